"""Traction fields on a regular grid: the data model, its readers and writers.

Traction force microscopy (TFM), or a simulation, gives the force per area
that a tissue exerts on its substrate, sampled on a regular grid of square
elements. :class:`TractionField` holds one frame of such data as plain arrays
in one fixed set of conventions, so that everything downstream (force balance,
the mean stress of a free colony, per-cell inference) never has to ask which
program wrote the file.

Conventions (see also the project's conventions page):

* **Grid.** Element ``(iy, ix)`` is a square of side ``h = element_size``
  centred at ``(x[ix], y[iy])``; arrays are indexed ``[iy, ix]`` (row = y).
  ``y`` grows downward (image convention, row 0 at the top), so ``ty > 0``
  points down the image.
* **Sign.** ``(tx, ty)`` is the traction the tissue exerts ON the substrate;
  contractile tractions point toward the colony centre. Readers take
  ``sign=-1`` for files that store the substrate's force on the cells.
* **Units.** Physical fields are stored with lengths in µm
  (``length_unit="um"``) and tractions in Pa (``traction_unit="Pa"``);
  simulation fields use simulation units for both (``"sim"``). Units are
  converted once, in the readers, and the conversion is recorded in
  ``metadata``. Forces and moments come out in nN and nN·µm
  (1 Pa x 1 µm² = 1e-3 nN).
* **Mask.** ``mask`` is True where the traction is valid. Missing points and
  NaN values become ``mask=False`` and are stored as 0.0 in ``tx``/``ty``, so
  sums over the arrays never meet a NaN.

Readers: :func:`read_traction` returns one :class:`TractionField` (a
multi-frame file needs ``frame=``); :func:`read_traction_series` returns every
frame of one or several files. Supported formats: text tables of
``x y tx ty [|t|]`` (``"table"``), pairs of NumPy arrays ``*tx.npy``/``*ty.npy``
including pyTFM output folders (``"npy"``), ``.npz`` archives (``"npz"``),
MATLAB v5 and v7.3 files (``"mat"``) and TIFF maps, two-channel or as a
``*_tx.tif``/``*_ty.tif`` pair (``"tiff"``). Writers:
:func:`write_traction_csv` and :func:`write_traction_tiff`; both write
atomically and round-trip through the readers.

Examples
--------
>>> import numpy as np
>>> t = TractionField.from_grid(np.ones((2, 3)), np.zeros((2, 3)),
...                             element_size=2.0, length_unit="um",
...                             traction_unit="Pa")
>>> t.x, t.y
(array([1., 3., 5.]), array([1., 3.]))
>>> t.net_force()  # 6 elements x 1 Pa x 4 um^2 = 24e-3 nN
array([0.024, 0.   ])
"""

from __future__ import annotations

import io
import math
import os
import re
import struct
import warnings
import zipfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tfminfer._atomic import atomic_write_bytes, atomic_write_text
from tfminfer.errors import InputError
from tfminfer.grid import Grid

__all__ = [
    "COORDINATE_UNITS",
    "FORMATS",
    "TRACTION_UNITS",
    "TractionField",
    "TractionWarning",
    "read_traction",
    "read_traction_series",
    "write_traction_csv",
    "write_traction_tiff",
]

#: Traction units accepted by the readers and their factor to Pa ("sim": none).
TRACTION_UNITS: dict[str, float] = {"Pa": 1.0, "kPa": 1e3, "nN/um2": 1e3, "sim": 1.0}
#: Units a file's coordinates can be in: pixels, micrometres, simulation units.
COORDINATE_UNITS: tuple[str, ...] = ("px", "um", "sim")
#: Format names for ``format=`` (``"auto"`` detects them by extension and content).
FORMATS: tuple[str, ...] = ("table", "npy", "npz", "mat", "tiff")

_SPACING_RTOL = 1e-6  # uniform grid spacing, relative to the spacing
_SNAP_RTOL = 1e-2  # a table point may sit this far (x spacing) off its grid node
_SQUARE_RTOL = 1e-3  # table x and y spacings must agree this well
_MAX_ELEMENTS = 10_000_000
_PLAUSIBLE_PA = 1e6
_NN_PER_PA_UM2 = 1e-3  # 1 Pa * 1 um^2 = 1e-12 N = 1e-3 nN
_UNIT_PAIRS = {("um", "Pa"): "nN", ("sim", "sim"): "sim"}
_ROLES = ("x", "y", "tx", "ty", "magnitude")


class TractionWarning(UserWarning):
    """A traction file read but suspicious: implausible magnitudes (likely a
    unit mistake) or a magnitude column that disagrees with ``hypot(tx, ty)``."""


