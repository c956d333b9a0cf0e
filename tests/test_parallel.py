"""The executor: serial, process pool and Dask LocalCluster agree with a plain loop, in task order;
a failing task is named; a dead worker's task is rerun; an unanswering scheduler is a one-line error."""

import os
import socket
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError, MissingExtraError
from heteronav.parallel import (PoolExecutor, SerialExecutor, TaskError, WorkerDiedError, check_scheduler_address,
                                make_executor)

ITEMS = list(range(7))


def slow_square(k, *, offset=0):
    """k^2 + offset, finishing in reverse order of k (later tasks sleep less)."""
    time.sleep(0.02 * (len(ITEMS) - k))
    return k * k + offset


def fail_on_three(k):
    if k == 3:
        raise ValueError("three is bad")
    return k


def die_once(k, *, marker_dir):
    """Kills its own worker the first time task 2 runs (a marker file says it already died once)."""
    marker = Path(marker_dir) / f"died_{k}"
    if k == 2 and not marker.exists():
        marker.write_text("x")
        os._exit(17)
    return 10 * k


def always_die(k):
    if k == 1:
        os._exit(9)
    return k


def closed_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there any more
    return port


EXPECTED = [k * k + 5 for k in ITEMS]


def test_serial_matches_loop_and_reports_progress():
    seen = []
    with SerialExecutor() as ex:
        out = ex.map(slow_square, ITEMS, offset=5, label="sq", progress=lambda d, t, l: seen.append((d, t, l)))
    assert out == EXPECTED
    assert seen[0] == (0, 7, "sq") and seen[-1] == (7, 7, "sq") and [d for d, _, _ in seen] == list(range(8))


@pytest.fixture(scope="module")
def pool():
    with PoolExecutor(2) as ex:
        yield ex


def test_pool_results_in_task_order(pool):
    seen = []
    assert pool.map(slow_square, ITEMS, offset=5, progress=lambda d, t, l: seen.append(d)) == EXPECTED
    assert sorted(seen) == seen and seen[-1] == len(ITEMS)
    assert pool.workers == 2 and pool.kind == "pool"


def scaled(x, *, factor):
    time.sleep(0.001 * (x % 5))  # finish out of order
    return factor * x


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(xs=st.lists(st.integers(-1000, 1000), max_size=12), factor=st.integers(-3, 3))
def test_pool_and_serial_equal_the_plain_loop(pool, xs, factor):
    expected = [factor * x for x in xs]
    assert SerialExecutor().map(scaled, xs, factor=factor) == expected
    assert pool.map(scaled, xs, factor=factor) == expected


def test_pool_names_the_failing_task(pool):
    names = [f"img_{k}.png" for k in ITEMS]
    with pytest.raises(TaskError, match=r"^task img_3\.png: ValueError: three is bad$") as err:
        pool.map(fail_on_three, ITEMS, names=names)
    assert isinstance(err.value.cause, ValueError)
    assert pool.map(abs, [-1, -2]) == [1, 2]  # still usable afterwards


def test_serial_names_the_failing_task():
    with pytest.raises(TaskError, match=r"^task tasks\[3\]: ValueError"):
        SerialExecutor().map(fail_on_three, ITEMS)


@pytest.mark.slow
def test_pool_reruns_the_task_of_a_dead_worker(pool, tmp_path):
    assert pool.map(die_once, ITEMS, marker_dir=str(tmp_path)) == [10 * k for k in ITEMS]
    assert (tmp_path / "died_2").exists()  # it really died once


@pytest.mark.slow
def test_pool_gives_up_on_a_task_that_always_kills_its_worker(tmp_path):
    with PoolExecutor(1, retries=1) as ex, pytest.raises(WorkerDiedError, match=r"^task tasks\[1\]: its worker died 2 times"):
        ex.map(always_die, [0, 1, 2])


