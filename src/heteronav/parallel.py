"""Map a function over tasks: in this process, on a pool of the machine's cores, or on Dask.

One interface, :class:`Executor`, with three implementations:

- :class:`SerialExecutor`: in this process, one task after the other (``--workers 1``).
- :class:`PoolExecutor`: a :class:`concurrent.futures.ProcessPoolExecutor` of ``workers`` processes
  (default: every core) started with the ``spawn`` context, so numba and OpenCV start clean in each
  worker (no forked thread pools). Each worker limits OpenCV's and numba's own threads to
  ``cpu_count // workers`` so the pool does not oversubscribe the cores.
- :class:`DaskExecutor`: ``dask.distributed`` (the ``dask`` extra): joins a running scheduler
  (``scheduler="tcp://HOST:PORT"``) or starts a ``LocalCluster`` of ``workers`` processes on the
  loopback interface.

Every executor returns the results **in task order**, calls the progress hook as tasks finish,
re-raises a task's exception as :class:`TaskError` naming the task, and reruns the task of a worker
that died: Dask's scheduler does that itself (up to its ``allowed-failures``); the process pool is
rebuilt and the lost tasks resubmitted, at most ``retries`` times, and then a
:class:`WorkerDiedError` names the task. Tasks must be module-level functions with small, picklable
arguments (paths, numbers) that return small results or write their products to disk through
:mod:`heteronav.io.atomic`, so memory stays flat however many tasks there are.

Examples
--------
>>> with make_executor(workers=1) as ex:
...     ex.map(abs, [-2, 3, -4], label="abs")
[2, 3, 4]
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import os
import re
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from heteronav.errors import HeteronavError, InputError, MissingExtraError
from heteronav.progress import ProgressHook

#: Seconds to wait for a Dask scheduler to answer before ``--scheduler`` is an error.
CONNECT_TIMEOUT_S = 5.0
#: Seconds to wait for a LocalCluster to start its workers.
CLUSTER_START_TIMEOUT_S = 60.0
#: Times the process pool is rebuilt after a worker died, before the task is given up.
POOL_RETRIES = 2
BACKENDS = ("auto", "serial", "pool", "dask")
_ADDRESS = re.compile(r"^(tcp|tls)://[^\s:/]+:\d{1,5}$")


class TaskError(HeteronavError):
    """A task raised: the message names the task and the original error (kept as ``cause``)."""

    def __init__(self, task: str, cause: BaseException) -> None:
        msg = str(cause).splitlines()[0] if str(cause) else ""
        super().__init__(f"task {task}: {type(cause).__name__}: {msg}" if msg else f"task {task}: {type(cause).__name__}")
        self.task = task
        self.cause = cause


class WorkerDiedError(HeteronavError):
    """The worker running a task died (killed, out of memory) more often than the retries allow."""

    def __init__(self, task: str, attempts: int) -> None:
        super().__init__(f"task {task}: its worker died {attempts} times (killed or out of memory); giving up")
        self.task = task
        self.attempts = attempts


def cpu_count() -> int:
    """Cores this process may use (the affinity mask where the OS has one)."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except (AttributeError, OSError):
        return max(os.cpu_count() or 1, 1)


def _task_names(names: Sequence[str] | None, n: int, label: str) -> list[str]:
    if names is None:
        return [f"{label}[{i}]" for i in range(n)]
    names = [str(s) for s in names]
    if len(names) != n:
        raise InputError(f"names: expected {n} task names, got {len(names)}")
    return names


