"""Timing helper shared by the benchmark scripts (run as ``python benchmarks/<name>.py``)."""

import threading
import time


def best_of(repeats, fn, *args, **kwargs):
    """Shortest wall time of ``repeats`` calls ``fn(*args, **kwargs)`` [s]."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(*args, **kwargs)
        times.append(time.perf_counter() - t0)
    return min(times)


class PeakMemory:
    """Largest sum of the resident sizes [MB] of process ``pid`` and its children, sampled
    every ``interval`` s in a thread while the ``with`` block runs (``.peak``)."""

    def __init__(self, pid, interval=0.1):
        import psutil  # only the memory benchmarks need it

        self._root, self._interval, self._psutil = psutil.Process(pid), interval, psutil
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self.peak = 0.0

    def _sample(self):
        while not self._done.is_set():
            try:
                tree = [self._root, *self._root.children(recursive=True)]
                self.peak = max(self.peak, sum(p.memory_info().rss for p in tree) / 2**20)
            except self._psutil.Error:
                pass
            time.sleep(self._interval)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._done.set()
        self._thread.join()
