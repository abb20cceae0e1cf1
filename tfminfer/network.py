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
- ``edge_outside (E,)``: what lies beyond each edge, an :class:`Outside` code:
  ``INTERIOR`` (a cell on both sides), ``MEDIUM`` (a traction-free medium:
  pressure 0, no tension; the default for an outer edge) or ``UNKNOWN`` (the
  field of view cuts the tissue there). Producers fill it (extraction from the
  image border and the 0-label, Surface Evolver from its outer boundary, SPV
  has none); the inference reads it.
- ``edge_curvatures (E,)``: signed curvature of each edge [1/length], 0 for a
  straight chord. A curved edge is the circular arc through its two vertices
  whose centre of curvature lies on the left of ``srce -> trgt`` when the
  curvature is positive, i.e. it bulges into the right cell (Young–Laplace:
  ``P_left - P_right = T kappa``). Arc lengths and the areas and perimeters
  of cells include the arcs; centroids are those of the polygons.
- ``boundary (C,)`` (derived): cells with an outer edge (medium or unknown).

Invariants are checked once, on construction. Geometry is computed by the
pure functions of this module (``edge_vectors``, ``cell_areas``, ...), which
reduce over cells with ``np.bincount`` on the index arrays.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from tfminfer.errors import InputError
from tfminfer.units import Units, units_of

