"""Rasterisation: label images against exact geometry and reference rasterisers, the pixel
convention, grids of points, stacks, and input checks."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.path import Path

from tfminfer import CellNetwork, InputError, spv
from tfminfer.network import cell_areas, cell_centroids, cell_perimeters, cell_polygons
from tfminfer.raster import (
    MAX_PIXELS,
    cells_on_grid,
    label_image,
    label_stack,
    physical_to_pixel,
    pixel_to_physical,
)


# ------------------------------------------------------------------------- tissues
@pytest.fixture(scope="module")
def small_tissue():
    """36 relaxed SPV cells in a 6 x 6 periodic box, for the slow reference rasterisers."""
    state = spv.init(36, spv.Params(), rng=3)
    return spv.to_network(spv.run(state, spv.Params(v0=0), 200))


@pytest.fixture(scope="module")
def hexagons():
    positions, box = spv.hexagonal_lattice(8, 8)
    return spv.to_network(spv.from_positions(positions, box))


def open_patch(net):
    """The cells of a periodic network that do not cross the box, as an open network."""
    v, off, cv = net.vertices, net.cell_offsets, net.cell_vertices
    poly = cell_polygons(net)
    keep = [
        c for c in range(net.n_cells)
        if np.allclose(poly[off[c]:off[c + 1]], v[cv[off[c]:off[c + 1]]], rtol=0, atol=1e-12)
    ]
    sizes = np.diff(off)[keep]
    corners = np.concatenate([cv[off[c]:off[c + 1]] for c in keep])
    return CellNetwork.from_polygons(v, np.r_[0, np.cumsum(sizes)], corners), keep


def square_grid(nx, ny, *, periodic):
    """Unit squares with integer corners; cell i + nx j covers [i, i+1) x [j, j+1)."""
    if periodic:
        vid = lambda i, j: (i % nx) + nx * (j % ny)  # noqa: E731
        vertices = [(i, j) for j in range(ny) for i in range(nx)]
    else:
        vid = lambda i, j: i + (nx + 1) * j  # noqa: E731
        vertices = [(i, j) for j in range(ny + 1) for i in range(nx + 1)]
    cells = [
        [vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)]
        for j in range(ny) for i in range(nx)
    ]
    return CellNetwork.from_polygons(
        np.array(vertices, float), np.arange(nx * ny + 1) * 4, np.ravel(cells),
        box=(nx, ny) if periodic else None,
    )


# ------------------------------------------------------------- reference rasterisers
def pixel_centres(shape, pixel_size, origin):
    rows, cols = np.indices(shape)
    return pixel_to_physical(rows, cols, pixel_size=pixel_size, origin=origin)


def polygon_images(net):
    """(cell, polygon) for every cell and, if periodic, its 8 neighbouring images."""
    poly, off = cell_polygons(net), net.cell_offsets
    shifts = [(0.0, 0.0)]
    if net.box is not None:
        lx, ly = net.box
        shifts = [(i * lx, j * ly) for i in (-1, 0, 1) for j in (-1, 0, 1)]
    for c in range(net.n_cells):
        for s in shifts:
            yield c, poly[off[c]:off[c + 1]] + s


def in_box(net, x, y):
    if net.box is None:
        return np.ones(x.shape, dtype=bool)
    return (x >= 0) & (x < net.box[0]) & (y >= 0) & (y < net.box[1])


def reference_parity(net, pixel_size, shape, origin=(0.0, 0.0)):
    """Plain-numpy per-polygon scanline rule: labels and number of cells claiming each pixel.

    A centre is inside a polygon when an odd number of its sides have
    ``ylo <= y < yhi`` and cross ``y`` at ``x_cross <= x`` (the half-open rule).
    """
    x, y = pixel_centres(shape, pixel_size, origin)
    labels = np.zeros(shape, dtype=np.int64)
    hits = np.zeros(shape, dtype=np.int64)
    for c, p in polygon_images(net):
        q = np.roll(p, -1, axis=0)
        odd = np.zeros(shape, dtype=bool)
        for (x0, y0), (x1, y1) in zip(p, q, strict=True):
            if y0 == y1:
                continue
            if y0 > y1:
                x0, y0, x1, y1 = x1, y1, x0, y0
            crosses = (y >= y0) & (y < y1)
            xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
            odd ^= crosses & (xc <= x)
        labels[odd] = c + 1
        hits += odd
    outside = ~in_box(net, x, y)
    labels[outside] = 0
    hits[outside] = 0
    return labels, hits


def reference_matplotlib(net, pixel_size, shape, origin=(0.0, 0.0)):
    """matplotlib point-in-polygon at pixel centres, and each centre's distance to the edges."""
    x, y = pixel_centres(shape, pixel_size, origin)
    points = np.column_stack([x.ravel(), y.ravel()])
    labels = np.zeros(points.shape[0], dtype=np.int64)
    distance = np.full(points.shape[0], np.inf)
    for c, p in polygon_images(net):
        labels[Path(p).contains_points(points)] = c + 1
        q = np.roll(p, -1, axis=0)
        for a, b in zip(p, q, strict=True):
            ab = b - a
            s = np.clip((points - a) @ ab / (ab @ ab), 0.0, 1.0)
            d = np.hypot(*(points - a - s[:, None] * ab).T)
            np.minimum(distance, d, out=distance)
    labels[~in_box(net, x, y).ravel()] = 0
    return labels.reshape(shape), distance.reshape(shape)


