"""Sub-pixel junctions of ``extract_network(subpixel=True)`` (``tfminfer._junctions``) and the
cell-area mismatch flag, against label images drawn from known geometry.

Tolerances. A pixel-corner junction lies within 1/sqrt(2) px of the true one (uniformly
placed: RMS ~0.41 px, more after vertex merging). The refined junction is where the chords
of its edges best fit their crack midpoints; a digital straight line fitted over ``n`` px
places itself within ~0.2 px (10 px) to ~0.1 px (30 px) of the true line (the midpoints'
errors are a sawtooth of the line's phase), and three such lines meet within about as much.
Measured: three straight half-planes with 30 px edges RMS 0.09 px (max 0.20 over 50
junctions); an SPV tissue at ~22 px per cell diameter (10 px edges) RMS 0.23 px against 0.47
at the pixel corners. The tests allow about 1.5 times the measured figures.
"""

import numpy as np
import pytest

from tests.test_extract import check_invariants, on_outside, vertex_degrees
from tfminfer import InputError, spv
from tfminfer import _junctions as junctions
from tfminfer._junctions import MAX_SHIFT
from tfminfer.extract import extract_network
from tfminfer.network import cell_areas, minimum_image
from tfminfer.raster import label_image


def three_sectors(point, angles, n=60):
    """Labels 1-3: the sectors around ``point`` (x, y) [px] between the boundary rays at
    ``angles`` (radians, increasing), sampled at the pixel centres."""
    yy, xx = np.mgrid[0:n, 0:n] + 0.5
    phi = np.mod(np.arctan2(yy - point[1], xx - point[0]) - angles[0], 2 * np.pi)
    rel = np.mod(np.asarray(angles) - angles[0], 2 * np.pi)
    return 1 + (phi >= rel[1]).astype(int) + (phi >= rel[2]).astype(int)


def inner_junction(net, n):
    """The one vertex of degree 3 away from the image border [px]."""
    inner = (vertex_degrees(net) == 3) & ~on_outside(net)
    assert inner.sum() == 1
    return net.vertices[inner][0]


def nearest_distances(truth, net, h):
    """Distance [px] of every true vertex to the nearest extracted vertex."""
    d = minimum_image(truth.vertices[:, None, :] - net.vertices[None], truth.box)
    return np.hypot(d[..., 0], d[..., 1]).min(axis=1) / h


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


@pytest.fixture(scope="module")
def tissue():
    """100 relaxed SPV cells in a 10 x 10 periodic box (as in test_extract)."""
    return spv.to_network(spv.run(spv.init(100, spv.Params(), rng=1), spv.Params(v0=0), 300))


H = 0.05  # 20 px per unit length, ~22 px per cell diameter


# --------------------------------------------------------------- analytic cases
def test_three_straight_boundaries_meet_at_the_true_point():
    """Three half-planes meeting at a random non-lattice point, at random angles: the
    junction is found within 0.15 px RMS (measured 0.09), 0.35 px at most (0.20), where
    the pixel corner is 0.45 px RMS away."""
    rng = np.random.default_rng(12)
    before, after = [], []
    for _ in range(25):
        point = 30 + rng.uniform(-0.5, 0.5, 2)
        angles = rng.uniform(0, 2 * np.pi) + np.array([0, 2, 4]) * np.pi / 3
        angles = angles + rng.uniform(-0.3, 0.3, 3)
        labels = three_sectors(point, angles)
        for subpixel, out in ((False, before), (True, after)):
            net, rep = extract_network(labels, pixel_size=1.0, subpixel=subpixel)
            out.append(np.hypot(*(inner_junction(net, 60) - point)))
        check_invariants(net, rep, labels, pixel_size=1.0, outline=False)
        assert rep.repairs["subpixel"] and rep.repairs["junctions_refined"] >= 1
    assert rms(after) <= 0.15 and max(after) <= 0.35
    assert rms(before) >= 0.3 and rms(after) <= 0.4 * rms(before)


