"""The cell network: the one data model every producer and consumer shares.

A :class:`CellNetwork` is a polygon tiling held as index arrays, with the
vocabulary vertex / edge / cell used throughout tfminfer:

- ``vertices (V, 2)``: positions (x, y) in physical units.
- ``edges (E, 2)``: vertex ids ``(srce, trgt)``; every undirected edge once.
- ``edge_cells (E, 2)``: the cell on the left and on the right of
  ``srce -> trgt``; ``-1`` is the outside (medium or beyond the field of view).
  Because cell polygons run counter-clockwise, a cell whose boundary goes
  ``srce -> trgt`` lies on the edge's left.
- cells in compressed-sparse-row form: the vertices of cell ``c`` are
  ``cell_vertices[cell_offsets[c]:cell_offsets[c + 1]]`` in positive
  (counter-clockwise in x, y) order, and ``cell_edges`` holds, at the same
  positions, the id of the edge from each vertex to the next one.
- ``box``: ``None`` for an open tissue, ``(Lx, Ly)`` for a periodic one; edge
  vectors then use the minimum image, so every edge must be shorter than half
  the box.
- ``cell_ids (C,)``: the label (or SPV particle index) each cell came from.
- ``boundary (C,)``: cells cut by the image border or touching the outside.

Invariants are checked once, on construction. Geometry is computed by the
pure functions of this module (``edge_vectors``, ``cell_areas``, ...), which
reduce over cells with ``np.bincount`` on the index arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tfminfer.errors import InputError

__all__ = [
    "CellNetwork",
    "cell_areas",
    "cell_centroids",
    "cell_perimeters",
    "cell_polygons",
    "edge_lengths",
    "edge_vectors",
    "minimum_image",
    "shape_indices",
]


def minimum_image(vectors, box):
    """Wrap difference vectors into the nearest periodic image.

    Parameters
    ----------
    vectors : (..., 2) ndarray
        Difference vectors [length].
    box : (2,) array_like or None
        Periodic box side lengths ``(Lx, Ly)``; ``None`` returns ``vectors``.

    Returns
    -------
    (..., 2) ndarray
        Vectors with each component in ``[-L/2, L/2)``.
    """
    vectors = np.asarray(vectors, dtype=float)
    if box is None:
        return vectors
    box = np.asarray(box, dtype=float)
    return vectors - box * np.round(vectors / box)


@dataclass(frozen=True, eq=False)
class CellNetwork:
    """A polygon network of cells; see the module docstring for the fields.

    Build one with :meth:`from_polygons` unless you already have consistent
    edge arrays. All fields are validated on construction and a violated
    invariant raises :class:`~tfminfer.errors.InputError`.
    """

    vertices: np.ndarray
    edges: np.ndarray
    edge_cells: np.ndarray
    cell_offsets: np.ndarray
    cell_vertices: np.ndarray
    cell_edges: np.ndarray
    box: tuple[float, float] | None = None
    cell_ids: np.ndarray | None = None
    boundary: np.ndarray | None = None
    length_unit: str = "sim"
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        def put(name, value):
            object.__setattr__(self, name, value)

        put("vertices", np.ascontiguousarray(self.vertices, dtype=float))
        for name in ("edges", "edge_cells", "cell_offsets", "cell_vertices", "cell_edges"):
            put(name, np.ascontiguousarray(getattr(self, name), dtype=np.int64))
        n_cells = self.cell_offsets.size - 1
        if self.cell_ids is None:
            put("cell_ids", np.arange(max(n_cells, 0), dtype=np.int64))
        else:
            put("cell_ids", np.ascontiguousarray(self.cell_ids, dtype=np.int64))
        if self.boundary is None:
            on_outside = np.zeros(max(n_cells, 0), dtype=bool)
            outer = self.edge_cells[(self.edge_cells == -1).any(axis=1)]
            on_outside[outer[outer >= 0]] = True
            put("boundary", on_outside)
        else:
            put("boundary", np.ascontiguousarray(self.boundary, dtype=bool))
        if self.box is not None:
            box = tuple(float(b) for b in np.asarray(self.box, dtype=float).reshape(-1))
            if len(box) != 2 or not all(np.isfinite(b) and b > 0 for b in box):
                raise InputError(f"box must be two positive lengths (Lx, Ly); got {self.box!r}")
            put("box", box)
        self._validate()

    # ------------------------------------------------------------------ checks
    def _validate(self):
        v, e, ec = self.vertices, self.edges, self.edge_cells
        off, cv, ce = self.cell_offsets, self.cell_vertices, self.cell_edges
        if v.ndim != 2 or v.shape[1] != 2:
            raise InputError(f"vertices must have shape (V, 2); got {v.shape}")
        if not np.isfinite(v).all():
            bad = np.flatnonzero(~np.isfinite(v).all(axis=1))
            raise InputError(
                f"vertices contain NaN or inf at vertex ids {bad[:5].tolist()}; "
                "remove or repair those vertices before building the network"
            )
        if e.ndim != 2 or e.shape[1] != 2 or ec.shape != e.shape:
            raise InputError(
                f"edges and edge_cells must both have shape (E, 2); got {e.shape} and {ec.shape}"
            )
        if off.ndim != 1 or off.size < 1 or off[0] != 0 or np.any(np.diff(off) < 3):
            raise InputError(
                "cell_offsets must start at 0 and give every cell at least 3 vertices"
            )
        if cv.shape != (off[-1],) or ce.shape != cv.shape:
            raise InputError(
                f"cell_vertices and cell_edges must have length cell_offsets[-1] = {off[-1]}; "
                f"got {cv.shape} and {ce.shape}"
            )
        n_cells = off.size - 1
        if self.cell_ids.shape != (n_cells,) or self.boundary.shape != (n_cells,):
            raise InputError(f"cell_ids and boundary must have shape ({n_cells},)")
        if e.size and (e.min() < 0 or e.max() >= len(v)):
            raise InputError(f"edges refer to vertex ids outside 0..{len(v) - 1}")
        if ec.size and (ec.min() < -1 or ec.max() >= n_cells):
            raise InputError(f"edge_cells must hold cell ids in -1..{n_cells - 1}")
        if cv.size and (cv.min() < 0 or cv.max() >= len(v)):
            raise InputError(f"cell_vertices refer to vertex ids outside 0..{len(v) - 1}")
        if ce.size and (ce.min() < 0 or ce.max() >= len(e)):
            raise InputError(f"cell_edges refer to edge ids outside 0..{len(e) - 1}")
        both = (ec >= 0).all(axis=1)
        same = both & (ec[:, 0] == ec[:, 1])
        if same.any():
            raise InputError(
                f"edges {np.flatnonzero(same)[:5].tolist()} have the same cell on both sides; "
                "an interior edge must separate two distinct cells"
            )
        if (ec == -1).all(axis=1).any():
            raise InputError("some edges have no cell on either side; drop them")
        # Each polygon side must be the edge joining consecutive vertices, and the
        # polygon must lie on that edge's recorded side.
        owner = np.repeat(np.arange(n_cells), np.diff(off))
        nxt = _next_in_cell(off)
        a, b = cv, cv[nxt]
        srce, trgt = e[ce, 0], e[ce, 1]
        forward = (srce == a) & (trgt == b)
        backward = (srce == b) & (trgt == a)
        if not (forward | backward).all():
            bad = np.unique(owner[~(forward | backward)])
            raise InputError(
                f"cells {bad[:5].tolist()} are not closed polygons: cell_edges do not join "
                "consecutive cell_vertices"
            )
        side = np.where(forward, 0, 1)
        if not (ec[ce, side] == owner).all():
            bad = np.unique(owner[ec[ce, side] != owner])
            raise InputError(
                f"edge_cells disagree with the polygons of cells {bad[:5].tolist()}: the cell "
                "going srce -> trgt must be edge_cells[:, 0] (left), the other [:, 1] (right)"
            )
        areas = cell_areas(self)
        if (areas <= 0).any():
            bad = np.flatnonzero(areas <= 0)
            raise InputError(
                f"cells {bad[:5].tolist()} are not positively oriented (signed area "
                f"{areas[bad[:3]].tolist()}); list each cell's vertices counter-clockwise in (x, y)"
            )

    # ------------------------------------------------------------- properties
    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def n_edges(self) -> int:
        return len(self.edges)

    @property
    def n_cells(self) -> int:
        return self.cell_offsets.size - 1

    @property
    def cell_sizes(self) -> np.ndarray:
        """Number of vertices (= sides) of each cell, ``(C,)``."""
        return np.diff(self.cell_offsets)

    @property
    def cell_of_corner(self) -> np.ndarray:
        """Cell index of every entry of ``cell_vertices``, ``(S,)``."""
        return np.repeat(np.arange(self.n_cells), self.cell_sizes)

    # ------------------------------------------------------------ construction
    @classmethod
    def from_polygons(
        cls,
        vertices,
        cell_offsets,
        cell_vertices,
        *,
        box=None,
        cell_ids=None,
        boundary=None,
        length_unit="sim",
        metadata=None,
    ) -> CellNetwork:
        """Build a network from cell polygons that share vertex ids.

        Parameters
        ----------
        vertices : (V, 2) array_like
            Vertex positions [length].
        cell_offsets : (C + 1,) array_like of int
            CSR offsets into ``cell_vertices``.
        cell_vertices : (S,) array_like of int
            Each cell's vertex ids, counter-clockwise in (x, y).
        box, cell_ids, boundary, length_unit, metadata
            As the fields of :class:`CellNetwork`. ``boundary`` defaults to
            the cells that touch the outside.

        Returns
        -------
        CellNetwork
            With edges oriented from the lower to the higher vertex id.
        """
        off = np.asarray(cell_offsets, dtype=np.int64)
        cv = np.asarray(cell_vertices, dtype=np.int64)
        if off.ndim != 1 or off.size < 1 or off[0] != 0 or off[-1] != cv.size:
            raise InputError(
                "cell_offsets must be CSR offsets: start at 0, end at len(cell_vertices) "
                f"= {cv.size}; got first {off[:1].tolist()}, last {off[-1:].tolist()}"
            )
        if np.any(np.diff(off) < 3):
            raise InputError("every cell needs at least 3 vertices")
        n_cells = off.size - 1
        owner = np.repeat(np.arange(n_cells), np.diff(off))
        a, b = cv, cv[_next_in_cell(off)]
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        if np.any(lo == hi):
            raise InputError("a cell polygon repeats a vertex consecutively; remove duplicates")
        keys = lo * (int(cv.max(initial=0)) + 1) + hi
        uniq, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
        if np.any(counts > 2):
            raise InputError(
                "some vertex pair is a side of more than two cell polygons; the polygons "
                "overlap or a periodic image was not resolved"
            )
        n_edges = uniq.size
        edges = np.empty((n_edges, 2), dtype=np.int64)
        edges[inverse, 0] = lo
        edges[inverse, 1] = hi
        edge_cells = np.full((n_edges, 2), -1, dtype=np.int64)
        side = np.where(a == lo, 0, 1)
        taken = np.zeros((n_edges, 2), dtype=np.int64)
        np.add.at(taken, (inverse, side), 1)
        if np.any(taken > 1):
            raise InputError(
                "two cells traverse a shared edge in the same direction; "
                "list every cell's vertices counter-clockwise in (x, y)"
            )
        edge_cells[inverse, side] = owner
        return cls(
            vertices=vertices,
            edges=edges,
            edge_cells=edge_cells,
            cell_offsets=off,
            cell_vertices=cv,
            cell_edges=inverse.astype(np.int64),
            box=box,
            cell_ids=cell_ids,
            boundary=boundary,
            length_unit=length_unit,
            metadata={} if metadata is None else dict(metadata),
        )

    # ----------------------------------------------------------------- tables
    def tables(self):
        """Vertices, edges and cells as pandas DataFrames.

        Returns
        -------
        dict of str -> pandas.DataFrame
            ``"vertices"`` (x, y), ``"edges"`` (srce, trgt, cell_left,
            cell_right, length) and ``"cells"`` (cell_id, n_sides, area,
            perimeter, shape_index, centroid_x, centroid_y, boundary), each
            indexed by its id. Lengths in ``length_unit``.
        """
        import pandas as pd

        u = self.length_unit
        centroids = cell_centroids(self)
        areas = cell_areas(self)
        perimeters = cell_perimeters(self)
        vertices = pd.DataFrame(
            {f"x_{u}": self.vertices[:, 0], f"y_{u}": self.vertices[:, 1]}
        ).rename_axis("vertex")
        edges = pd.DataFrame(
            {
                "srce": self.edges[:, 0],
                "trgt": self.edges[:, 1],
                "cell_left": self.edge_cells[:, 0],
                "cell_right": self.edge_cells[:, 1],
                f"length_{u}": edge_lengths(self),
            }
        ).rename_axis("edge")
        cells = pd.DataFrame(
            {
                "cell_id": self.cell_ids,
                "n_sides": self.cell_sizes,
                f"area_{u}2": areas,
                f"perimeter_{u}": perimeters,
                "shape_index": perimeters / np.sqrt(areas),
                f"centroid_x_{u}": centroids[:, 0],
                f"centroid_y_{u}": centroids[:, 1],
                "boundary": self.boundary,
            }
        ).rename_axis("cell")
        return {"vertices": vertices, "edges": edges, "cells": cells}


def _next_in_cell(cell_offsets):
    """Index of the next corner of the same cell for every CSR position."""
    off = np.asarray(cell_offsets)
    idx = np.arange(off[-1]) + 1
    ends = off[1:] - 1
    idx[ends] = off[:-1]
    return idx


# ---------------------------------------------------------------- geometry
def edge_vectors(network: CellNetwork) -> np.ndarray:
    """Vectors ``trgt - srce`` of every edge, minimum image if periodic, ``(E, 2)``."""
    v = network.vertices
    return minimum_image(v[network.edges[:, 1]] - v[network.edges[:, 0]], network.box)


def edge_lengths(network: CellNetwork) -> np.ndarray:
    """Length of every edge, ``(E,)`` [length]."""
    return np.hypot(*edge_vectors(network).T)


def cell_polygons(network: CellNetwork) -> np.ndarray:
    """Each cell's corners unwrapped around its first vertex, ``(S, 2)`` in CSR order.

    In a periodic box the corners of one cell are made contiguous by adding
    minimum-image side vectors to the cell's first vertex, so the polygon may
    stick out of the box.
    """
    v = network.vertices
    off, cv = network.cell_offsets, network.cell_vertices
    if network.box is None:
        return v[cv]
    nxt = _next_in_cell(off)
    sides = minimum_image(v[cv[nxt]] - v[cv], network.box)
    # Running sum of sides within each cell; the corner k is first + sum of sides before k.
    csum = np.cumsum(sides, axis=0) - sides
    starts = np.repeat(off[:-1], np.diff(off))
    return v[cv[starts]] + csum - csum[starts]


def _polygon_sums(network):
    poly = cell_polygons(network)
    nxt = _next_in_cell(network.cell_offsets)
    owner = network.cell_of_corner
    origin = poly[np.repeat(network.cell_offsets[:-1], network.cell_sizes)]
    p, q = poly - origin, poly[nxt] - origin
    cross = p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0]
    return poly, p, q, cross, owner, origin


def cell_areas(network: CellNetwork) -> np.ndarray:
    """Signed polygon area of every cell (positive for CCW), ``(C,)`` [length²]."""
    *_, cross, owner, _ = _polygon_sums(network)
    return 0.5 * np.bincount(owner, weights=cross, minlength=network.n_cells)


def cell_perimeters(network: CellNetwork) -> np.ndarray:
    """Perimeter of every cell, ``(C,)`` [length]."""
    poly = cell_polygons(network)
    nxt = _next_in_cell(network.cell_offsets)
    seg = np.hypot(*(poly[nxt] - poly).T)
    return np.bincount(network.cell_of_corner, weights=seg, minlength=network.n_cells)


def cell_centroids(network: CellNetwork) -> np.ndarray:
    """Area centroid of every cell, ``(C, 2)`` [length]; wrapped into the box if periodic."""
    _, p, q, cross, owner, origin = _polygon_sums(network)
    n = network.n_cells
    area6 = 3.0 * np.bincount(owner, weights=cross, minlength=n)
    cx = np.bincount(owner, weights=(p[:, 0] + q[:, 0]) * cross, minlength=n) / area6
    cy = np.bincount(owner, weights=(p[:, 1] + q[:, 1]) * cross, minlength=n) / area6
    first = origin[network.cell_offsets[:-1]] if n else np.zeros((0, 2))
    centroids = first + np.column_stack([cx, cy])
    if network.box is not None:
        centroids = np.mod(centroids, np.asarray(network.box))
    return centroids


def shape_indices(network: CellNetwork) -> np.ndarray:
    """Shape index ``P / sqrt(A)`` of every cell, ``(C,)`` [dimensionless]."""
    return cell_perimeters(network) / np.sqrt(cell_areas(network))