# ---------------------------------------------------------------- pixel convention
def test_pixel_physical_convention_and_round_trip():
    x, y = pixel_to_physical([0, 2], [0, 3], pixel_size=0.5, origin=(10.0, -1.0))
    np.testing.assert_allclose(x, [10.25, 11.75])  # x from the column
    np.testing.assert_allclose(y, [-0.75, 0.25])  # y grows downward with the row
    rows, cols = physical_to_pixel(x, y, pixel_size=0.5, origin=(10.0, -1.0))
    np.testing.assert_allclose(rows, [0, 2])
    np.testing.assert_allclose(cols, [0, 3])
    # np.rint of the fractional position is the pixel that contains the point.
    r, c = physical_to_pixel(10.99, 0.01, pixel_size=0.5, origin=(10.0, -1.0))
    assert (int(np.rint(r)), int(np.rint(c))) == (2, 1)


# ------------------------------------------------------------------ label images
def test_hexagon_pixel_areas(hexagons):
    # Error bound: a pixel is miscounted only if its square straddles the boundary, so
    # |count * h^2 - A| <= (band of half-width h/sqrt(2) around the perimeter) ~ sqrt(2) P h;
    # we require P h. The lattice box (8.60 x 7.44) is not a multiple of h here.
    h = 0.05
    labels = label_image(hexagons, pixel_size=h)
    assert labels.shape == (math.ceil(7.4448 / h), math.ceil(8.5966 / h))
    assert labels.dtype == np.uint16
    counts = np.bincount(labels.ravel(), minlength=hexagons.n_cells + 1)
    assert counts[0] == 0  # the last row and column centres still lie inside the box
    err = np.abs(counts[1:] * h**2 - cell_areas(hexagons))
    assert np.all(err <= cell_perimeters(hexagons) * h)


def test_spv_pixel_areas_and_confluence(spv_tissue):
    net = spv_tissue
    h = 0.05  # L = 20 = 400 h
    labels = label_image(net, pixel_size=h)
    assert labels.shape == (400, 400)
    counts = np.bincount(labels.ravel(), minlength=net.n_cells + 1)
    # Confluent: every pixel centre in the box belongs to exactly one cell, so none is 0
    # and the pixel areas add up to the box exactly.
    assert counts[0] == 0
    assert counts.sum() * h**2 == pytest.approx(400.0, rel=1e-12)
    err = np.abs(counts[1:] * h**2 - cell_areas(net))
    assert np.all(err <= cell_perimeters(net) * h)  # bound as in test_hexagon_pixel_areas


def test_pixel_at_centroid_is_its_cell(spv_tissue, hexagons):
    for net, h in ((spv_tissue, 0.05), (hexagons, 0.04)):  # Voronoi cells are convex
        labels = label_image(net, pixel_size=h)
        rows, cols = physical_to_pixel(*cell_centroids(net).T, pixel_size=h)
        r, c = np.rint(rows).astype(int), np.rint(cols).astype(int)
        np.testing.assert_array_equal(labels[r, c], np.arange(net.n_cells) + 1)


def test_matches_matplotlib_and_parity_references(small_tissue):
    net = small_tissue
    h = 6.0 / 87.3  # not a divisor of L: the last row and column lie beyond the box
    labels = label_image(net, pixel_size=h)
    assert labels.shape == (88, 88)
    truth, distance = reference_matplotlib(net, h, labels.shape)
    parity, hits = reference_parity(net, h, labels.shape)
    clear = distance > 1e-9  # centres on (or within rounding of) an edge may go either way
    assert clear.mean() > 0.99
    np.testing.assert_array_equal(labels[clear], truth[clear])
    np.testing.assert_array_equal(labels[clear], parity[clear])
    assert np.all(hits[clear][truth[clear] > 0] == 1)
    assert np.all(labels[-1, :] == 0) and np.all(labels[:, -1] == 0)
    assert np.all(labels[:-1, :-1] > 0)


