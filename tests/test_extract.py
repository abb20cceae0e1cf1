"""Label image -> CellNetwork: the numba tracer against a plain-Python tracer, network
invariants on random Voronoi label images, round trips against SPV tissues (periodic, a
cropped field of view, a colony on medium), each repair rule on a hand-made image, and
the input checks.

Area tolerance used throughout, ``|A_polygon - A_pixels| <= c * (boundary cracks) px^2``
(a crack is one pixel side on the cell boundary):

- Without vertex merging, a polygon joins vertices that lie on the traced crack boundary,
  so its area differs from the pixel count only by the area between each side and the
  crack path it replaces. Along a digitised straight edge the staircase deviates from the
  chord by less than a quarter pixel on average (pixel-centre sampling is unbiased along
  the line; the chord's ends, being boundary corners, lie within 1/sqrt(2) px of the true
  line), so that area is below ~1/4 px^2 per crack; with ``outline_tolerance=1`` the
  outside stretches stay within 1 px of their sides too. We allow ``c = 0.5``; the largest
  ratio seen on 300 random Voronoi images is 0.29.
- Merging vertices closer than 2 px moves each by up to ~1 px, which changes a cell's area
  by at most (shift) x (its two sides) / 2 per moved vertex, summed over the cell at most
  (shift) x (perimeter): a loose extra 1 px^2 per crack. Observed: at most 0.45 on the same
  images; we allow ``c = 0.75`` with merging. Both figures are for cells of 40 px and more;
  in cells of a few pixels a 1 px shift is a large fraction of the cell, so the random
  images with smaller cells are checked without merging.
"""

import dataclasses
import json
import math

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy import ndimage
from scipy.sparse.csgraph import connected_components

from tests.networks import window_network
from tfminfer import CellNetwork, InputError, spv
from tfminfer._crack_trace import trace_loops
from tfminfer.extract import ExtractionReport, extract_network
from tfminfer.inference import vertex_system
from tfminfer.network import Outside, cell_areas, cell_polygons, edge_lengths, minimum_image
from tfminfer.raster import label_image

AREA_PER_CRACK = 0.5  # px^2 per boundary crack without vertex merging (module docstring)
AREA_PER_CRACK_MERGED = 0.75  # the same with the default 2 px vertex merging


# ------------------------------------------------------------------------ helpers
def voronoi_labels(shape, n, seed, *, zero_fraction=0.0, periodic=False):
    """Nearest-seed label image with scattered ids (7, 14, ...); some cells set to 0."""
    rng = np.random.default_rng(seed)
    ny, nx = shape
    flat = rng.choice(ny * nx, n, replace=False)
    ids = np.zeros(shape, dtype=np.int64)
    ids.reshape(-1)[flat] = 7 * np.arange(1, n + 1)
    if periodic:
        ids = np.tile(ids, (3, 3))
    _, (rows, cols) = ndimage.distance_transform_edt(ids == 0, return_indices=True)
    labels = ids[rows, cols]
    if periodic:
        labels = labels[ny:2 * ny, nx:2 * nx]
    if zero_fraction:
        gone = 7 * (1 + np.flatnonzero(rng.random(n) < zero_fraction))
        labels[np.isin(labels, gone)] = 0
    return labels


def crack_perimeters(cells, n_cells, *, periodic=False):
    """Number of pixel sides on the boundary of each cell (label c + 1), ``(n_cells,)``."""
    out = np.zeros(n_cells + 1)
    if periodic:
        pairs = [(cells, np.roll(cells, -1, 0)), (cells, np.roll(cells, -1, 1))]
    else:
        pad = np.pad(cells, 1, constant_values=-1)
        pairs = [(pad[:-1], pad[1:]), (pad[:, :-1], pad[:, 1:])]
    for a, b in pairs:
        d = a != b
        np.add.at(out, a[d & (a > 0)], 1)
        np.add.at(out, b[d & (b > 0)], 1)
    return out[1:]


def is_simple(poly):
    """Plain O(n^2) test: no two non-adjacent sides of the closed polygon share a point."""
    n = len(poly)

    def orient(p, q, r):
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    def on(p, q, r):  # r on segment pq, given collinear
        return min(p[0], q[0]) <= r[0] <= max(p[0], q[0]) and min(p[1], q[1]) <= r[1] <= max(
            p[1], q[1])

    def meet(a, b, c, d):
        o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
        if o1 * o2 < 0 and o3 * o4 < 0:
            return True
        return ((o1 == 0 and on(a, b, c)) or (o2 == 0 and on(a, b, d))
                or (o3 == 0 and on(c, d, a)) or (o4 == 0 and on(c, d, b)))

    if len({tuple(p) for p in poly}) < n:
        return False
    for i in range(n):
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue
            if meet(poly[i], poly[(i + 1) % n], poly[j], poly[(j + 1) % n]):
                return False
    return True


def neighbour_pairs(net, ids=None):
    """Set of cell pairs sharing an edge, as sorted tuples of ``ids[cell]``."""
    ec = net.edge_cells[(net.edge_cells >= 0).all(axis=1)]
    if ids is not None:
        ec = ids[ec]
    return {tuple(sorted(p)) for p in ec.tolist()}


def pair_lengths(net, ids=None):
    """Length of the shared edges of every neighbour pair (summed), keyed like neighbour_pairs."""
    ok = (net.edge_cells >= 0).all(axis=1)
    ec = net.edge_cells[ok]
    if ids is not None:
        ec = ids[ec]
    out = {}
    for p, length in zip(ec.tolist(), edge_lengths(net)[ok].tolist(), strict=True):
        key = tuple(sorted(p))
        out[key] = out.get(key, 0.0) + length
    return out


def graph_components(net):
    g = sp.coo_matrix((np.ones(net.n_edges), (net.edges[:, 0], net.edges[:, 1])),
                      shape=(net.n_vertices, net.n_vertices))
    return connected_components(g, directed=False)[0]


def vertex_degrees(net):
    return np.bincount(net.edges.ravel(), minlength=net.n_vertices)


def on_outside(net):
    out = np.zeros(net.n_vertices, dtype=bool)
    out[net.edges[(net.edge_cells == -1).any(axis=1)].ravel()] = True
    return out


