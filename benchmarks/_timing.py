"""Timing helper shared by the benchmark scripts (run as ``python benchmarks/<name>.py``)."""

import time


def best_of(repeats, fn, *args, **kwargs):
    """Shortest wall time of ``repeats`` calls ``fn(*args, **kwargs)`` [s]."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(*args, **kwargs)
        times.append(time.perf_counter() - t0)
    return min(times)
