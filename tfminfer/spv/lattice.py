"""Regular configurations with exact answers (analytic test cases).

A triangular lattice of cell centres tiles the plane with regular hexagons.
With spacing ``a`` the cell area is ``sqrt(3) a^2 / 2`` and the perimeter
``2 sqrt(3) a``, so unit-area cells have ``a = sqrt(2 / sqrt(3))`` and
``P = sqrt(8 sqrt(3)) = 3.722419``. Square lattices are avoided: four
co-circular centres make the triangulation degenerate.
"""

from __future__ import annotations

import numpy as np

from tfminfer.errors import InputError

__all__ = ["hexagonal_lattice"]


def hexagonal_lattice(nx: int, ny: int, *, cell_area: float = 1.0):
    """Centres of a periodic triangular lattice of ``nx * ny`` hexagonal cells.

    Parameters
    ----------
    nx, ny : int
        Cells per row and number of rows; ``ny`` must be even for the lattice
        to be periodic.
    cell_area : float
        Area of every hexagon [length²].

    Returns
    -------
    positions : (nx * ny, 2) ndarray
        Cell centres [length].
    box : (2,) ndarray
        ``(nx a, ny a sqrt(3) / 2)`` with ``a`` the lattice spacing.
    """
    if nx < 1 or ny < 2 or ny % 2:
        raise InputError(f"need nx >= 1 and an even ny >= 2; got nx={nx}, ny={ny}")
    if not cell_area > 0:
        raise InputError(f"cell_area must be > 0; got {cell_area!r}")
    a = np.sqrt(2.0 * cell_area / np.sqrt(3.0))
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny))
    x = (ix + 0.5 * (iy % 2) + 0.25) * a
    y = (iy + 0.5) * a * np.sqrt(3.0) / 2.0
    positions = np.column_stack([x.ravel(), y.ravel()])
    return positions, np.array([nx * a, ny * a * np.sqrt(3.0) / 2.0])
