"""What every traction loader of :mod:`tfminfer.io` shares.

A loader turns one path into a :class:`_Source`: the frames as the file has
them (:class:`_Frame`, NaN = invalid, coordinates in the file's units) and the
units the file declares. :mod:`tfminfer.io.traction` (tractions) and
:mod:`tfminfer.io.displacements` (substrate displacements) then convert units,
coordinates and sign once, for every format. The loaders read either vector
quantity: a :class:`_Quantity` (:data:`TRACTION` or :data:`DISPLACEMENT`) names
its components, their aliases in files, their units and the markers of
component files. The unit and column-name aliases
and the guard that turns a third-party reader's errors into
:class:`~tfminfer.errors.InputError` live here too.

Every reader checks the sizes a file declares (shape x itemsize) before it
allocates, so that a few bytes of header cannot claim gigabytes: at most
:data:`MAX_ARRAY_BYTES` for one array (a MATLAB variable, a ``.npy`` array, a TIFF
page, a PNG image) and :data:`MAX_FILE_BYTES` for all the arrays read from one file (the
variables used from a MATLAB file or an ``.npz`` archive, a TIFF stack). Both are module constants a
caller may raise for a genuine, larger file.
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
    """One frame as the file has it: NaN = invalid, coordinates in file units.

    ``tx`` and ``ty`` are the first and second component of the quantity read
    (a traction, or a displacement ``ux``, ``uy``).
    """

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
    traction_unit: str | None = None  # the unit of the components (a length for displacements)
    files: list[str] = field(default_factory=list)
    info: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)  # become TractionWarnings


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

_DISPLACEMENT_ALIASES = {
    "x": _ALIASES["x"],
    "y": _ALIASES["y"],
    "tx": {"ux", "u", "dx", "uoriginal", "ufiltered", "usmoothed", "displacementx", "dispx"},
    "ty": {"uy", "v", "dy", "voriginal", "vfiltered", "vsmoothed", "displacementy", "dispy"},
    "magnitude": {"|u|", "magnitude", "mag", "umag", "|d|", "|displacement|", "absu"},
}


@dataclass(frozen=True)
class _Quantity:
    """A vector quantity the loaders read: names, aliases, units and file-name markers."""

    name: str  # "traction" or "displacement"
    roles: tuple[str, str]  # public names of the two components (variables= keys)
    aliases: dict  # internal role ("tx", "ty", "x", "y", "magnitude") -> normalised names
    array_aliases: dict  # the same for named arrays (.npz, MATLAB)
    unit_aliases: dict  # unit names of the components -> canonical unit
    # (first, second) component markers in the names of component files; a traction
    # marker may sit anywhere in the name (last one wins), a displacement marker ends it.
    markers: tuple[tuple[str, str], ...]
    markers_anywhere: bool

    @property
    def layout(self) -> str:
        a, b = self.roles
        return f"x y {a} {b}"

_ARRAY_COORDINATES = {
    "x": {"x", "xtfm", "xgrid", "xpos", "xtraction"},
    "y": {"y", "ytfm", "ygrid", "ypos", "ytraction"},
}

TRACTION = _Quantity(
    name="traction", roles=("tx", "ty"), aliases=_ALIASES,
    array_aliases={"tx": _ALIASES["tx"], "ty": _ALIASES["ty"], **_ARRAY_COORDINATES},
    unit_aliases=_TRACTION_ALIASES, markers=(("tx", "ty"),), markers_anywhere=True,
)  # fmt: skip
DISPLACEMENT = _Quantity(
    name="displacement", roles=("ux", "uy"), aliases=_DISPLACEMENT_ALIASES,
    array_aliases={"tx": _DISPLACEMENT_ALIASES["tx"], "ty": _DISPLACEMENT_ALIASES["ty"],
                   "x": _ARRAY_COORDINATES["x"] | {"xpiv", "xdisplacement"},
                   "y": _ARRAY_COORDINATES["y"] | {"ypiv", "ydisplacement"}},
    unit_aliases=_LENGTH_ALIASES, markers=(("ux", "uy"), ("dx", "dy"), ("u", "v")),
    markers_anywhere=False,
)  # fmt: skip


@dataclass(frozen=True)
class _Options:
    format: str
    units: str | None
    pixel_size: float | None
    coordinates: str | None
    sign: float
    variables: dict | None  # keys are internal roles: tx, ty (the two components), x, y
    grid_step: float | None
    image_shape: tuple[int, int] | None
    image_pixel_size: float | None = None
    quantity: _Quantity = TRACTION
    # which of several candidate arrays (PIVlab's u_original / u_filtered) to read:
    # a name fragment, None = prefer "filtered" when there is a choice
    variant: str | None = None



def _norm(name: str) -> str:
    return re.sub(r"[\s_\-]", "", name.lower())


_PARSE_ERRORS: tuple[type[BaseException], ...] = (
    OSError, ValueError, LookupError, TypeError, EOFError, AttributeError,
    NotImplementedError, zipfile.BadZipFile, struct.error,
)  # fmt: skip


#: Largest single array [bytes] a reader allocates from one file's declared shape and dtype.
MAX_ARRAY_BYTES = 2**31
#: Largest total [bytes] a reader allocates for the arrays it uses from one file.
MAX_FILE_BYTES = 2**33


def _gib(n: float) -> str:
    return f"{n / 2**30:.3g} GiB"


def _check_declared(p: Path, what: str, shape: tuple, itemsize: int, *, total: bool = False) -> int:
    """Bytes ``shape`` x ``itemsize`` declare; InputError above the limit, before allocating.

    ``total=True`` checks against :data:`MAX_FILE_BYTES` (everything read from ``p``) instead
    of :data:`MAX_ARRAY_BYTES` (one array); a byte count is passed as ``shape=(n,)``,
    ``itemsize=1``.
    """
    n = int(itemsize)
    for d in shape:
        n *= int(d)
    limit, name = (MAX_FILE_BYTES, "MAX_FILE_BYTES") if total else (MAX_ARRAY_BYTES,
                                                                     "MAX_ARRAY_BYTES")
    if n > limit:
        size = (f"declare {n} bytes" if len(shape) == 1 and itemsize == 1 else
                f"declares shape {tuple(int(d) for d in shape)} x {int(itemsize)} bytes")
        raise InputError(
            f"{p}: {what} {size} = {_gib(n)}, above the limit of {_gib(limit)} "
            f"({'for all arrays read from one file' if total else 'per array'}); the file is "
            "corrupt or hostile, or too large to read in memory. If it is genuine, split it, "
            f"or raise tfminfer.io._source.{name}."
        )
    return n


def _npy_header(fh: Any) -> tuple[tuple, np.dtype]:
    """Shape and dtype the header of a .npy stream declares, without reading its data."""
    fmt = np.lib.format
    version = fmt.read_magic(fh)
    # version 3 differs from 2 only in allowing UTF-8 field names
    read = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
    shape, _, dtype = read(fh)
    return shape, dtype


def _check_npy(p: Path, what: str, fh: Any) -> None:
    """Check the size the .npy stream ``fh`` declares; ``fh`` is left at its start."""
    start = fh.tell()
    shape, dtype = _npy_header(fh)
    fh.seek(start)
    _check_declared(p, what, shape, dtype.itemsize)


def _frame_index(src: _Source, frame, series: str) -> int:
    """The frame of ``src`` that ``frame`` names (None: the only one), or InputError."""
    n = len(src.frames)
    if frame is None:
        if n > 1:
            raise InputError(
                f"{src.path}: holds {n} frames; pass frame=k (0-based, 0..{n - 1}) or read "
                f"them all with {series}()."
            )
        return 0
    if isinstance(frame, bool) or not isinstance(frame, (int, np.integer)):
        raise InputError(f"frame: expected an integer frame index, got {frame!r}.")
    if not 0 <= frame < n:
        raise InputError(
            f"{src.path}: frame={frame} is out of range; the file holds {n} frame(s), "
            f"pass 0..{n - 1}."
        )
    return int(frame)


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
    except MemoryError as err:
        raise InputError(
            f"{p}: could not {what}: the data it declares do not fit in memory (MemoryError); "
            "the file is corrupt or too large."
        ) from err


def _optional_errors() -> tuple[type[BaseException], ...]:
    return (MatReadError, tifffile.TiffFileError)


def _check_field(fld: Any, fn: str) -> TractionField:
    if not isinstance(fld, TractionField):
        raise InputError(f"{fn}: expected a TractionField, got {type(fld).__name__}.")
    return fld