class Executor:
    """Maps a function over tasks. Use as a context manager (or call :meth:`close`).

    Attributes
    ----------
    kind : str
        ``"serial"``, ``"pool"`` or ``"dask"``.
    workers : int
        Processes (serial: 1) the tasks are spread over.
    """

    kind = "abstract"
    workers = 1

    def map(self, fn: Callable, items: Sequence, *, label: str = "tasks", names: Sequence[str] | None = None,
            progress: ProgressHook | None = None, **common: Any) -> list:
        """``[fn(item, **common) for item in items]``, run on this executor.

        Parameters
        ----------
        fn : callable
            A module-level function (it is pickled by reference to the workers).
        items : sequence
            One small, picklable argument per task (a path, an index, a tuple).
        label : str
            The progress label, and the prefix of default task names ``label[i]``.
        names : sequence of str, optional
            A name per task for errors (e.g. the image file).
        progress : ProgressHook, optional
            Called as ``progress(done, total, label)`` as tasks finish (in any order).
        **common
            Keyword arguments passed to every task.

        Returns
        -------
        list
            The results, in the order of ``items``.

        Raises
        ------
        TaskError
            When a task raises (the first failure seen; the other tasks are not waited for).
        WorkerDiedError
            When a task's worker died more often than the executor retries.
        """
        raise NotImplementedError

    def close(self) -> None:
        """Release the workers (idempotent)."""

    def describe(self) -> str:
        """A short description for logs and reports, e.g. ``"pool of 2 processes"``."""
        return self.kind

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SerialExecutor(Executor):
    """Runs every task in this process, in order."""

    kind = "serial"
    workers = 1

    def map(self, fn, items, *, label="tasks", names=None, progress=None, **common):
        items = list(items)
        names = _task_names(names, len(items), label)
        out = []
        if progress:
            progress(0, len(items), label)
        for k, item in enumerate(items):
            try:
                out.append(fn(item, **common))
            except Exception as exc:  # noqa: BLE001 (re-raised, named)
                raise TaskError(names[k], exc) from exc
            if progress:
                progress(k + 1, len(items), label)
        return out

    def describe(self) -> str:
        return "serial (this process)"


def _limit_threads(threads: int) -> None:
    """Pool initializer: at most ``threads`` OpenCV, numba and BLAS threads in this worker.

    BLAS (NumPy's OpenBLAS) is limited through ``threadpoolctl`` when it is installed (the
    ``parallel`` extra): without the limit every worker runs a BLAS thread per core, and on a
    machine whose cores are all busy a small product can take 50 times longer, the threads waiting
    for each other.
    """
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(threads)  # BLAS and OpenMP pools of this process, for its lifetime
    except ImportError:
        pass
    try:
        import cv2

        cv2.setNumThreads(threads)
    except ImportError:  # pragma: no cover: OpenCV is a core dependency
        pass
    try:
        import numba

        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    except ImportError:  # pragma: no cover
        pass


