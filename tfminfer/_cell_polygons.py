"""Cell polygons from traced boundary loops: vertices, edges that pair up, merging, checks.

The steps of ``docs/extract.md`` that work on the boundary rather than on the
pixels: polygon corners at the junction corners of each loop, extra vertices
on outside stretches (the outline, degenerate cells), stretches that would
double an edge split, short sides contracted into one vertex, and the
validation whose failures climb the repair ladder of step 11. Positions are
``(col, row)`` in pixel units. A pass either returns the polygons or records in
:class:`PendingRepairs` what the next pass must change.

The outside of the tissue (next to the medium, label 0, and along an open
image's border) follows its traced outline: every outside stretch gets the
Douglas-Peucker vertices (degree 2) that bring it within the outline
tolerance of its chords, ``DEFAULT_OUTLINE_TOLERANCE`` unless
``extract_network(outline_tolerance=)`` sets one. A colony cell on a curved
edge keeps its area this way; drawn as one chord between its two junctions it
can lose most of it. Border stretches are straight between their vertices
(image corners are vertices), so in practice only the medium gets vertices.
Cell-cell edges always join their two junctions. With ``fit_arcs`` and no
tolerance given the outside stretches are left to the arc fits, which the
extra vertices would cut into pieces too flat to fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tfminfer._crack_trace import vertex_map
from tfminfer._label_repairs import longest_neighbour
from tfminfer.errors import InputError

#: Outline tolerance [px] of the outside stretches when ``extract_network`` gets
#: ``outline_tolerance=None`` without ``fit_arcs``: 1 px keeps a curved colony edge within
#: a pixel of its traced outline (within the digitisation) with a vertex every few pixels
#: on tight curves and few on straight stretches.
DEFAULT_OUTLINE_TOLERANCE = 1.0


@dataclass
class PendingRepairs:
    """Repairs decided by one pass and applied by the next (``docs/extract.md``, step 11)."""

    merges: dict = field(default_factory=dict)  # label value -> value it merges into (0 drop)
    frozen: set = field(default_factory=set)  # values whose vertices are not merged
    refined: dict = field(default_factory=dict)  # value -> 1: vertices within 1 px, 2: exact
    forced: list = field(default_factory=list)  # extra vertex corners (row, col), wrapped


@dataclass
class Polygons:
    """Polygons ready for the network, in pixel units."""

    vertices: np.ndarray  # (V, 2) (col, row) [px], wrapped into the box if periodic
    added: np.ndarray  # (V,) bool: added on a boundary stretch, not a junction
    offsets: np.ndarray  # (C + 1,)
    corners: np.ndarray  # (S,) vertex ids
    side_nb: np.ndarray  # (S,) value across the side leaving each corner
    values: np.ndarray  # (C,) label value of each polygon
    side_start: np.ndarray  # (S,) loop entry (into the path arrays) where each side starts
    side_steps: np.ndarray  # (S,) cracks the side's traced stretch follows along its loop


@dataclass
class _Corners:
    """Polygon corners along the traced loops, before merging, in pixel units."""

    poly_v: np.ndarray  # (S,) vertex id of each corner
    poly_nb: np.ndarray  # (S,) value across the loop's crack leaving it
    poly_at: np.ndarray  # (S,) its entry into the loop arrays (unwrapped position)
    voff: np.ndarray  # (L + 1,) corners of loop k are voff[k]:voff[k + 1]
    pos: np.ndarray  # (V, 2) (col, row) of every vertex [px]


def build_polygons(lab, loops, cell_ids, periodic, merge_px, outline_px, repairs, pending):
    """Polygons of the traced cells, or None after recording repairs in ``pending``.

    ``outline_px``: the outline tolerance [px] of the outside stretches
    (:func:`outline_tolerance`), None for straight stretches between junctions.
    ``repairs`` (the report's dict, holding the options) gets the tolerance used, the
    vertex counts of this pass and every repair decided; ``pending`` the repairs the
    next pass applies.
    """
    ny, nx = lab.shape
    repairs["outline_tolerance_px"] = outline_px
    repairs["vertices_added"] = []  # describes the last pass, like the vertex counts
    pixels = _PixelCounts(lab)
    raw, vid, n_junctions = _junction_corners(lab, loops, periodic, pending.forced)
    corners = _outside_corners(loops, raw, vid, cell_ids, periodic, lab.shape, outline_px,
                               pixels, repairs, pending)
    if corners is None:
        return None
    repairs["raw_vertices"] = int(corners.pos.shape[0])

    # Two different boundary stretches between the same two vertices (a two-sided face,
    # e.g. a thin 0-channel between two cells) would collapse into one edge: split each
    # such stretch at its corner farthest from the chord, and trace again.
    split_at = _parallel_stretches(corners.poly_v, corners.poly_nb, corners.poly_at,
                                   corners.voff, loops.loop_cell, loops.loop_off,
                                   loops.path_i, loops.path_j)
    if split_at.size:
        qi, qj = loops.path_i[split_at], loops.path_j[split_at]
        if periodic:
            qi, qj = qi % ny, qj % nx
        pending.forced += list(zip(qi.tolist(), qj.tolist(), strict=True))
        repairs["parallel_edges_split"] += int(split_at.size)
        return None
    box_px = np.array([nx, ny], dtype=float) if periodic else None
    if periodic:
        _check_periodic_sides(loops, corners, box_px, merge_px, cell_ids)
    new_pos, junction, poly, side_nb, offsets, kept = _merge_vertices(
        loops, corners, n_junctions, lab.shape, merge_px, box_px, periodic, pending.frozen,
        repairs)

    # Validation: positive, simple polygons.
    bad = _invalid_cells(new_pos, offsets, poly, box_px)
    if bad.size:
        for k in bad.tolist():
            s0, s1 = loops.loop_off[k], loops.loop_off[k + 1]
            ks = raw.poly_at[raw.voff[k]:raw.voff[k + 1]] - s0
            _repair_invalid(int(loops.loop_cell[k]), loops.path_i[s0:s1], loops.path_j[s0:s1],
                            loops.path_nb[s0:s1], ks, lab.shape, periodic, cell_ids, pixels,
                            pending, repairs)
        return None
    # Drop vertices no polygon uses (merged-away inverse ids are all used by construction).
    used_v = np.unique(poly)
    remap = np.full(new_pos.shape[0], -1, dtype=np.int64)
    remap[used_v] = np.arange(used_v.size)
    # The traced stretch of each side: from its corner (the last member of its vertex's
    # cluster along the loop) to the next corner (the first member of the next cluster).
    at = corners.poly_at
    start, stop = at[kept], at[_next(corners.voff)][kept]
    loop_len = np.diff(loops.loop_off)[np.repeat(np.arange(offsets.size - 1), np.diff(offsets))]
    steps = (stop - start) % loop_len
    return Polygons(
        vertices=new_pos[used_v],
        added=~junction[used_v],
        offsets=offsets,
        corners=remap[poly],
        side_nb=side_nb.astype(np.int64),
        values=loops.loop_cell.astype(np.int64),
        side_start=start.astype(np.int64),
        side_steps=np.where(steps == 0, loop_len, steps).astype(np.int64),
    )


def outline_tolerance(outline_px, *, fit_arcs):
    """The outline tolerance [px] to use: ``outline_px`` if given, else the default.

    None stays None with ``fit_arcs`` (the arcs follow the outline) and is
    ``DEFAULT_OUTLINE_TOLERANCE`` otherwise.
    """
    if outline_px is not None or fit_arcs:
        return outline_px
    return DEFAULT_OUTLINE_TOLERANCE


def _junction_corners(lab, loops, periodic, forced):
    """The corners of every loop that are lattice vertices (or forced ones), in loop order.

    Returns the corners, the vertex id of every loop entry (``-1`` for none) and the
    number of lattice (junction) vertices; the forced vertices are numbered after them.
    """
    ny, nx = lab.shape
    vmap, v_rows, v_cols = vertex_map(lab, periodic)
    n_junctions = v_rows.size
    if forced:
        extra = np.array(forced, dtype=np.int64).reshape(-1, 2)
        extra = np.unique(extra[vmap[extra[:, 0], extra[:, 1]] < 0], axis=0)
        vmap[extra[:, 0], extra[:, 1]] = v_rows.size + np.arange(extra.shape[0])
        v_rows = np.concatenate([v_rows, extra[:, 0]])
        v_cols = np.concatenate([v_cols, extra[:, 1]])
    lengths = np.diff(loops.loop_off)
    n_loops = lengths.size
    if periodic:
        vid = vmap[loops.path_i % ny, loops.path_j % nx]
    else:
        vid = vmap[loops.path_i, loops.path_j]
    if np.unique(loops.loop_cell).size != n_loops:
        raise AssertionError("a cell has more than one outer boundary loop")  # pragma: no cover
    ventry = np.flatnonzero(vid >= 0)
    entry_loop = np.repeat(np.arange(n_loops), lengths)
    nv = np.bincount(entry_loop[ventry], minlength=n_loops)
    corners = _Corners(
        poly_v=vid[ventry].astype(np.int64),
        poly_nb=loops.path_nb[ventry],
        poly_at=ventry,
        voff=np.concatenate([[0], np.cumsum(nv)]),
        pos=np.column_stack([v_cols, v_rows]).astype(float),  # (col, row) = (x, y) / h
    )
    return corners, vid, n_junctions


def _outside_corners(loops, corners, vid, cell_ids, periodic, shape, outline_px, pixels,
                     repairs, pending):
    """``corners`` with extra vertices on outside stretches (``docs/extract.md``, step 9).

    Degenerate cells (fewer than three vertices) get them until they have three, and
    with ``outline_px`` every outside stretch follows its outline within that distance.
    A degenerate cell with no outside stretch is scheduled for merging: returns None.
    """
    path_i, path_j, path_nb = loops.path_i, loops.path_j, loops.path_nb
    loop_cell, loop_off = loops.loop_cell, loops.loop_off
    ny, nx = shape
    voff = corners.voff
    nv = np.diff(voff)
    n_loops = nv.size
    n_raw = corners.pos.shape[0]
    extra_pos = []
    replaced = {}
    todo = nv < 3
    if outline_px is not None:
        outside_sides = np.bincount(np.repeat(np.arange(n_loops), nv),
                                    weights=corners.poly_nb <= 0, minlength=n_loops)
        todo |= outside_sides > 0
    n_outline = 0
    for k in np.flatnonzero(todo).tolist():
        v = int(loop_cell[k])
        s0, s1 = loop_off[k], loop_off[k + 1]
        ks = (corners.poly_at[voff[k]:voff[k + 1]] - s0).tolist()
        found = _outside_vertices(path_i[s0:s1], path_j[s0:s1], path_nb[s0:s1], ks, outline_px)
        if found is None:
            target = longest_neighbour(v, path_nb[s0:s1])
            pending.merges[v] = target
            repairs["degenerate_merged"].append({
                "cell_id": int(cell_ids[v]),
                "into": int(cell_ids[target]) if target else None,
                "pixels": pixels[v],
            })
            continue
        outline, needed = found
        added = outline + needed
        n_outline += len(outline)
        if not added:
            continue
        new_ks = sorted(set(ks) | set(added))
        ids = []
        for q in new_ks:
            if q in ks:
                ids.append(int(vid[s0 + q]))
            else:
                ids.append(n_raw + len(extra_pos))
                pi, pj = path_i[s0 + q], path_j[s0 + q]
                extra_pos.append((pj % nx if periodic else pj, pi % ny if periodic else pi))
        replaced[k] = (ids, path_nb[s0 + np.array(new_ks)].tolist(), s0 + np.array(new_ks))
        if needed:
            repairs["vertices_added"].append({"cell_id": int(cell_ids[v]), "count": len(needed)})
    repairs["outline_vertices"] = n_outline
    if pending.merges:
        return None
    if not replaced:
        return corners
    return _splice(corners, replaced, extra_pos)


def _splice(corners, replaced, extra_pos):
    """``corners`` with the corners of the loops in ``replaced`` swapped for new ones.

    ``replaced``: loop -> (vertex ids, values across, loop entries); ``extra_pos``: the
    positions of the new vertices, numbered after the existing ones.
    """
    voff = corners.voff
    parts_v, parts_nb, parts_at = [], [], []
    for k in range(voff.size - 1):
        if k in replaced:
            parts_v.append(np.array(replaced[k][0], dtype=np.int64))
            parts_nb.append(np.array(replaced[k][1], dtype=np.int64))
            parts_at.append(replaced[k][2])
        else:
            parts_v.append(corners.poly_v[voff[k]:voff[k + 1]])
            parts_nb.append(corners.poly_nb[voff[k]:voff[k + 1]])
            parts_at.append(corners.poly_at[voff[k]:voff[k + 1]])
    nv = np.array([p.size for p in parts_v])
    return _Corners(
        poly_v=np.concatenate(parts_v),
        poly_nb=np.concatenate(parts_nb),
        poly_at=np.concatenate(parts_at),
        voff=np.concatenate([[0], np.cumsum(nv)]),
        pos=np.vstack([corners.pos, np.array(extra_pos, dtype=float).reshape(-1, 2)]),
    )


def _check_periodic_sides(loops, corners, box_px, merge_px, cell_ids):
    """Refuse sides that minimum-image edge vectors cannot represent.

    Edge vectors of a periodic network are minimum images: every side, as traced, must be
    shorter than half the box (with room for the vertex merging).
    """
    at, voff = corners.poly_at, corners.voff
    side = np.abs(np.column_stack([loops.path_j[at[_next(voff)]] - loops.path_j[at],
                                   loops.path_i[at[_next(voff)]] - loops.path_i[at]]))
    long = (side >= box_px / 2 - merge_px).any(axis=1)
    if long.any():
        nv = np.diff(voff)
        bad = np.unique(loops.loop_cell[np.repeat(np.arange(nv.size), nv)[long]])
        nx, ny = box_px.astype(int).tolist()
        raise InputError(
            f"cells {cell_ids[bad][:5].tolist()} have an edge longer than half the periodic "
            f"box ({nx} x {ny} px), which minimum-image edge vectors cannot represent; "
            "use an image with more cells per period"
        )


def _merge_vertices(loops, corners, n_junctions, shape, merge_px, box_px, periodic,
                    frozen_cells, repairs):
    """Contract short sides (``docs/extract.md``, step 10) and rebuild the polygons.

    Returns the vertex positions (one per cluster), whether each cluster holds a
    junction, the polygons' corners (cluster ids), values across and CSR offsets, and
    which of the loop corners are kept as polygon corners.
    """
    ny, nx = shape
    poly_v, voff, pos = corners.poly_v, corners.voff, corners.pos
    nv = np.diff(voff)
    owner = np.repeat(np.arange(nv.size), nv)
    sides = _border_sides(pos, ny, nx, periodic)
    frozen = np.zeros(pos.shape[0], dtype=bool)
    if frozen_cells:
        frozen[poly_v[np.isin(loops.loop_cell[owner], list(frozen_cells))]] = True
    roots = _contract(pos, poly_v, voff, merge_px, box_px, sides, frozen)
    repairs["vertices_merged"] = int(np.unique(poly_v).size - np.unique(roots[poly_v]).size)

    # Cluster positions: mean of the members (of the border members, if any).
    rv = roots[poly_v]
    keep = rv != rv[_next(voff)]
    counts = np.bincount(owner, weights=keep, minlength=nv.size).astype(np.int64)
    used, inverse = np.unique(roots, return_inverse=True)
    new_pos = _cluster_positions(pos, inverse, used.size, sides > 0, box_px, nx, ny)
    junction = np.zeros(used.size, dtype=bool)
    np.logical_or.at(junction, inverse, np.arange(pos.shape[0]) < n_junctions)
    offsets = np.concatenate([[0], np.cumsum(counts)])
    return new_pos, junction, inverse[poly_v[keep]], corners.poly_nb[keep], offsets, keep


class _PixelCounts:
    """Pixels per label value, counted on first use."""

    def __init__(self, lab):
        self._lab, self._counts = lab, None

    def __getitem__(self, v):
        if self._counts is None:
            self._counts = np.bincount(self._lab.reshape(-1))
        return int(self._counts[v])


def _repair_invalid(v, pi, pj, nb, ks, shape, periodic, cell_ids, pixels, pending, repairs):
    """Record the next repair of cell ``v`` whose polygon is invalid (``docs/extract.md``, step 11).

    ``pi, pj, nb``: its boundary loop; ``ks``: positions of its vertices in the loop.
    """
    entry = {"cell_id": int(cell_ids[v])}
    if v not in pending.frozen:
        # First try without merging this cell's vertices ...
        pending.frozen.add(v)
        entry["action"] = "vertices not merged"
    elif pending.refined.get(v, 0) < 2:
        # ... then with vertices along its whole boundary, shared with the neighbours: within
        # 1 px, then at every turn (the pixel outline itself, always a simple polygon).
        level = pending.refined.get(v, 0) + 1
        pending.refined[v] = level
        added = np.array(_boundary_vertices(pi, pj, ks.tolist(), 1.0 if level == 1 else 0.0),
                         dtype=np.int64)
        qi, qj = pi[added], pj[added]
        if periodic:
            qi, qj = qi % shape[0], qj % shape[1]
        pending.forced += list(zip(qi.tolist(), qj.tolist(), strict=True))
        entry["action"] = ("vertices added along the boundary" if level == 1
                           else "vertices at every boundary turn")
        entry["count"] = int(added.size)
    else:
        target = longest_neighbour(v, nb)
        pending.merges[v] = target
        entry["action"] = "merged"
        entry["into"] = int(cell_ids[target]) if target else None
        entry["pixels"] = pixels[v]
    repairs["invalid_repaired"].append(entry)


def _border_sides(pos, ny, nx, periodic):
    """Bit mask of the image sides each vertex ``(col, row)`` lies on (1 left, 2 right,
    4 top, 8 bottom; two bits at an image corner, 0 inside or when periodic)."""
    if periodic:
        return np.zeros(pos.shape[0], dtype=np.int64)
    x, y = pos[:, 0], pos[:, 1]
    return ((x == 0) * 1 + (x == nx) * 2 + (y == 0) * 4 + (y == ny) * 8).astype(np.int64)


def _next(offsets):
    idx = np.arange(offsets[-1]) + 1
    sizes = np.diff(offsets)
    ends = offsets[1:][sizes > 0] - 1
    idx[ends] = offsets[:-1][sizes > 0]
    return idx


def _farthest(pi, pj, a, b, n):
    """Corner of the loop stretch ``a -> b`` (exclusive, cyclic) farthest from its chord.

    Returns ``(position, distance [px])``, or ``(None, 0)`` for a stretch without
    interior corners; a closed stretch (``a == b``) measures from corner ``a``.
    """
    span = (b - a) % n or n
    if span < 2:
        return None, 0.0
    q = (a + np.arange(1, span)) % n
    ax, ay, bx, by = pj[a], pi[a], pj[b], pi[b]
    if a == b:
        d = np.hypot(pj[q] - ax, pi[q] - ay)
    else:
        d = np.abs((bx - ax) * (pi[q] - ay) - (by - ay) * (pj[q] - ax)) / math.hypot(
            bx - ax, by - ay)
    m = int(np.argmax(d))
    return int(q[m]), float(d[m])


def _parallel_stretches(poly_v, poly_nb, poly_at, voff, loop_cell, loop_off, path_i, path_j):
    """Path entries at which to split polygon sides that do not pair up as one edge.

    A side ``p -> q`` of cell ``c`` across ``nb`` is consistent when it is the only side on
    ``{p, q}`` and faces the outside (``nb <= 0``), or when exactly one other side lies on
    ``{p, q}``: ``q -> p`` of cell ``nb`` across ``c``. For every other side, the corner of
    its stretch farthest from the chord is returned (entries into the path arrays).
    """
    nxt = _next(voff)
    owner = np.repeat(np.arange(voff.size - 1), np.diff(voff))
    cell = loop_cell[owner]
    a, b = poly_v, poly_v[nxt]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = lo * (int(poly_v.max(initial=0)) + 1) + hi
    order = np.argsort(key, kind="stable")
    _, start, count = np.unique(key[order], return_index=True, return_counts=True)
    bad = np.zeros(a.size, dtype=bool)
    one = order[start[count == 1]]
    bad[one[poly_nb[one] > 0]] = True
    s, t = order[start[count == 2]], order[start[count == 2] + 1]
    paired = (a[s] == b[t]) & (b[s] == a[t]) & (poly_nb[s] == cell[t]) & (poly_nb[t] == cell[s])
    bad[s[~paired]] = True
    bad[t[~paired]] = True
    for g in np.flatnonzero(count > 2):
        bad[order[start[g]:start[g] + count[g]]] = True
    out = []
    for k in np.flatnonzero(bad).tolist():
        s0, s1 = loop_off[owner[k]], loop_off[owner[k] + 1]
        q, _ = _farthest(path_i[s0:s1], path_j[s0:s1], poly_at[k] - s0, poly_at[nxt[k]] - s0,
                         s1 - s0)
        if q is not None:
            out.append(s0 + q)
    return np.array(out, dtype=np.int64)


def _boundary_vertices(pi, pj, ks, tolerance):
    """Douglas-Peucker corners (positions in the loop) along every stretch of one loop."""
    ks = sorted(ks) or [0]
    return _douglas_peucker(pi, pj, [(a, ks[(t + 1) % len(ks)]) for t, a in enumerate(ks)],
                            tolerance)


def _douglas_peucker(pi, pj, stretches, tolerance):
    """Loop positions that bring every stretch ``(a, b)`` within ``tolerance`` of its chords."""
    n = pi.size
    added = []
    stack = list(stretches)
    while stack:
        a, b = stack.pop()
        q, d = _farthest(pi, pj, a, b, n)
        if q is not None and d > tolerance:
            added.append(q)
            stack += [(a, q), (q, b)]
    return added


def _outside_vertices(pi, pj, nb, ks, tolerance):
    """Loop positions to turn into vertices on the outside stretches of one cell boundary.

    ``pi, pj, nb``: corners of the loop and the value across the crack leaving
    each; ``ks``: positions of the loop's vertices. With a ``tolerance`` [px],
    every outside stretch (``nb <= 0``) is first simplified by Douglas-Peucker;
    then, while the loop has fewer than three vertices, the outside corner
    farthest from the chord of its stretch is added. Returns the positions
    added for the outline and for the three-vertex minimum, or None when the
    loop cannot reach three vertices (no outside stretch to put them on).
    """
    n = pi.size
    ks = sorted(ks)
    outline, needed = [], []
    if not ks:
        if nb[0] > 0:
            return None
        ks = [0]
        needed.append(0)
    if tolerance is not None:
        outline = _douglas_peucker(
            pi, pj, [(a, ks[(t + 1) % len(ks)]) for t, a in enumerate(ks) if nb[a] <= 0],
            tolerance)
        ks = sorted(set(ks) | set(outline))
    while len(ks) < 3:
        best, best_d = None, 0.0
        for t, a in enumerate(ks):
            if nb[a] > 0:
                continue
            q, d = _farthest(pi, pj, a, ks[(t + 1) % len(ks)], n)
            if q is not None and d > best_d:
                best, best_d = q, d
        if best is None:
            return None
        ks = sorted(ks + [best])
        needed.append(best)
    return outline, needed


def _contract(pos, poly_v, voff, merge_px, box_px, sides, frozen):
    """Union-find roots of the vertices after contracting short sides (docs/extract.md, step 10).

    ``sides``: image-side bit mask of each vertex; the border vertices of a cluster must
    share a side, so that the merged vertex (their mean) stays on the border. ``frozen``
    vertices are never merged.
    """
    n_v = pos.shape[0]
    roots = np.arange(n_v)
    if merge_px <= 0 or poly_v.size == 0:
        return roots
    nxt = _next(voff)
    a, b = poly_v, poly_v[nxt]
    d = pos[b] - pos[a]
    if box_px is not None:
        d -= box_px * np.round(d / box_px)
    length = np.hypot(d[:, 0], d[:, 1])
    short = (length < merge_px) & ~frozen[a] & ~frozen[b]
    if not short.any():
        return roots
    lo, hi = np.minimum(a[short], b[short]), np.maximum(a[short], b[short])
    pairs, first = np.unique(np.stack([lo, hi], axis=1), axis=0, return_index=True)
    order = np.argsort(length[short][first], kind="stable")
    pairs = pairs[order]
    involved = np.zeros(n_v, dtype=bool)
    involved[pairs.ravel()] = True
    owner = np.repeat(np.arange(voff.size - 1), np.diff(voff))
    sel = involved[a] | involved[b]
    nbrs = {}
    for u, w in zip(a[sel].tolist(), b[sel].tolist(), strict=True):
        if involved[u]:
            nbrs.setdefault(u, set()).add(w)
        if involved[w]:
            nbrs.setdefault(w, set()).add(u)
    cells = {}
    sel = involved[poly_v]
    for u, c in zip(poly_v[sel].tolist(), owner[sel].tolist(), strict=True):
        cells.setdefault(u, set()).add(c)
    parent = {}
    members = {}
    common_side = {}  # cluster root -> AND of its border members' side masks (15 = none)

    def find(x):
        while x in parent:
            x = parent[x]
        return x

    def neighbours(c):
        out = set()
        for u in members.get(c, (c,)):
            for w in nbrs[u]:
                out.add(find(w))
        out.discard(c)
        return out

    def cell_set(c):
        out = set()
        for u in members.get(c, (c,)):
            out |= cells[u]
        return out

    def polygon(k):
        seq = [find(x) for x in poly_v[voff[k]:voff[k + 1]].tolist()]
        return [x for i, x in enumerate(seq) if x != seq[i - 1]] or seq[:1]

    for u, w in pairs.tolist():
        cu, cw = find(u), find(w)
        side_u = common_side.get(cu, int(sides[cu]) or 15)
        side_w = common_side.get(cw, int(sides[cw]) or 15)
        if cu == cw or not side_u & side_w or neighbours(cu) & neighbours(cw):
            continue
        ok = True
        for k in cell_set(cu) & cell_set(cw):
            seq = polygon(k)
            if len(seq) < 4 or seq.count(cu) != 1 or seq.count(cw) != 1:
                ok = False
                break
            i, j = seq.index(cu), seq.index(cw)
            if (i - j) % len(seq) not in (1, len(seq) - 1):
                ok = False
                break
        if not ok:
            continue
        if len(members.get(cu, (cu,))) < len(members.get(cw, (cw,))):
            cu, cw = cw, cu
        parent[cw] = cu
        members[cu] = list(members.get(cu, (cu,))) + list(members.pop(cw, (cw,)))
        common_side[cu] = side_u & side_w
    for u in parent:
        roots[u] = find(u)
    return roots


def _cluster_positions(pos, inverse, n, on_border, box_px, nx, ny):
    """Mean position of each cluster; border members only if it has any; wrapped if periodic."""
    weight = np.ones(pos.shape[0])
    has_border = np.zeros(n, dtype=bool)
    np.logical_or.at(has_border, inverse, on_border)
    weight[has_border[inverse] & ~on_border] = 0.0
    ref = np.zeros((n, 2))
    ref[inverse[::-1]] = pos[::-1]  # first member of each cluster
    rel = pos - ref[inverse]
    if box_px is not None:
        rel -= box_px * np.round(rel / box_px)
    total = np.bincount(inverse, weights=weight, minlength=n)
    mean = np.column_stack([
        np.bincount(inverse, weights=rel[:, 0] * weight, minlength=n),
        np.bincount(inverse, weights=rel[:, 1] * weight, minlength=n),
    ]) / total[:, None]
    out = ref + mean
    if box_px is not None:
        out = np.mod(out, box_px)
        out = np.where(out >= box_px, out - box_px, out)
    else:
        # Image corners among the members win: keep a cluster at the corner exactly.
        corner = (np.isin(pos[:, 0], (0, nx)) & np.isin(pos[:, 1], (0, ny)))
        out[inverse[corner]] = pos[corner]
    return out


def _invalid_cells(pos, offsets, corners, box_px):
    """Polygons (pixel units) that are not simple or not positively oriented."""
    nxt = _next(offsets)
    owner = np.repeat(np.arange(offsets.size - 1), np.diff(offsets))
    if box_px is None:
        poly = pos[corners]
    else:
        sides = pos[corners[nxt]] - pos[corners]
        sides -= box_px * np.round(sides / box_px)
        csum = np.cumsum(sides, axis=0) - sides
        starts = np.repeat(offsets[:-1], np.diff(offsets))
        poly = pos[corners[starts]] + csum - csum[starts]
    p, q = poly, poly[nxt]
    cross = p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0]
    area2 = np.bincount(owner, weights=cross, minlength=offsets.size - 1)
    bad = (area2 <= 0) | _not_simple(poly, offsets)
    return np.flatnonzero(bad)


def _orient(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


def _on_segment(px, py, ax, ay, bx, by):
    return ((np.minimum(ax, bx) <= px) & (px <= np.maximum(ax, bx))
            & (np.minimum(ay, by) <= py) & (py <= np.maximum(ay, by)))


def _not_simple(poly, offsets):
    """Cells whose polygon (``poly (S, 2)`` corners in CSR ``offsets``) is not simple.

    Non-adjacent sides must not share a point, adjacent sides must not fold back.
    """
    sizes = np.diff(offsets)
    bad = np.zeros(sizes.size, dtype=bool)
    for m in np.unique(sizes).tolist():
        cells = np.flatnonzero(sizes == m)
        corner = offsets[cells][:, None] + np.arange(m)[None, :]
        x, y = poly[corner, 0], poly[corner, 1]  # (n, m)
        x1, y1 = np.roll(x, -1, axis=1), np.roll(y, -1, axis=1)
        x2, y2 = np.roll(x, -2, axis=1), np.roll(y, -2, axis=1)
        ux, uy, vx, vy = x1 - x, y1 - y, x2 - x1, y2 - y1
        fold = ((ux * vy - uy * vx) == 0) & ((ux * vx + uy * vy) < 0)
        bad[cells] |= fold.any(axis=1)
        ia, ib = np.triu_indices(m, k=2)
        keep = ~((ia == 0) & (ib == m - 1))
        ia, ib = ia[keep], ib[keep]
        if ia.size == 0:
            continue
        ax, ay, bx, by = x[:, ia], y[:, ia], x1[:, ia], y1[:, ia]
        cx, cy, dx, dy = x[:, ib], y[:, ib], x1[:, ib], y1[:, ib]
        d1, d2 = _orient(cx, cy, dx, dy, ax, ay), _orient(cx, cy, dx, dy, bx, by)
        d3, d4 = _orient(ax, ay, bx, by, cx, cy), _orient(ax, ay, bx, by, dx, dy)
        cross = (((d1 > 0) & (d2 < 0)) | ((d1 < 0) & (d2 > 0))) & (
            ((d3 > 0) & (d4 < 0)) | ((d3 < 0) & (d4 > 0)))
        touch = ((d1 == 0) & _on_segment(ax, ay, cx, cy, dx, dy)) | (
            (d2 == 0) & _on_segment(bx, by, cx, cy, dx, dy)) | (
            (d3 == 0) & _on_segment(cx, cy, ax, ay, bx, by)) | (
            (d4 == 0) & _on_segment(dx, dy, ax, ay, bx, by))
        bad[cells] |= (cross | touch).any(axis=1)
    return bad
