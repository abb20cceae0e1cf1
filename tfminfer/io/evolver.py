"""Surface Evolver 2D dumps: foam-like tissues with exact tensions and pressures.

A two-dimensional Surface Evolver run (``STRING`` model, ``SPACE_DIMENSION 2``)
relaxes a network of line-tension edges around area-constrained bodies. Its
dump file (``.dmp``) is therefore a tissue whose mechanics is known exactly:
the ``density`` of every edge is its line tension and the
``lagrange_multiplier`` of every body's area constraint is the body's pressure
(relative to the outside, which has pressure 0). :func:`read_surface_evolver`
turns such a dump into a :class:`~tfminfer.network.CellNetwork` plus those
ground-truth arrays, so that inference methods can be checked against it.

The file, as read here
----------------------
* ``vertices``: ``id x y [FIXED] [CONSTRAINT c ...] [attribute value ...]``.
* ``edges``: ``id v1 v2 [density D] [original N] [color C] ...``; ``density``
  (or its synonym ``tension``) is the line tension, default 1.0 when absent
  (Surface Evolver's default).
* ``faces`` (or ``facets``): ``id e1 e2 ...`` a closed, signed edge loop
  (``-e`` is edge ``e`` traversed from ``v2`` to ``v1``), followed by
  optional attributes.
* ``bodies``: ``id f1 [f2 ...] [volume V] [lagrange_multiplier P] ...``; a
  signed face list, the target area and the pressure. A body with a
  prescribed ``pressure P`` and no multiplier gets ``P``.
* Comments ``//`` and ``/* ... */``, lines continued by a trailing ``\\``,
  attributes in any order, keywords in any case; unknown keywords are
  ignored. The ``read`` command that ends the data, and everything after it,
  is ignored; a dump (it has ``vertices_predicted``) without ``read`` is
  taken as truncated.
* Not supported, with an :class:`~tfminfer.errors.InputError`: SOAPFILM and
  3D files, TORUS (periodic) domains, symmetry groups, the QUADRATIC and
  LAGRANGE models, vertices on parametric ``BOUNDARY`` curves.

Edges in a Surface Evolver tissue are subdivided: one cell-cell interface is a
chain of short straight *pieces* joined by degree-2 vertices, and it is curved
when the two cells' pressures differ (Laplace's law). With ``chords=True``
(default) each chain becomes one straight network edge, a *chord*, between the
junctions at its ends; ``arc_length`` and ``arc_chord_ratio`` say how much the
chord shortens the real interface. With ``chords=False`` every piece is a
network edge.

Conventions: lengths, tensions and pressures stay in the simulation's units
(``length_unit="sim"``). The outside of the foam is traction-free, so every
outer edge of the network is :attr:`~tfminfer.network.Outside.MEDIUM`
(``network.edge_outside``). Cells run counter-clockwise in (x, y) (a face loop
that runs clockwise is reversed). The pressure sign is that of tfminfer
(positive pushes outward): the multiplier of a body whose signed face list
encloses a negative area is negated, so that it is the pressure of the
positively oriented cell.

Examples
--------
Two unit squares side by side, as a dump of a 2-D string model:

>>> import pathlib, tempfile
>>> from tfminfer.io import read_surface_evolver
>>> dump = pathlib.Path(tempfile.mkdtemp()) / "two_cells.dmp"
>>> _ = dump.write_text("\\n".join([
...     "SPACE_DIMENSION 2", "STRING", "", "vertices", "1 0 0", "2 1 0", "3 2 0", "4 0 1",
...     "5 1 1", "6 2 1", "", "edges", "1 1 2 density 1", "2 2 5 density 1",
...     "3 5 4 density 1", "4 4 1 density 1", "5 2 3 density 1", "6 3 6 density 1",
...     "7 6 5 density 1", "", "faces", "1 1 2 3 4", "2 5 6 7 -2", "", "bodies",
...     "1 1 volume 1 lagrange_multiplier 0.5", "2 2 volume 1 lagrange_multiplier 0.25",
...     "", "read", ""]))
>>> tissue = read_surface_evolver(dump)
>>> tissue.network.n_cells, tissue.pressure.tolist()
(2, [0.5, 0.25])
>>> [Outside(k).name for k in tissue.network.edge_outside].count("MEDIUM")
4
"""