__all__ = [
    "CellNetwork",
    "Outside",
    "arc_lengths",
    "arc_tangents",
    "cells_beside",
    "edge_tangents",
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


class Outside(enum.IntEnum):
    """What lies beyond an edge (the codes of ``CellNetwork.edge_outside``)."""

    INTERIOR = 0  #: a cell on both sides
    MEDIUM = 1  #: traction-free medium beyond: pressure 0, no tension
    UNKNOWN = 2  #: tissue beyond the field of view: nothing known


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
    edge_outside: np.ndarray | None = None
    edge_curvatures: np.ndarray | None = None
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
        outer = (self.edge_cells == -1).any(axis=1) if self.edge_cells.ndim == 2 else None
        if self.edge_outside is None and outer is not None:
            put("edge_outside", np.where(outer, Outside.MEDIUM, Outside.INTERIOR).astype(np.int8))
        elif self.edge_outside is not None:
            put("edge_outside", _outside_codes(self.edge_outside, "edge_outside"))
        if self.edge_curvatures is None:
            put("edge_curvatures", np.zeros(len(self.edges), dtype=float))
        else:
            put("edge_curvatures", np.ascontiguousarray(self.edge_curvatures, dtype=float))
        units_of(self.length_unit)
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
        if self.cell_ids.shape != (n_cells,):
            raise InputError(f"cell_ids must have shape ({n_cells},); got {self.cell_ids.shape}")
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
        self._validate_edge_fields()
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
        areas = _polygon_areas(self)
        if (areas <= 0).any():
            bad = np.flatnonzero(areas <= 0)
            raise InputError(
                f"cells {bad[:5].tolist()} are not positively oriented (signed area "
                f"{areas[bad[:3]].tolist()}); list each cell's vertices counter-clockwise in (x, y)"
            )

    def _validate_edge_fields(self):
        n_edges = len(self.edges)
        kinds = self.edge_outside  # codes checked by _outside_codes
        if kinds.shape != (n_edges,):
            raise InputError(f"edge_outside must hold one Outside code per edge, shape "
                             f"({n_edges},); got shape {kinds.shape}")
        outer = (self.edge_cells == -1).any(axis=1)
        wrong = outer != (kinds != Outside.INTERIOR)
        if wrong.any():
            raise InputError(
                f"edge_outside disagrees with edge_cells at edges "
                f"{np.flatnonzero(wrong)[:5].tolist()}: "
                "an edge with -1 on one side is MEDIUM or UNKNOWN, an edge between two cells "
                "is INTERIOR")
        kappa = self.edge_curvatures
        if kappa.shape != (n_edges,) or not np.isfinite(kappa).all():
            raise InputError(f"edge_curvatures must be {n_edges} finite numbers [1/length], one "
                             f"per edge (0 = straight); got shape {kappa.shape}")
        if kappa.any():
            half = 0.5 * np.abs(kappa) * np.hypot(*edge_vectors(self).T)
            if (half > 1 + 1e-12).any():
                bad = np.flatnonzero(half > 1 + 1e-12)
                raise InputError(f"edges {bad[:5].tolist()} have a curvature larger than 2 / "
                                 "their chord length: no circular arc through their vertices "
                                 "has it")

    # ------------------------------------------------------------- properties
    @property
    def units(self) -> Units:
        """The unit system of the network's lengths (:mod:`tfminfer.units`)."""
        return units_of(self.length_unit)

    @property
    def boundary(self) -> np.ndarray:
        """Cells with an outer edge (medium or unknown beyond it), ``(C,)`` bool."""
        return cells_beside(self, self.edge_outside != Outside.INTERIOR)

    @property
    def medium_edges(self) -> np.ndarray:
        """Edges with the medium beyond them, ``(E,)`` bool."""
        return self.edge_outside == Outside.MEDIUM

    @property
    def uncertain(self) -> np.ndarray:
        """Cells next to an unknown outside (beyond the field of view), ``(C,)`` bool."""
        return cells_beside(self, self.edge_outside == Outside.UNKNOWN)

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
        side_outside=None,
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
        side_outside : (S,) array_like of Outside codes, optional
            What lies beyond each polygon side (the side from each corner to
            the next, CSR order), read where the side is an outer edge.
            Default: the medium beyond every outer edge.
        box, cell_ids, length_unit, metadata
            As the fields of :class:`CellNetwork`.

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
        edge_outside = None
        if side_outside is not None:
            codes = _outside_codes(side_outside, "side_outside")
            if codes.shape != cv.shape:
                raise InputError(f"side_outside must give one Outside code per polygon side, "
                                 f"shape {cv.shape}; got {codes.shape}")
            edge_outside = np.full(n_edges, Outside.INTERIOR, dtype=np.int8)
            outer = counts[inverse] == 1
            edge_outside[inverse[outer]] = np.where(
                codes[outer] == Outside.UNKNOWN, Outside.UNKNOWN, Outside.MEDIUM)
        return cls(
            vertices=vertices,
            edges=edges,
            edge_cells=edge_cells,
            cell_offsets=off,
            cell_vertices=cv,
            cell_edges=inverse.astype(np.int64),
            box=box,
            cell_ids=cell_ids,
            edge_outside=edge_outside,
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
            cell_right, chord length, outside, curvature) and ``"cells"`` (cell_id, n_sides, area,
            perimeter, shape_index, centroid_x, centroid_y, boundary), each
            indexed by its id. Units in the column names (:mod:`tfminfer.units`).
        """
        import pandas as pd  # local: ``import tfminfer`` imports this module; pandas takes ~0.25 s

        u = self.units
        centroids = cell_centroids(self)
        areas = cell_areas(self)
        perimeters = cell_perimeters(self)
        vertices = pd.DataFrame(
            {u.column("x", "length"): self.vertices[:, 0],
             u.column("y", "length"): self.vertices[:, 1]}
        ).rename_axis("vertex")
        edges = pd.DataFrame(
            {
                "srce": self.edges[:, 0],
                "trgt": self.edges[:, 1],
                "cell_left": self.edge_cells[:, 0],
                "cell_right": self.edge_cells[:, 1],
                u.column("length"): edge_lengths(self),
                "outside": [Outside(k).name.lower() for k in self.edge_outside],
                u.column("curvature"): self.edge_curvatures,
            }
        ).rename_axis("edge")
        cells = pd.DataFrame(
            {
                "cell_id": self.cell_ids,
                "n_sides": self.cell_sizes,
                u.column("area"): areas,
                u.column("perimeter", "length"): perimeters,
                "shape_index": perimeters / np.sqrt(areas),
                u.column("centroid_x", "length"): centroids[:, 0],
                u.column("centroid_y", "length"): centroids[:, 1],
                "boundary": self.boundary,
            }
        ).rename_axis("cell")
        return {"vertices": vertices, "edges": edges, "cells": cells}


def _outside_codes(values, name):
    """``values`` as int8 :class:`Outside` codes, refusing anything else."""
    arr = np.asarray(values)
    if arr.dtype.kind not in "iu" or not np.isin(arr, list(Outside)).all():
        raise InputError(f"{name} must hold Outside codes (Outside.INTERIOR = 0, MEDIUM = 1, "
                         f"UNKNOWN = 2); got dtype {arr.dtype} with values "
                         f"{np.unique(arr)[:5].tolist()}")
    return np.ascontiguousarray(arr, dtype=np.int8)


def _next_in_cell(cell_offsets):
    """Index of the next corner of the same cell for every CSR position."""
    off = np.asarray(cell_offsets)
    idx = np.arange(off[-1]) + 1
    ends = off[1:] - 1
    idx[ends] = off[:-1]
    return idx


def cells_beside(network: CellNetwork, edges) -> np.ndarray:
    """Cells on either side of the selected edges, ``(C,)`` bool.

    Parameters
    ----------
    network : CellNetwork
    edges : (E,) bool array_like
    """
    cells = network.edge_cells[np.asarray(edges, dtype=bool)].ravel()
    out = np.zeros(network.n_cells, dtype=bool)
    out[cells[cells >= 0]] = True
    return out


# ---------------------------------------------------------------- geometry
def edge_vectors(network: CellNetwork) -> np.ndarray:
    """Vectors ``trgt - srce`` of every edge, minimum image if periodic, ``(E, 2)``."""
    v = network.vertices
    return minimum_image(v[network.edges[:, 1]] - v[network.edges[:, 0]], network.box)


def edge_lengths(network: CellNetwork) -> np.ndarray:
    """Chord length of every edge (the straight distance srce -> trgt), ``(E,)`` [length]."""
    return np.hypot(*edge_vectors(network).T)


def _arc_half_angles(network):
    """Half the angle each edge's arc subtends at its centre of curvature, ``(E,)`` [rad]."""
    half_chord = 0.5 * edge_lengths(network)
    return np.arcsin(np.clip(np.abs(network.edge_curvatures) * half_chord, 0.0, 1.0))


def arc_lengths(network: CellNetwork) -> np.ndarray:
    """Length of every edge along its arc (its chord where straight), ``(E,)`` [length]."""
    chords = edge_lengths(network)
    kappa = np.abs(network.edge_curvatures)
    curved = kappa > 0
    out = chords.copy()
    out[curved] = 2.0 * _arc_half_angles(network)[curved] / kappa[curved]
    return out


def edge_tangents(network: CellNetwork) -> np.ndarray:
    """Unit tangents of every edge at its two ends, pointing into the edge, ``(E, 2, 2)``.

    ``[:, 0]`` is the tangent at ``srce`` (towards ``trgt`` along the arc),
    ``[:, 1]`` the tangent at ``trgt`` (towards ``srce``). A straight edge has
    ``+u`` and ``-u``, ``u`` its chord's unit vector; an arc of curvature
    ``kappa`` turns them by its half-angle ``theta`` towards the side it bulges
    into: ``cos(theta) u + sign(kappa) sin(theta) n`` at ``srce`` and
    ``-cos(theta) u + sign(kappa) sin(theta) n`` at ``trgt``, with ``n`` the
    unit normal from the left cell to the right one. An edge under tension
    ``T`` pulls each of its end vertices with ``T`` times this tangent.
    """
    return arc_tangents(network, network.edge_curvatures)


def arc_tangents(network: CellNetwork, kappa: np.ndarray, *, rates: bool = False):
    """:func:`edge_tangents` of the arcs of curvatures ``kappa`` through the edges' ends.

    Parameters
    ----------
    network : CellNetwork
    kappa : (E,) ndarray
        Signed curvatures [1 / length], as ``network.edge_curvatures``.
    rates : bool
        Also return the tangents' derivatives with respect to ``kappa``.

    Returns
    -------
    tangents : (E, 2, 2) ndarray
    d_tangents : (E, 2, 2) ndarray [length], only with ``rates``
    """
    vec = edge_vectors(network)
    chord = np.hypot(*vec.T)
    u = vec / chord[:, None]
    n = np.column_stack([u[:, 1], -u[:, 0]])  # left -> right
    # The signed half-angle: sin(theta) = kappa chord / 2.
    theta = np.arcsin(np.clip(kappa * chord / 2, -1.0, 1.0))
    c, sn = np.cos(theta)[:, None], np.sin(theta)[:, None]
    tangents = np.stack([c * u + sn * n, -c * u + sn * n], axis=1)
    if not rates:
        return tangents
    rate = (chord / 2 / np.maximum(np.cos(theta), 1e-12))[:, None]
    return tangents, np.stack([rate * (-sn * u + c * n), rate * (sn * u + c * n)], axis=1)


def _segment_areas(network):
    """Signed area between each edge's arc and its chord, ``(E,)`` [length²].

    Positive when the arc bulges to the right of ``srce -> trgt`` (positive
    curvature): the left cell gains that area and the right cell loses it.
    """
    kappa = network.edge_curvatures
    curved = kappa != 0
    out = np.zeros(network.n_edges)
    theta = _arc_half_angles(network)[curved]
    out[curved] = np.sign(kappa[curved]) * (theta - np.sin(theta) * np.cos(theta)) / kappa[
        curved] ** 2
    return out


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


def _polygon_areas(network):
    *_, cross, owner, _ = _polygon_sums(network)
    return 0.5 * np.bincount(owner, weights=cross, minlength=network.n_cells)


def cell_areas(network: CellNetwork) -> np.ndarray:
    """Signed area of every cell (positive for CCW), arcs included, ``(C,)`` [length²]."""
    areas = _polygon_areas(network)
    if network.edge_curvatures.any():
        seg = _segment_areas(network)
        ec = network.edge_cells
        for side, sign in ((0, 1.0), (1, -1.0)):
            inside = ec[:, side] >= 0
            areas += sign * np.bincount(ec[inside, side], weights=seg[inside],
                                        minlength=network.n_cells)
    return areas


def cell_perimeters(network: CellNetwork) -> np.ndarray:
    """Perimeter of every cell along its edges' arcs, ``(C,)`` [length]."""
    if network.edge_curvatures.any():
        seg = arc_lengths(network)[network.cell_edges]
    else:
        poly = cell_polygons(network)
        seg = np.hypot(*(poly[_next_in_cell(network.cell_offsets)] - poly).T)
    return np.bincount(network.cell_of_corner, weights=seg, minlength=network.n_cells)


def cell_centroids(network: CellNetwork) -> np.ndarray:
    """Area centroid of every cell's polygon, ``(C, 2)`` [length]; wrapped into a periodic box."""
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
