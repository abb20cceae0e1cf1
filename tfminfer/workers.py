"""Independent tasks on local worker processes or a Dask cluster: one layer for every job.

Frames of a movie (:mod:`tfminfer.movie`), points of a parameter sweep
(:mod:`tfminfer.sweep`) and anything else made of independent, deterministic tasks run
through :func:`run_tasks`: serially in this process, on local processes
(:class:`concurrent.futures.ProcessPoolExecutor`), or on a ``dask.distributed``
cluster. Results come back as they finish, with the index of their task, so the
caller can record each at once (a killed job loses only the tasks in flight) and
put them in order itself: which worker ran a task, and when, never changes its result.

Each worker process limits the BLAS and OpenMP libraries to one thread, so that two
workers on two cores do not each start a pool of threads that fight over them, and
ends when its parent is killed (Linux), so that no worker outlives an interrupted job.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

from tfminfer._allocator import M_MMAP_THRESHOLD, M_TRIM_THRESHOLD, set_option
from tfminfer._checks import positive_int
from tfminfer.errors import InputError

__all__ = ["LATER", "SCHEDULER_TIMEOUT", "connect", "default_workers", "run_tasks"]

#: How long to wait for a dask scheduler before saying it cannot be reached.
SCHEDULER_TIMEOUT = "10s"

#: What an iterator of tasks yields to :func:`run_tasks` when its next task depends on a
#: result not yet in: nothing is submitted until another task finishes.
LATER = object()


def default_workers() -> int:
    """The cores this process may use (its CPU affinity where the system tells it)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _start_worker(parent: int) -> None:
    """Initialise a local worker: one BLAS/OpenMP thread, and stop when the parent dies.

    A worker of a parent killed with SIGKILL would otherwise finish its task and wait,
    reparented, for work that never comes; on Linux the kernel sends it SIGKILL when the
    parent goes (``PR_SET_PDEATHSIG``).
    """
    from threadpoolctl import threadpool_limits

    _load_blas()
    threadpool_limits(1)
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL)  # 1 = PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # no prctl: the worker ends when its pipe breaks
            pass
    if os.getppid() != parent:  # the parent died before the line above
        os._exit(1)


def _load_blas():
    """Load numpy's and scipy's BLAS libraries: a thread limit reaches only the libraries
    loaded when it is set (scipy's OpenBLAS, loaded by the first task, ran two threads in
    the local workers of a parent that had not loaded it, and in a Dask worker's first
    task)."""
    import numpy  # noqa: F401
    import scipy.linalg  # noqa: F401


def _single_threaded_call(fn, task):
    """``fn(task)`` with one BLAS/OpenMP thread: a Dask worker process is not started by us,
    so its thread pools are limited per task (two workers on two cores would otherwise
    each run a pool of two threads)."""
    from threadpoolctl import threadpool_limits

    _load_blas()
    with threadpool_limits(1):
        return fn(task)


def _tune_dask_worker(dask_worker) -> None:
    """Make a Dask worker fit for the frames (run on each worker by ``client.run``).

    - Its statistical profiler is stopped: it samples the running tasks every 10 ms on
      the worker's event loop, which must take the GIL from tasks that spend much of
      their time in Python (a 10-frame movie on a 2-worker LocalCluster: 247 s with it,
      145 s without, under load). The dashboard's profile page stays empty.
    - glibc's allocator gets back its large thresholds: Dask's nanny starts workers
      with ``MALLOC_TRIM_THRESHOLD_=65536``, which also fixes the mmap threshold at its
      128 kB floor, so that every array of a frame is mapped and unmapped afresh (one
      2048² frame: 16-18 s against 11 s; with the thresholds below, 10.4-11 s). The
      values are glibc's own dynamic maximum (32 MB) and twice it.
    """
    for name in ("profile", "profile-cycle"):
        callback = dask_worker.periodic_callbacks.pop(name, None)
        if callback is not None:
            callback.stop()
    set_option(M_MMAP_THRESHOLD, 32 * 2**20)
    set_option(M_TRIM_THRESHOLD, 64 * 2**20)


