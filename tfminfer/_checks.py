"""Argument checks shared by every public function.

Each check returns the value in its canonical type or raises
:class:`~tfminfer.errors.InputError` with one message shape: the argument's
name, what was expected (with the unit in brackets), what was given, and, where
it helps, how to fix it. Booleans are never numbers here: ``pixel_size=True``
is refused, not read as 1.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from tfminfer.errors import InputError

__all__ = [
    "choice",
    "finite_pair",
    "flag",
    "nonnegative_float",
    "positive_float",
    "positive_int",
    "regular_file",
    "real",
]


def real(value) -> float:
    """``value`` as a float if it is a real number (not a bool or a string), else NaN."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        return math.nan
    return float(value)


def _unit(unit):
    return f" [{unit}]" if unit else ""


def _fix(fix):
    return f"; {fix}" if fix else ""


def positive_float(value, name, *, unit=None, fix=None) -> float:
    """``value`` as a finite float > 0."""
    v = real(value)
    if not (math.isfinite(v) and v > 0):
        raise InputError(
            f"{name} must be a positive finite number{_unit(unit)}; got {value!r}{_fix(fix)}")
    return v


def nonnegative_float(value, name, *, unit=None, fix=None) -> float:
    """``value`` as a finite float >= 0."""
    v = real(value)
    if not (math.isfinite(v) and v >= 0):
        raise InputError(f"{name} must be a finite number >= 0{_unit(unit)}; got {value!r}"
                         f"{_fix(fix)}")
    return v


def positive_int(value, name, *, minimum=1, fix=None) -> int:
    """``value`` as an int >= ``minimum`` (integral floats such as 3.0 are accepted)."""
    v = real(value)
    if not (math.isfinite(v) and v == int(v) and int(v) >= minimum):
        what = "a positive integer" if minimum == 1 else f"an integer >= {minimum}"
        raise InputError(f"{name} must be {what}; got {value!r}{_fix(fix)}")
    return int(v)


def regular_file(path, what):
    """InputError unless ``path`` is a regular file (not missing, not a folder, FIFO,
    device or socket, which would hang or mislead a reader); returns it as a Path."""
    from pathlib import Path

    p = Path(path)
    try:
        ok = p.is_file()
        exists = ok or p.exists()
    except OSError as err:  # e.g. a name too long for the file system
        raise InputError(f"{path}: cannot be read ({err.strerror}) ({what})") from None
    if not exists:
        raise InputError(f"{p}: no such file ({what}); check the path (relative paths start "
                         f"from {Path.cwd()})")
    if not ok:
        raise InputError(f"{p}: not a regular file ({what}): a folder, pipe or device cannot be "
                         "read as one; give the file itself")
    return p


def flag(value, name) -> bool:
    """``value`` if it is True or False (numpy booleans included)."""
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(f"{name} must be True or False; got {value!r}")
    return bool(value)


def choice(value, name, options):
    """``value`` if it is one of ``options``."""
    if not isinstance(value, str) or value not in options:
        raise InputError(f"{name} must be one of {', '.join(map(repr, options))}; got {value!r}")
    return value


def finite_pair(value, name, *, unit=None) -> tuple[float, float]:
    """``value`` as two finite floats, e.g. an ``(x, y)`` origin."""
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        arr = np.array([])
    if arr.shape != (2,) or not np.isfinite(arr).all() or isinstance(value, (bool, str)):
        raise InputError(f"{name} must be two finite numbers (x, y){_unit(unit)}; got {value!r}")
    return float(arr[0]), float(arr[1])