def test_lattice_junctions_stay_exact():
    """Boundaries along pixel sides meet at a pixel corner: the fit leaves it there (to
    rounding), and the report's shift is zero."""
    labels = np.kron([[1, 2], [3, 3]], np.ones((8, 8), dtype=int))
    net, rep = extract_network(labels, subpixel=True, pixel_size=0.5)
    plain, _ = extract_network(labels, pixel_size=0.5, subpixel=False)
    assert np.allclose(net.vertices, plain.vertices, atol=1e-9)
    assert np.allclose(rep.vertex_shift, 0, atol=1e-9)


def test_shift_is_reported_in_length_units():
    rng = np.random.default_rng(3)
    point = 30 + rng.uniform(-0.5, 0.5, 2)
    labels = three_sectors(point, np.array([0.3, 2.4, 4.3]))
    net, rep = extract_network(labels, subpixel=True, pixel_size=0.25)
    plain, plain_rep = extract_network(labels, pixel_size=0.25, subpixel=False)
    assert np.allclose(net.vertices - rep.vertex_shift, plain.vertices)
    assert np.allclose(plain_rep.vertex_shift, 0) and not plain_rep.repairs["subpixel"]
    moved = np.hypot(*rep.vertex_shift.T) > 0
    assert moved.sum() == rep.repairs["junctions_refined"] >= 1
    assert (np.hypot(*rep.vertex_shift.T) <= MAX_SHIFT * 0.25 + 1e-12).all()
    assert not (moved & rep.vertex_added).any()


# ------------------------------------------------------------- the border
def test_border_vertices_move_along_the_border():
    """A straight boundary at a slant meets the top image border at x0 (not a pixel
    corner): its border vertex moves along the border to within 0.25 px of x0 (the line
    fitted over ~30 px, measured 0.05-0.15) and stays exactly on it; image corners stay."""
    rng = np.random.default_rng(5)
    yy, xx = np.mgrid[0:40, 0:50] + 0.5
    errors_before, errors_after = [], []
    for _ in range(10):
        x0, slope = rng.uniform(20, 30), rng.uniform(-0.6, 0.6)
        labels = np.where(xx < x0 + slope * yy, 1, 2)
        for subpixel, errors in ((False, errors_before), (True, errors_after)):
            net, rep = extract_network(labels, pixel_size=1.0, subpixel=subpixel)
            v = net.vertices
            top = np.flatnonzero((v[:, 1] == 0) & (v[:, 0] > 0) & (v[:, 0] < 50))
            assert top.size == 1
            errors.append(abs(v[top[0], 0] - x0))
            corners = np.isin(v[:, 0], (0, 50)) & np.isin(v[:, 1], (0, 40))
            assert corners.sum() == 4 and not rep.vertex_shift[corners].any()
        check_invariants(net, rep, labels, pixel_size=1.0)  # border edges on the border
    assert max(errors_after) <= 0.25 and rms(errors_after) <= 0.5 * rms(errors_before)


def test_cropped_tissue_keeps_border_vertices_on_the_border(tissue):
    labels = label_image(tissue, pixel_size=H, shape=(150, 160), origin=(1.3, 2.1))
    net, rep = extract_network(labels, subpixel=True, pixel_size=H)
    check_invariants(net, rep, labels, pixel_size=H)  # includes: border edges on one side
    v = net.vertices / H
    moved = (rep.vertex_shift != 0).any(axis=1)
    on_side = np.isin(v[:, 0], (0, 160)) | np.isin(v[:, 1], (0, 150))
    assert (moved & on_side).any()
    plain, _ = extract_network(labels, pixel_size=H, subpixel=False)
    was_on_side = np.isin(plain.vertices[:, 0] / H, (0, 160)) | np.isin(
        plain.vertices[:, 1] / H, (0, 150))
    assert (was_on_side == on_side).all()


# ------------------------------------------------------------- SPV tissues
def test_spv_junctions_to_a_fraction_of_a_pixel(tissue):
    """At ~22 px per cell diameter: RMS 0.23 px (0.35 allowed) against 0.47 at the pixel
    corners; all within 1.2 px."""
    labels = label_image(tissue, pixel_size=H)
    net, rep = extract_network(labels, subpixel=True, pixel_size=H, periodic=True,
                               length_unit="sim")
    plain, _ = extract_network(labels, pixel_size=H, periodic=True, length_unit="sim",
                               subpixel=False)
    check_invariants(net, rep, labels, pixel_size=H, periodic=True)
    after, before = nearest_distances(tissue, net, H), nearest_distances(tissue, plain, H)
    assert rms(after) <= 0.35 and rms(before) >= 0.4 and rms(after) <= 0.6 * rms(before)
    assert after.max() <= 1.2
    assert rep.repairs["junctions_refined"] >= 0.95 * (~rep.vertex_added).sum()