from __future__ import annotations

import dataclasses
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tfminfer.arcs import fit_arcs
from tfminfer.errors import InputError
from tfminfer.io._evolver_text import _logical_lines, _parse
from tfminfer.network import CellNetwork, Outside

__all__ = ["DEFAULT_DENSITY", "EvolverTissue", "read_surface_evolver"]

#: Surface Evolver's edge tension when an edge has no ``density`` attribute.
DEFAULT_DENSITY = 1.0

_TOTAL_ENERGY = re.compile(r"^\s*//\s*Total energy:\s*(\S+)", re.M | re.I)


@dataclass(frozen=True, eq=False)
class EvolverTissue:
    """A Surface Evolver tissue: its network and its exact mechanics.

    Attributes
    ----------
    network : CellNetwork
        Open network (``box=None``, ``length_unit="sim"``), one cell per
        Surface Evolver face, counter-clockwise; ``network.cell_ids`` are the
        face ids; ``network.metadata`` records the source and how the file was
        read (see :func:`read_surface_evolver`).
    edge_tension : (E,) ndarray of float
        Line tension of every network edge [energy / length]: the ``density``
        of its pieces, their length-weighted mean if they differ.
    pressure : (C,) ndarray of float
        Pressure of every cell [energy / length²]: the body's
        ``lagrange_multiplier`` (sign-corrected, see the module docstring);
        NaN for a face with no body or a body with no multiplier.
    arc_length : (E,) ndarray of float
        Length of the chain of pieces each edge stands for [length].
    arc_chord_ratio : (E,) ndarray of float
        ``arc_length / edge length`` (>= 1; exactly 1 for a single piece and
        for pieces on one straight line, up to rounding).
    arc_residual : (E,) ndarray of float
        RMS distance of each chain's vertices to the arc fitted to it
        [length]; 0 without arcs.
    edge_piece_offsets : (E + 1,) ndarray of int
        CSR offsets into ``edge_pieces``.
    edge_pieces : (P,) ndarray of int
        The Surface Evolver edge ids of each network edge's pieces, in order
        from its ``srce`` to its ``trgt``; negative where the piece runs from
        its ``v2`` to its ``v1``.
    vertex_ids : (V,) ndarray of int
        Surface Evolver id of every network vertex.
    vertex_pinned : (V,) ndarray of bool
        Vertices that are ``FIXED`` or on a ``CONSTRAINT``: external forces
        may act there, so force balance need not hold.
    body_ids : (C,) ndarray of int
        Surface Evolver body of every cell, -1 if none.
    target_area : (C,) ndarray of float
        The body's prescribed ``volume`` (its target area) [length²], with
        the sign of its pressure correction; NaN if none.
    """

    network: CellNetwork
    edge_tension: np.ndarray
    pressure: np.ndarray
    arc_length: np.ndarray
    arc_chord_ratio: np.ndarray
    arc_residual: np.ndarray
    edge_piece_offsets: np.ndarray
    edge_pieces: np.ndarray
    vertex_ids: np.ndarray
    vertex_pinned: np.ndarray
    body_ids: np.ndarray
    target_area: np.ndarray

    @property
    def metadata(self) -> dict:
        """Provenance and reading notes; the same dict as ``network.metadata``."""
        return self.network.metadata