def check_invariants(net, rep, labels_in, *, pixel_size, periodic=False, outline=True,
                     euler=True, area_per_crack=AREA_PER_CRACK_MERGED):
    """The invariants every extraction (network and report) must satisfy (docs/extract.md).

    ``euler=False`` skips the Euler check on a torus with medium, where a medium region
    may wrap around the box (a face that is not a disc).
    """
    h = pixel_size
    assert isinstance(rep, ExtractionReport) and net.metadata == {"source": "extract_network"}
    cells = rep.labels
    assert cells.shape == np.shape(labels_in) and cells.dtype == np.int32
    ny, nx = cells.shape
    # Interior edges separate two distinct cells; outside edges are typed: along the image
    # border UNKNOWN (MEDIUM with border="medium"), elsewhere (next to label 0) MEDIUM.
    ec = net.edge_cells
    interior = (ec >= 0).all(axis=1)
    assert (ec[interior, 0] != ec[interior, 1]).all()
    kinds = net.edge_outside
    assert ((kinds == Outside.INTERIOR) == interior).all()
    border = rep.border_edges
    assert border.dtype == bool and border.shape == (net.n_edges,)
    assert not (border & interior).any() and not (periodic and border.any())
    beyond = Outside.MEDIUM if rep.repairs["border"] == "medium" else Outside.UNKNOWN
    assert (kinds[border] == beyond).all()
    assert (kinds[~interior & ~border] == Outside.MEDIUM).all()
    # Border edges lie on one side of the image.
    if not periodic:
        ends = net.vertices[net.edges[border]] / h  # (B, 2 ends, 2)
        on_x = np.isclose(ends[:, 0, 0], ends[:, 1, 0]) & np.isin(
            np.round(ends[:, 0, 0], 9), (0, nx))
        on_y = np.isclose(ends[:, 0, 1], ends[:, 1, 1]) & np.isin(
            np.round(ends[:, 0, 1], 9), (0, ny))
        assert (on_x | on_y).all()
    # Border cells: exactly the cells with a pixel on the image border.
    assert rep.border_cells.dtype == bool and rep.border_cells.shape == (net.n_cells,)
    rim = np.zeros(net.n_cells + 1, dtype=bool)
    if not periodic:
        rim[np.concatenate([cells[0], cells[-1], cells[:, 0], cells[:, -1]])] = True
    assert (rep.border_cells == rim[1:]).all()
    # Polygons: positive (also checked by CellNetwork) and simple.
    assert (cell_areas(net) > 0).all()
    poly = cell_polygons(net) / h
    off = net.cell_offsets
    for c in range(net.n_cells):
        assert is_simple([tuple(p) for p in poly[off[c]:off[c + 1]].tolist()]), c
    # Areas against the pixel counts of the repaired label image.
    counts = np.bincount(cells.ravel(), minlength=net.n_cells + 1)[1:]
    assert rep.pixel_areas.dtype == np.int64 and (counts == rep.pixel_areas).all()
    perimeter = crack_perimeters(cells, net.n_cells, periodic=periodic)
    err = np.abs(cell_areas(net) / h**2 - counts)
    check = slice(None) if outline else ~net.boundary
    assert (err[check] <= area_per_crack * perimeter[check]).all(), (err / perimeter).max()
    # Boundary flags: cells with an outer edge, so on the image border or next to a 0-pixel
    # (a contact shorter than merge_distance is contracted away and leaves no outer edge).
    touching = np.zeros(net.n_cells + 1, dtype=bool)
    pad = np.pad(cells, 1, mode="wrap") if periodic else np.pad(cells, 1)  # outside = 0
    near0 = ndimage.binary_dilation(pad == 0, structure=ndimage.generate_binary_structure(2, 1))
    touching[np.unique(pad[near0])] = True
    assert not (net.boundary & ~touching[1:]).any()
    outer = ec[~interior]
    assert (np.flatnonzero(net.boundary) == np.unique(outer[outer >= 0])).all()
    # Interior junctions join at least three cells; added vertices sit on one edge.
    added = rep.vertex_added
    assert added.dtype == bool and added.shape == (net.n_vertices,)
    assert (vertex_degrees(net)[~on_outside(net) & ~added] >= 3).all()
    assert (vertex_degrees(net)[added] == 2).all()
    # Euler: V - E + F = 1 + K (planar, F with the unbounded face) or V - E + F = 0 (torus
    # with every face a disc), F = cells + enclosed 0-regions.
    zero, n_zero = ndimage.label(cells == 0)
    if periodic:
        if euler:
            holes = rep.repairs["medium_holes"]
            assert net.n_vertices - net.n_edges + net.n_cells == -holes
    else:
        edge = np.unique(np.concatenate([zero[0], zero[-1], zero[:, 0], zero[:, -1]]))
        holes = n_zero - np.count_nonzero(edge)
        assert holes == rep.repairs["medium_holes"]
        assert net.n_vertices - net.n_edges + net.n_cells == graph_components(net) - holes