def test_periodic_image_shifted_across_its_seams(tissue):
    """Rolling a periodic image by whole pixels moves every refined vertex by as much."""
    labels = label_image(tissue, pixel_size=H)
    net, _ = extract_network(labels, subpixel=True, pixel_size=H, periodic=True, length_unit="sim")
    roll = (37, 91)  # rows, cols
    rolled, _ = extract_network(np.roll(labels, roll, axis=(0, 1)), subpixel=True, pixel_size=H,
                                periodic=True, length_unit="sim")
    expected = np.mod(net.vertices + np.array(roll[::-1]) * H, tissue.box)
    d = minimum_image(expected[:, None, :] - rolled.vertices[None], tissue.box)
    assert rolled.n_vertices == net.n_vertices
    assert np.hypot(d[..., 0], d[..., 1]).min(axis=1).max() <= 1e-9


# ------------------------------------------------------------- degenerate cases
def test_two_cells_and_a_lone_cell():
    two = np.kron([[1, 2]], np.ones((12, 10), dtype=int))
    net, rep = extract_network(two, subpixel=True, pixel_size=1.0)
    check_invariants(net, rep, two, pixel_size=1.0)
    assert np.allclose(cell_areas(net), 120)
    lone = np.zeros((20, 20), dtype=int)
    lone[5:15, 4:16] = 3
    net, rep = extract_network(lone, subpixel=True, pixel_size=1.0)
    assert not rep.vertex_shift.any() and rep.repairs["junctions_refined"] == 0


def test_ill_conditioned_junction_keeps_its_corner():
    """Two 2-px thin cells under a wide one, on medium: each junction on the short 2-px
    edge between them sees only two collinear lines (the short edge's two points pull
    too little), so it keeps its pixel corner exactly."""
    labels = np.zeros((20, 30), dtype=int)
    labels[:10] = 1
    labels[10:12, :15] = 2
    labels[10:12, 15:] = 3
    net, rep = extract_network(labels, subpixel=True, pixel_size=1.0, merge_distance=0)
    check_invariants(net, rep, labels, pixel_size=1.0, outline=False)
    junctions = np.isclose(net.vertices[:, 0], 15) & np.isin(net.vertices[:, 1], (10, 12))
    assert junctions.sum() == 2
    assert not rep.vertex_shift[junctions].any()
    assert rep.repairs["junctions_kept"] >= 2


def test_very_short_edges_stay_valid():
    """Voronoi images with many junctions a pixel or two apart: every network is valid
    (simple, positive cells: check_invariants) and no vertex moves more than MAX_SHIFT."""
    from tests.test_extract import voronoi_labels

    for seed in range(6):
        labels = voronoi_labels((50, 60), 60, seed)
        net, rep = extract_network(labels, subpixel=True, pixel_size=1.0, merge_distance=0,
                                   min_piece_pixels=4)
        check_invariants(net, rep, labels, pixel_size=1.0, area_per_crack=np.inf)
        assert (np.hypot(*rep.vertex_shift.T) <= MAX_SHIFT + 1e-12).all()


def test_subpixel_must_be_a_flag():
    with pytest.raises(InputError, match="subpixel"):
        extract_network(np.ones((8, 8), dtype=int), pixel_size=1.0, subpixel="yes")


# ------------------------------------------------------------- area mismatch
def half_disk_on_a_block(radius=15):
    """Cell 2: a half disk of ``radius`` px on medium, standing on cell 1, which fills the
    bottom of the image (a rectangle whose corners are vertices: image corners and the
    points where the medium meets the border)."""
    n = 2 * radius + 20
    yy, xx = np.mgrid[0:n, 0:n] + 0.5
    c = n / 2
    labels = np.zeros((n, n), dtype=int)
    labels[((xx - c) ** 2 + (yy - c) ** 2 < radius**2) & (yy < c)] = 2
    labels[yy >= c] = 1
    return labels