def test_make_executor_choices_and_bad_input():
    assert isinstance(make_executor(workers=1), SerialExecutor)
    p = make_executor(workers=3)
    assert isinstance(p, PoolExecutor) and p.workers == 3 and p.threads >= 1
    p.close()
    with pytest.raises(InputError, match="^--workers"):
        make_executor(workers=0)
    with pytest.raises(InputError, match="^backend"):
        make_executor(backend="threads")
    with pytest.raises(InputError, match="^--scheduler"):
        make_executor(scheduler="tcp://127.0.0.1:1", backend="pool")
    for bad in ("127.0.0.1:8786", "tcp://host", "http://127.0.0.1:80", "tcp://127.0.0.1:99999"):
        with pytest.raises(InputError, match="^--scheduler"):
            check_scheduler_address(bad)
    assert check_scheduler_address(" tcp://127.0.0.1:8786 ") == "tcp://127.0.0.1:8786"


def test_missing_dask_extra_is_named(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(MissingExtraError, match=r"heteronav\[dask\]"):
        make_executor(workers=2, backend="dask")


# --- Dask ------------------------------------------------------------------------------------------

def _need_dask():
    pytest.importorskip("distributed", reason="the dask extra is not installed")


@pytest.fixture(scope="module")
def dask_ex():
    _need_dask()
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers cannot import the test module
    ex = make_executor(workers=2, backend="dask")
    try:
        assert ex.address.startswith("tcp://127.0.0.1:")  # loopback only
        yield ex
    finally:
        ex.close()


def test_dask_localcluster_results_in_task_order(dask_ex):
    seen = []
    assert dask_ex.map(slow_square, ITEMS, offset=5, progress=lambda d, t, l: seen.append(d)) == EXPECTED
    assert seen[0] == 0 and seen[-1] == len(ITEMS) and dask_ex.workers == 2


def test_dask_names_the_failing_task(dask_ex):
    with pytest.raises(TaskError, match=r"^task p3: ValueError: three is bad$"):
        dask_ex.map(fail_on_three, ITEMS, names=[f"p{k}" for k in ITEMS])


def test_dask_joins_a_running_scheduler_by_address(dask_ex):
    with make_executor(scheduler=dask_ex.address) as joined:
        assert joined.kind == "dask" and joined.workers == 2
        assert joined.map(slow_square, ITEMS, offset=5) == EXPECTED


@pytest.mark.slow
def test_dask_reruns_the_task_of_a_dead_worker(dask_ex, tmp_path):
    assert dask_ex.map(die_once, ITEMS, marker_dir=str(tmp_path)) == [10 * k for k in ITEMS]
    assert (tmp_path / "died_2").exists()


def test_unreachable_scheduler_is_a_one_line_error_within_seconds():
    _need_dask()
    from heteronav.parallel import DaskExecutor

    port = closed_port()
    t0 = time.perf_counter()
    with pytest.raises(InputError, match=rf"^--scheduler: no Dask scheduler answered at tcp://127\.0\.0\.1:{port}") as err:
        DaskExecutor(scheduler=f"tcp://127.0.0.1:{port}", connect_timeout_s=1.5)
    assert time.perf_counter() - t0 < 15
    assert "\n" not in str(err.value)


def test_single_blas_thread_limits_blas_in_the_block_only():
    """Inside the block every BLAS pool of this process has one thread; afterwards the former counts."""
    threadpoolctl = pytest.importorskip("threadpoolctl", reason="the parallel extra (threadpoolctl) is not installed")
    import numpy  # noqa: F401 (loads its BLAS)

    from heteronav.parallel import single_blas_thread

    def blas():
        return [p["num_threads"] for p in threadpoolctl.threadpool_info() if p["user_api"] == "blas"]

    before = blas()
    assert before  # numpy's BLAS is seen
    with single_blas_thread():
        inside = blas()
    assert inside and all(n == 1 for n in inside)
    assert blas() == before