def read_surface_evolver(path: str | os.PathLike, *, chords: bool = True,
                         arcs: bool = True) -> EvolverTissue:
    """Read a 2D Surface Evolver dump (STRING model) into a tissue.

    Parameters
    ----------
    path : str or path-like
        A Surface Evolver ``.dmp`` (or ``.fe`` datafile with plain numbers).
    chords : bool, optional
        True (default): one straight edge per junction-to-junction chain of
        pieces. Junctions are vertices of degree >= 3 in the graph of the
        pieces that bound faces, and degree-2 vertices where the cells on the
        two sides change. Where straight chords would leave a cell with fewer
        than three corners, join two junctions twice, or give a cell a
        non-positive area, the middle vertex of the offending chain is kept
        as well (counted in ``metadata["n_kept_subdivision_vertices"]``).
        A ``FIXED`` degree-2 vertex is not a junction. False: every piece is
        an edge and every vertex on a face is kept.
    arcs : bool, optional
        With ``chords``: give every chord the circular arc through its ends
        that best fits its chain's vertices (:func:`tfminfer.arcs.fit_arcs`),
        so that the network's areas, perimeters and end tangents follow the
        curved interfaces; ``arc_residual`` says how well. False: straight
        chords.

    Returns
    -------
    EvolverTissue
        The network and its tensions, pressures and chain diagnostics.
        ``metadata`` holds ``source``, ``format``, ``chords``,
        ``n_default_density`` (pieces without ``density``, given
        :data:`DEFAULT_DENSITY`), ``density_max_relative_spread`` and
        ``n_mixed_density_edges`` (edges whose pieces disagree: their tension
        is the length-weighted mean, the spread is ``(max - min) / |mean|``),
        ``n_pressure_sign_flipped``, ``n_cells_without_pressure``,
        ``n_pinned_vertices``, ``n_unused_vertices`` and ``n_unused_edges``
        (not on any face, dropped), and ``total_energy`` when the dump says it.

    Raises
    ------
    InputError
        If the file is missing or unreadable, is not a 2D STRING model, or is
        inconsistent (unknown ids, open face loops, overlapping faces); the
        message names the file, the section and the line.
    """
    if not isinstance(chords, (bool, np.bool_)):
        raise InputError(f"chords: expected True or False, got {chords!r}.")
    if not isinstance(arcs, (bool, np.bool_)):
        raise InputError(f"arcs: expected True or False, got {arcs!r}.")
    if not isinstance(path, (str, os.PathLike)):
        raise InputError(f"path: expected a file path, got {type(path).__name__}.")
    p = Path(path)
    if not p.is_file():
        what = "is a folder" if p.is_dir() else "no such file"
        raise InputError(f"{p}: {what}; pass the path of a Surface Evolver .dmp file.")
    try:
        text = p.read_text(encoding="utf-8", errors="strict")
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(
            f"{p}: cannot be read as a Surface Evolver text dump ({err}); "
            "pass a .dmp text file written by Surface Evolver's `dump` command."
        ) from err
    dump = _parse(_logical_lines(text, p), p)
    match = _TOTAL_ENERGY.search(text)
    if match:
        try:
            dump.metadata["total_energy"] = float(match.group(1))
        except ValueError:
            pass
    try:
        return _build(dump, p, bool(chords), bool(arcs) and bool(chords))
    except InputError as err:
        if str(err).startswith(str(p)):
            raise
        raise InputError(f"{p}: {err}") from err


# --------------------------------------------------------------------------------------
# Building the network
# --------------------------------------------------------------------------------------


