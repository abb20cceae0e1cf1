"""Substrate displacement fields on a regular grid: the data model.

Particle image velocimetry (PIV) of the beads in a gel gives the substrate's
displacement, sampled on a regular grid. :class:`DisplacementField` holds one
frame of it in the conventions of :class:`tfminfer.traction.TractionField`, so
that :func:`tfminfer.fttc.traction_from_displacements` turns it into tractions
on the same grid without asking which program wrote the file.

Conventions (as for traction fields):

* **Grid.** Element ``(iy, ix)`` is a square of side ``h = element_size``
  centred at ``(x[ix], y[iy])``; arrays are indexed ``[iy, ix]`` (row = y), y
  grows downward (image convention), so ``uy > 0`` points down the image.
* **Units.** Lengths and displacements in µm (``length_unit="um"``), or both in
  simulation units (``"sim"``). Files usually hold displacements in pixels of
  the bead image; the readers (:func:`tfminfer.io.read_displacements`) convert
  them once, with an explicit pixel size, and record the conversion in
  ``metadata``.
* **Mask.** ``mask`` is True where the displacement is valid. NaN values become
  ``mask=False`` and are stored as 0.0 in ``ux``/``uy``.

Examples
--------
>>> import numpy as np
>>> u = DisplacementField.from_grid(np.full((2, 3), 0.1), np.zeros((2, 3)),
...                                 element_size=2.0, length_unit="um")
>>> u.x, u.y, u.shape
(array([1., 3., 5.]), array([1., 3.]), (2, 3))
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tfminfer import _checks
from tfminfer.errors import InputError
from tfminfer.grid import Grid

__all__ = ["DisplacementField"]

_SPACING_RTOL = 1e-6  # as for traction fields
_LENGTH_UNITS = ("um", "sim")


@dataclass(frozen=True, eq=False, kw_only=True)
class DisplacementField:
    """One frame of substrate displacement on a regular grid of square elements.

    Parameters
    ----------
    x : (nx,) array_like of float
        Element-centre x coordinates [``length_unit``], strictly increasing with
        uniform spacing ``element_size`` (to 1e-6 relative).
    y : (ny,) array_like of float
        Element-centre y coordinates [``length_unit``], same rules; y grows downward.
    ux, uy : (ny, nx) array_like of float
        Displacement of the substrate surface [``length_unit``], indexed ``[iy, ix]``.
    element_size : float
        Grid spacing h [``length_unit``].
    length_unit : {"um", "sim"}
        Unit of the coordinates and of the displacements.
    mask : (ny, nx) bool array_like, optional
        True where the displacement is valid. Default: all True. Elements where
        ``ux`` or ``uy`` is not finite are set to False.
    metadata : dict, optional
        Provenance: source file, format, frame and the conversions applied.

    Notes
    -----
    On construction the arrays are copied to float64 (``mask`` to bool) and made
    read-only; ``ux`` and ``uy`` are 0.0 wherever ``mask`` is False. Bad input
    raises :class:`~tfminfer.errors.InputError`. Instances compare by identity.
    """

    x: np.ndarray
    y: np.ndarray
    ux: np.ndarray
    uy: np.ndarray
    element_size: float
    length_unit: str
    mask: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.length_unit not in _LENGTH_UNITS:
            raise InputError(
                f"DisplacementField: length_unit={self.length_unit!r} is not supported; "
                "expected 'um' (physical data) or 'sim' (simulations). Convert pixels when "
                "reading (read_displacements(units='px', pixel_size=...))."
            )
        h = _checks.positive_float(self.element_size, "DisplacementField element_size",
                                   unit="length_unit")
        x = _coordinates(self.x, "x", h)
        y = _coordinates(self.y, "y", h)
        shape = (y.size, x.size)
        ux = _component(self.ux, "ux", shape)
        uy = _component(self.uy, "uy", shape)
        if self.mask is None:
            mask = np.ones(shape, dtype=bool)
        else:
            mask = np.asarray(self.mask)
            if mask.dtype != bool or mask.shape != shape:
                raise InputError(
                    f"DisplacementField mask: expected a boolean array of shape {shape} "
                    f"(ny, nx), got dtype {mask.dtype} and shape {mask.shape}; pass "
                    "mask=np.asarray(m, dtype=bool) on the same grid as ux and uy."
                )
        mask = mask & np.isfinite(ux) & np.isfinite(uy)
        ux = np.where(mask, ux, 0.0)
        uy = np.where(mask, uy, 0.0)
        if not isinstance(self.metadata, Mapping):
            raise InputError(
                "DisplacementField metadata: expected a dict, got "
                f"{type(self.metadata).__name__}; pass metadata={{...}} or leave it out."
            )
        for name, value in (("x", x), ("y", y), ("ux", ux), ("uy", uy), ("mask", mask)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "element_size", h)
        object.__setattr__(self, "metadata", dict(self.metadata))

    @classmethod
    def from_grid(
        cls,
        ux: np.ndarray,
        uy: np.ndarray,
        *,
        element_size: float,
        length_unit: str,
        origin: tuple[float, float] = (0.0, 0.0),
        mask: np.ndarray | None = None,
        metadata: dict | None = None,
    ) -> DisplacementField:
        """Build a field from (ny, nx) arrays on a grid anchored at ``origin``.

        Element ``(iy, ix)`` is centred at ``(ox + (ix + 0.5) h, oy + (iy + 0.5) h)``.

        Parameters
        ----------
        ux, uy : (ny, nx) array_like of float
            Displacement [``length_unit``]; NaN marks invalid elements.
        element_size : float
            Grid spacing h [``length_unit``].
        length_unit : {"um", "sim"}
        origin : (float, float), optional
            Top-left corner of element (0, 0) [``length_unit``].
        mask, metadata : optional
            As in :class:`DisplacementField`.

        Returns
        -------
        DisplacementField
        """
        h = _checks.positive_float(element_size, "from_grid element_size", unit="length_unit")
        origin = _checks.finite_pair(origin, "from_grid origin", unit="length_unit")
        shape = np.shape(ux)
        if len(shape) != 2:
            raise InputError(
                f"from_grid ux: expected a 2-D (ny, nx) array, got shape {shape}; pass one "
                "frame at a time."
            )
        x, y = Grid(origin, h, shape).centres()
        return cls(x=x, y=y, ux=ux, uy=uy, element_size=h, length_unit=length_unit,
                   mask=mask, metadata={} if metadata is None else metadata)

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
        """``(xmin, xmax, ymin, ymax)`` of the element edges [``length_unit``]."""
        return self.grid.extent


def _coordinates(values: Any, name: str, h: float) -> np.ndarray:
    try:
        v = np.array(values, dtype=float)
    except (TypeError, ValueError) as err:
        raise InputError(
            f"DisplacementField {name}: expected a 1-D array of numbers, got "
            f"{type(values).__name__}."
        ) from err
    if v.ndim != 1 or v.size == 0 or not np.all(np.isfinite(v)):
        raise InputError(
            f"DisplacementField {name}: expected a non-empty 1-D array of finite element "
            f"centres, got shape {v.shape}; pass the coordinate vector, not a meshgrid, and "
            "mark bad data with mask."
        )
    if v.size > 1:
        d = np.diff(v)
        if np.any(np.abs(d - h) > _SPACING_RTOL * h):
            raise InputError(
                f"DisplacementField {name}: expected increasing centres with uniform spacing "
                f"equal to element_size={h!r} (to {_SPACING_RTOL:g} relative), got spacings "
                f"from {d.min()!r} to {d.max()!r}; the grid is not regular - resample the "
                "displacements onto a regular grid first."
            )
    return v


def _component(values: Any, name: str, shape: tuple[int, int]) -> np.ndarray:
    try:
        a = np.array(values, dtype=float)
    except (TypeError, ValueError) as err:
        raise InputError(
            f"DisplacementField {name}: expected a numeric (ny, nx) array, got "
            f"{type(values).__name__}."
        ) from err
    if a.shape != shape:
        raise InputError(
            f"DisplacementField {name}: expected shape {shape} = (len(y), len(x)), got "
            f"{a.shape}; arrays are indexed [iy, ix] (row = y)."
        )
    return a