def test_area_mismatch_flags_a_cell_drawn_as_a_chord():
    """Without outline vertices the half disk is a triangle (two junctions and the
    outline point farthest from their chord): area R**2 for pi R**2 / 2 pixels, a
    mismatch of 2 / pi - 1 = -36 %. With arcs (or outline vertices) it is the half disk."""
    labels = half_disk_on_a_block()
    net, rep = extract_network(labels, pixel_size=0.5, outline_tolerance=1e3)
    expected = cell_areas(net) / 0.25 / rep.pixel_areas - 1
    assert np.allclose(rep.area_mismatch, expected)
    disk = net.cell_ids.tolist().index(2)
    assert -0.45 <= rep.area_mismatch[disk] <= -0.25
    assert rep.misshapen.tolist() == [i == disk for i in range(net.n_cells)]
    assert rep.repairs["misshapen_cells"] == 1
    loose, loose_rep = extract_network(labels, pixel_size=0.5, outline_tolerance=1e3,
                                       area_tolerance=0.5)
    assert not loose_rep.misshapen.any()
    arcs, arcs_rep = extract_network(labels, pixel_size=0.5, fit_arcs=True)
    assert np.abs(arcs_rep.area_mismatch).max() <= 0.05 and not arcs_rep.misshapen.any()


@pytest.mark.parametrize("value", [-0.1, np.nan, "big", None])
def test_bad_area_tolerance(value):
    with pytest.raises(InputError, match="area_tolerance"):
        extract_network(np.ones((8, 8), dtype=int), pixel_size=1.0, area_tolerance=value)


def test_tiled_conjugate_gradients_equal_the_whole_factor(tissue, monkeypatch):
    """The solver of large networks (conjugate gradients preconditioned by tiles of
    junctions), forced here on 100 cells (~400 unknowns, tiles of 4 x 8 vertex spacings),
    gives the junctions of the whole sparse factor, which small networks use. Measured
    agreement 4e-14 px; 1e-10 px allowed (the iterations stop at a relative residual of
    1e-12; on the 2048^2-8192^2 frames, whose normal matrices hold nearly free modes that
    only the fit's 1e-9 ridge ties down, the two agree to 3e-8 px, as closely as the whole
    factor's own orderings agree with each other)."""
    labels = label_image(tissue, pixel_size=H)
    whole, _ = extract_network(labels, subpixel=True, pixel_size=H, periodic=True,
                               length_unit="sim")
    calls = {"cg": 0, "spsolve": 0}

    def counted(name, fn):
        def wrapper(*args, **kwargs):
            calls[name] += 1
            return fn(*args, **kwargs)
        return wrapper

    monkeypatch.setattr(junctions, "_DIRECT", 10)
    monkeypatch.setattr(junctions, "_TILE_LENGTH", 8.0)
    monkeypatch.setattr(junctions, "cg", counted("cg", junctions.cg))
    monkeypatch.setattr(junctions, "spsolve", counted("spsolve", junctions.spsolve))
    tiled, _ = extract_network(labels, subpixel=True, pixel_size=H, periodic=True,
                               length_unit="sim")
    assert calls["cg"] >= 3 and calls["spsolve"] == 0  # every step iterated, none fell back
    assert np.abs(tiled.vertices - whole.vertices).max() / H <= 1e-10


def test_tile_order_covers_every_unknown_once():
    """Each unknown appears once, tiles in non-decreasing order, a vertex's two together."""
    rng = np.random.default_rng(4)
    pos = rng.uniform(0, 200, (500, 2))
    col = np.full((500, 2), -1)
    two = rng.random(500) < 0.8
    one = ~two & (rng.random(500) < 0.5)
    n_two, n_one = int(two.sum()), int(one.sum())
    col[two] = np.arange(2 * n_two).reshape(-1, 2)
    col[one, 0] = 2 * n_two + np.arange(n_one)
    order, tiles = junctions._tile_order(pos, col)
    assert np.array_equal(np.sort(order), np.arange(2 * n_two + n_one))
    assert (np.diff(tiles) >= 0).all() and np.unique(tiles).size > 1
    where = np.empty(order.size, dtype=int)
    where[order] = np.arange(order.size)
    assert (tiles[where[col[two, 0]]] == tiles[where[col[two, 1]]]).all()