# ---------------------------------------------------------- tracer vs plain Python
def reference_loops(lab, periodic):
    """Boundary loops traced by a plain dict of directed cracks (the numba tracer's spec).

    A crack is a pixel side, directed so that its pixel lies on its left in (x, y) =
    (col, row); loops start at the top side of their first pixel in raster order, and at a
    corner with two ways on (the cell touches itself diagonally) the right turn is taken.
    """
    ny, nx = lab.shape

    def val(r, c):
        if periodic:
            return int(lab[r % ny, c % nx])
        return int(lab[r, c]) if 0 <= r < ny and 0 <= c < nx else -1

    def wrap(p):
        return (p[0] % ny, p[1] % nx) if periodic else p

    out_of = {}  # (cell, corner) -> list of (direction, right value)
    for r in range(ny):
        for c in range(nx):
            a = int(lab[r, c])
            if a <= 0:
                continue
            corners = [(r, c), (r, c + 1), (r + 1, c + 1), (r + 1, c)]
            neighbours = [(r - 1, c), (r, c + 1), (r + 1, c), (r, c - 1)]
            for k in range(4):
                b = val(*neighbours[k])
                if b == a:
                    continue
                p, q = corners[k], corners[(k + 1) % 4]
                # (x, y) = (col, row): keep the pixel centre on the left of p -> q.
                dx, dy = q[1] - p[1], q[0] - p[0]
                cx, cy = c + 0.5 - p[1], r + 0.5 - p[0]
                if dx * cy - dy * cx < 0:
                    p, q = q, p
                    dx, dy = -dx, -dy
                out_of.setdefault((a, wrap(p)), []).append(((dy, dx), b))
    done = set()
    loops = []
    for r in range(ny):
        for c in range(nx):
            a = int(lab[r, c])
            if a <= 0 or val(r - 1, c) == a or (a, (r, c), (0, 1)) in done:
                continue
            ui, uj, d = r, c, (0, 1)
            corners, rights = [], []
            while True:
                done.add((a, wrap((ui, uj)), d))
                corners.append((ui, uj))
                rights.append(dict(out_of[(a, wrap((ui, uj)))])[d])
                ui, uj = ui + d[0], uj + d[1]
                options = [e for e, _ in out_of[(a, wrap((ui, uj)))] if e != (-d[0], -d[1])]
                if len(options) > 1:  # right turn in (x, y): cross(d, e) < 0
                    options = [e for e in options if d[1] * e[0] - d[0] * e[1] < 0]
                d = options[0]
                if wrap((ui, uj)) == (r, c) and d == (0, 1):
                    break
            loops.append((a, corners, rights))
    return loops


label_images = st.integers(2, 14).flatmap(lambda ny: st.integers(2, 14).flatmap(
    lambda nx: st.lists(st.lists(st.integers(0, 3), min_size=nx, max_size=nx),
                        min_size=ny, max_size=ny)))


@settings(max_examples=40, deadline=None)
@given(label_images, st.booleans())
def test_tracer_matches_plain_python_reference(rows, periodic):
    lab = np.array(rows, dtype=np.int32)
    path_i, path_j, path_nb, loop_cell, loop_off, loop_area2, closed = trace_loops(lab, periodic)
    ref = reference_loops(lab, periodic)
    assert len(ref) == loop_cell.size
    for k, (cell, corners, rights) in enumerate(ref):
        s = slice(loop_off[k], loop_off[k + 1])
        assert loop_cell[k] == cell
        assert list(zip(path_i[s].tolist(), path_j[s].tolist(), strict=True)) == corners
        assert path_nb[s].tolist() == rights
    # Shoelace of the crack loops = pixel count of each label (holes negative). (On a
    # torus a label may wrap around the box; extract_network refuses those.)
    if not periodic:
        assert closed.all()
        area = np.bincount(loop_cell, weights=loop_area2 / 2, minlength=4)
        assert np.allclose(area[1:], np.bincount(lab.ravel(), minlength=4)[1:])


# ------------------------------------------------------- invariants on random images
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(8, 70), st.integers(8, 70), st.integers(6, 400), st.integers(0, 2**32 - 1),
       st.sampled_from([0.0, 0.3]), st.sampled_from([0.0, 2.0]))
