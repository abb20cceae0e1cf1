"""Periodic Delaunay triangulation and Voronoi geometry of the cell centres.

A :class:`Triangulation` is built from scratch with ``scipy.spatial.Delaunay``
on the points plus a ghost layer of periodic images, then kept up to date
between time steps by edge flips (:func:`tfminfer.spv.kernels.repair`): a
solid changes neighbours in well under 1 % of steps, a fluid in most steps but
only locally, so a full rebuild is needed only when a triangle inverts.

The ghost layer holds the images within distance ``d`` of the box. It must be
deeper than about twice the largest circumradius near the border; the build
checks the result (``2N`` triangles, every edge matched to its twin, every edge
locally Delaunay, all triangles positive) and deepens the layer up to the full
3 x 3 tiling when a check fails, so tiny boxes are handled exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay

from tfminfer.errors import InputError
from tfminfer.spv import kernels

__all__ = ["MIN_CELLS", "Triangulation", "build_triangulation", "voronoi_geometry"]

MIN_CELLS = 16
"""Fewest cells the engine accepts; below it a periodic Voronoi tiling degenerates."""


@dataclass(frozen=True, eq=False)
class Triangulation:
    """Periodic Delaunay triangulation as index arrays (see :mod:`tfminfer.spv.kernels`).

    The arrays are owned by the engine and updated in place while it runs.
    """

    tri: np.ndarray  # (T, 3) int64
    shift: np.ndarray  # (T, 3, 2) int64
    nbr: np.ndarray  # (T, 3) int64
    nbr_corner: np.ndarray  # (T, 3) int64

    def copy(self) -> Triangulation:
        return Triangulation(
            self.tri.copy(), self.shift.copy(), self.nbr.copy(), self.nbr_corner.copy()
        )

    def as_dict(self) -> dict:
        return {
            "tri": self.tri,
            "shift": self.shift,
            "nbr": self.nbr,
            "nbr_corner": self.nbr_corner,
        }


def incircle_tolerance(box, n) -> float:
    """Flip threshold for the in-circle determinant, scaled by the mean cell area squared."""
    mean_area = box[0] * box[1] / n
    return 1e-12 * mean_area**2


def _ghost_points(positions, box, depth):
    n = len(positions)
    pts, ids, offs = [positions], [np.arange(n)], [np.zeros((n, 2), dtype=np.int64)]
    for ox in (-1, 0, 1):
        for oy in (-1, 0, 1):
            if ox == 0 and oy == 0:
                continue
            img = positions + np.array([ox * box[0], oy * box[1]])
            inside = (
                (img[:, 0] >= -depth)
                & (img[:, 0] <= box[0] + depth)
                & (img[:, 1] >= -depth)
                & (img[:, 1] <= box[1] + depth)
            )
            pts.append(img[inside])
            ids.append(np.flatnonzero(inside))
            offs.append(np.tile(np.array([ox, oy], dtype=np.int64), (inside.sum(), 1)))
    return np.concatenate(pts), np.concatenate(ids), np.concatenate(offs)


def _match_neighbours(tri, shift, n):
    """Twin of every directed edge; ``None`` if some edge has no unique twin."""
    n_tri = len(tri)
    c1 = np.array([1, 2, 0])
    c2 = np.array([2, 0, 1])
    p1, p2 = tri[:, c1], tri[:, c2]  # edge opposite corner c runs c+1 -> c+2
    ds = shift[:, c2] - shift[:, c1]
    if np.abs(ds).max(initial=0) >= 16:
        return None
    key = ((p1 * n + p2) * 32 + (ds[..., 0] + 16)) * 32 + (ds[..., 1] + 16)
    twin = ((p2 * n + p1) * 32 + (-ds[..., 0] + 16)) * 32 + (-ds[..., 1] + 16)
    flat = key.ravel()
    order = np.argsort(flat, kind="stable")
    sorted_keys = flat[order]
    if np.any(sorted_keys[1:] == sorted_keys[:-1]):
        return None
    where = np.searchsorted(sorted_keys, twin.ravel())
    where = np.minimum(where, flat.size - 1)
    if np.any(sorted_keys[where] != twin.ravel()):
        return None
    partner = order[where].reshape(n_tri, 3)
    return partner // 3, partner % 3


def _delaunay_violations(positions, box, tr, eps):
    return kernels.count_violations(positions, box, tr.tri, tr.shift, tr.nbr, tr.nbr_corner, eps)


def check_positions(positions, box):
    """Validate positions ``(N, 2)`` and box ``(2,)``; return them as float arrays."""
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 2 or positions.shape[1] != 2:
        raise InputError(f"positions must have shape (N, 2); got {positions.shape}")
    if len(positions) < MIN_CELLS:
        raise InputError(
            f"the SPV engine needs at least {MIN_CELLS} cells; got {len(positions)}. "
            "Use a larger tissue."
        )
    if not np.isfinite(positions).all():
        raise InputError("positions contain NaN or inf; every cell centre must be finite")
    box = np.asarray(box, dtype=float).reshape(-1)
    if box.shape != (2,) or not np.all(np.isfinite(box)) or np.any(box <= 0):
        raise InputError(f"box must be two positive side lengths (Lx, Ly); got {box!r}")
    return positions, box


def wrap_positions(positions, box):
    """Positions wrapped into ``[0, L)`` per axis."""
    wrapped = np.mod(positions, box)
    wrapped[wrapped >= box] = 0.0  # np.mod may round a tiny negative up to L
    return wrapped


def build_triangulation(positions, box) -> Triangulation:
    """Periodic Delaunay triangulation of wrapped positions from scratch.

    Parameters
    ----------
    positions : (N, 2) ndarray
        Cell centres inside ``[0, Lx) x [0, Ly)``.
    box : (2,) ndarray
        Box side lengths.

    Returns
    -------
    Triangulation
        With ``2N`` counter-clockwise triangles.

    Raises
    ------
    InputError
        If the points have no valid periodic triangulation (for example
        coincident points), even with the full 3 x 3 tiling.
    """
    positions, box = check_positions(positions, box)
    n = len(positions)
    eps = incircle_tolerance(box, n)
    depth = min(4.0 * np.sqrt(box[0] * box[1] / n), max(box))
    while True:
        pts, ids, offs = _ghost_points(positions, box, depth)
        simplices = Delaunay(pts).simplices.astype(np.int64)
        p = pts[simplices]
        cross = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (
            p[:, 1, 1] - p[:, 0, 1]
        ) * (p[:, 2, 0] - p[:, 0, 0])
        simplices[cross < 0] = simplices[cross < 0][:, [0, 2, 1]]
        tri_ids, tri_offs = ids[simplices], offs[simplices]
        keep, lead = kernels.select_canonical(tri_ids, tri_offs)
        rot = (lead[keep, None] + np.arange(3)) % 3
        rows = np.flatnonzero(keep)[:, None]
        tri = np.ascontiguousarray(tri_ids[rows, rot])
        shift = np.ascontiguousarray(tri_offs[rows, rot])
        if len(tri) == 2 * n:
            matched = _match_neighbours(tri, shift, n)
            if matched is not None:
                tr = Triangulation(tri, shift, matched[0].astype(np.int64),
                                   matched[1].astype(np.int64))
                if (kernels.min_orientation(positions, box, tri, shift) > 0
                        and _delaunay_violations(positions, box, tr, eps) == 0):
                    return tr
        if depth >= max(box):
            raise InputError(
                "no periodic Delaunay triangulation of these positions was found even with "
                "the full 3 x 3 tiling; check for coincident cell centres"
            )
        depth = min(2.0 * depth, max(box))


def voronoi_geometry(positions, box, tr: Triangulation):
    """Circumcentre offsets, cell areas and perimeters for a triangulation.

    Returns
    -------
    offsets : (T, 3, 2) ndarray
        Corner-to-circumcentre vectors [length].
    areas, perimeters : (N,) ndarray
        Voronoi cell areas [length²] and perimeters [length].
    """
    off = kernels.circumcentre_offsets(positions, box, tr.tri, tr.shift)
    areas, perimeters = kernels.areas_perimeters(tr.tri, tr.nbr, tr.nbr_corner, off,
                                                 len(positions))
    return off, areas, perimeters
