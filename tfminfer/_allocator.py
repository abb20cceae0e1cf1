"""glibc's allocator, where a long run needs it to give memory back (Linux only; elsewhere
these calls do nothing).

Threads that each allocate and free arrays of tens of MB (the writers of a movie's
outputs, :mod:`tfminfer.pipeline`) each get an allocator arena of their own, and glibc
raises its mmap threshold to the size of the largest array freed (up to 32 MB), so those
arrays come from the arenas and what is freed there stays resident: the sum of every
arena's high-water mark, not what is in use.
"""

from __future__ import annotations

import ctypes
import sys

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters


def _libc():
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL("libc.so.6")
    except OSError:  # not glibc
        return None


_LIBC = _libc()


def trim() -> None:
    """Return the free memory of every arena to the system (``malloc_trim(0)``)."""
    if _LIBC is not None and hasattr(_LIBC, "malloc_trim"):
        _LIBC.malloc_trim(0)


def set_option(parameter: int, value: int) -> None:
    """``mallopt(parameter, value)``."""
    if _LIBC is not None and hasattr(_LIBC, "mallopt"):
        _LIBC.mallopt(parameter, value)