def test_invariants_on_random_voronoi_images(ny, nx, cell_px, seed, zero_fraction, merge):
    """``cell_px``: mean pixels per cell. Merging vertices 2 px apart moves them by ~1 px,
    which the area bound absorbs only for cells well above the merge scale; cells below
    40 px are checked without merging."""
    if cell_px < 40:
        merge = 0.0
    labels = voronoi_labels((ny, nx), max(2, ny * nx // cell_px), seed,
                            zero_fraction=zero_fraction)
    if not labels.any():
        labels[:5, :5] = 3
    h = 0.25
    bound = AREA_PER_CRACK_MERGED if merge else AREA_PER_CRACK
    net, rep = extract_network(labels, pixel_size=h, outline_tolerance=1.0, merge_distance=merge,
                          min_piece_pixels=4)
    check_invariants(net, rep, labels, pixel_size=h, area_per_crack=bound)
    # Straight sides between junctions only: the interior cells obey the same bound.
    plain, plain_rep = extract_network(labels, pixel_size=h, merge_distance=merge,
                                       min_piece_pixels=4)
    check_invariants(plain, plain_rep, labels, pixel_size=h, outline=False, area_per_crack=bound)
    assert set(plain.cell_ids.tolist()) <= set(np.unique(labels).tolist()) | set(
        r["new_id"] for r in plain_rep.repairs["split"])


@settings(max_examples=12, deadline=None)
@given(st.integers(30, 60), st.integers(30, 60), st.integers(40, 120), st.integers(0, 2**32 - 1),
       st.sampled_from([0.0, 0.2]))
def test_invariants_on_random_periodic_images(ny, nx, cell_px, seed, zero_fraction):
    labels = voronoi_labels((ny, nx), ny * nx // cell_px, seed, zero_fraction=zero_fraction,
                            periodic=True)
    try:
        net, rep = extract_network(labels, pixel_size=0.5, periodic=True, outline_tolerance=1.0)
    except InputError as err:
        # Few seeds can make a cell touch its own image or span half the box: refused.
        assert "periodic box" in str(err)
        assume(False)
    assert net.box == (nx * 0.5, ny * 0.5)
    check_invariants(net, rep, labels, pixel_size=0.5, periodic=True, euler=zero_fraction == 0)
    assert not rep.border_cells.any()


# ------------------------------------------------------------- SPV round trips
@pytest.fixture(scope="module")
def tissue():
    """100 relaxed SPV cells in a 10 x 10 periodic box."""
    state = spv.run(spv.init(100, spv.Params(), rng=1), spv.Params(v0=0), 300)
    return spv.to_network(state)


H = 0.05  # 20 px per unit length, ~22 px per cell diameter
SHORT = 3.0  # px: true edges shorter than this may be merged into a four-fold vertex


def check_adjacency(truth, net, truth_ids, seen=None):
    """Every extracted neighbour pair is true; return the true pairs not found among those
    with an edge >= SHORT (restricted to the true edges flagged in ``seen``)."""
    found = neighbour_pairs(net, truth_ids)
    assert found <= set(pair_lengths(truth))
    ok = (truth.edge_cells >= 0).all(axis=1) & (edge_lengths(truth) >= SHORT * H)
    if seen is not None:
        ok &= seen
    required = {tuple(sorted(p)) for p in truth.edge_cells[ok].tolist()}
    return required - found


def test_periodic_spv_round_trip(tissue):
    labels = label_image(tissue, pixel_size=H)
    assert labels.shape == (200, 200)
    net, rep = extract_network(labels, pixel_size=H, periodic=True, length_unit="sim")
    check_invariants(net, rep, labels, pixel_size=H, periodic=True)
    assert net.box == tissue.box and net.length_unit == "sim"
    assert net.n_cells == tissue.n_cells
    assert (net.cell_ids == np.arange(1, 101)).all()  # label = SPV index + 1
    truth_ids = np.arange(100)
    assert check_adjacency(tissue, net, truth_ids) == set()
    # Every true vertex has an extracted vertex within ~1 px (1.5 px where a short edge
    # was merged into one vertex at the mean of its ends).
    d = minimum_image(tissue.vertices[:, None, :] - net.vertices[None], tissue.box)
    dist = np.hypot(d[..., 0], d[..., 1]).min(axis=1) / H
    short = np.zeros(tissue.n_vertices, dtype=bool)
    short[tissue.edges[edge_lengths(tissue) < SHORT * H].ravel()] = True
    assert dist[~short].max() < 1.0
    assert dist.max() < 1.5
    assert np.median(dist) < 0.6
    # Polygon areas against the exact cell areas.
    perimeter = crack_perimeters(rep.labels, 100, periodic=True)
    err = np.abs(cell_areas(net) - cell_areas(tissue)) / H**2
    assert (err <= AREA_PER_CRACK_MERGED * perimeter).all()


def test_cropped_field_of_view(tissue):
    """An open window onto the periodic tissue: border cells, border edges, no medium."""
    origin = np.array([1.3, 2.1])
    shape = (150, 160)
    labels = label_image(tissue, pixel_size=H, shape=shape, origin=tuple(origin))
    net, rep = extract_network(labels, pixel_size=H)
    check_invariants(net, rep, labels, pixel_size=H)
    assert net.box is None
    assert set(net.edge_outside.tolist()) == {Outside.INTERIOR, Outside.UNKNOWN}
    assert not net.medium_edges.any()
    assert (rep.border_edges == (net.edge_outside == Outside.UNKNOWN)).all()
    # True vertices well inside the image are found within 1 px, and so are the true
    # neighbour pairs whose edge lies inside.
    local = np.mod(tissue.vertices - origin, tissue.box)
    inside = ((local > 2 * H) & (local < np.array(shape[::-1]) * H - 2 * H)).all(axis=1)
    a, b = tissue.edges.T
    seen = inside[a] & inside[b] & np.isclose(
        local[b] - local[a], minimum_image(local[b] - local[a], tissue.box)).all(axis=1)
    assert check_adjacency(tissue, net, net.cell_ids - 1, seen) == set()
    d = (local[inside][:, None, :] - net.vertices[None]) / H
    assert np.hypot(d[..., 0], d[..., 1]).min(axis=1).max() < 1.0
    # Border cells are exactly those with pixels on the image border.
    cells = rep.labels
    on_border = np.unique(np.concatenate([cells[0], cells[-1], cells[:, 0], cells[:, -1]]))
    assert set(np.flatnonzero(rep.border_cells).tolist()) == set(
        (on_border - 1).tolist())
    # Cells with an outer edge are border cells (one whose border contact is shorter than
    # merge_distance has none), and every outer edge is the unknown beyond the field of view.
    assert not (net.boundary & ~rep.border_cells).any()
    assert (net.boundary == net.uncertain).all()
    # border="medium": the same network, with the border edges counted as medium.
    as_medium, as_medium_rep = extract_network(labels, pixel_size=H, border="medium")
    assert (as_medium.medium_edges == as_medium_rep.border_edges).all()
    assert (as_medium_rep.border_edges == rep.border_edges).all()
    assert not as_medium.uncertain.any()


def test_colony_on_medium(tissue):
    """The cells of a window as a colony on medium (0 around): medium edges, boundary cells."""
    colony, keep = window_network(tissue, 1.0, 8.5)
    labels = label_image(colony, pixel_size=H, shape=(190, 190))
    net, rep = extract_network(labels, pixel_size=H)
    check_invariants(net, rep, labels, pixel_size=H, outline=False)
    assert net.n_cells == colony.n_cells
    truth_ids = net.cell_ids - 1  # index into the colony
    assert check_adjacency(colony, net, truth_ids) == set()
    assert set(net.edge_outside.tolist()) == {Outside.INTERIOR, Outside.MEDIUM}
    assert not rep.border_edges.any() and not rep.border_cells.any()
    # Medium edges join the same cells to the outside as the true outer edges.
    def outer(n, ids):
        return set(ids[n.edge_cells[(n.edge_cells == -1).any(axis=1)].max(axis=1)].tolist())

    assert outer(net, truth_ids) == outer(colony, np.arange(colony.n_cells))
    assert (net.boundary[np.argsort(truth_ids)] == colony.boundary).all()
    # Junctions (degree >= 3) are found within ~1 px; the outline corners of single cells
    # are not junctions and are found only with outline_tolerance.
    junction = vertex_degrees(colony) >= 3
    d = (colony.vertices[:, None, :] - net.vertices[None]) / H
    assert np.hypot(d[..., 0], d[..., 1]).min(axis=1)[junction].max() < 1.1
    traced, traced_rep = extract_network(labels, pixel_size=H, outline_tolerance=1.0)
    check_invariants(traced, traced_rep, labels, pixel_size=H)
    d = (colony.vertices[:, None, :] - traced.vertices[None]) / H
    assert np.hypot(d[..., 0], d[..., 1]).min(axis=1).max() < 2.0
    assert traced_rep.repairs["outline_vertices"] > 0


# ------------------------------------------------------------ the repair rules
def test_four_fold_vertex_is_one_vertex():
    # Exactly on the pixel lattice: one corner with four labels.
    labels = np.kron([[1, 2], [3, 4]], np.ones((6, 6), dtype=int))
    net, rep = extract_network(labels, pixel_size=1.0)
    inner = ~on_outside(net)
    assert inner.sum() == 1 and vertex_degrees(net)[inner].tolist() == [4]
    assert net.vertices[inner].tolist() == [[6.0, 6.0]]
    # Digitised off the lattice: two three-label corners one pixel apart, joined by a
    # 1 px edge between cells 2 and 3, merge into one vertex of degree 4 at their mean.
    r, c = np.mgrid[0:21, 0:21]
    labels = np.where(r < 10, np.where(c < 10, 1, 2), np.where(c < 11, 3, 4))
    net, rep = extract_network(labels, pixel_size=0.1)
    inner = ~on_outside(net)
    assert vertex_degrees(net)[inner].tolist() == [4]
    assert np.allclose(net.vertices[inner], [[1.05, 1.0]])
    assert (2, 3) not in neighbour_pairs(net, net.cell_ids)
    assert rep.repairs["vertices_merged"] == 1
    # Sub-pixel: the point nearest the four boundary lines (x = 10 and 11 px, y = 10 px,
    # two each) is again their mean, (10.5, 10) px; the pull of each line depends on how
    # far its points lie from the vertex, so within 0.1 px.
    fitted, _ = extract_network(labels, pixel_size=0.1, subpixel=True)
    assert np.allclose(fitted.vertices[~on_outside(fitted)], [[1.05, 1.0]], atol=0.01)
    unmerged, _ = extract_network(labels, pixel_size=0.1, merge_distance=0)
    assert (~on_outside(unmerged)).sum() == 2
    assert (2, 3) in neighbour_pairs(unmerged, unmerged.cell_ids)


def test_one_pixel_gap_is_closed():
    labels = np.array([[1, 1, 1, 0, 2, 2, 2]] * 6)
    net, rep = extract_network(labels, pixel_size=1.0, min_piece_pixels=0)
    assert rep.repairs["gap_pixels_closed"] == 6
    assert not (rep.labels == 0).any()
    assert neighbour_pairs(net, net.cell_ids) == {(1, 2)}
    assert set(net.edge_outside.tolist()) == {Outside.INTERIOR, Outside.UNKNOWN}
    # Without gap closing the line is medium between the two cells.
    kept, _ = extract_network(labels, pixel_size=1.0, min_piece_pixels=0, close_gaps=False)
    assert neighbour_pairs(kept, kept.cell_ids) == set()
    assert kept.medium_edges.sum() == 2
    # A three-pixel gap is a 0-region, not a gap.
    wide = np.array([[1, 1, 1, 0, 0, 0, 2, 2, 2]] * 6)
    net, rep = extract_network(wide, pixel_size=1.0, min_piece_pixels=0)
    assert rep.repairs["gap_pixels_closed"] == 0
    assert net.medium_edges.sum() == 2


def test_watershed_lines_give_the_confluent_network():
    confluent = voronoi_labels((120, 140), 30, 5)
    edge = np.zeros(confluent.shape, dtype=bool)
    edge[:, 1:] |= confluent[:, 1:] != confluent[:, :-1]
    edge[1:, :] |= confluent[1:, :] != confluent[:-1, :]
    lined = np.where(edge, 0, confluent)
    a, _ = extract_network(confluent, pixel_size=1.0)
    b, b_rep = extract_network(lined, pixel_size=1.0)
    check_invariants(b, b_rep, lined, pixel_size=1.0, outline=False)
    assert b_rep.repairs["gap_pixels_closed"] >= edge.sum() - 2 * sum(edge.shape)
    assert set(b.cell_ids.tolist()) == set(a.cell_ids.tolist())
    # The same neighbours, except across near-four-fold junctions (edges < 4 px).
    pa, pb = pair_lengths(a, a.cell_ids), pair_lengths(b, b.cell_ids)
    assert all(pa[p] < 4 for p in set(pa) - set(pb))
    assert all(pb[p] < 4 for p in set(pb) - set(pa))
    assert len(set(pa) ^ set(pb)) <= 0.05 * len(pa)
    junctions = a.vertices[~on_outside(a)]
    d = junctions[:, None, :] - b.vertices[None]
    assert np.hypot(d[..., 0], d[..., 1]).min(axis=1).max() < 2.0


def test_non_contiguous_label_is_split():
    labels = np.kron([[5, 2], [3, 5]], np.ones((10, 10), dtype=int))
    net, rep = extract_network(labels, pixel_size=1.0)
    assert net.cell_ids.tolist() == [2, 3, 5, 6]
    assert rep.repairs["split"] == [{"label": 5, "new_id": 6, "pixels": 100}]
    # The diagonal contact of the two pieces is a four-fold vertex.
    inner = ~on_outside(net)
    assert vertex_degrees(net)[inner].tolist() == [4]


def test_tiny_cell_is_merged_into_the_longest_neighbour():
    labels = np.kron([[1, 2]], np.ones((30, 15), dtype=int))
    labels[14:16, 13:16] = 9  # 6 px: 6 sides against cell 1, 4 against cell 2
    net, rep = extract_network(labels, pixel_size=1.0)
    assert net.cell_ids.tolist() == [1, 2]
    assert rep.repairs["tiny_merged"] == [
        {"label": 9, "pixels": 6, "into": 1, "fragment": False}]
    # Cell 1 lost 4 px to the tiny cell and gets all 6 back; cell 2 lost 2 px.
    assert rep.pixel_areas.tolist() == [15 * 30 + 2, 15 * 30 - 2]
    # A speck alone in the medium is dropped; min_piece_pixels=0 keeps everything.
    specks = np.zeros((20, 20), dtype=int)
    specks[2:12, 2:12] = 1
    specks[15:17, 15:17] = 4
    net, rep = extract_network(specks, pixel_size=1.0)
    assert net.cell_ids.tolist() == [1]
    assert rep.repairs["tiny_dropped"] == [{"label": 4, "pixels": 4}]
    assert extract_network(specks, pixel_size=1.0, min_piece_pixels=0)[0].n_cells == 2


def test_holes():
    # A 0-hole inside one cell: the cell keeps its outer boundary.
    labels = np.kron([[1, 2]], np.ones((20, 20), dtype=int))
    labels[8:12, 5:9] = 0
    net, rep = extract_network(labels, pixel_size=0.5)
    assert rep.repairs["holes_filled"] == [
        {"cell_id": 1, "medium_pixels": 16, "enclosed_cells": [], "enclosed_pixels": 0}]
    assert np.allclose(cell_areas(net), [100.0, 100.0])
    assert not net.medium_edges.any()
    # A cell inside another cell becomes part of it.
    labels[8:12, 5:9] = 7
    net, rep = extract_network(labels, pixel_size=0.5)
    assert net.cell_ids.tolist() == [1, 2]
    assert rep.repairs["holes_filled"][0]["enclosed_cells"] == [7]
    # A 0-region enclosed by several cells is medium: a bounded outside face.
    labels = np.kron([[1, 2], [3, 4]], np.ones((10, 10), dtype=int))
    labels[8:12, 8:12] = 0
    net, rep = extract_network(labels, pixel_size=1.0)
    assert rep.repairs["holes_filled"] == []
    assert rep.repairs["medium_holes"] == 1
    # Each cell's stretch along the hole is an L: its corner is an outline vertex (the
    # outline follows the medium by default), so two medium edges per cell.
    assert net.medium_edges.sum() == 8
    assert net.n_vertices - net.n_edges + net.n_cells == 1 - 1
    check_invariants(net, rep, labels, pixel_size=1.0, outline=False)


def test_degenerate_cells():
    # Two cells on medium, each touching only the other: two junctions per cell. With an
    # outline tolerance too large to add outline vertices, each gets a third vertex on its
    # medium stretch; by default (1 px) the outline gives them their true corners.
    no_outline = 1e3  # px: the Douglas-Peucker outline adds no vertex
    labels = np.zeros((20, 30), dtype=int)
    labels[5:15, 5:15] = 1
    labels[5:15, 15:25] = 2
    net, rep = extract_network(labels, pixel_size=1.0, outline_tolerance=no_outline)
    assert net.cell_sizes.tolist() == [3, 3]
    assert rep.repairs["vertices_added"] == [
        {"cell_id": 1, "count": 1}, {"cell_id": 2, "count": 1}]
    assert net.medium_edges.sum() == 4
    exact, _ = extract_network(labels, pixel_size=1.0)
    assert exact.cell_sizes.tolist() == [4, 4] and np.allclose(cell_areas(exact), 100)
    # A lone cell on medium.
    lone = np.zeros((20, 20), dtype=int)
    lone[5:15, 5:15] = 3
    net, rep = extract_network(lone, pixel_size=1.0, outline_tolerance=no_outline)
    assert net.cell_sizes.tolist() == [3]
    assert rep.repairs["vertices_added"] == [{"cell_id": 3, "count": 3}]
    assert np.allclose(cell_areas(extract_network(lone, pixel_size=1.0)[0]), 100)
    # The whole image one cell: the four image corners.
    net, rep = extract_network(np.ones((7, 9), dtype=np.uint8), pixel_size=2.0)
    assert net.n_vertices == 4 and np.allclose(cell_areas(net), 7 * 9 * 4)
    assert rep.border_cells.tolist() == [True]
    # A cell squeezed between two others meets only two junctions: merged away.
    labels = np.kron([[1], [2]], np.ones((20, 40), dtype=int))
    labels[17:23, 15:25] = 5
    net, rep = extract_network(labels, pixel_size=1.0)
    assert net.cell_ids.tolist() == [1, 2]
    merged = rep.repairs["degenerate_merged"]
    assert merged == [{"cell_id": 5, "into": 1, "pixels": 60}]
    assert rep.repairs["passes"] == 2


def test_border_and_medium_edges_of_a_colony_cut_by_the_border():
    labels = np.zeros((30, 30), dtype=int)
    labels[:15, :15] = 1
    labels[:15, 15:25] = 2
    labels[15:22, :20] = 3
    net, rep = extract_network(labels, pixel_size=1.0)
    check_invariants(net, rep, labels, pixel_size=1.0, outline=False)
    kinds = net.edge_outside
    assert rep.border_edges.any() and (net.medium_edges & ~rep.border_edges).any()
    assert (kinds[rep.border_edges] == Outside.UNKNOWN).all()
    assert net.boundary.all()
    assert rep.border_cells.tolist() == [True, True, True]
    # Where the medium meets the image border there is a (degree-2) vertex.
    border_medium = np.isclose(net.vertices, [25.0, 0.0]).all(axis=1)
    assert border_medium.sum() == 1
    assert vertex_degrees(net)[border_medium].tolist() == [2]
    with_medium, with_medium_rep = extract_network(labels, pixel_size=1.0, border="medium")
    assert (with_medium.medium_edges == (kinds != Outside.INTERIOR)).all()
    assert (with_medium_rep.border_edges == rep.border_edges).all()


def test_label_ids_and_dtypes_are_kept():
    base = np.kron([[1, 2], [3, 3]], np.ones((6, 6), dtype=int))
    ref, _ = extract_network(base, pixel_size=1.0)
    for dtype in (np.uint8, np.int16, np.uint32, np.int64, np.uint64):
        net, rep = extract_network(base.astype(dtype), pixel_size=1.0)
        assert np.allclose(net.vertices, ref.vertices)
    big = np.where(base > 0, base * 10**12, 0)
    net, rep = extract_network(big, pixel_size=1.0)
    assert net.cell_ids.tolist() == [10**12, 2 * 10**12, 3 * 10**12]
    assert isinstance(net, CellNetwork) and net.length_unit == "um"
    assert rep.repairs["pixel_size"] == 1.0


def test_vertex_positions_are_pixel_corners():
    """Corner (r, c) sits at (x, y) = (c, r) * pixel_size: pixel centres at +0.5."""
    labels = np.zeros((10, 12), dtype=int)
    labels[2:7, 3:6] = 1
    labels[2:7, 6:10] = 2
    net, _ = extract_network(labels, pixel_size=0.5, outline_tolerance=0.1, merge_distance=0)
    assert {tuple(v) for v in (net.vertices / 0.5).tolist()} == {
        (3, 2), (6, 2), (10, 2), (10, 7), (6, 7), (3, 7)}
    assert np.allclose(cell_areas(net), [15 * 0.25, 20 * 0.25])


def test_thin_medium_channel_between_two_cells_stays_two_edges():
    """Without gap closing, a 1-px 0-channel between cells 1 and 2 ends at two junctions:
    both stretches along it join the same two vertices and each gets an extra vertex."""
    labels = np.kron([[1, 2]], np.ones((20, 10), dtype=int))
    labels[5:15, 10] = 0
    net, rep = extract_network(labels, pixel_size=1.0, close_gaps=False)
    check_invariants(net, rep, labels, pixel_size=1.0, outline=False)
    assert rep.repairs["parallel_edges_split"] == 2
    assert net.medium_edges.sum() >= 3
    assert rep.repairs["medium_holes"] == 1
    assert neighbour_pairs(net, net.cell_ids) == {(1, 2)}


# A noisy 17 x 18 image (found by a randomised search) whose cell 10 is a thin shape with
# a polygon that folds: the repairs go up the ladder to vertices at every boundary turn.
NOISY = [
    "661111333337770707",
    "661113323327777777",
    "661133333322777777",
    "061333033222777777",
    "663633373222277777",
    "634633332222227777",
    "033333332222212770",
    "333303322222222777",
    "333333122202222447",
    "333033222244474444",
    "330333444444444544",
    "303344444444344444",
    "333444447444444440",
    "334444446444444444",
    "355555555555555555",
    "545555555555515055",
    "555555155555556155",
]


def test_invalid_polygon_repairs():
    labels = np.array([[int(ch) for ch in row] for row in NOISY])
    net, rep = extract_network(labels, pixel_size=1.0, close_gaps=False, min_piece_pixels=0)
    check_invariants(net, rep, labels, pixel_size=1.0, area_per_crack=np.inf)
    actions = [e["action"] for e in rep.repairs["invalid_repaired"]]
    assert actions[0] == "vertices not merged"
    assert "merged" not in actions  # no cell was lost
    assert rep.repairs["passes"] > len(actions)  # one pass per repair
    assert rep.vertex_added.any()
    assert len(set(net.cell_ids.tolist())) == net.n_cells


def test_outline_tolerance_follows_a_curved_colony_edge():
    r, c = np.mgrid[0:80, 0:80]
    disk = (r - 40) ** 2 + (c - 40) ** 2 < 30**2
    labels = np.where(disk, 1 + (c > 40) + 2 * (r > 40), 0)
    # One chord per medium stretch (a tolerance too large for any outline vertex) against
    # the outline followed within 1 px (the default).
    plain, plain_rep = extract_network(labels, pixel_size=1.0, outline_tolerance=1e3)
    traced, traced_rep = extract_network(labels, pixel_size=1.0)
    check_invariants(traced, traced_rep, labels, pixel_size=1.0)
    assert plain.n_vertices == 5  # the centre and the 4 rim junctions
    err_plain = np.abs(cell_areas(plain) - plain_rep.pixel_areas)
    err_traced = np.abs(cell_areas(traced) - traced_rep.pixel_areas)
    assert err_traced.max() < 0.1 * err_plain.max()
    added = traced_rep.vertex_added
    assert added.sum() == traced_rep.repairs["outline_vertices"] > 10
    assert (vertex_degrees(traced)[added] == 2).all()
    assert traced.medium_edges.sum() == traced.n_edges - 4


def test_medium_edges_fit_the_inference():
    labels = np.zeros((30, 30), dtype=int)
    labels[5:25, 3:15] = 1
    labels[5:25, 15:27] = 2
    labels[:5, 3:27] = 3
    net, rep = extract_network(labels, pixel_size=0.5)
    medium = net.medium_edges
    # outside=None reads edge_outside; the same mask passed explicitly changes nothing.
    default = vertex_system(net)
    assert (default.medium == medium).all()
    assert (default.uncertain == net.uncertain).all() and net.uncertain.any()
    assert (vertex_system(net, outside=medium).medium == medium).all()
    border = rep.border_edges
    assert border.any() and not (medium & border).any()


def test_periodic_cell_spanning_the_box_is_an_error():
    stripes = np.kron([[1], [2]], np.ones((10, 20), dtype=int))
    with pytest.raises(InputError, match="wrap around the whole periodic box"):
        extract_network(stripes, pixel_size=1.0, periodic=True)
    net, _ = extract_network(stripes, pixel_size=1.0)  # fine as an open image
    assert net.n_cells == 2


# ------------------------------------------------------------------ input checks
@pytest.mark.parametrize(
    "labels, match",
    [
        (np.ones((4, 4)), "integers"),
        (np.ones((4, 4), dtype=bool), "integers"),
        (np.ones((2, 4, 4), dtype=int), "2-D"),
        (np.ones(5, dtype=int), "2-D"),
        (np.zeros((0, 3), dtype=int), "2-D"),
        (np.array([[1, -1], [2, 2]]), ">= 0"),
        (np.zeros((5, 5), dtype=int), "no cell"),
        ([["a", "b"]], "integers"),
        (np.array([[2**63, 1]], dtype=np.uint64), "int64"),
    ],
)
def test_bad_labels(labels, match):
    with pytest.raises(InputError, match=match):
        extract_network(labels, pixel_size=1.0)


@pytest.mark.parametrize("pixel_size", [0, -1.0, math.nan, math.inf, "1", None, True])
def test_bad_pixel_size(pixel_size):
    with pytest.raises(InputError, match="pixel_size"):
        extract_network(np.ones((4, 4), dtype=int), pixel_size=pixel_size)


@pytest.mark.parametrize(
    "options, match",
    [
        ({"border": "outside"}, "border"),
        ({"merge_distance": -1}, "merge_distance"),
        ({"min_piece_pixels": math.nan}, "min_piece_pixels"),
        ({"outline_tolerance": -0.5}, "outline_tolerance"),
        ({"periodic": 1}, "periodic"),
        ({"close_gaps": "yes"}, "close_gaps"),
        ({"length_unit": 1e-6}, "length_unit"),
        ({"min_piece_pixels": 100}, "no cell after removing"),
    ],
)
def test_bad_options(options, match):
    labels = np.kron([[1, 2]], np.ones((5, 5), dtype=int))
    with pytest.raises(InputError, match=match):
        extract_network(labels, pixel_size=1.0, **options)


def test_input_is_not_modified():
    labels = np.kron([[1, 0, 2]], np.ones((6, 1), dtype=int)).repeat(3, axis=1)
    before = labels.copy()
    extract_network(labels, pixel_size=1.0)
    assert (labels == before).all()


# ------------------------------------------------------------------ the report
REPAIR_KEYS = {  # docs/extract.md, "The report"
    "shape", "pixel_size", "length_unit", "periodic", "border", "merge_distance_px",
    "min_piece_pixels", "close_gaps", "outline_tolerance_px", "fit_arcs", "n_labels",
    "gap_pixels_closed",
    "tiny_merged", "tiny_dropped", "split", "holes_filled", "degenerate_merged",
    "invalid_repaired", "parallel_edges_split", "vertices_added", "outline_vertices",
    "raw_vertices", "vertices_merged", "medium_holes", "passes", "curved_edges",
    "subpixel", "area_tolerance", "junctions_refined", "junctions_kept", "misshapen_cells",
    "image", "ridge_points", "ridge_rejected", "ridge_fwhm_px", "ridge_arcs",
}


def colony_cut_by_the_border():
    """Three rectangular cells on medium, cut by the top and left image borders."""
    labels = np.zeros((30, 30), dtype=int)
    labels[:15, :15] = 1
    labels[:15, 15:25] = 2
    labels[15:22, :20] = 3
    return labels


def test_report_fields_have_the_documented_shapes_and_dtypes():
    labels = colony_cut_by_the_border()
    net, rep = extract_network(labels, pixel_size=0.5)
    assert net.metadata == {"source": "extract_network"}
    assert rep.labels.shape == labels.shape and rep.labels.dtype == np.int32
    assert rep.pixel_areas.shape == (net.n_cells,) and rep.pixel_areas.dtype == np.int64
    assert rep.border_cells.shape == (net.n_cells,) and rep.border_cells.dtype == bool
    assert rep.border_edges.shape == (net.n_edges,) and rep.border_edges.dtype == bool
    assert rep.vertex_added.shape == (net.n_vertices,) and rep.vertex_added.dtype == bool
    assert rep.vertex_shift.shape == (net.n_vertices, 2) and rep.vertex_shift.dtype == float
    assert rep.area_mismatch.shape == (net.n_cells,) and rep.area_mismatch.dtype == float
    assert rep.misshapen.shape == (net.n_cells,) and rep.misshapen.dtype == bool
    assert set(rep.repairs) == REPAIR_KEYS
    assert json.loads(json.dumps(rep.repairs)) == rep.repairs  # plain JSON values only
    with pytest.raises(dataclasses.FrozenInstanceError):
        rep.labels = None
    check_invariants(net, rep, labels, pixel_size=0.5, outline=False)


@pytest.mark.parametrize("border", ["unknown", "medium"])
def test_border_edges_are_the_image_border_outside(border):
    labels = colony_cut_by_the_border()
    net, rep = extract_network(labels, pixel_size=1.0, border=border)
    outer = (net.edge_cells == -1).any(axis=1)
    ends = net.vertices[net.edges]  # (E, 2 ends, 2)
    on_side = [(ends[:, :, axis] == at).all(axis=1) for axis in (0, 1) for at in (0, 30)]
    assert (rep.border_edges == np.any(on_side, axis=0)).all()
    assert rep.border_edges[on_side[0]].any() and rep.border_edges[on_side[2]].any()
    if border == "unknown":
        assert (rep.border_edges == (net.edge_outside == Outside.UNKNOWN)).all()
        assert (net.medium_edges == (outer & ~rep.border_edges)).all()
        assert net.uncertain.all()
    else:
        assert (net.medium_edges == outer).all() and not net.uncertain.any()
    assert rep.border_cells.all() and net.medium_edges.any()


def test_report_labels_are_the_network_rasterised():
    """Axis-aligned cells are exact polygons, so the report's labels (cell index + 1) are
    what raster.label_image gives back for the network, and count the pixel areas."""
    labels = np.kron([[4, 0, 9], [2, 2, 7]], np.ones((6, 8), dtype=int))
    net, rep = extract_network(labels, pixel_size=0.25, merge_distance=0)
    assert net.cell_ids.tolist() == [2, 4, 7, 9]
    back = label_image(net, pixel_size=0.25, shape=labels.shape)
    assert (back == rep.labels).all()
    assert (np.bincount(back.ravel(), minlength=net.n_cells + 1)[1:] == rep.pixel_areas).all()
    assert np.allclose(cell_areas(net) / 0.25**2, rep.pixel_areas)
    # Row c of a cell table is label c + 1, whatever the input ids.
    assert (net.cell_ids[rep.labels[labels > 0] - 1] == labels[labels > 0]).all()


def test_every_repair_of_one_image_is_reported():
    labels = np.zeros((40, 60), dtype=int)
    labels[5:35, 5:25] = 1
    labels[5:35, 26:50] = 2  # a 1-px 0-line at col 25: a gap
    labels[10:14, 10:14] = 0  # a hole in cell 1
    labels[20:25, 30:35] = 3  # the first piece of label 3
    labels[28:33, 40:45] = 3  # its second piece: split
    labels[2, 55] = 8  # a speck alone in the medium: dropped
    labels[30:32, 10:12] = 6  # a tiny piece inside cell 1: merged
    net, rep = extract_network(labels, pixel_size=1.0)
    repairs = rep.repairs
    assert repairs["gap_pixels_closed"] == 30
    assert repairs["tiny_dropped"] == [{"label": 8, "pixels": 1}]
    assert repairs["tiny_merged"] == [{"label": 6, "pixels": 4, "into": 1, "fragment": False}]
    assert repairs["split"] == [{"label": 3, "new_id": 9, "pixels": 25}]
    filled = {e["cell_id"]: e for e in repairs["holes_filled"]}
    assert filled[1]["medium_pixels"] == 16
    assert set(filled[2]["enclosed_cells"]) == {3, 9}
    assert net.cell_ids.tolist() == [1, 2]
    # The gap column ties between the two cells and goes to the smaller label.
    assert rep.pixel_areas.tolist() == [30 * 20 + 30, 30 * 24]
