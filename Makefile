# The README's two commands: `make demo` and `make test`. Each sets itself up on a fresh machine.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
DEMO_OUT ?= out/demo

.PHONY: demo test install bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	$(PY) -m pip install -q --no-deps 'djitellopy>=2.5,<3'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/heteronav demo --out $(DEMO_OUT)

# Every test, the slow ones included (-m "slow or not slow" overrides any marker filter), and the
# doctests of the package. pytest's exit 5 (no test collected) is a failure like any other.
test: $(STAMP)
	$(PY) -m pytest -q -n 2 -m "slow or not slow" --durations=15 tests
	$(PY) -m pytest -q -p no:cacheprovider --doctest-modules src/heteronav

bench: $(STAMP)
	$(PY) benchmarks/run_all.py

clean:
	rm -rf $(VENV) out .pytest_cache