def test_open_network_matches_references(small_tissue):
    net, keep = open_patch(small_tissue)
    assert 0 < net.n_cells < small_tissue.n_cells and net.boundary.any()
    h, origin = 0.07, (-0.31, 0.123)
    labels = label_image(net, pixel_size=h, origin=origin)
    top_right = net.vertices[net.cell_vertices].max(axis=0)
    rows, cols = (top_right - [origin[0], origin[1]])[::-1] / h
    assert labels.shape == (math.ceil(rows), math.ceil(cols))
    truth, distance = reference_matplotlib(net, h, labels.shape, origin)
    parity, _ = reference_parity(net, h, labels.shape, origin)
    clear = distance > 1e-9
    np.testing.assert_array_equal(labels[clear], truth[clear])
    # Same vertices and the same half-open rule: pixel for pixel (random vertices put no
    # centre within rounding of an edge).
    np.testing.assert_array_equal(labels, parity)
    assert (labels == 0).any() and set(np.unique(labels)) == set(range(net.n_cells + 1))


@pytest.mark.parametrize("periodic", [False, True])
def test_centres_exactly_on_edges_and_vertices_go_to_one_cell(periodic):
    # Unit squares, pixel centres on a 0.25 lattice through every edge and vertex. The
    # half-open rule gives cell (i, j) exactly the centres in [i, i+1) x [j, j+1): 16 each.
    net = square_grid(3, 3, periodic=periodic)
    h, origin = 0.25, (-0.125, -0.125)
    shape = (12, 12) if periodic else (14, 14)  # open: one row/column beyond x, y = 3
    labels = label_image(net, pixel_size=h, origin=origin, shape=shape)
    counts = np.bincount(labels.ravel(), minlength=10)
    np.testing.assert_array_equal(counts[1:], 16)
    x, y = pixel_centres(shape, h, origin)
    expected = np.where((x < 3) & (y < 3), 1 + np.floor(x) + 3 * np.floor(y), 0)
    np.testing.assert_array_equal(labels, expected)
    parity, hits = reference_parity(net, h, shape, origin)
    np.testing.assert_array_equal(labels, parity)
    assert hits.max() == 1


def test_vertex_ties_follow_the_half_open_rule():
    # Four triangles around (1, 1) in the square [0, 2]^2: the diagonals run through pixel
    # centres and the centre vertex is one, so ties at a vertex and along slanted edges
    # decide. The centre goes to the cell that holds (1 + e, 1 + e^2): the right triangle.
    vertices = np.array([[0, 0], [2, 0], [2, 2], [0, 2], [1, 1]], float)
    net = CellNetwork.from_polygons(vertices, [0, 3, 6, 9, 12], [0, 1, 4, 1, 2, 4, 2, 3, 4,
                                                                 3, 0, 4])
    h, origin, shape = 0.25, (-0.125, -0.125), (9, 9)
    labels = label_image(net, pixel_size=h, origin=origin, shape=shape)
    parity, hits = reference_parity(net, h, shape, origin)
    np.testing.assert_array_equal(labels, parity)
    assert hits.max() == 1
    assert labels[4, 4] == 2  # the pixel centred on the vertex (1, 1)
    # The documented rule, independently: matplotlib at the centres nudged by (e, e^2).
    x, y = pixel_centres(shape, h, origin)
    e = 1e-4
    nudged = np.column_stack([x.ravel() + e, y.ravel() + e**2])
    expected = np.zeros(nudged.shape[0], dtype=np.int64)
    for c, p in polygon_images(net):
        expected[Path(p).contains_points(nudged)] = c + 1
    np.testing.assert_array_equal(labels.ravel(), expected)


@settings(max_examples=15, deadline=None)
@given(m=st.integers(min_value=24, max_value=90), shift=st.floats(-0.5, 0.5))
def test_periodic_confluence_for_any_divisor(small_tissue, m, shift):
    # Any pixel_size = L / m tiles the box: no gaps, the areas add up to L^2. A shifted
    # origin leaves exactly the pixels with centres outside the box unlabelled.
    h = 6.0 / m
    labels = label_image(small_tissue, pixel_size=h)
    assert labels.shape == (m, m) and labels.min() > 0
    shifted = label_image(small_tissue, pixel_size=h, origin=(shift * h, 0.0))
    x, _ = pixel_centres(shifted.shape, h, (shift * h, 0.0))
    np.testing.assert_array_equal(shifted == 0, x >= 6.0)


def test_uint32_beyond_65535_cells():
    net = square_grid(257, 256, periodic=False)
    labels = label_image(net, pixel_size=0.25)
    assert labels.dtype == np.uint32 and labels.shape == (1024, 1028)
    assert labels.max() == 257 * 256
    np.testing.assert_array_equal(np.bincount(labels.ravel())[1:], 16)