def connect(scheduler: Any):
    """A ``distributed.Client`` for ``scheduler`` (an address or a client), checked now.

    Returns ``(client, owned)``: ``owned`` is True when this call made the client (the
    caller closes it).

    Raises
    ------
    InputError
        Without the ``dask`` extra, or when the scheduler cannot be reached within
        :data:`SCHEDULER_TIMEOUT`.
    """
    try:
        from distributed import Client
    except ImportError:
        raise InputError("a dask scheduler needs the optional extra: "
                         "pip install 'tfminfer[dask]'") from None
    if isinstance(scheduler, Client):
        return scheduler, False
    if not isinstance(scheduler, str):
        raise InputError(f"scheduler: expected an address such as 'tcp://host:8786' or a "
                         f"distributed.Client, got {type(scheduler).__name__}")
    try:
        return Client(scheduler, timeout=SCHEDULER_TIMEOUT), True
    except (OSError, TimeoutError, ValueError) as err:
        raise InputError(f"cannot reach the dask scheduler at {scheduler!r} within "
                         f"{SCHEDULER_TIMEOUT} ({type(err).__name__}); check the address and "
                         "that the scheduler is running") from None
    except Exception as err:  # something answered there that is not a scheduler
        raise InputError(f"{scheduler!r} answered, but not as a dask scheduler "
                         f"({type(err).__name__}); check the address and port") from None


def run_tasks(fn: Callable, tasks: Sequence | Iterator, *, workers: int = 1, client=None,
              in_flight: int | None = None) -> Iterator[tuple[int, Any]]:
    """Run ``fn(task)`` for every task; yield ``(index, result)`` as each finishes.

    Parameters
    ----------
    fn : callable
        A module-level function (it is pickled to the workers).
    tasks : sequence or iterator
        Its arguments, one per call; each is pickled to a worker. An iterator is read
        only when a worker can take a task, after the results before it were yielded,
        so its next task may depend on them; it yields :data:`LATER` when that task
        waits for a result still running (the index counts the tasks it yields).
    workers : int
        Local processes; 1 runs the tasks here, in order (ignored with ``client``).
    client : distributed.Client, optional
        Run on this Dask cluster instead (see :func:`connect`).
    in_flight : int, optional
        Most tasks submitted and not yet collected (default twice the workers), so
        that a long job holds a bounded number of inputs and results in memory.

    Yields
    ------
    (int, object)
        The task's index in ``tasks`` and ``fn``'s result. An exception in a task is
        raised here, and the tasks not yet started are cancelled.
    """
    workers = positive_int(workers, "workers", fix="give the number of local processes (>= 1)")
    following = iter(tasks)
    if client is None and workers == 1:
        for k, task in enumerate(following):
            if task is LATER:
                raise RuntimeError("a task waits for a result, but tasks run one at a time "
                                   "here: nothing can finish before it")
            yield k, fn(task)
        return
    if client is not None:
        from distributed import wait as dask_wait

        limit = in_flight or 2 * max(1, len(client.scheduler_info().get("workers", {})))
        try:
            client.run(_tune_dask_worker)
        except Exception:  # noqa: BLE001 - a cluster may refuse; the tasks run either way
            pass

        def submit(task):
            return client.submit(_single_threaded_call, fn, task, pure=False)

        def wait_some(pending):
            return dask_wait(pending, return_when="FIRST_COMPLETED").done

        yield from _bounded(following, submit, wait_some, limit)
        return
    with ProcessPoolExecutor(max_workers=workers, initializer=_start_worker,
                             initargs=(os.getpid(),)) as pool:
        def submit(task):
            return pool.submit(fn, task)

        def wait_some(pending):
            return wait(pending, return_when=FIRST_COMPLETED).done

        try:
            yield from _bounded(following, submit, wait_some, in_flight or 2 * workers)
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def _bounded(tasks, submit, wait_some, limit):
    """Keep at most ``limit`` futures pending; yield ``(index, result)`` as they finish."""
    index = {}
    count = 0
    more = True
    while more or index:
        while more and len(index) < limit:
            task = next(tasks, _END)
            if task is _END:
                more = False
            elif task is LATER:
                break
            else:
                index[submit(task)] = count
                count += 1
        if not index:
            if more:
                raise RuntimeError("a task waits for a result, but no task is running")
            return
        for fut in wait_some(list(index)):
            k = index.pop(fut)
            try:
                result = fut.result()
            except BaseException:
                for other in index:
                    other.cancel()
                raise
            yield k, result


_END = object()