def _build(dump, path, chords, arcs):
    vids = np.array(sorted(dump.vertices), dtype=np.int64)
    vindex = {v: k for k, v in enumerate(vids.tolist())}
    xy = np.array([dump.vertices[v][:2] for v in vids.tolist()], dtype=float)
    pinned = np.array([dump.vertices[v][2] for v in vids.tolist()], dtype=bool)
    for eid, (v1, v2, _, lineno) in dump.edges.items():
        for v in (v1, v2):
            if v not in vindex:
                raise InputError(
                    f"{path}: edges section, line {lineno}: edge {eid} uses vertex {v}, "
                    "which is not in the vertices section; the file is inconsistent."
                )
    face_ids = list(dump.faces)
    loops, written_areas = _face_loops(dump, path, vids, vindex, xy)
    used_edges = _piece_sides(dump, path, face_ids, loops)
    used, junction = _junctions(dump, vindex, len(vids), used_edges)
    keep = junction.copy() if chords else used.copy()
    segments, n_promoted = _cells_at_kept_vertices(path, loops, keep, xy)

    # Renumber the kept vertices in Surface Evolver id order.
    new_index = np.full(len(vids), -1, dtype=np.int64)
    new_index[keep] = np.arange(int(keep.sum()))
    cell_vertices = np.array([new_index[a] for cell in segments for a, _ in cell], dtype=np.int64)
    cell_offsets = np.concatenate([[0], np.cumsum([len(cell) for cell in segments])])
    metadata = {
        "source": str(path),
        "format": "surface_evolver_dmp",
        **dump.metadata,
        "chords": chords,
        "tension_source": "edge density",
        "pressure_source": "body lagrange_multiplier",
    }
    # A foam's outer boundary faces the traction-free outside of the run.
    network = CellNetwork.from_polygons(
        xy[keep],
        cell_offsets,
        cell_vertices,
        box=None,
        cell_ids=np.array(face_ids, dtype=np.int64),
        length_unit="sim",
        metadata=metadata,
        side_outside=np.full(cell_vertices.size, Outside.MEDIUM, dtype=np.int8),
    )
    edge_piece_offsets, edge_pieces = _edge_pieces(network, segments, dump.edges, vindex,
                                                   new_index)
    tension, arc_length, chord_length, notes = _edge_tensions(
        path, network, dump.edges, vindex, xy, vids[keep], edge_piece_offsets, edge_pieces)
    residual = np.zeros(network.n_edges)
    if arcs:
        curvature, residual = _chain_arcs(network, dump.edges, vindex, xy, edge_piece_offsets,
                                          edge_pieces)
        network = dataclasses.replace(network, edge_curvatures=curvature)
    pressure, body_ids, target_area, n_flipped = _pressures(dump, path, face_ids, written_areas)
    network.metadata.update(
        **notes,
        n_pressure_sign_flipped=n_flipped,
        n_cells_without_pressure=int(np.isnan(pressure).sum()),
        n_pinned_vertices=int(pinned[used].sum()),
        n_unused_vertices=int((~used).sum()),
        n_unused_edges=len(dump.edges) - len(used_edges),
        n_kept_subdivision_vertices=int(n_promoted),
    )
    return EvolverTissue(
        network=network,
        edge_tension=tension,
        pressure=pressure,
        arc_length=arc_length,
        arc_chord_ratio=arc_length / chord_length,
        arc_residual=residual,
        edge_piece_offsets=edge_piece_offsets,
        edge_pieces=edge_pieces,
        vertex_ids=vids[keep],
        vertex_pinned=pinned[keep],
        body_ids=body_ids,
        target_area=target_area,
    )


def _face_loops(dump, path, vids, vindex, xy):
    """Every face as counter-clockwise directed pieces, and its signed area as written.

    A piece is ``(signed edge, start vertex, end vertex)`` in vertex indices.
    """
    loops, written_areas = [], []
    for fid, (loop, lineno) in dump.faces.items():
        where = f"{path}: faces section, line {lineno} (face {fid})"
        pieces = []
        for s in loop:
            if abs(s) not in dump.edges:
                raise InputError(
                    f"{where}: edge {abs(s)} is not in the edges section; the file is "
                    "inconsistent or truncated."
                )
            v1, v2 = dump.edges[abs(s)][:2]
            a, b = (v1, v2) if s > 0 else (v2, v1)
            pieces.append((s, vindex[a], vindex[b]))
        for k, (s, _, b) in enumerate(pieces):
            s_next, a_next, _ = pieces[(k + 1) % len(pieces)]
            if b != a_next:
                raise InputError(
                    f"{where}: the edge loop is not closed: edge {s} ends at vertex "
                    f"{vids[b]} but the next edge {s_next} starts at vertex {vids[a_next]}. "
                    "List the face's edges head to tail, with a minus sign for reversed edges."
                )
        if len(pieces) < 3:
            raise InputError(
                f"{where}: the face has {len(pieces)} edge(s); a cell needs at least 3. "
                "Refine the surface in Surface Evolver (`r`) before dumping."
            )
        starts = np.array([a for _, a, _ in pieces])
        ends = np.array([b for _, _, b in pieces])
        p, q = xy[starts], xy[ends]
        area = 0.5 * float(np.sum(p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0]))
        if not area:
            raise InputError(f"{where}: the face has zero area; it cannot be a cell.")
        if area < 0:
            pieces = [(-s, b, a) for s, a, b in reversed(pieces)]
        loops.append(pieces)
        written_areas.append(area)
    return loops, written_areas


