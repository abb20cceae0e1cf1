"""What every traction loader of :mod:`tfminfer.io` shares.

A loader turns one path into a :class:`_Source`: the frames as the file has
them (:class:`_Frame`, NaN = invalid, coordinates in the file's units) and the
units the file declares. :mod:`tfminfer.io.traction` then converts units,
coordinates and sign once, for every format. The unit and column-name aliases
and the guard that turns a third-party reader's errors into
:class:`~tfminfer.errors.InputError` live here too.
"""

from __future__ import annotations

import re
import struct
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tifffile
from scipy.io.matlab import MatReadError

from tfminfer.errors import InputError
from tfminfer.traction import TractionField


@dataclass
class _Frame:
    """One frame as the file has it: NaN = invalid, coordinates in file units."""

    tx: np.ndarray
    ty: np.ndarray
    x: np.ndarray | None = None  # None: a bare grid with no coordinates
    y: np.ndarray | None = None
    element_size: float | None = None
    label: str | None = None


@dataclass
class _Source:
    """What a loader found in one path."""

    path: Path
    format: str
    frames: list[_Frame]
    length_unit: str | None = None  # declared by the file
    traction_unit: str | None = None
    files: list[str] = field(default_factory=list)
    info: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)  # become TractionWarnings


@dataclass(frozen=True)
class _Options:
    format: str
    units: str | None
    pixel_size: float | None
    coordinates: str | None
    sign: float
    variables: dict | None
    grid_step: float | None
    image_shape: tuple[int, int] | None
    image_pixel_size: float | None = None


_LENGTH_ALIASES = {
    "px": "px", "pix": "px", "pixel": "px", "pixels": "px",
    "um": "um", "µm": "um", "μm": "um", "micron": "um", "microns": "um",
    "micrometer": "um", "micrometre": "um", "micrometers": "um", "micrometres": "um",
    "sim": "sim",
}  # fmt: skip
_TRACTION_ALIASES = {
    "pa": "Pa", "n/m2": "Pa", "n/m^2": "Pa", "n/m²": "Pa",
    "kpa": "kPa",
    "nn/um2": "nN/um2", "nn/um^2": "nN/um2", "nn/um²": "nN/um2",
    "nn/µm2": "nN/um2", "nn/µm^2": "nN/um2", "nn/µm²": "nN/um2",
    "nn/μm2": "nN/um2", "nn/μm^2": "nN/um2", "nn/μm²": "nN/um2",
    "sim": "sim",
}  # fmt: skip
# Column and variable names, compared after _norm (case, spaces, "_" and "-" ignored).
_ALIASES = {
    "x": {"x", "xpos", "xposition", "positionx", "xcoord", "xcoordinate"},
    "y": {"y", "ypos", "yposition", "positiony", "ycoord", "ycoordinate"},
    "tx": {"tx", "tractionx", "tfmx", "tfmtx"},
    "ty": {"ty", "tractiony", "tfmy", "tfmty"},
    "magnitude": {"|t|", "t", "magnitude", "mag", "tmag", "|traction|", "traction", "abst"},
}


def _norm(name: str) -> str:
    return re.sub(r"[\s_\-]", "", name.lower())


_PARSE_ERRORS: tuple[type[BaseException], ...] = (
    OSError, ValueError, LookupError, TypeError, EOFError, AttributeError,
    NotImplementedError, zipfile.BadZipFile, struct.error,
)  # fmt: skip


def _guarded(p: Path, what: str, fn: Callable[[], Any]) -> Any:
    """Call a third-party reader, turning its errors into InputError naming the file."""
    errors = _PARSE_ERRORS + _optional_errors()
    try:
        return fn()
    except InputError:
        raise
    except errors as err:
        raise InputError(
            f"{p}: could not {what} ({type(err).__name__}: {err}); the file is unreadable, "
            "corrupt or not in the expected format. Check the file, or pass format=."
        ) from err


def _optional_errors() -> tuple[type[BaseException], ...]:
    return (MatReadError, tifffile.TiffFileError)


def _check_field(fld: Any, fn: str) -> TractionField:
    if not isinstance(fld, TractionField):
        raise InputError(f"{fn}: expected a TractionField, got {type(fld).__name__}.")
    return fld