# --------------------------------------------------------------------------------------
# The data model
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False, kw_only=True)
class TractionField:
    """One frame of traction on a regular grid of square, cell-centred elements.

    Parameters
    ----------
    x : (nx,) array_like of float
        Element-centre x coordinates [``length_unit``], strictly increasing with
        uniform spacing ``element_size`` (to 1e-6 relative).
    y : (ny,) array_like of float
        Element-centre y coordinates [``length_unit``], same rules; y grows
        downward (row 0 at the top).
    tx, ty : (ny, nx) array_like of float
        Traction components [``traction_unit``] the tissue exerts ON the
        substrate, indexed ``[iy, ix]``.
    element_size : float
        Side h of the square element [``length_unit``], equal to the grid spacing.
    length_unit : {"um", "sim"}
        Unit of ``x``, ``y`` and ``element_size``.
    traction_unit : {"Pa", "sim"}
        Unit of ``tx`` and ``ty``; must be ``"Pa"`` with ``"um"`` and ``"sim"``
        with ``"sim"``.
    mask : (ny, nx) bool array_like, optional
        True where the traction is valid. Default: all True. Elements where
        ``tx`` or ``ty`` is not finite are set to False.
    metadata : dict, optional
        Provenance: source file, format, frame, sign and conversions applied.
    coverage : (ny, nx) float array_like, optional
        Fraction of each element's area that lies inside the measured domain,
        in (0, 1]. Default: all 1. Partial elements (< 1) occur where the
        domain is not a whole number of elements, e.g. a periodic box of side
        L with L / h not an integer; their traction is force / covered area.

    Notes
    -----
    On construction the arrays are copied to float64 (``mask`` to bool) and
    made read-only; ``tx`` and ``ty`` are set to 0.0 wherever ``mask`` is
    False, so they never hold NaN. Bad input raises
    :class:`~tfminfer.errors.InputError`. Instances compare by identity.
    """

    x: np.ndarray
    y: np.ndarray
    tx: np.ndarray
    ty: np.ndarray
    element_size: float
    length_unit: str
    traction_unit: str
    mask: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)
    coverage: np.ndarray | None = None

    def __post_init__(self) -> None:
        if (self.length_unit, self.traction_unit) not in _UNIT_PAIRS:
            raise InputError(
                f"TractionField: length_unit={self.length_unit!r} with "
                f"traction_unit={self.traction_unit!r} is not supported; expected "
                "('um', 'Pa') for physical data or ('sim', 'sim') for simulations. "
                "Convert other units when reading (read_traction(units=..., pixel_size=...))."
            )
        h = _positive_float(self.element_size, "TractionField element_size")
        x = _grid_coordinates(self.x, "x", h)
        y = _grid_coordinates(self.y, "y", h)
        shape = (y.size, x.size)
        tx = _float_grid(self.tx, "tx", shape)
        ty = _float_grid(self.ty, "ty", shape)
        if self.mask is None:
            mask = np.ones(shape, dtype=bool)
        else:
            mask = np.asarray(self.mask)
            if mask.dtype != bool or mask.shape != shape:
                raise InputError(
                    f"TractionField mask: expected a boolean array of shape {shape} "
                    f"(ny, nx), got dtype {mask.dtype} and shape {mask.shape}; pass "
                    "mask=np.asarray(m, dtype=bool) on the same grid as tx and ty."
                )
        mask = mask & np.isfinite(tx) & np.isfinite(ty)
        tx = np.where(mask, tx, 0.0)
        ty = np.where(mask, ty, 0.0)
        if self.coverage is None:
            coverage = np.ones(shape)
        else:
            coverage = np.array(self.coverage, dtype=float)
            if coverage.shape != shape or not np.all((coverage > 0) & (coverage <= 1)):
                raise InputError(
                    f"TractionField coverage: expected fractions in (0, 1] of shape {shape} "
                    f"(ny, nx), got shape {coverage.shape}; leave it out for whole elements."
                )
        if not isinstance(self.metadata, Mapping):
            raise InputError(
                f"TractionField metadata: expected a dict, got {type(self.metadata).__name__}; "
                "pass metadata={...} or leave it out."
            )
        for name, value in (("x", x), ("y", y), ("tx", tx), ("ty", ty), ("mask", mask),
                            ("coverage", coverage)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "element_size", h)
        object.__setattr__(self, "metadata", dict(self.metadata))

    @classmethod
    def from_grid(
        cls,
        tx: np.ndarray,
        ty: np.ndarray,
        *,
        element_size: float,
        length_unit: str,
        traction_unit: str,
        origin: tuple[float, float] = (0.0, 0.0),
        mask: np.ndarray | None = None,
        metadata: dict | None = None,
        coverage: np.ndarray | None = None,
    ) -> TractionField:
        """Build a field from (ny, nx) traction arrays on a grid anchored at ``origin``.

        Element ``(iy, ix)`` covers ``[ox + ix h, ox + (ix+1) h) x [oy + iy h,
        oy + (iy+1) h)``, so its centre is ``(ox + (ix + 0.5) h, oy + (iy + 0.5) h)``.

        Parameters
        ----------
        tx, ty : (ny, nx) array_like of float
            Traction [``traction_unit``]; NaN marks invalid elements.
        element_size : float
            Element side h [``length_unit``].
        length_unit, traction_unit : str
            ``"um"`` and ``"Pa"``, or ``"sim"`` and ``"sim"``.
        origin : (float, float), optional
            ``(ox, oy)``, the top-left corner of element (0, 0) [``length_unit``].
        mask, metadata, coverage : optional
            As in :class:`TractionField`.

        Returns
        -------
        TractionField
        """
        h = _positive_float(element_size, "from_grid element_size")
        ox, oy = _pair_of_floats(origin, "from_grid origin")
        shape = np.shape(tx)
        if len(shape) != 2:
            raise InputError(
                f"from_grid tx: expected a 2-D (ny, nx) array, got shape {shape}; "
                "pass one frame at a time."
            )
        ny, nx = shape
        return cls(
            x=ox + (np.arange(nx) + 0.5) * h,
            y=oy + (np.arange(ny) + 0.5) * h,
            tx=tx,
            ty=ty,
            element_size=h,
            length_unit=length_unit,
            traction_unit=traction_unit,
            mask=mask,
            metadata={} if metadata is None else metadata,
            coverage=coverage,
        )

    @classmethod
    def from_forces(
        cls,
        fx: np.ndarray,
        fy: np.ndarray,
        *,
        element_size: float,
        length_unit: str,
        traction_unit: str,
        origin: tuple[float, float] = (0.0, 0.0),
        mask: np.ndarray | None = None,
        metadata: dict | None = None,
        coverage: np.ndarray | None = None,
    ) -> TractionField:
        """Build a field from forces per element, the inverse of :meth:`forces`.

        Parameters
        ----------
        fx, fy : (ny, nx) array_like of float
            Force on the substrate in each element [nN for ``("um", "Pa")``,
            simulation units for ``("sim", "sim")``]; NaN marks invalid elements.
        element_size, length_unit, traction_unit, origin, mask, metadata, coverage
            As in :meth:`from_grid`.

        Returns
        -------
        TractionField
            Traction ``t = f / (h^2 coverage)`` converted to ``traction_unit``.
        """
        h = _positive_float(element_size, "from_forces element_size")
        factor = _NN_PER_PA_UM2 if traction_unit == "Pa" else 1.0
        fx = np.asarray(fx, dtype=float)
        fy = np.asarray(fy, dtype=float)
        cover = 1.0 if coverage is None else np.asarray(coverage, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = 1.0 / (h * h * factor * cover)
        return cls.from_grid(
            fx * scale,
            fy * scale,
            element_size=h,
            length_unit=length_unit,
            traction_unit=traction_unit,
            origin=origin,
            mask=mask,
            metadata=metadata,
            coverage=coverage,
        )

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``, the grid shape."""
        return (self.y.size, self.x.size)

    @property
    def grid(self) -> Grid:
        """The element grid (:class:`tfminfer.grid.Grid`) the field lives on."""
        return Grid.from_centres(self.x, self.y, self.element_size)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` of the element edges [``length_unit``]; see
        :attr:`tfminfer.grid.Grid.extent`."""
        return self.grid.extent

    @property
    def element_area(self) -> float:
        """Area h² of one element [``length_unit``²]."""
        return self.element_size * self.element_size

    @property
    def valid_area(self) -> float:
        """Total area of the valid (``mask``) elements [``length_unit``²]."""
        return float(np.sum(self.coverage[self.mask])) * self.element_area

    @property
    def force_unit(self) -> str:
        """Unit of :meth:`forces` and :meth:`net_force`: ``"nN"`` or ``"sim"``."""
        return _UNIT_PAIRS[(self.length_unit, self.traction_unit)]

    def forces(self) -> np.ndarray:
        """Force each element exerts on the substrate, traction x element area.

        Returns
        -------
        (ny, nx, 2) ndarray of float
            ``[..., 0]`` is fx and ``[..., 1]`` is fy [:attr:`force_unit`: nN for
            physical data, i.e. Pa x µm² x 1e-3], traction x covered area; 0.0
            where ``mask`` is False.
        """
        factor = _NN_PER_PA_UM2 if self.traction_unit == "Pa" else 1.0
        area = self.element_area * factor * self.coverage
        return np.stack([self.tx * area, self.ty * area], axis=-1)

    def net_force(self) -> np.ndarray:
        """Net force on the substrate over the valid elements, ``∫ t dA``.

        Returns
        -------
        (2,) ndarray of float
            ``(Fx, Fy)`` [:attr:`force_unit`].
        """
        return self.forces().sum(axis=(0, 1))

    def first_moment(self, *, origin: tuple[float, float] | None = None) -> np.ndarray:
        """First moment of the traction, ``M = ∫ (r - origin) ⊗ t dA``, over valid elements.

        For a free colony in force balance the mean stress over its area A is
        ``σ̄ = -M / A`` (M is then independent of ``origin``); in general
        ``M(o') = M(o) - (o' - o) ⊗ F`` with F the :meth:`net_force`. The
        integral is the midpoint rule over the elements.

        Parameters
        ----------
        origin : (float, float), optional
            Reference point [``length_unit``]. Default: the grid centre
            ``((x[0] + x[-1]) / 2, (y[0] + y[-1]) / 2)``.

        Returns
        -------
        (2, 2) ndarray of float
            ``M[i, j] = Σ (r_i - o_i) f_j`` with i, j in (x, y)
            [:attr:`force_unit` x ``length_unit``: nN·µm for physical data].
        """
        if origin is None:
            ox = 0.5 * (self.x[0] + self.x[-1])
            oy = 0.5 * (self.y[0] + self.y[-1])
        else:
            ox, oy = _pair_of_floats(origin, "first_moment origin")
        f = self.forces()
        rx = (self.x - ox)[None, :]
        ry = (self.y - oy)[:, None]
        return np.array(
            [
                [np.sum(rx * f[..., 0]), np.sum(rx * f[..., 1])],
                [np.sum(ry * f[..., 0]), np.sum(ry * f[..., 1])],
            ]
        )


def _positive_float(value: Any, name: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        out = math.nan
    if isinstance(value, bool) or not (math.isfinite(out) and out > 0):
        raise InputError(f"{name}: expected a finite number > 0, got {value!r}; pass e.g. 1.0.")
    return out


def _pair_of_floats(value: Any, name: str) -> tuple[float, float]:
    arr = np.asarray(value, dtype=float) if _is_numeric_pair(value) else None
    if arr is None or not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected two finite numbers (x, y), got {value!r}.")
    return float(arr[0]), float(arr[1])


def _is_numeric_pair(value: Any) -> bool:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return arr.shape == (2,)


def _grid_coordinates(values: Any, name: str, h: float) -> np.ndarray:
    try:
        v = np.array(values, dtype=float)
    except (TypeError, ValueError) as err:
        raise InputError(
            f"TractionField {name}: expected a 1-D array of numbers, got {type(values).__name__}."
        ) from err
    if v.ndim != 1 or v.size == 0:
        raise InputError(
            f"TractionField {name}: expected a non-empty 1-D array of element centres, got "
            f"shape {v.shape}; pass the coordinate vector, not a meshgrid."
        )
    if not np.all(np.isfinite(v)):
        raise InputError(
            f"TractionField {name}: coordinates must be finite, got {np.sum(~np.isfinite(v))} "
            "non-finite values; mark bad data with mask, not with NaN coordinates."
        )
    if v.size > 1:
        d = np.diff(v)
        if np.any(np.abs(d - h) > _SPACING_RTOL * h):
            raise InputError(
                f"TractionField {name}: expected strictly increasing centres with uniform "
                f"spacing equal to element_size={h!r} (to {_SPACING_RTOL:g} relative), got "
                f"spacings from {d.min()!r} to {d.max()!r}; resample onto a regular grid "
                "or fix element_size."
            )
    return v


def _float_grid(values: Any, name: str, shape: tuple[int, int]) -> np.ndarray:
    try:
        a = np.array(values, dtype=float)
    except (TypeError, ValueError) as err:
        raise InputError(
            f"TractionField {name}: expected a numeric (ny, nx) array, got {type(values).__name__}."
        ) from err
    if a.shape != shape:
        raise InputError(
            f"TractionField {name}: expected shape {shape} = (len(y), len(x)), got {a.shape}; "
            "arrays are indexed [iy, ix] (row = y)."
        )
    return a


# --------------------------------------------------------------------------------------
# Reading: options and the raw frames every loader produces
# --------------------------------------------------------------------------------------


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


def _check_options(
    *,
    format: str,
    units: str | None,
    pixel_size: float | None,
    coordinates: str | None,
    sign: float,
    variables: Mapping | None,
    grid_step: float | None,
    image_shape: Sequence[int] | None,
) -> _Options:
    if not isinstance(format, str) or format not in ("auto", *FORMATS):
        raise InputError(
            f"format: expected 'auto' or one of {', '.join(map(repr, FORMATS))}, got "
            f"{format!r}; leave format='auto' to detect it from the file."
        )
    if units is not None:
        canon = _TRACTION_ALIASES.get(units.lower()) if isinstance(units, str) else None
        if canon is None:
            raise InputError(
                f"units: expected one of {', '.join(map(repr, TRACTION_UNITS))} (the unit of "
                f"the tractions in the file), got {units!r}."
            )
        units = canon
    if coordinates is not None:
        canon = _LENGTH_ALIASES.get(coordinates.lower()) if isinstance(coordinates, str) else None
        if canon is None:
            raise InputError(
                f"coordinates: expected one of {', '.join(map(repr, COORDINATE_UNITS))} (the "
                f"unit of the file's coordinates), got {coordinates!r}."
            )
        coordinates = canon
    if pixel_size is not None:
        pixel_size = _positive_float(pixel_size, "pixel_size [µm per pixel]")
    if grid_step is not None:
        grid_step = _positive_float(grid_step, "grid_step [pixels between grid points]")
    if image_shape is not None:
        ok = (
            isinstance(image_shape, Sequence)
            and len(image_shape) == 2
            and all(isinstance(n, (int, np.integer)) and n > 0 for n in image_shape)
        )
        if not ok:
            raise InputError(
                f"image_shape: expected (height, width) of the source image in pixels, got "
                f"{image_shape!r}; e.g. image_shape=(1984, 2026)."
            )
        if grid_step is not None:
            raise InputError(
                "grid_step and image_shape: got both; pass one (image_shape=(H, W) sets "
                "grid_step to mean(H / ny, W / nx), as pyTFM does)."
            )
        image_shape = (int(image_shape[0]), int(image_shape[1]))
    numeric = isinstance(sign, (int, float, np.integer, np.floating))
    if isinstance(sign, bool) or not numeric or sign not in (1, -1):
        raise InputError(
            f"sign: expected +1 (file stores the tissue's traction on the substrate) or -1 "
            f"(file stores the substrate's force on the cells), got {sign!r}."
        )
    if variables is not None:
        if not isinstance(variables, Mapping):
            raise InputError(
                f"variables: expected a dict such as {{'tx': 'Tx', 'ty': 'Ty'}}, got "
                f"{type(variables).__name__}."
            )
        bad = [k for k in variables if k not in _ROLES]
        if bad:
            raise InputError(
                f"variables: unknown keys {bad}; expected keys among {list(_ROLES)} mapping "
                "to names (or column numbers) in the file."
            )
        variables = dict(variables)
    return _Options(
        format=format,
        units=units,
        pixel_size=pixel_size,
        coordinates=coordinates,
        sign=float(sign),
        variables=variables,
        grid_step=grid_step,
        image_shape=image_shape,
    )


# --------------------------------------------------------------------------------------
# Public readers
# --------------------------------------------------------------------------------------


def read_traction(
    path: str | os.PathLike,
    *,
    format: str = "auto",
    units: str | None = None,
    pixel_size: float | None = None,
    coordinates: str | None = None,
    sign: int = 1,
    frame: int | None = None,
    variables: Mapping[str, str | int] | None = None,
    grid_step: float | None = None,
    image_shape: tuple[int, int] | None = None,
) -> TractionField:
    """Read one frame of a traction field from a file or a folder.

    Parameters
    ----------
    path : str or path-like
        A file, or a folder holding ``*tx.npy``/``*ty.npy`` (pyTFM) or
        ``*_tx.tif``/``*_ty.tif`` pairs. For a pair, either file may be given.
    format : {"auto", "table", "npy", "npz", "mat", "tiff"}, optional
        ``"auto"`` (default) detects the format from the extension, then the content.
    units : {"Pa", "kPa", "nN/um2", "sim"}, optional
        Unit of the tractions in the file. Default: the unit the file declares
        (unit-suffixed table headers such as ``tx_kPa``, the metadata of TIFFs
        written by :func:`write_traction_tiff`), else Pa. kPa and nN/µm² are
        multiplied by 1000; the result is stored in Pa. ``"sim"``: no conversion.
    pixel_size : float, optional
        Micrometres per pixel [µm/px] of the image the coordinates refer to.
        Pixel coordinates become ``x_um = x_px * pixel_size``.
    coordinates : {"px", "um", "sim"}, optional
        Unit of the file's coordinates (of ``grid_step`` for bare grids).
        Default: what the file declares, else ``"px"`` if ``pixel_size`` is
        given, else ``"sim"`` if ``units="sim"``; otherwise an error asks for one.
    sign : {+1, -1}, optional
        -1 flips the tractions, for files that store the substrate's force on
        the cells instead of the tissue's traction on the substrate.
    frame : int, optional
        0-based frame of a multi-frame file (MATLAB cell arrays, 3-D arrays,
        multi-page TIFFs, folders with several pairs). Required when the file
        holds more than one frame; use :func:`read_traction_series` for all.
    variables : dict, optional
        Names of the data in the file, keys among ``"tx"``, ``"ty"``, ``"x"``,
        ``"y"``, ``"magnitude"``: MATLAB variables (``"S.Tx"`` for a struct
        field), ``.npz`` keys, or table header names or 0-based column numbers.
        Default: detected from common names (see Notes).
    grid_step : float, optional
        For bare grids with no coordinates (``.npy`` pairs, ``.npz`` without
        x/y, uncalibrated TIFF): distance between grid points in ``coordinates``
        units (pixels of the source image for ``"px"``; 1 if each array element
        is one pixel of size ``pixel_size``).
    image_shape : (int, int), optional
        For bare grids, ``(H, W)`` of the source image in pixels instead of
        ``grid_step``: the step is ``mean(H / ny, W / nx)``, the pyTFM rule.

    Returns
    -------
    TractionField
        In µm and Pa (or simulation units), ``metadata`` recording the source,
        format, frame, sign and conversions.

    Raises
    ------
    InputError
        Missing, unreadable or unrecognised file; a table that is not a regular
        grid; tx/ty of different shapes; no valid traction; missing or
        conflicting units; more than one frame and no ``frame``.

    Warns
    -----
    TractionWarning
        Tractions above 1e6 Pa after conversion (likely a unit mistake), or a
        table's magnitude column that disagrees with ``hypot(tx, ty)``.

    Notes
    -----
    Coordinates. Files with coordinates (tables, MATLAB/npz ``x``/``y`` as
    vectors or meshgrids, calibrated TIFF) give element centres directly;
    decreasing coordinates are reordered to increasing. Bare grids put element
    ``(iy, ix)`` at ``((ix + 0.5) * grid_step, (iy + 0.5) * grid_step)`` in the
    file's units; for pyTFM, grid point (i, j) of a (ny, nx) grid on an (H, W)
    bead image sits at pixel about ``(i H / ny, j W / nx)``, so pass
    ``image_shape=(H, W)`` and the bead-image ``pixel_size``. Table points may
    come in any order and may be missing (they become ``mask=False``).

    Names detected (case and underscores ignored): tx from ``tx, t_x, Tx,
    traction_x, TFM_x``; ty likewise; x from ``x, x_TFM, x_grid, x_pos``; y likewise.
    MATLAB 3-D arrays hold frames along the last axis (``ny x nx x nt``), NumPy
    3-D arrays along the first (``nt, ny, nx``).

    Examples
    --------
    >>> t = read_traction("Traction_PIV1.txt", pixel_size=0.646875)  # doctest: +SKIP
    >>> t = read_traction("traction_force.mat", pixel_size=0.646875, frame=0)  # doctest: +SKIP
    >>> t = read_traction("KO_analyzed/05tx.npy", pixel_size=0.201,
    ...                   image_shape=(1984, 2026))  # doctest: +SKIP
    """
    opts = _check_options(
        format=format, units=units, pixel_size=pixel_size, coordinates=coordinates,
        sign=sign, variables=variables, grid_step=grid_step, image_shape=image_shape,
    )  # fmt: skip
    src = _load(path, opts)
    n = len(src.frames)
    if frame is None:
        if n > 1:
            raise InputError(
                f"{src.path}: holds {n} frames; pass frame=k (0-based, 0..{n - 1}) or read "
                "them all with read_traction_series()."
            )
        k = 0
    else:
        if isinstance(frame, bool) or not isinstance(frame, (int, np.integer)):
            raise InputError(f"frame: expected an integer frame index, got {frame!r}.")
        if not 0 <= frame < n:
            raise InputError(
                f"{src.path}: frame={frame} is out of range; the file holds {n} frame(s), "
                f"pass 0..{n - 1}."
            )
        k = int(frame)
    fld = _build(src, k, opts)
    _emit_warnings(src.notes, [fld], stacklevel=3)
    return fld


def read_traction_series(
    paths: str | os.PathLike | Sequence[str | os.PathLike],
    *,
    format: str = "auto",
    units: str | None = None,
    pixel_size: float | None = None,
    coordinates: str | None = None,
    sign: int = 1,
    variables: Mapping[str, str | int] | None = None,
    grid_step: float | None = None,
    image_shape: tuple[int, int] | None = None,
) -> list[TractionField]:
    """Read every frame of one multi-frame file, or of several files in order.

    Parameters
    ----------
    paths : path-like or sequence of path-like
        One path (all its frames, in file order) or a sequence of paths (their
        frames concatenated in the given order; sort file names yourself, e.g.
        ``Traction_PIV1.txt ... Traction_PIV15.txt`` numerically).
    format, units, pixel_size, coordinates, sign, variables, grid_step, image_shape
        As in :func:`read_traction`, applied to every file.

    Returns
    -------
    list of TractionField
        One per frame; ``metadata["frame"]`` is the index within its file.
    """
    opts = _check_options(
        format=format, units=units, pixel_size=pixel_size, coordinates=coordinates,
        sign=sign, variables=variables, grid_step=grid_step, image_shape=image_shape,
    )  # fmt: skip
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    elif not isinstance(paths, Sequence) or len(paths) == 0:
        raise InputError(f"paths: expected a path or a non-empty sequence of paths, got {paths!r}.")
    fields: list[TractionField] = []
    notes: list[str] = []
    for p in paths:
        src = _load(p, opts)
        fields.extend(_build(src, k, opts) for k in range(len(src.frames)))
        notes.extend(src.notes)
    _emit_warnings(notes, fields, stacklevel=3)
    return fields


def _emit_warnings(notes: list[str], fields: list[TractionField], *, stacklevel: int) -> None:
    for note in dict.fromkeys(notes):
        warnings.warn(note, TractionWarning, stacklevel=stacklevel)
    for fld in fields:
        if fld.traction_unit != "Pa":
            continue
        peak = float(np.max(np.hypot(fld.tx, fld.ty)))
        if peak > _PLAUSIBLE_PA:
            given = fld.metadata.get("traction_unit_in_file", "Pa")
            warnings.warn(
                f"{fld.metadata.get('source')}: largest traction {peak:.3g} Pa after reading "
                f"the file as {given}; cell tractions are below ~1e4 Pa, so more than "
                f"{_PLAUSIBLE_PA:g} Pa usually means a unit mistake (a file in Pa read with "
                "units='kPa', or displacements read as tractions). Check units=.",
                TractionWarning,
                stacklevel=stacklevel,
            )
            return


# --------------------------------------------------------------------------------------
# From a raw frame to a TractionField: units, coordinates, sign, mask
# --------------------------------------------------------------------------------------


def _resolve_units(src: _Source, opts: _Options) -> tuple[str, str]:
    """Return (traction unit in file, coordinate unit in file)."""
    where = src.path
    for given, declared, arg in (
        (opts.units, src.traction_unit, "units"),
        (opts.coordinates, src.length_unit, "coordinates"),
    ):
        if given is not None and declared is not None and given != declared:
            raise InputError(
                f"{where}: {arg}={given!r} contradicts the file, which declares {declared!r}; "
                f"drop {arg}= to use the file's unit, or fix the file."
            )
    t_unit = opts.units or src.traction_unit
    c_unit = opts.coordinates or src.length_unit
    if t_unit is None:
        t_unit = "sim" if c_unit == "sim" else "Pa"
    if c_unit is None:
        if opts.pixel_size is not None:
            c_unit = "px"
        elif t_unit == "sim":
            c_unit = "sim"
        else:
            raise InputError(
                f"{where}: the unit of the coordinates is unknown; pass pixel_size=<µm per "
                "pixel> if they are pixels (coordinates='px'), or coordinates='um' if they "
                "are already micrometres (coordinates='sim' with units='sim' for simulations)."
            )
    if c_unit == "px" and opts.pixel_size is None:
        raise InputError(
            f"{where}: coordinates are in pixels but no pixel_size was given; pass "
            "pixel_size=<µm per pixel of the image the coordinates refer to>."
        )
    if c_unit != "px" and opts.pixel_size is not None:
        raise InputError(
            f"{where}: pixel_size={opts.pixel_size!r} was given but the coordinates are in "
            f"{c_unit!r}; drop pixel_size, or pass coordinates='px' if they are pixels."
        )
    if (c_unit == "sim") != (t_unit == "sim"):
        raise InputError(
            f"{where}: coordinates in {c_unit!r} with tractions in {t_unit!r}; simulation "
            "units must be used for both (coordinates='sim', units='sim') or for neither."
        )
    return t_unit, c_unit


def _build(src: _Source, k: int, opts: _Options) -> TractionField:
    fr = src.frames[k]
    where = src.path
    t_unit, c_unit = _resolve_units(src, opts)
    factor = TRACTION_UNITS[t_unit] * opts.sign
    tx = np.asarray(fr.tx, dtype=float) * factor
    ty = np.asarray(fr.ty, dtype=float) * factor
    if tx.shape != ty.shape:
        raise InputError(
            f"{where}: tx has shape {tx.shape} but ty has shape {ty.shape}; both components "
            "must be on the same grid."
        )
    valid = np.isfinite(tx) & np.isfinite(ty)
    if not valid.any():
        raise InputError(
            f"{where}: frame {k} has no valid traction (every value is NaN or missing); "
            "check the variables/columns read, or pick another frame."
        )
    ny, nx = tx.shape
    meta: dict[str, Any] = {
        "source": str(where),
        "format": src.format,
        "frame": k,
        "n_frames": len(src.frames),
        "sign": int(opts.sign),
        "convention": "traction exerted by the tissue on the substrate",
        "traction_unit_in_file": t_unit,
        "traction_factor": TRACTION_UNITS[t_unit],
        "coordinates_in_file": c_unit,
        "pixel_size_um": opts.pixel_size,
    }
    if fr.label is not None:
        meta["frame_label"] = fr.label
    if src.files:
        meta["files"] = list(src.files)
    meta.update(src.info)
    if fr.x is None:
        step = opts.grid_step
        if opts.image_shape is not None:
            step = float(np.mean(np.array(opts.image_shape) / np.array([ny, nx])))
        if step is None:
            raise InputError(
                f"{where}: the grid has no coordinates; pass grid_step=<{c_unit} between grid "
                "points> (1 if each array element is one pixel of size pixel_size), or "
                "image_shape=(H, W) of the source image for pyTFM-style grids."
            )
        x = (np.arange(nx) + 0.5) * step
        y = (np.arange(ny) + 0.5) * step
        h = step
        meta["grid_step"] = step
        meta["grid_rule"] = "element (iy, ix) centred at ((ix+0.5)*grid_step, (iy+0.5)*grid_step)"
    else:
        if opts.grid_step is not None or opts.image_shape is not None:
            raise InputError(
                f"{where}: the file carries its own coordinates; drop grid_step/image_shape "
                "(they apply only to bare grids without coordinates)."
            )
        x, y = fr.x, fr.y
        h = fr.element_size
        if h is None:
            raise InputError(
                f"{where}: the grid has a single element, so its size cannot be inferred "
                "from the coordinates; such a field cannot be read."
            )
    scale = opts.pixel_size if c_unit == "px" else 1.0
    length_unit = "sim" if c_unit == "sim" else "um"
    try:
        return TractionField(
            x=np.asarray(x, dtype=float) * scale,
            y=np.asarray(y, dtype=float) * scale,
            tx=tx,
            ty=ty,
            element_size=h * scale,
            length_unit=length_unit,
            traction_unit="sim" if t_unit == "sim" else "Pa",
            mask=valid,
            metadata=meta,
        )
    except InputError as err:
        raise InputError(f"{where}: {err}") from err


# --------------------------------------------------------------------------------------
# Dispatch
# --------------------------------------------------------------------------------------

_EXTENSIONS = {
    ".csv": "table", ".txt": "table", ".tsv": "table", ".dat": "table", ".tab": "table",
    ".npy": "npy", ".npz": "npz", ".mat": "mat", ".tif": "tiff", ".tiff": "tiff",
}  # fmt: skip
_PAIR_EXTENSIONS = {"npy": (".npy",), "tiff": (".tif", ".tiff")}


def _load(path: str | os.PathLike, opts: _Options) -> _Source:
    if not isinstance(path, (str, os.PathLike)):
        raise InputError(f"path: expected a file or folder path, got {type(path).__name__}.")
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file or folder; check the path.")
    fmt = opts.format
    if p.is_dir():
        if fmt not in ("auto", "npy", "tiff"):
            raise InputError(
                f"{p}: is a folder; format={fmt!r} needs a file. Folders are read as "
                "*tx.npy/*ty.npy (pyTFM) or *_tx.tif/*_ty.tif pairs."
            )
        return _load_pair_folder(p, fmt, opts)
    if fmt == "auto":
        fmt = _EXTENSIONS.get(p.suffix.lower()) or _sniff(p)
    if opts.variables is not None and fmt in ("npy", "tiff"):
        raise InputError(
            f"{p}: variables= does not apply to {fmt} files (they hold unnamed arrays); drop it."
        )
    if fmt == "table":
        return _load_table(p, opts)
    if fmt == "npz":
        return _load_npz(p, opts)
    if fmt == "mat":
        return _load_mat(p, opts)
    if fmt == "npy":
        return _load_pair(p, "npy")
    if _pair_partner(p) is not None:
        return _load_pair(p, "tiff")
    return _load_tiff_channels(p)


def _sniff(p: Path) -> str:
    head = _guarded(p, "read", lambda: _read_head(p))
    if head.startswith(b"\x93NUMPY"):
        return "npy"
    if head.startswith(b"PK"):
        return "npz"
    if head.startswith(b"MATLAB") or head[512:520] == b"\x89HDF\r\n\x1a\n":
        return "mat"
    if head[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
        return "tiff"
    if b"\x00" not in head[:512]:
        return "table"
    raise InputError(
        f"{p}: unknown traction file format (extension {p.suffix!r}); supported: text "
        "tables (.csv/.txt/.tsv/.dat), .npy pairs and pyTFM folders, .npz, MATLAB .mat "
        "(v5, v7.3), TIFF (.tif/.tiff). Pass format= one of "
        f"{', '.join(map(repr, FORMATS))} if the extension is misleading."
    )


def _read_head(p: Path) -> bytes:
    with open(p, "rb") as fh:
        return fh.read(520)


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
    import tifffile
    from scipy.io.matlab import MatReadError

    return (MatReadError, tifffile.TiffFileError)


# --------------------------------------------------------------------------------------
# Text tables
# --------------------------------------------------------------------------------------

_MISSING = {"", "nan", "-nan", "+nan", "na", "n/a", "null", "none"}
_ALIASES = {
    "x": {"x", "xpos", "xposition", "positionx", "xcoord", "xcoordinate"},
    "y": {"y", "ypos", "yposition", "positiony", "ycoord", "ycoordinate"},
    "tx": {"tx", "tractionx", "tfmx", "tfmtx"},
    "ty": {"ty", "tractiony", "tfmy", "tfmty"},
    "magnitude": {"|t|", "t", "magnitude", "mag", "tmag", "|traction|", "traction", "abst"},
}
_ARRAY_ALIASES = {
    "tx": _ALIASES["tx"],
    "ty": _ALIASES["ty"],
    "x": {"x", "xtfm", "xgrid", "xpos", "xtraction"},
    "y": {"y", "ytfm", "ygrid", "ypos", "ytraction"},
}
_UNIT_IN_BRACKETS = re.compile(r"^(?P<name>.*?)\s*[\[(]\s*(?P<unit>[^\])]*?)\s*[\])]$")


def _norm(name: str) -> str:
    return re.sub(r"[\s_\-]", "", name.lower())


def _split_unit(token: str) -> tuple[str, str | None]:
    """``'tx [kPa]'`` / ``'tx_kPa'`` / ``'tx'`` -> (base name, unit or None)."""
    m = _UNIT_IN_BRACKETS.match(token)
    if m:
        return m["name"], m["unit"]
    if "_" in token:
        base, suffix = token.rsplit("_", 1)
        if suffix.lower() in _LENGTH_ALIASES or suffix.lower() in _TRACTION_ALIASES:
            return base, suffix
    return token, None


def _parse_float(tok: str, decimal_comma: bool) -> float:
    if tok.lower() in _MISSING:
        return math.nan
    if decimal_comma:
        tok = tok.replace(",", ".")
    return float(tok)


def _is_number(tok: str, decimal_comma: bool) -> bool:
    try:
        _parse_float(tok, decimal_comma)
    except ValueError:
        return False
    return True


def _load_table(p: Path, opts: _Options) -> _Source:
    raw = _guarded(p, "read", p.read_bytes)
    if b"\x00" in raw[:4096]:
        raise InputError(
            f"{p}: is a binary file, not a text table of x y tx ty; pass the right format= "
            "or the right file."
        )
    text = raw.decode("utf-8-sig", errors="replace")
    lines = [ln.strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith(("#", "%", "//"))]
    if not lines:
        raise InputError(f"{p}: the table is empty; expected rows of x y tx ty [|t|].")
    sample = lines[-1]
    delim = next((d for d in (";", "\t", ",") if d in sample), None)
    decimal_comma = delim != "," and "," in sample

    def split(line: str) -> list[str]:
        if delim is None:
            return line.split()
        return [tok.strip() for tok in line.split(delim)]

    first = split(lines[0])
    has_header = not all(_is_number(tok, decimal_comma) for tok in first)
    header = _merge_bracket_tokens(first) if has_header else None
    rows = lines[1:] if has_header else lines
    ncol = len(split(rows[0])) if rows else len(header or [])
    if not rows:
        raise InputError(f"{p}: the table has a header but no data rows.")
    data = np.empty((len(rows), ncol))
    for i, line in enumerate(rows):
        toks = split(line)
        if len(toks) != ncol:
            raise InputError(
                f"{p}: data row {i + 1} has {len(toks)} columns, expected {ncol} like the first "
                "row; fix the row or remove it."
            )
        try:
            data[i] = [_parse_float(tok, decimal_comma) for tok in toks]
        except ValueError as err:
            raise InputError(
                f"{p}: data row {i + 1} ({line[:60]!r}) holds a value that is not a number; "
                "expected numeric columns x y tx ty [|t|]."
            ) from err
    if header is not None and len(header) != ncol:
        raise InputError(
            f"{p}: the header has {len(header)} names ({header}) but the rows have {ncol} "
            "columns; fix the header."
        )
    cols, length_unit, traction_unit = _table_columns(p, header, ncol, opts.variables)
    xs, ys = data[:, cols["x"]], data[:, cols["y"]]
    txs, tys = data[:, cols["tx"]], data[:, cols["ty"]]
    notes = []
    if "magnitude" in cols:
        mag = data[:, cols["magnitude"]]
        hyp = np.hypot(txs, tys)
        ok = np.isfinite(mag) & np.isfinite(hyp)
        scale = float(np.max(hyp[ok])) if ok.any() else 0.0
        if ok.any() and not np.allclose(mag[ok], hyp[ok], rtol=1e-3, atol=1e-6 * scale):
            notes.append(
                f"{p}: the magnitude column (column {cols['magnitude']}) differs from "
                "hypot(tx, ty) by up to "
                f"{np.max(np.abs(mag[ok] - hyp[ok])):.3g}; the columns may not be x y tx ty "
                "|t| - check them, or name them with variables=."
            )
    frame = _grid_from_points(p, xs, ys, txs, tys)
    info = {"columns": {k: (header[v] if header else v) for k, v in cols.items()}}
    return _Source(
        path=p, format="table", frames=[frame], length_unit=length_unit,
        traction_unit=traction_unit, files=[str(p)], info=info, notes=notes,
    )  # fmt: skip


def _merge_bracket_tokens(tokens: list[str]) -> list[str]:
    """Rejoin ``['x', '[px]']`` (a whitespace-split header) into ``['x [px]']``."""
    out: list[str] = []
    for tok in tokens:
        if out and tok[:1] in "[(" and tok[-1:] in "])":
            out[-1] = f"{out[-1]} {tok}"
        else:
            out.append(tok)
    return out


def _table_columns(
    p: Path, header: list[str] | None, ncol: int, variables: dict | None
) -> tuple[dict[str, int], str | None, str | None]:
    cols: dict[str, int] = {}
    units: dict[str, str | None] = {}
    for role, ref in (variables or {}).items():
        if isinstance(ref, (int, np.integer)) and not isinstance(ref, bool):
            if not 0 <= ref < ncol:
                raise InputError(
                    f"{p}: variables[{role!r}]={ref} is not a column number; the table has "
                    f"{ncol} columns (0..{ncol - 1})."
                )
            cols[role] = int(ref)
            units[role] = _split_unit(header[ref])[1] if header else None
        elif isinstance(ref, str) and header is not None:
            hits = [i for i, h in enumerate(header) if h == ref]
            hits = hits or [i for i, h in enumerate(header) if h.lower() == ref.lower()]
            if len(hits) != 1:
                raise InputError(
                    f"{p}: variables[{role!r}]={ref!r} does not name one column of the header "
                    f"{header}; use a header name or a 0-based column number."
                )
            cols[role] = hits[0]
            units[role] = _split_unit(header[hits[0]])[1]
        else:
            raise InputError(
                f"{p}: variables[{role!r}]={ref!r}: expected a 0-based column number"
                + (" or a header name" if header is not None else " (the table has no header)")
                + "."
            )
    if header is not None:
        for i, name in enumerate(header):
            if i in cols.values():
                continue
            base, unit = _split_unit(name)
            role = next((r for r, al in _ALIASES.items() if _norm(base) in al), None)
            if role is None or role in cols:
                if role is not None and role != "magnitude":
                    raise InputError(
                        f"{p}: columns {header[cols[role]]!r} and {name!r} both look like "
                        f"{role}; name the right one with variables={{{role!r}: ...}}."
                    )
                continue
            cols[role] = i
            units[role] = unit
    elif not variables:
        if ncol not in (4, 5):
            raise InputError(
                f"{p}: a table without header must have 4 or 5 columns (x y tx ty [|t|]), got "
                f"{ncol}; add a header or pass variables={{'x': 0, 'y': 1, 'tx': 2, 'ty': 3}}."
            )
        cols = {"x": 0, "y": 1, "tx": 2, "ty": 3}
        if ncol == 5:
            cols["magnitude"] = 4
    missing = [r for r in ("x", "y", "tx", "ty") if r not in cols]
    if missing:
        raise InputError(
            f"{p}: found no column for {missing} in the header {header}; expected names like "
            "x, y, tx, ty (optionally with units, e.g. x_um, tx [Pa]) or pass variables= "
            "with the column names or numbers."
        )
    length_unit = _agreed_unit(p, units, ("x", "y"), _LENGTH_ALIASES, "coordinate")
    traction_unit = _agreed_unit(p, units, ("tx", "ty"), _TRACTION_ALIASES, "traction")
    return cols, length_unit, traction_unit


def _agreed_unit(
    p: Path, units: dict[str, str | None], roles: tuple[str, str], aliases: dict, what: str
) -> str | None:
    found = {}
    for role in roles:
        u = units.get(role)
        if u is None:
            continue
        canon = aliases.get(u.lower())
        if canon is None:
            raise InputError(
                f"{p}: the {role} column declares unit {u!r}, which is not a known {what} unit "
                f"({', '.join(sorted(set(aliases.values())))}); fix the header or pass variables= "
                "with column numbers and units= / coordinates= explicitly."
            )
        found[role] = canon
    if len(set(found.values())) > 1:
        raise InputError(
            f"{p}: the {roles[0]} and {roles[1]} columns declare different units {found}; "
            "fix the header."
        )
    return next(iter(found.values()), None)


@dataclass
class _Axis:
    coords: np.ndarray  # node coordinates, increasing
    index: np.ndarray  # node index of each point
    step: float | None
    exact: bool  # the file's values are uniform and complete: kept as they are
    intercept: float


def _axis_from_points(p: Path, values: np.ndarray, name: str) -> _Axis:
    u, inverse = np.unique(values, return_inverse=True)
    scale = max(float(np.max(np.abs(u))), float(u[-1] - u[0]))
    starts = np.concatenate([[True], np.diff(u) > 1e-9 * scale])
    groups = np.split(u, np.flatnonzero(starts)[1:])
    centres = np.array([np.median(g) for g in groups])
    label = np.cumsum(starts) - 1
    if centres.size == 1:
        return _Axis(centres, np.zeros(values.size, dtype=int), None, True, float(centres[0]))
    k = np.rint((centres - centres[0]) / np.min(np.diff(centres)))
    for _ in range(2):  # refine spacing by least squares, then re-snap
        design = np.stack([np.ones_like(k), k], axis=1)
        (a, b), *_ = np.linalg.lstsq(design, centres, rcond=None)
        k = np.rint((centres - centres[0]) / b)
    design = np.stack([np.ones_like(k), k], axis=1)
    (a, b), *_ = np.linalg.lstsq(design, centres, rcond=None)
    dev = float(np.max(np.abs(centres - (a + b * k))))
    n = int(k[-1]) + 1
    if dev > _SNAP_RTOL * b or np.any(np.diff(k) <= 0) or n > _MAX_ELEMENTS:
        raise InputError(
            f"{p}: the {name} coordinates ({centres.size} distinct values from {centres[0]:g} "
            f"to {centres[-1]:g}) do not lie on a regular grid (a point sits {dev:.3g} off a "
            f"spacing of {b:.6g}); tables must sample a regular grid of square elements - "
            "resample the data onto one first."
        )
    d = np.diff(centres)
    exact = n == centres.size and float(np.max(np.abs(d - b))) <= _SPACING_RTOL * b
    if exact:
        b = (centres[-1] - centres[0]) / (n - 1)
    coords = centres if exact else a + b * np.arange(n)
    return _Axis(coords, k.astype(int)[label[inverse]], float(b), exact, float(a))


def _grid_from_points(
    p: Path, xs: np.ndarray, ys: np.ndarray, txs: np.ndarray, tys: np.ndarray
) -> _Frame:
    bad = ~(np.isfinite(xs) & np.isfinite(ys))
    if bad.any():
        raise InputError(
            f"{p}: {int(bad.sum())} rows have missing or non-finite x/y coordinates (first at "
            f"data row {int(np.flatnonzero(bad)[0]) + 1}); every row needs a position - drop "
            "those rows."
        )
    ax = _axis_from_points(p, xs, "x")
    ay = _axis_from_points(p, ys, "y")
    hx, hy = ax.step, ay.step
    if hx is None and hy is None:
        raise InputError(
            f"{p}: all points share one position, so the grid spacing is unknown; a table "
            "needs at least two distinct x or y values."
        )
    h = hx if hy is None else hy if hx is None else 0.5 * (hx + hy)
    if hx is not None and hy is not None:
        if abs(hx - hy) > _SQUARE_RTOL * h:
            raise InputError(
                f"{p}: the grid spacing is {hx:.6g} in x but {hy:.6g} in y; traction grids "
                "must have square elements - resample onto a square grid."
            )
    for axis in (ax, ay):  # keep the file's values only if they already fit spacing h
        if axis.coords.size > 1 and np.max(np.abs(np.diff(axis.coords) - h)) > 0.1 * (
            _SPACING_RTOL * h
        ):
            axis.coords = axis.intercept + h * np.arange(axis.coords.size)
    nx, ny = ax.coords.size, ay.coords.size
    if nx * ny > _MAX_ELEMENTS:
        raise InputError(
            f"{p}: the points span a {ny} x {nx} grid, far more than the {xs.size} rows; this "
            "is not a regular grid - resample the data onto one first."
        )
    flat = ay.index * nx + ax.index
    if np.unique(flat).size != flat.size:
        raise InputError(
            f"{p}: some grid positions appear in more than one row; each (x, y) must appear "
            "once - remove the duplicates."
        )
    tx = np.full(ny * nx, np.nan)
    ty = np.full(ny * nx, np.nan)
    tx[flat] = txs
    ty[flat] = tys
    return _Frame(tx.reshape(ny, nx), ty.reshape(ny, nx), ax.coords, ay.coords, h)


# --------------------------------------------------------------------------------------
# Arrays with names: npz and MATLAB
# --------------------------------------------------------------------------------------


def _load_npz(p: Path, opts: _Options) -> _Source:
    def read() -> dict:
        with open(p, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            return {k: np.asarray(z[k]) for k in z.files}

    tree = _guarded(p, "read the .npz archive", read)
    frames, info = _frames_from_tree(p, tree, opts.variables, frames_last=False)
    return _Source(path=p, format="npz", frames=frames, files=[str(p)], info=info)


def _load_mat(p: Path, opts: _Options) -> _Source:
    import h5py

    if _guarded(p, "read", lambda: h5py.is_hdf5(p)):
        tree = _guarded(p, "read the MATLAB v7.3 (HDF5) file", lambda: _read_mat73(p))
        fmt = "mat-v7.3"
    else:
        tree = _guarded(p, "read the MATLAB file", lambda: _read_mat5(p))
        fmt = "mat-v5"
    frames, info = _frames_from_tree(p, tree, opts.variables, frames_last=True)
    return _Source(path=p, format=fmt, frames=frames, files=[str(p)], info=info)


def _read_mat5(p: Path) -> dict:
    from scipy.io import loadmat

    raw = loadmat(p, struct_as_record=False, squeeze_me=False)
    return {k: _decode_mat5(v) for k, v in raw.items() if not k.startswith("__")}


def _decode_mat5(v: Any) -> Any:
    """MATLAB v5 value -> numeric ndarray, list (cell array, MATLAB order) or dict (struct)."""
    from scipy.io.matlab import mat_struct

    if isinstance(v, mat_struct):
        return {f: _decode_mat5(getattr(v, f)) for f in v._fieldnames}
    if isinstance(v, np.ndarray) and v.dtype == object:
        items = [_decode_mat5(e) for e in v.ravel(order="F")]
        if v.size == 1 and isinstance(items[0], dict):
            return items[0]
        return items
    return v


def _read_mat73(p: Path) -> dict:
    import h5py

    with h5py.File(p, "r") as f:
        return {k: _decode_h5(f, f[k]) for k in f if not k.startswith("#")}


def _decode_h5(f: Any, node: Any) -> Any:
    """MATLAB v7.3 node -> as :func:`_decode_mat5`; undoes MATLAB's transposition."""
    import h5py

    if isinstance(node, h5py.Group):
        return {k: _decode_h5(f, node[k]) for k in node if not k.startswith("#")}
    cls = node.attrs.get("MATLAB_class", b"")
    cls = cls.decode() if isinstance(cls, bytes) else str(cls)
    if node.attrs.get("MATLAB_empty", 0):
        return np.zeros((0, 0))
    data = node[()]
    if node.dtype == h5py.ref_dtype or cls == "cell":
        # HDF5 row-major order of the stored (transposed) array = MATLAB linear order
        return [_decode_h5(f, f[ref]) for ref in np.ravel(data)]
    if cls == "char":
        return np.asarray(data).T  # kept as numbers; never matched as a traction
    return np.asarray(data).T


def _flatten_tree(tree: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in tree.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten_tree(v, f"{name}."))
        else:
            out[name] = v
    return out


def _is_numeric(v: Any) -> bool:
    return isinstance(v, np.ndarray) and v.dtype.kind in "biuf"


def _frames_from_tree(
    p: Path, tree: dict, variables: dict | None, *, frames_last: bool
) -> tuple[list[_Frame], dict]:
    leaves = _flatten_tree(tree)
    usable = {k: v for k, v in leaves.items() if _is_numeric(v) or isinstance(v, list)}
    if variables and "magnitude" in variables:
        raise InputError(f"{p}: variables['magnitude'] applies only to text tables; drop it.")
    names: dict[str, str | None] = {}
    for role in ("tx", "ty", "x", "y"):
        ref = (variables or {}).get(role)
        if ref is not None:
            if not isinstance(ref, str) or ref not in leaves:
                raise InputError(
                    f"{p}: variables[{role!r}]={ref!r} is not a variable of the file; it holds "
                    f"{sorted(usable)}."
                )
            names[role] = ref
            continue
        hits = [k for k in usable if _norm(k.rsplit(".", 1)[-1]) in _ARRAY_ALIASES[role]]
        if len(hits) > 1:
            raise InputError(
                f"{p}: several variables could be {role}: {hits}; name the right one with "
                f"variables={{{role!r}: ...}}."
            )
        names[role] = hits[0] if hits else None
    if names["tx"] is None or names["ty"] is None:
        hint = ""
        if any(k.startswith(("u_original", "u_filtered")) for k in leaves):
            hint = " (this looks like PIVlab output, which holds displacements, not tractions)"
        raise InputError(
            f"{p}: found no traction variables{hint}; looked for tx/ty, Tx/Ty, t_x/t_y, "
            f"traction_x/_y, TFM_x/_y among {sorted(usable)}. Name them with "
            "variables={'tx': ..., 'ty': ...}."
        )
    if (names["x"] is None) != (names["y"] is None):
        raise InputError(
            f"{p}: found coordinates {names['x'] or names['y']!r} but not the other one; pass "
            "both with variables={'x': ..., 'y': ...}, or neither (bare grid + grid_step)."
        )
    txs = _frame_arrays(p, names["tx"], leaves[names["tx"]], frames_last)
    tys = _frame_arrays(p, names["ty"], leaves[names["ty"]], frames_last)
    if len(txs) != len(tys):
        raise InputError(
            f"{p}: {names['tx']!r} holds {len(txs)} frames but {names['ty']!r} holds "
            f"{len(tys)}; both must have the same frames."
        )
    n = len(txs)
    xs = ys = [None] * n
    if names["x"] is not None:
        xs = _coordinate_frames(p, names["x"], leaves[names["x"]], n)
        ys = _coordinate_frames(p, names["y"], leaves[names["y"]], n)
    frames = []
    for k in range(n):
        tx, ty = txs[k], tys[k]
        if tx.shape != ty.shape:
            raise InputError(
                f"{p}: frame {k}: {names['tx']!r} has shape {tx.shape} but {names['ty']!r} has "
                f"shape {ty.shape}; both components must be on the same grid."
            )
        if xs[k] is None:
            frames.append(_Frame(tx, ty))
        else:
            frames.append(_frame_with_axes(p, tx, ty, xs[k], ys[k], names))
    return frames, {"variables": {k: v for k, v in names.items() if v is not None}}


def _frame_arrays(p: Path, name: str, node: Any, frames_last: bool) -> list[np.ndarray]:
    if isinstance(node, list):
        items = node
    elif _is_numeric(node) and node.ndim == 2:
        items = [node]
    elif _is_numeric(node) and node.ndim == 3:
        items = list(np.moveaxis(node, -1, 0) if frames_last else node)
    else:
        shape = getattr(node, "shape", None)
        raise InputError(
            f"{p}: {name!r} must be a 2-D array, a 3-D stack of frames or a cell array of 2-D "
            f"arrays; got {type(node).__name__} with shape {shape}."
        )
    out = []
    for k, a in enumerate(items):
        if not (_is_numeric(a) and a.ndim == 2 and a.size > 0):
            raise InputError(
                f"{p}: frame {k} of {name!r} is not a non-empty 2-D numeric array (got "
                f"{type(a).__name__} with shape {getattr(a, 'shape', None)}); check variables=."
            )
        out.append(np.asarray(a, dtype=float))
    if not out:
        raise InputError(f"{p}: {name!r} holds no frames.")
    return out


def _coordinate_frames(p: Path, name: str, node: Any, n: int) -> list[np.ndarray]:
    if isinstance(node, list):
        if len(node) not in (1, n) or not all(_is_numeric(a) for a in node):
            raise InputError(
                f"{p}: {name!r} is a cell array of {len(node)} items; expected 1 or {n} numeric "
                "arrays, one per traction frame."
            )
        return (
            [np.asarray(a, dtype=float) for a in node]
            if len(node) == n
            else [np.asarray(node[0], dtype=float)] * n
        )
    return [np.asarray(node, dtype=float)] * n


def _coordinate_vector(p: Path, c: np.ndarray, name: str, shape: tuple, axis: int) -> np.ndarray:
    n = shape[axis]
    if c.ndim == 2 and c.shape == shape and n != c.size:
        vec = c[0, :] if axis == 1 else c[:, 0]
        rebuilt = np.broadcast_to(vec[None, :] if axis == 1 else vec[:, None], shape)
        tol = 1e-9 * max(1.0, float(np.nanmax(np.abs(c))))
        if not np.all(np.abs(c - rebuilt) <= tol):
            raise InputError(
                f"{p}: {name!r} is a {shape} grid but not a meshgrid varying only along "
                f"{'columns' if axis == 1 else 'rows'}; x must vary along columns and y along "
                "rows, as for MATLAB meshgrid. Check the variables, or transpose them."
            )
    elif c.size == n and (c.ndim <= 1 or (c.ndim == 2 and 1 in c.shape)):
        vec = c.ravel()
    else:
        raise InputError(
            f"{p}: {name!r} has shape {c.shape}; expected a vector of {n} values or a {shape} "
            "meshgrid matching the traction arrays."
        )
    if not np.all(np.isfinite(vec)):
        raise InputError(f"{p}: {name!r} holds non-finite coordinates; coordinates must be finite.")
    return vec.astype(float)


def _uniform_axis(p: Path, v: np.ndarray, name: str) -> tuple[np.ndarray, bool, float | None]:
    if v.size == 1:
        return v, False, None
    d = np.diff(v)
    flip = bool(np.all(d < 0))
    if flip:
        v, d = v[::-1], -d[::-1]
    elif not np.all(d > 0):
        raise InputError(f"{p}: {name!r} coordinates are not monotonic; expected a regular grid.")
    h = float((v[-1] - v[0]) / (v.size - 1))
    if np.max(np.abs(d - h)) > _SPACING_RTOL * h:
        raise InputError(
            f"{p}: {name!r} coordinates are not uniformly spaced (spacings {d.min():.6g} to "
            f"{d.max():.6g}); traction grids must be regular - resample first."
        )
    return v, flip, h


def _frame_with_axes(
    p: Path, tx: np.ndarray, ty: np.ndarray, x: np.ndarray, y: np.ndarray, names: dict
) -> _Frame:
    xv = _coordinate_vector(p, x, names["x"], tx.shape, axis=1)
    yv = _coordinate_vector(p, y, names["y"], tx.shape, axis=0)
    xv, fx, hx = _uniform_axis(p, xv, names["x"])
    yv, fy, hy = _uniform_axis(p, yv, names["y"])
    if fx:
        tx, ty = tx[:, ::-1], ty[:, ::-1]
    if fy:
        tx, ty = tx[::-1, :], ty[::-1, :]
    if hx is not None and hy is not None and abs(hx - hy) > _SPACING_RTOL * max(hx, hy):
        raise InputError(
            f"{p}: grid spacing {hx:.6g} in x but {hy:.6g} in y; traction grids must have "
            "square elements."
        )
    return _Frame(tx, ty, xv, yv, hx if hx is not None else hy)


# --------------------------------------------------------------------------------------
# Pairs of component files: *tx.npy/*ty.npy (pyTFM) and *_tx.tif/*_ty.tif
# --------------------------------------------------------------------------------------

_COMPONENT = re.compile(r"t([xy])", re.IGNORECASE)


def _pair_partner(p: Path) -> tuple[Path, Path] | None:
    """(tx file, ty file) if the name has a tx/ty marker and the partner exists."""
    stem = p.name[: len(p.name) - len(p.suffix)]
    hits = list(_COMPONENT.finditer(stem))
    if not hits:
        return None
    m = hits[-1]
    comp = m.group(1)
    other = {"x": "y", "y": "x", "X": "Y", "Y": "X"}[comp]
    partner = p.with_name(stem[: m.start(1)] + other + stem[m.end(1) :] + p.suffix)
    if not partner.is_file():
        return None
    return (p, partner) if comp in "xX" else (partner, p)


def _natural_key(s: str) -> list:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", s)]


def _load_pair_folder(d: Path, fmt: str, opts: _Options) -> _Source:
    families = ("npy", "tiff") if fmt == "auto" else (fmt,)
    found: dict[str, list[tuple[Path, Path]]] = {}
    for fam in families:
        pairs = []
        for f in sorted(d.iterdir(), key=lambda q: _natural_key(q.name)):
            stem = f.name[: len(f.name) - len(f.suffix)]
            if f.suffix.lower() in _PAIR_EXTENSIONS[fam] and stem.lower().endswith("tx"):
                pair = _pair_partner(f)
                if pair is not None:
                    pairs.append(pair)
        if pairs:
            found[fam] = pairs
    if not found:
        raise InputError(
            f"{d}: the folder holds no *tx.npy/*ty.npy (pyTFM) or *_tx.tif/*_ty.tif pairs; "
            "pass a file instead, or check the folder."
        )
    if len(found) > 1:
        raise InputError(
            f"{d}: the folder holds both .npy and .tif component pairs; pass format='npy' or "
            "format='tiff', or the tx file itself."
        )
    if opts.variables is not None:
        raise InputError(f"{d}: variables= does not apply to component pairs; drop it.")
    fam, pairs = next(iter(found.items()))
    sources = [_load_pair(tx, fam, pair=(tx, ty)) for tx, ty in pairs]
    frames = [fr for s in sources for fr in s.frames]
    units = {(s.length_unit, s.traction_unit) for s in sources}
    if len(units) > 1:
        raise InputError(
            f"{d}: the pairs in the folder declare different units {sorted(map(str, units))}; "
            "read them one by one."
        )
    lu, tu = units.pop()
    files = [f for s in sources for f in s.files]
    return _Source(path=d, format=fam, frames=frames, length_unit=lu, traction_unit=tu, files=files)


def _load_pair(p: Path, fam: str, pair: tuple[Path, Path] | None = None) -> _Source:
    pair = pair or _pair_partner(p)
    if pair is None:
        raise InputError(
            f"{p}: a single component file; expected a pair such as 05tx.npy + 05ty.npy or "
            "map_tx.tif + map_ty.tif next to each other (the name must contain tx or ty)"
            + (", or one two-channel TIFF" if fam == "tiff" else "")
            + "."
        )
    txp, typ = pair
    stem = txp.name[: len(txp.name) - len(txp.suffix)]
    label = stem[: [m.start() for m in _COMPONENT.finditer(stem)][-1]].rstrip("_-. ")
    if fam == "npy":
        tx = _guarded(txp, "read the .npy file", lambda: _read_npy(txp))
        ty = _guarded(typ, "read the .npy file", lambda: _read_npy(typ))
        txs, tys = _stack_frames(txp, tx), _stack_frames(typ, ty)
        cal: dict = {}
    else:
        tx, cal = _guarded(txp, "read the TIFF file", lambda: _read_tiff(txp))
        ty, _ = _guarded(typ, "read the TIFF file", lambda: _read_tiff(typ))
        txs, tys = _stack_frames(txp, tx), _stack_frames(typ, ty)
    if len(txs) != len(tys) or txs[0].shape != tys[0].shape:
        raise InputError(
            f"{txp}: tx holds {len(txs)} frame(s) of shape {txs[0].shape} but {typ.name} holds "
            f"{len(tys)} of shape {tys[0].shape}; both components must be on the same grid."
        )
    n = len(txs)
    frames = []
    for k in range(n):
        lab = label if n == 1 else f"{label}[{k}]"
        frames.append(_calibrated_frame(txs[k], tys[k], cal, lab))
    return _Source(
        path=txp, format=fam, frames=frames, length_unit=cal.get("length_unit"),
        traction_unit=cal.get("traction_unit"), files=[str(txp), str(typ)],
    )  # fmt: skip


def _read_npy(p: Path) -> np.ndarray:
    with open(p, "rb") as fh:
        return np.load(fh, allow_pickle=False)


def _stack_frames(p: Path, a: np.ndarray) -> list[np.ndarray]:
    a = np.asarray(a)
    if a.dtype.kind not in "biuf" or a.ndim < 2 or a.size == 0:
        raise InputError(
            f"{p}: expected a numeric 2-D array (or a stack of 2-D frames), got dtype {a.dtype} "
            f"and shape {a.shape}."
        )
    a = a.astype(float)
    return [a] if a.ndim == 2 else list(a.reshape(-1, *a.shape[-2:]))


# --------------------------------------------------------------------------------------
# TIFF
# --------------------------------------------------------------------------------------


def _read_tiff(p: Path) -> tuple[np.ndarray, dict]:
    """Array, axes and calibration of the first series of a TIFF."""
    import tifffile

    with tifffile.TiffFile(p) as tif:
        series = tif.series[0]
        data = series.asarray()
        axes = series.axes
        ij = tif.imagej_metadata or {}
        page = tif.pages.first
        xres = page.tags.get("XResolution")
        yres = page.tags.get("YResolution")
        res = (xres.value if xres else None, yres.value if yres else None)
    return data, {"axes": axes, **_tiff_calibration(p, ij, res)}


def _tiff_calibration(p: Path, ij: dict, res: tuple) -> dict:
    if "tfminfer_element_size" in ij:
        try:
            cal = {
                "element_size": float(ij["tfminfer_element_size"]),
                "x0": float(ij["tfminfer_x0"]),
                "y0": float(ij["tfminfer_y0"]),
                "length_unit": _LENGTH_ALIASES[str(ij["tfminfer_length_unit"]).lower()],
                "traction_unit": _TRACTION_ALIASES[str(ij["tfminfer_traction_unit"]).lower()],
            }
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(
                f"{p}: incomplete or invalid tfminfer calibration in the ImageJ metadata "
                f"({type(err).__name__}: {err}); rewrite the file with write_traction_tiff()."
            ) from err
        return cal
    unit = _LENGTH_ALIASES.get(str(ij.get("unit", "")).lower())
    if unit not in ("um", "sim") or res[0] is None or res[1] is None:
        return {}
    hx, hy = (float(r[1]) / float(r[0]) for r in res)
    if abs(hx - hy) > _SPACING_RTOL * max(hx, hy):
        raise InputError(
            f"{p}: ImageJ calibration has pixel width {hx:.6g} but height {hy:.6g}; traction "
            "grids must have square elements."
        )
    return {
        "element_size": hx,
        "x0": (0.5 - float(ij.get("xorigin", 0.0))) * hx,
        "y0": (0.5 - float(ij.get("yorigin", 0.0))) * hx,
        "length_unit": unit,
    }


def _calibrated_frame(tx: np.ndarray, ty: np.ndarray, cal: dict, label: str | None) -> _Frame:
    if "element_size" not in cal:
        return _Frame(tx, ty, label=label)
    h = cal["element_size"]
    ny, nx = tx.shape
    return _Frame(tx, ty, cal["x0"] + h * np.arange(nx), cal["y0"] + h * np.arange(ny), h, label)


def _load_tiff_channels(p: Path) -> _Source:
    data, cal = _guarded(p, "read the TIFF file", lambda: _read_tiff(p))
    a = np.asarray(data)
    axes = cal.pop("axes")
    if a.dtype.kind not in "biuf":
        raise InputError(f"{p}: TIFF data of type {a.dtype} is not numeric.")
    ch = next((i for i, c in enumerate(axes) if c in "CS" and a.shape[i] == 2), None)
    if ch is None and a.ndim == 3:
        ch = 0 if a.shape[0] == 2 else 2 if a.shape[2] == 2 else None
    if ch is None and a.ndim == 4:
        ch = 1 if a.shape[1] == 2 else 3 if a.shape[3] == 2 else None
    if ch is None:
        raise InputError(
            f"{p}: expected a two-channel TIFF (tx, ty) with the channel axis first or last, "
            f"got shape {a.shape} (axes {axes!r}); for one map per component name the files "
            "*_tx.tif and *_ty.tif."
        )
    a = np.moveaxis(a.astype(float), ch, 0)
    ny, nx = a.shape[-2:]
    a = a.reshape(2, -1, ny, nx)
    n = a.shape[1]
    frames = [
        _calibrated_frame(a[0, k], a[1, k], cal, None if n == 1 else str(k)) for k in range(n)
    ]
    return _Source(
        path=p, format="tiff", frames=frames, length_unit=cal.get("length_unit"),
        traction_unit=cal.get("traction_unit"), files=[str(p)],
    )  # fmt: skip


# --------------------------------------------------------------------------------------
# Writers
# --------------------------------------------------------------------------------------


def _check_field(fld: Any, fn: str) -> TractionField:
    if not isinstance(fld, TractionField):
        raise InputError(f"{fn}: expected a TractionField, got {type(fld).__name__}.")
    return fld


def write_traction_csv(field: TractionField, path: str | os.PathLike) -> Path:
    """Write a field as a comma-separated table, one row per element.

    Columns ``x_<lu>, y_<lu>, tx_<tu>, ty_<tu>`` (e.g. ``x_um,y_um,tx_Pa,ty_Pa``),
    x varying fastest, values as ``%.17g`` so that :func:`read_traction` gives
    the same field back. Masked elements are written with ``tx = ty = nan``.
    The write is atomic (temporary file in the same folder, then ``os.replace``).

    Parameters
    ----------
    field : TractionField
    path : str or path-like
        Output file; missing folders are created.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    fld = _check_field(field, "write_traction_csv field")
    path = Path(path)
    yy, xx = np.meshgrid(fld.y, fld.x, indexing="ij")
    table = np.column_stack(
        [
            xx.ravel(),
            yy.ravel(),
            np.where(fld.mask, fld.tx, np.nan).ravel(),
            np.where(fld.mask, fld.ty, np.nan).ravel(),
        ]
    )
    lu, tu = fld.length_unit, fld.traction_unit
    header = f"x_{lu},y_{lu},tx_{tu},ty_{tu}"

    buf = io.StringIO()
    np.savetxt(buf, table, fmt="%.17g", delimiter=",", header=header, comments="")
    return atomic_write_text(path, buf.getvalue())


def write_traction_tiff(
    field: TractionField, path: str | os.PathLike, *, paired: bool = False
) -> tuple[Path, ...]:
    """Write a field as float32 ImageJ TIFF, one two-channel file or a pair.

    Pixel (iy, ix) of the image is element (iy, ix) of the field; masked
    elements are NaN. The calibration is written so that ImageJ shows
    physical coordinates (X/YResolution = 1 / element_size pixels per unit,
    ``unit=micron`` or ``unit=sim``, ``xorigin``/``yorigin`` in pixels) and so
    that :func:`read_traction` restores the field exactly up to float32
    rounding of the tractions (element size, first centre and units are also
    stored as ``tfminfer_*`` keys of the ImageJ description). Writes are atomic.
    Both maps of a pair are written independently, each atomically.

    Parameters
    ----------
    field : TractionField
    path : str or path-like
        Output file, e.g. ``"traction.tif"``; missing folders are created.
    paired : bool, optional
        False (default): one file with two channels, axes ``CYX`` (tx, ty).
        True: two single-channel files ``<stem>_tx<suffix>`` and ``<stem>_ty<suffix>``.

    Returns
    -------
    tuple of pathlib.Path
        The file(s) written.
    """
    import tifffile

    fld = _check_field(field, "write_traction_tiff field")
    path = Path(path)
    h = fld.element_size
    x0, y0 = float(fld.x[0]), float(fld.y[0])
    meta = {
        "unit": "micron" if fld.length_unit == "um" else fld.length_unit,
        "xorigin": 0.5 - x0 / h,
        "yorigin": 0.5 - y0 / h,
        "tfminfer_element_size": repr(h),
        "tfminfer_x0": repr(x0),
        "tfminfer_y0": repr(y0),
        "tfminfer_length_unit": fld.length_unit,
        "tfminfer_traction_unit": fld.traction_unit,
    }
    tx = np.where(fld.mask, fld.tx, np.nan).astype(np.float32)
    ty = np.where(fld.mask, fld.ty, np.nan).astype(np.float32)
    tu = fld.traction_unit

    def encode(data: np.ndarray, axes: str, labels: list[str]) -> bytes:
        buf = io.BytesIO()
        tifffile.imwrite(
            buf, data, imagej=True, resolution=(1.0 / h, 1.0 / h),
            metadata={"axes": axes, "Labels": labels, **meta},
        )  # fmt: skip
        return buf.getvalue()

    if not paired:
        tiff = encode(np.stack([tx, ty]), "CYX", [f"tx [{tu}]", f"ty [{tu}]"])
        return (atomic_write_bytes(path, tiff),)
    out = []
    for comp, data in (("tx", tx), ("ty", ty)):
        target = path.with_name(f"{path.stem}_{comp}{path.suffix or '.tif'}")
        out.append(atomic_write_bytes(target, encode(data, "YX", [f"{comp} [{tu}]"])))
    return tuple(out)