def _piece_sides(dump, path, face_ids, loops):
    """``{edge id: [left cell, right cell]}`` of the pieces on faces (-1 = none).

    Each piece is on the left of at most one face and on the right of at most
    one, and no two pieces join the same pair of vertices.
    """
    used_edges = {}
    for c, pieces in enumerate(loops):
        for s, _, _ in pieces:
            side = 0 if s > 0 else 1
            sides = used_edges.setdefault(abs(s), [-1, -1])
            if sides[side] != -1 or sides[1 - side] == c:
                other = face_ids[sides[side]] if sides[side] != -1 else face_ids[c]
                raise InputError(
                    f"{path}: faces section: edge {abs(s)} bounds faces {other} and "
                    f"{face_ids[c]} on the same side (or one face twice); faces overlap or "
                    "a face loop is wrong."
                )
            sides[side] = c
    pair_of = {}
    for eid in used_edges:
        v1, v2 = dump.edges[eid][:2]
        key = (min(v1, v2), max(v1, v2))
        if key in pair_of:
            raise InputError(
                f"{path}: edges section: edges {pair_of[key]} and {eid} both join vertices "
                f"{key[0]} and {key[1]}; a polygon network needs one edge per vertex pair. "
                "Refine the surface (`r`) before dumping."
            )
        pair_of[key] = eid
    return used_edges


def _junctions(dump, vindex, n_vertices, used_edges):
    """Vertices on a face piece, and those that are junctions (degree != 2 or the
    cells on the two sides change there)."""
    degree = np.zeros(n_vertices, dtype=np.int64)
    cell_pair = {}  # vertex -> the (sorted) pairs of cells on the two sides of its pieces
    for eid, sides in used_edges.items():
        for v in dump.edges[eid][:2]:
            degree[vindex[v]] += 1
            cell_pair.setdefault(vindex[v], set()).add(tuple(sorted(sides)))
    used = degree > 0
    sides_change = np.array([len(cell_pair.get(k, ())) > 1 for k in range(n_vertices)],
                            dtype=bool)
    return used, used & ((degree != 2) | sides_change)


def _cells_at_kept_vertices(path, loops, keep, xy):
    """Cells split at the kept vertices (see :func:`_segments`); ``keep`` grows in place
    until every cell is a polygon. Returns the cells and how many vertices were added."""
    n_promoted = 0
    while True:
        segments, promote = _segments(loops, keep, xy)
        if not promote:
            return segments, n_promoted
        promote = [v for v in promote if not keep[v]]
        if not promote:
            raise InputError(
                f"{path}: faces section: some cells cannot be made polygons of at least 3 "
                "corners with one edge per vertex pair; refine the surface (`r`)."
            )
        keep[promote] = True
        n_promoted += len(promote)


