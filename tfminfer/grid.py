"""Regular grids of square elements: pixels of an image, elements of a traction field.

One convention for every grid in tfminfer (``docs/conventions.md``). Element
(or pixel) ``[iy, ix]`` of a :class:`Grid` covers

    [ox + ix h, ox + (ix + 1) h) x [oy + iy h, oy + (iy + 1) h)

and has its centre at ``(ox + (ix + 0.5) h, oy + (iy + 0.5) h)``, with
``(ox, oy) = origin`` the corner of element ``[0, 0]`` and ``h = spacing``.
Arrays on the grid are indexed ``[iy, ix]`` (row = y), so y grows downward with
the row, as in an image. An image of pixel size ``p`` is ``Grid((0, 0), p,
image.shape)``; a traction field's element grid is rebuilt from its element
centres by :meth:`Grid.from_centres`. Lengths are in the unit of whatever the
grid describes (µm for data, simulation units for SPV tissues).

>>> g = Grid((0.0, 0.0), 2.0, (3, 4))
>>> g.to_physical([0, 1], [0, 2])
(array([1., 5.]), array([1., 3.]))
>>> g.centres()[0]
array([1., 3., 5., 7.])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tfminfer import _checks
from tfminfer.errors import InputError

__all__ = ["Grid"]

@dataclass(frozen=True)
class Grid:
    """A regular grid of square elements.

    Parameters
    ----------
    origin : (float, float)
        Corner ``(x, y)`` of element ``[0, 0]`` [length].
    spacing : float
        Side of an element (pixel) [length].
    shape : (int, int)
        ``(ny, nx)``.
    period : (float, float), optional
        Box ``(Lx, Ly)`` of a periodic tissue the grid tiles from (0, 0); the
        last row/column is partial when ``spacing`` does not divide it.
    """

    origin: tuple[float, float]
    spacing: float
    shape: tuple[int, int]
    period: tuple[float, float] | None = None

    def __post_init__(self):
        put = object.__setattr__
        put(self, "origin", _checks.finite_pair(self.origin, "grid origin", unit="length"))
        put(self, "spacing", _checks.positive_float(self.spacing, "grid spacing", unit="length"))
        try:
            ny, nx = self.shape
            ny = _checks.positive_int(ny, "grid shape", minimum=0)
            nx = _checks.positive_int(nx, "grid shape", minimum=0)
        except (TypeError, ValueError):
            raise InputError(f"grid shape must be two integers >= 0 (ny, nx); got "
                             f"{self.shape!r}") from None
        put(self, "shape", (ny, nx))
        if self.period is not None:
            px, py = _checks.finite_pair(self.period, "grid period", unit="length")
            if px <= 0 or py <= 0:
                raise InputError(f"grid period must be two positive lengths (Lx, Ly); got "
                                 f"{self.period!r}")
            put(self, "period", (px, py))

    @classmethod
    def from_centres(cls, x, y, spacing, *, period=None) -> Grid:
        """The grid whose element centres are ``x (nx,)`` and ``y (ny,)`` at ``spacing``."""
        h = _checks.positive_float(spacing, "spacing", unit="length")
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        if x.ndim != 1 or y.ndim != 1 or x.size == 0 or y.size == 0:
            raise InputError(f"element centres must be two non-empty 1-D arrays x (nx,), y (ny,); "
                             f"got shapes {x.shape} and {y.shape}")
        return cls((float(x[0] - h / 2), float(y[0] - h / 2)), h, (y.size, x.size), period)

    @property
    def n_elements(self) -> int:
        return self.shape[0] * self.shape[1]

    @property
    def element_area(self) -> float:
        """Area of one element [length²]."""
        return self.spacing**2

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` of the element edges [length].

        For ``matplotlib.pyplot.imshow`` (row 0 at the top) pass
        ``extent=(xmin, xmax, ymax, ymin)``.
        """
        ny, nx = self.shape
        ox, oy = self.origin
        return ox, ox + nx * self.spacing, oy, oy + ny * self.spacing

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Element-centre coordinates ``x (nx,)``, ``y (ny,)`` [length]."""
        ny, nx = self.shape
        h = self.spacing
        return (self.origin[0] + (np.arange(nx) + 0.5) * h,
                self.origin[1] + (np.arange(ny) + 0.5) * h)

    def to_physical(self, rows, cols):
        """Physical position ``(x, y)`` of (fractional) element indices; integers are centres."""
        rows, cols = np.broadcast_arrays(np.asarray(rows, dtype=float),
                                         np.asarray(cols, dtype=float))
        h = self.spacing
        return self.origin[0] + (cols + 0.5) * h, self.origin[1] + (rows + 0.5) * h

    def to_index(self, x, y):
        """Fractional ``(rows, cols)`` of physical points; the inverse of :meth:`to_physical`.

        The element containing a point is ``np.floor`` of ``rows + 0.5`` and
        ``cols + 0.5``.
        """
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        h = self.spacing
        return (y - self.origin[1]) / h - 0.5, (x - self.origin[0]) / h - 0.5

    def element_of(self, points) -> np.ndarray:
        """Integer ``[iy, ix]`` of the element containing each point of ``points (N, 2)``."""
        p = np.asarray(points, dtype=float)
        idx = np.floor((p - np.asarray(self.origin)) / self.spacing).astype(np.int64)
        return idx[:, ::-1]

    def coverage(self) -> np.ndarray:
        """Fraction of each element inside the periodic box (1 for an open grid), ``(ny, nx)``."""
        if self.period is None:
            return np.ones(self.shape)
        ny, nx = self.shape
        h = self.spacing
        fx = np.clip((self.period[0] - np.arange(nx) * h) / h, 0, 1)
        fy = np.clip((self.period[1] - np.arange(ny) * h) / h, 0, 1)
        return fy[:, None] * fx[None, :]

    def coarsened(self, factor: int) -> Grid:
        """The grid of ``factor x factor`` blocks of elements (trailing partial blocks dropped)."""
        factor = _checks.positive_int(factor, "factor")
        ny, nx = self.shape
        return Grid(self.origin, self.spacing * factor, (ny // factor, nx // factor), self.period)

