"""The representative part of the reliability sweep (``benchmarks/reliability_bench.py --quick``):
a few cases of every class over several commands as real ``heteronav`` subprocesses under a memory
limit and a timeout, and interrupts at random (seeded) moments of a ``survey``. The full sweep
(every class over every subcommand) is the benchmark; its counts are in
``benchmarks/results/reliability.md``."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "reliability_bench.py"


def _bench():
    sys.path.insert(0, str(BENCH.parent))
    spec = importlib.util.spec_from_file_location("reliability_bench", BENCH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["reliability_bench"] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_representative_bad_inputs_and_interrupts(tmp_path):
    rb = _bench()
    res = rb.sweep(tmp_path, quick=True, workers=2, timeout_s=120, memory_gb=2.0, limit_gb=2.5,
                   rng=np.random.default_rng(16), interrupts=3)
    assert all(c["rc"] == 0 for c in res["controls"].values()), res["controls"]
    summary = rb.summarise(res)
    classes = set(summary["by_class"])
    assert {"damaged_file", "special_file", "nan_value", "out_of_range", "non_positive_height", "resource",
            "output_target", "markup"} <= classes, classes
    failed = [(o.id, o.rc, o.notes) for o in res["cases"] if not o.ok]
    assert failed == []
    t = summary["total"]
    assert t["tracebacks"] == t["wrong_exit_0"] == t["partial_outputs"] == t["hangs"] == t["over_memory"] == 0
    assert t["peak_rss_mb"] < 2048
    (trials,) = res["interrupts"]
    assert trials["n"] == 3 and trials["ok"] == 3, trials


def test_the_harness_sees_a_traceback_a_wrong_exit_0_and_a_partial_output(tmp_path, monkeypatch):
    """The sweep's judge on made-up runs: each failure kind is counted (no case that cannot fail)."""
    rb = _bench()
    out = tmp_path / "o"

    def fake(text, rc, write=False):
        def run_argv(argv, timeout_s, mem_bytes, cwd, env=None):
            if write:
                out.mkdir()
                (out / "half.txt").write_text("x")
            return rc, 0.1, 50.0, text
        return run_argv

    case = rb.Case("c", "damaged_file", "plan", ["plan"], "error", str(out))
    judge = dict(timeout_s=5, mem_bytes=1 << 30, mem_limit_mb=2048, cwd=tmp_path, control_rc={})
    cases = {
        "traceback": fake("Traceback (most recent call last):\n  ...\nValueError: x\n", 1),
        "wrong_exit_0": fake("done\n", 0),
        "partial_output": fake("error: x\n", 2, write=True),
        "hang": fake("", None),
    }
    for kind, run in cases.items():
        monkeypatch.setattr(rb, "run_argv", run)
        o = rb.run_case(case, **judge)
        assert getattr(o, kind) and not o.ok, kind
        if out.exists():
            import shutil
            shutil.rmtree(out)
    monkeypatch.setattr(rb, "run_argv", fake("error: plan: bad\n", 2))
    o = rb.run_case(case, **judge)
    assert o.ok and o.one_line