def _edge_pieces(network, segments, edges, vindex, new_index):
    """CSR offsets and signed Surface Evolver pieces of every network edge, srce to trgt."""
    chain_of = {}
    for cell in segments:
        for a, chain in cell:
            b = _chain_end(chain, edges, vindex)
            ka, kb = int(new_index[a]), int(new_index[b])
            chain_of[(ka, kb)] = chain
            chain_of[(kb, ka)] = [-s for s in reversed(chain)]
    chains = [chain_of[(int(s), int(t))] for s, t in network.edges]
    counts = np.array([len(ch) for ch in chains], dtype=np.int64)
    edge_piece_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    edge_pieces = np.array([s for ch in chains for s in ch], dtype=np.int64)
    return edge_piece_offsets, edge_pieces


def _edge_tensions(path, network, edges, vindex, xy, kept_ids, edge_piece_offsets,
                   edge_pieces):
    """Tension, arc length and chord length of every network edge, and density notes."""
    counts = np.diff(edge_piece_offsets)
    ids = np.abs(edge_pieces)
    ends = np.array([edges[e][:2] for e in ids.tolist()], dtype=np.int64).reshape(-1, 2)
    piece_vec = xy[[vindex[v] for v in ends[:, 1]]] - xy[[vindex[v] for v in ends[:, 0]]]
    piece_len = np.hypot(piece_vec[:, 0], piece_vec[:, 1])
    raw = [edges[e][2] for e in ids.tolist()]
    n_default = len({e for e, d in zip(ids.tolist(), raw, strict=True) if d is None})
    density = np.array([DEFAULT_DENSITY if d is None else d for d in raw], dtype=float)
    owner = np.repeat(np.arange(network.n_edges), counts)
    arc_length = np.bincount(owner, weights=piece_len, minlength=network.n_edges)
    chord = network.vertices[network.edges[:, 1]] - network.vertices[network.edges[:, 0]]
    chord_length = np.hypot(chord[:, 0], chord[:, 1])
    if np.any(chord_length == 0):
        bad = np.flatnonzero(chord_length == 0)[:5]
        raise InputError(
            f"{path}: edges between coinciding vertices {kept_ids[network.edges[bad]].tolist()};"
            " merge the coinciding vertices."
        )
    starts = edge_piece_offsets[:-1]
    d_min = np.minimum.reduceat(density, starts) if density.size else density
    d_max = np.maximum.reduceat(density, starts) if density.size else density
    mixed = d_max > d_min
    tension = d_min.copy()
    if mixed.any():
        # arc_length >= chord length > 0; a zero mean makes the spread infinite.
        weighted = np.bincount(owner, weights=piece_len * density, minlength=network.n_edges)
        mean = weighted / arc_length
        with np.errstate(divide="ignore"):
            spread = (d_max - d_min) / np.abs(mean)
        tension[mixed] = mean[mixed]
        max_spread = float(spread[mixed].max())
    else:
        max_spread = 0.0
    notes = {
        "n_default_density": int(n_default),
        "default_density": DEFAULT_DENSITY,
        "n_mixed_density_edges": int(mixed.sum()),
        "density_max_relative_spread": max_spread,
    }
    return tension, arc_length, chord_length, notes


def _chain_arcs(network, edges, vindex, xy, edge_piece_offsets, edge_pieces):
    """Curvature and residual of the arc fitted to every chain's interior vertices."""
    counts = np.diff(edge_piece_offsets)
    first = np.zeros(edge_pieces.size, dtype=bool)
    first[edge_piece_offsets[:-1][counts > 0]] = True
    # The interior vertices of a chain are the starts of all its pieces but the first.
    starts = [vindex[edges[abs(s)][0] if s > 0 else edges[abs(s)][1]] for s in edge_pieces]
    owner = np.repeat(np.arange(network.n_edges), counts)
    v = network.vertices
    fit = fit_arcs(v[network.edges[:, 0]], v[network.edges[:, 1]],
                   xy[np.asarray(starts, dtype=np.int64)[~first]], owner[~first])
    return fit.curvatures, fit.residuals