@contextlib.contextmanager
def single_blas_thread():
    """One BLAS thread in this process while the block runs (``threadpoolctl``, the ``parallel``
    extra; without it nothing changes).

    For the calling process's serial work on small matrices (the stitcher's pose refinement and
    telemetry check): a multithreaded BLAS gains nothing there, and on a machine whose cores are
    busy (the pool's workers, other jobs) its threads wait for each other: a 288 x 48 SVD took
    670 ms instead of 2.5 ms at a load average of 13 on 2 cores.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        yield
        return
    with threadpool_limits(1, user_api="blas"):
        yield


class PoolExecutor(Executor):
    """A process pool (``spawn`` context) of ``workers`` processes; default every core.

    Parameters
    ----------
    workers : int, optional
        Processes; default :func:`cpu_count`.
    threads_per_worker : int, optional
        OpenCV / numba threads in each worker; default ``max(1, cpu_count() // workers)``.
    retries : int
        Times the pool is rebuilt and the unfinished tasks resubmitted after a worker died.
    context : {"spawn", "forkserver"}
        The multiprocessing start method.
    """

    kind = "pool"

    def __init__(self, workers: int | None = None, *, threads_per_worker: int | None = None,
                 retries: int = POOL_RETRIES, context: str = "spawn") -> None:
        n = cpu_count() if workers is None else int(workers)
        if n < 1:
            raise InputError(f"--workers: expected an integer >= 1, got {workers}")
        if context not in ("spawn", "forkserver"):
            raise InputError(f"context: expected spawn or forkserver, got {context!r}")
        self.workers = n
        self.threads = max(1, cpu_count() // n) if threads_per_worker is None else int(threads_per_worker)
        self.retries = int(retries)
        self._ctx = mp.get_context(context)
        self._pool: ProcessPoolExecutor | None = None

    def _get_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(self.workers, mp_context=self._ctx, initializer=_limit_threads,
                                             initargs=(self.threads,))
        return self._pool

    def _drop_pool(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def map(self, fn, items, *, label="tasks", names=None, progress=None, **common):
        items = list(items)
        names = _task_names(names, len(items), label)
        n = len(items)
        results: list = [None] * n
        deaths = [0] * n
        todo = deque(range(n))
        finished = 0
        window = 2 * self.workers  # tasks handed to the pool at a time: memory stays flat
        if progress:
            progress(0, n, label)
        while todo:
            pool = self._get_pool()
            inflight: dict = {}
            broken = False
            while (todo or inflight) and not broken:
                try:
                    while todo and len(inflight) < window:
                        k = todo.popleft()
                        inflight[pool.submit(fn, items[k], **common)] = k
                except BrokenProcessPool:
                    todo.appendleft(k)
                    broken = True
                    break
                ready, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
                for f in sorted(ready, key=inflight.get):
                    exc = f.exception()
                    if isinstance(exc, BrokenProcessPool):
                        broken = True
                        continue
                    k = inflight.pop(f)
                    if exc is not None:
                        self._drop_pool()
                        raise TaskError(names[k], exc) from exc
                    results[k] = f.result()
                    finished += 1
                    if progress:
                        progress(finished, n, label)
            if broken:
                # A worker died and the pool is unusable: the tasks that were in it are suspect. The
                # pool is rebuilt and they are resubmitted, at most `retries` times each.
                self._drop_pool()
                lost = sorted(inflight.values())
                for k in lost:
                    deaths[k] += 1
                    if deaths[k] > self.retries:
                        raise WorkerDiedError(names[k], deaths[k])
                todo.extendleft(reversed(lost))
        return results

    def close(self) -> None:
        self._drop_pool()

    def describe(self) -> str:
        return f"pool of {self.workers} processes x {self.threads} threads"


def _require_distributed():
    try:
        import distributed
    except ImportError:
        raise MissingExtraError("dask.distributed", "dask") from None
    return distributed


def check_scheduler_address(address: str) -> str:
    """``address`` if it reads ``tcp://HOST:PORT`` (or ``tls://``); else InputError naming ``--scheduler``."""
    a = str(address).strip()
    if not _ADDRESS.match(a) or not 0 < int(a.rsplit(":", 1)[1]) < 65536:
        raise InputError(f"--scheduler: expected tcp://HOST:PORT, got {address!r}")
    return a


class DaskExecutor(Executor):
    """Tasks scheduled by ``dask.distributed`` (the ``dask`` extra).

    Parameters
    ----------
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a running scheduler to join; its workers must have heteronav
        installed and see the same paths as this machine (a shared file system).
    workers : int, optional
        Without ``scheduler``: start a ``LocalCluster`` of this many worker processes (default every
        core), one task thread each, listening on 127.0.0.1 only; numba and OpenCV get
        ``cpu_count() // workers`` threads in each.
    threads_per_worker : int, optional
        numba / OpenCV threads in each LocalCluster worker; default ``max(1, cpu_count() // workers)``.
    connect_timeout_s : float
        How long a scheduler may take to answer.

    Raises
    ------
    MissingExtraError
        If ``distributed`` is not installed.
    InputError
        Naming ``--scheduler``, for a malformed address or a scheduler that does not answer in time.
    """

    kind = "dask"

    def __init__(self, scheduler: str | None = None, workers: int | None = None, *,
                 threads_per_worker: int | None = None, connect_timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        distributed = _require_distributed()
        self._cluster = None
        self._client = None
        self.scheduler = None if scheduler is None else check_scheduler_address(scheduler)
        if self.scheduler is not None:
            try:
                self._client = distributed.Client(self.scheduler, timeout=f"{connect_timeout_s}s",
                                                  set_as_default=False)
            except (OSError, TimeoutError) as exc:
                raise InputError(f"--scheduler: no Dask scheduler answered at {self.scheduler} within "
                                 f"{connect_timeout_s:g} s ({type(exc).__name__})") from None
            self.workers = max(len(self._client.scheduler_info().get("workers", {})), 1)
            return
        n = cpu_count() if workers is None else int(workers)
        if n < 1:
            raise InputError(f"--workers: expected an integer >= 1, got {workers}")
        self.workers = n
        threads = str(max(1, cpu_count() // n) if threads_per_worker is None else int(threads_per_worker))
        self._cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                 env={"NUMBA_NUM_THREADS": threads, "OPENCV_FOR_THREADS_NUM": threads},
                                                 host="127.0.0.1", dashboard_address=None,
                                                 scheduler_port=0, silence_logs=logging.CRITICAL,
                                                 timeout=f"{CLUSTER_START_TIMEOUT_S}s")
        self._client = distributed.Client(self._cluster, set_as_default=False)

    @property
    def address(self) -> str:
        """The scheduler's address (the one joined, or the LocalCluster's)."""
        return self._client.scheduler.address

    def map(self, fn, items, *, label="tasks", names=None, progress=None, **common):
        distributed = _require_distributed()
        items = list(items)
        names = _task_names(names, len(items), label)
        n = len(items)
        if progress:
            progress(0, n, label)
        if n == 0:
            return []
        futs = self._client.map(fn, items, pure=False, **common)
        index = {f.key: k for k, f in enumerate(futs)}
        failed: dict[int, BaseException] = {}
        finished = 0
        try:
            for f in distributed.as_completed(futs, loop=self._client.loop):
                if f.status == "error":
                    failed[index[f.key]] = f.exception()
                    break
                finished += 1
                if progress:
                    progress(finished, n, label)
            if failed:
                k = min(failed)
                exc = failed[k]
                if type(exc).__name__ == "KilledWorker":
                    raise WorkerDiedError(names[k], int(getattr(exc, "allowed_failures", 0) or 0) + 1) from exc
                raise TaskError(names[k], exc) from exc
            return self._client.gather(futs)
        finally:
            for f in futs:
                f.release()

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def describe(self) -> str:
        where = self.scheduler or "LocalCluster on 127.0.0.1"
        return f"dask ({where}), {self.workers} workers"


def make_executor(workers: int | None = None, scheduler: str | None = None, backend: str = "auto") -> Executor:
    """The executor that ``--workers`` / ``--scheduler`` / ``--dask`` ask for.

    Parameters
    ----------
    workers : int, optional
        Processes; default every core. ``1`` with ``backend="auto"`` runs in this process.
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a Dask scheduler to join (implies ``backend="dask"``).
    backend : {"auto", "serial", "pool", "dask"}
        ``auto``: Dask when a scheduler is given, serial for one worker, else a process pool.

    Raises
    ------
    InputError
        For an unknown backend, ``workers < 1``, or a scheduler with a non-Dask backend.
    """
    if backend not in BACKENDS:
        raise InputError(f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
    if workers is not None and int(workers) < 1:
        raise InputError(f"--workers: expected an integer >= 1, got {workers}")
    if scheduler is not None:
        if backend not in ("auto", "dask"):
            raise InputError(f"--scheduler: a scheduler needs the dask backend, not {backend!r}")
        return DaskExecutor(scheduler=scheduler)
    if backend == "dask":
        return DaskExecutor(workers=workers)
    if backend == "serial" or (backend == "auto" and workers is not None and int(workers) == 1):
        return SerialExecutor()
    return PoolExecutor(workers)


def run_map(executor: Executor | None, fn: Callable, items: Sequence, **kwargs) -> list:
    """``executor.map(fn, items, **kwargs)``, or serially in this process when ``executor`` is None."""
    return (executor or SerialExecutor()).map(fn, items, **kwargs)


__all__ = ["BACKENDS", "CONNECT_TIMEOUT_S", "DaskExecutor", "Executor", "PoolExecutor", "SerialExecutor", "single_blas_thread",
           "TaskError", "WorkerDiedError", "check_scheduler_address", "cpu_count", "make_executor", "run_map"]