@pytest.mark.parametrize("bad", [0.0, -0.1, float("nan"), float("inf"), "0.1x", None])
def test_bad_pixel_size(hexagons, bad):
    with pytest.raises(InputError, match="pixel_size must be a positive"):
        label_image(hexagons, pixel_size=bad)


def test_too_coarse_pixel_size(hexagons):
    # Unit-area cells: diameter sqrt(4 / pi) = 1.128, so at most 0.2821 per pixel.
    label_image(hexagons, pixel_size=0.282)
    with pytest.raises(InputError, match=r"pixel_size=0.3 gives 3.76 px per cell diameter.*"
                                         r"at least 4: use pixel_size <= 0.2821"):
        label_image(hexagons, pixel_size=0.3)


def test_too_large_image_and_bad_grid(hexagons):
    with pytest.raises(InputError, match=r"more than the 268435456 \(2\*\*28\)"):
        label_image(hexagons, pixel_size=8.6 / 2**15, shape=(2**15, 2**14 + 1))
    assert MAX_PIXELS == 2**28
    with pytest.raises(InputError, match="more than the"):
        label_image(hexagons, pixel_size=1e-4)  # default shape 74 449 x 85 966
    with pytest.raises(InputError, match="shape must be two positive integers"):
        label_image(hexagons, pixel_size=0.1, shape=(10, 0))
    with pytest.raises(InputError, match="origin must be two finite numbers"):
        label_image(hexagons, pixel_size=0.1, origin=(0.0, np.nan))
    with pytest.raises(InputError, match="network must be a tfminfer.network.CellNetwork"):
        label_image(np.zeros((3, 2)), pixel_size=0.1)


def test_cells_on_grid_is_label_image_minus_one_at_any_spacing(small_tissue):
    h, origin = 0.05, (0.3, -0.2)
    labels = label_image(small_tissue, pixel_size=h, shape=(130, 110), origin=origin)
    fine = cells_on_grid(small_tissue, spacing=h, shape=(130, 110), origin=origin)
    assert fine.dtype == np.int64
    np.testing.assert_array_equal(fine, labels.astype(np.int64) - 1)
    # Far below label_image's minimum resolution (TFM elements of about one cell): the
    # same rule at the grid points, -1 outside the box.
    coarse = cells_on_grid(small_tissue, spacing=0.9, shape=(8, 8))
    truth, distance = reference_matplotlib(small_tissue, 0.9, (8, 8))
    assert (distance > 1e-9).all()  # no point within rounding of an edge
    np.testing.assert_array_equal(coarse, truth - 1)
    assert (coarse[-1] == -1).all() and (coarse[:-1, :-1] >= 0).all()
    with pytest.raises(InputError, match="spacing must be a positive"):
        cells_on_grid(small_tissue, spacing=0.0, shape=(8, 8))


# ------------------------------------------------------------------------- stacks
@pytest.fixture(scope="module")
def trajectory(spv_state):
    params = spv.Params(v0=0.3)
    state = spv_state
    nets = [spv.to_network(state)]
    for _ in range(2):
        state = spv.run(state, params, 50)
        nets.append(spv.to_network(state))
    return nets


def test_label_stack(trajectory):
    stack = label_stack(trajectory, pixel_size=0.05)
    assert stack.shape == (3, 400, 400) and stack.dtype == np.uint16
    for k, net in enumerate(trajectory):
        np.testing.assert_array_equal(stack[k], label_image(net, pixel_size=0.05))
    assert (stack[0] != stack[2]).any()  # the cells moved


def test_label_stack_open_frames_share_the_grid(small_tissue):
    patch, _ = open_patch(small_tissue)
    moved = CellNetwork.from_polygons(patch.vertices + [1.0, 0.5], patch.cell_offsets,
                                      patch.cell_vertices)
    stack = label_stack([patch, moved], pixel_size=0.1)
    hi = moved.vertices[moved.cell_vertices].max(axis=0)
    assert stack.shape[1:] == (math.ceil(hi[1] / 0.1), math.ceil(hi[0] / 0.1))
    np.testing.assert_array_equal(stack[0], label_image(patch, pixel_size=0.1,
                                                        shape=stack.shape[1:]))


def test_label_stack_bad_input(trajectory, hexagons):
    with pytest.raises(InputError, match="open or all periodic with one box"):
        label_stack([trajectory[0], hexagons], pixel_size=0.05)
    with pytest.raises(InputError, match="networks is empty"):
        label_stack([], pixel_size=0.05)
    with pytest.raises(InputError, match="must be a sequence"):
        label_stack(hexagons, pixel_size=0.05)