def _chain_end(chain, edges, vindex):
    v1, v2 = edges[abs(chain[-1])][:2]
    return vindex[v2] if chain[-1] > 0 else vindex[v1]


def _segments(loops, keep, xy):
    """Split every oriented face loop at the kept vertices.

    Returns the cells as lists of ``(start vertex, [signed pieces])`` and the
    vertices that must be kept too because a cell would have fewer than three
    corners, two different chains would join the same pair of corners, or a
    cell's polygon would not have a positive area.
    """
    promote = set()
    cells = []
    seen = {}
    for pieces in loops:
        at = [k for k, (_, a, _) in enumerate(pieces) if keep[a]]
        n = len(pieces)
        if not at:
            promote.update(pieces[k][1] for k in (0, n // 3, (2 * n) // 3))
            cells.append([])
            continue
        cell = []
        for j, k in enumerate(at):
            stop = at[j + 1] if j + 1 < len(at) else at[0] + n
            chain = [pieces[m % n] for m in range(k, stop)]
            cell.append(chain)
        if len(cell) < 3:
            for chain in cell:
                promote.update(_middle(chain))
        for chain in cell:
            a, b = chain[0][1], chain[-1][2]
            canonical = tuple(s for s, _, _ in chain) if a < b else tuple(
                -s for s, _, _ in reversed(chain))  # fmt: skip
            key = (min(a, b), max(a, b))
            if a == b:
                promote.update(_middle(chain))
            elif key in seen and seen[key][0] != canonical:
                promote.update(_middle(chain))
                promote.update(_middle(seen[key][1]))
            else:
                seen.setdefault(key, (canonical, chain))
        corners = xy[[chain[0][1] for chain in cell]]
        nxt = np.roll(corners, -1, axis=0)
        area = 0.5 * np.sum(corners[:, 0] * nxt[:, 1] - corners[:, 1] * nxt[:, 0])
        if len(cell) >= 3 and area <= 0:
            # The most curved chain of the cell gets its middle vertex back.
            def sag(chain):
                arc = sum(np.hypot(*(xy[b] - xy[a])) for _, a, b in chain)
                return arc - np.hypot(*(xy[chain[-1][2]] - xy[chain[0][1]]))

            promote.update(_middle(max(cell, key=sag)))
        cells.append([(chain[0][1], [s for s, _, _ in chain]) for chain in cell])
    return cells, promote


def _middle(chain):
    """The interior vertex in the middle of a chain of pieces (none for one piece)."""
    if len(chain) < 2:
        return []
    return [chain[(len(chain) - 2) // 2][2]]


def _pressures(dump, path, face_ids, written_areas):
    n = len(face_ids)
    cell_of_face = {f: c for c, f in enumerate(face_ids)}
    pressure = np.full(n, np.nan)
    target = np.full(n, np.nan)
    body_ids = np.full(n, -1, dtype=np.int64)
    n_flipped = 0
    for bid, (faces, volume, multiplier, prescribed, lineno) in dump.bodies.items():
        where = f"{path}: bodies section, line {lineno} (body {bid})"
        cells = []
        enclosed = 0.0
        for s in faces:
            if abs(s) not in cell_of_face:
                raise InputError(
                    f"{where}: face {abs(s)} is not in the faces section; the file is "
                    "inconsistent or truncated."
                )
            c = cell_of_face[abs(s)]
            if body_ids[c] != -1:
                raise InputError(
                    f"{where}: face {abs(s)} already belongs to body {body_ids[c]}; a face "
                    "bounds at most one body in a 2D string model."
                )
            cells.append(c)
            enclosed += np.sign(s) * written_areas[c]
        value = multiplier if multiplier is not None else prescribed
        sign = -1.0 if enclosed < 0 else 1.0
        if value is not None and sign < 0:
            n_flipped += 1
        for c in cells:
            body_ids[c] = bid
            if value is not None:
                pressure[c] = sign * value
            if volume is not None:
                target[c] = sign * volume
    return pressure, body_ids, target, n_flipped
