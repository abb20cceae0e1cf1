"""What a vector field on a regular grid of square elements checks when it is made.

:class:`~tfminfer.traction.TractionField` and
:class:`~tfminfer.displacement.DisplacementField` hold two components on element
centres ``(x[ix], y[iy])`` spaced ``element_size`` apart, with a validity mask; these
functions check and normalise their arrays once, with messages that name the class.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from tfminfer import _checks
from tfminfer.errors import InputError
from tfminfer.grid import Grid

#: Largest deviation of the centres' spacing from ``element_size``, relative.
SPACING_RTOL = 1e-6


class OnGrid:
    """The grid of a field with element centres ``x``, ``y`` spaced ``element_size``."""

    x: np.ndarray
    y: np.ndarray
    element_size: float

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


def element_centres(values: Any, name: str, h: float, owner: str) -> np.ndarray:
    """``values`` as strictly increasing, finite element centres spaced ``h`` apart."""
    try:
        v = np.array(values, dtype=float)
    except (TypeError, ValueError) as err:
        raise InputError(
            f"{owner} {name}: expected a 1-D array of numbers, got {type(values).__name__}."
        ) from err
    if v.ndim != 1 or v.size == 0:
        raise InputError(
            f"{owner} {name}: expected a non-empty 1-D array of element centres, got "
            f"shape {v.shape}; pass the coordinate vector, not a meshgrid."
        )
    if not np.all(np.isfinite(v)):
        raise InputError(
            f"{owner} {name}: coordinates must be finite, got {np.sum(~np.isfinite(v))} "
            "non-finite values; mark bad data with mask, not with NaN coordinates."
        )
    if v.size > 1:
        d = np.diff(v)
        if np.any(np.abs(d - h) > SPACING_RTOL * h):
            raise InputError(
                f"{owner} {name}: expected strictly increasing centres with uniform "
                f"spacing equal to element_size={h!r} (to {SPACING_RTOL:g} relative), got "
                f"spacings from {d.min()!r} to {d.max()!r}; the grid is not regular: "
                "resample onto a regular grid or fix element_size."
            )
    return v


def _component(values: Any, name: str, shape: tuple[int, int], owner: str) -> np.ndarray:
    try:
        a = np.array(values, dtype=float)
    except (TypeError, ValueError) as err:
        raise InputError(
            f"{owner} {name}: expected a numeric (ny, nx) array, got {type(values).__name__}."
        ) from err
    if a.shape != shape:
        raise InputError(
            f"{owner} {name}: expected shape {shape} = (len(y), len(x)), got {a.shape}; "
            "arrays are indexed [iy, ix] (row = y)."
        )
    return a


def checked_fields(obj, owner: str, names: tuple[str, str]) -> dict:
    """The checked arrays of a field dataclass ``obj``: element size ``h``, centres ``x``,
    ``y``, the two components ``names`` (0.0 where invalid) and ``mask`` (False where
    given False or where a component is not finite); ``metadata`` must be a dict."""
    h = _checks.positive_float(obj.element_size, f"{owner} element_size", unit="length_unit")
    x = element_centres(obj.x, "x", h, owner)
    y = element_centres(obj.y, "y", h, owner)
    shape = (y.size, x.size)
    u, v = (_component(getattr(obj, n), n, shape, owner) for n in names)
    if obj.mask is None:
        mask = np.ones(shape, dtype=bool)
    else:
        mask = np.asarray(obj.mask)
        if mask.dtype != bool or mask.shape != shape:
            raise InputError(
                f"{owner} mask: expected a boolean array of shape {shape} (ny, nx), got "
                f"dtype {mask.dtype} and shape {mask.shape}; pass mask=np.asarray(m, "
                f"dtype=bool) on the same grid as {names[0]} and {names[1]}."
            )
    for name, values in zip(names, (u, v), strict=True):
        if np.isinf(values).any():
            raise InputError(
                f"{owner} {name}: {int(np.isinf(values).sum())} infinite value(s); an infinite "
                "traction or displacement is corrupt data, not a missing one: mark missing "
                "points with NaN (they are then masked) and check how the file was made.")
    mask = mask & np.isfinite(u) & np.isfinite(v)
    if not isinstance(obj.metadata, Mapping):
        raise InputError(
            f"{owner} metadata: expected a dict, got {type(obj.metadata).__name__}; pass "
            "metadata={...} or leave it out."
        )
    return {"element_size": h, "x": x, "y": y, names[0]: np.where(mask, u, 0.0),
            names[1]: np.where(mask, v, 0.0), "mask": mask}


def freeze(obj, values: dict) -> None:
    """Set the fields of frozen ``obj``; arrays read-only, metadata copied."""
    for name, value in values.items():
        if isinstance(value, np.ndarray):
            value.setflags(write=False)
        object.__setattr__(obj, name, value)
    object.__setattr__(obj, "metadata", dict(obj.metadata))


def grid_centres(first: Any, element_size: float, origin, name: str) -> tuple:
    """``(h, x, y)``: the element size and centres of a grid of ``first``'s (ny, nx) shape
    whose element (0, 0) has its top-left corner at ``origin`` (``from_grid``)."""
    h = _checks.positive_float(element_size, "from_grid element_size", unit="length_unit")
    origin = _checks.finite_pair(origin, "from_grid origin", unit="length_unit")
    shape = np.shape(first)
    if len(shape) != 2:
        raise InputError(
            f"from_grid {name}: expected a 2-D (ny, nx) array, got shape {shape}; pass one "
            "frame at a time."
        )
    x, y = Grid(origin, h, shape).centres()
    return h, x, y
