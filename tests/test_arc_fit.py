"""Arc fits of ``extract_network(fit_arcs=True)`` (``tfminfer._arc_fit``) against label
images drawn from known circles: a disk between four cells, a round cell on medium, an SPV
tissue whose edges are rasterised as arcs of chosen curvatures (point-in-region tests at the
pixel centres), straight interfaces at many angles and straight SPV tissues; the fit itself
on exact points; and ``fit_arcs=False`` leaving the extraction as it was.

Curvature tolerance. The arc is constrained through the edge's two end vertices, which are
pixel corners: each lies within ``DELTA = 1/sqrt(2)`` px of the true junction (the corner of
the pixel that holds it). With both ends moved by ``delta`` towards the bulge, the traced
points, seen from the new chord, make the profile ``s (1 - x**2) - delta`` (``x`` along the
chord, -1 to 1), which the least-squares arc through the ends fits with the sagitta
``s - 5/4 delta`` (``5/4 = int(1 - x**2) / int((1 - x**2)**2)``); for a fixed chord the
curvature is proportional to the sagitta to first order, so its relative error is
``5/4 delta / s``. The fit to the crack midpoints adds about 0.1 px of sagitta (measured
with the true vertices as ends: median 3 % at 2 px sagitta). Hence, for an arc of radius
``R`` and chord ``c``,

    |kappa R - 1| <= (5/4 DELTA + 0.1 px) / s,    s = R - sqrt(R**2 - c**2 / 4).

Observed on 120 disks between four cells and 90 round cells on medium besides the test
images: at most 0.61 and 0.82 of that bound (the added vertices of a round cell sit at outer
boundary corners, ~0.6 px outside the circle).
"""

import dataclasses
import math

import numpy as np
import pytest
from scipy import ndimage

from tfminfer import spv
from tfminfer._arc_fit import MIN_POINTS, MIN_SAGITTA, accept_arcs
from tfminfer.arcs import fit_arcs
from tfminfer.extract import extract_network
from tfminfer.network import cell_areas, edge_lengths, edge_vectors, minimum_image
from tfminfer.raster import label_image


def extraction_fit(x, y, owner, a, b):
    """The arcs extraction keeps: :func:`fit_arcs` with its acceptance criteria."""
    fit = fit_arcs(a, b, np.column_stack([x, y]), owner)
    curvatures, residuals = accept_arcs(fit)
    return fit._replace(curvatures=curvatures, residuals=residuals)

DELTA = 1 / math.sqrt(2)  # px: a pixel-corner vertex lies within this of the true point
FIT = 0.1  # px of sagitta: the fit to the crack midpoints (module docstring)
END_GAIN = 5 / 4  # sagitta lost per px of common end offset, least squares (docstring)


def sagitta(radius, chord):
    """Sagitta of the minor arc of ``radius`` on ``chord``."""
    return radius - np.sqrt(np.maximum(radius**2 - chord**2 / 4, 0.0))


def tolerance(radius, chord):
    """Bound on ``|kappa R - 1|`` (module docstring)."""
    return (END_GAIN * DELTA + FIT) / sagitta(radius, chord)


def pixel_centres(n):
    return np.mgrid[0:n, 0:n] + 0.5  # (y, x)


def disk_in_quadrants(radius, centre, n):
    """Cells 1-4: the quadrants of an ``n x n`` image around ``centre``; cell 5: a disk."""
    yy, xx = pixel_centres(n)
    labels = 1 + (xx > centre[0]) + 2 * (yy > centre[1])
    labels[(xx - centre[0]) ** 2 + (yy - centre[1]) ** 2 < radius**2] = 5
    return labels


def curved_label_image(net, kappa, pixel_size):
    """Labels (cell + 1) of a network whose edges are circular arcs of curvature ``kappa``.

    The straight polygons are rasterised by ``raster.label_image``; then every pixel centre
    inside the circular segment between an edge's chord and its arc is given to the cell
    that the arc bulges away from (the left cell when ``kappa > 0``). Minimum images in a
    periodic box. Assumes the segments do not overlap (moderate sagittas).
    """
    lab = label_image(net, pixel_size=pixel_size).astype(np.int64)
    ny, nx = lab.shape
    d = edge_vectors(net)
    chords = np.hypot(d[:, 0], d[:, 1])
    for e in np.flatnonzero(kappa):
        k, c = kappa[e], chords[e]
        t = d[e] / c
        left = np.array([-t[1], t[0]])
        mid = net.vertices[net.edges[e, 0]] + 0.5 * d[e]
        radius = 1.0 / abs(k)
        reach = 0.5 * c + sagitta(radius, c) + 2 * pixel_size
        lo = np.floor((mid - reach) / pixel_size).astype(int)
        hi = np.ceil((mid + reach) / pixel_size).astype(int)
        rows, cols = np.mgrid[lo[1]:hi[1] + 1, lo[0]:hi[0] + 1]
        p = np.stack([(cols + 0.5) * pixel_size - mid[0], (rows + 0.5) * pixel_size - mid[1]],
                     axis=-1)
        p = minimum_image(p, net.box)
        u, v = p @ t, p @ left
        centre_v = np.sign(k) * math.sqrt(radius**2 - c**2 / 4)
        segment = (u**2 + (v - centre_v) ** 2 < radius**2) & (np.sign(k) * v < 0)
        gainer = net.edge_cells[e, 0] if k > 0 else net.edge_cells[e, 1]
        if net.box is not None:
            rows, cols = rows % ny, cols % nx
        inside = segment & (rows >= 0) & (rows < ny) & (cols >= 0) & (cols < nx)
        lab[rows[inside], cols[inside]] = gainer + 1
    return lab


def straighten(net):
    return dataclasses.replace(net, edge_curvatures=np.zeros(net.n_edges))


def check_bulge_in_image(net, report, pixel_size):
    """Every curved edge bulges where the labels say: the point halfway between the chord's
    midpoint and the arc's apex lies in a pixel of the cell gaining the segment (the left
    cell when kappa > 0), and the point as far beyond the apex in the other cell. Checked
    where the sagitta is 3 px or more, so that both points are 1.5 px from the arc."""
    d = edge_vectors(net)
    c = np.hypot(d[:, 0], d[:, 1])
    checked = 0
    for e in np.flatnonzero(net.edge_curvatures):
        k = net.edge_curvatures[e]
        right = np.array([d[e, 1], -d[e, 0]]) / c[e]
        mid = net.vertices[net.edges[e, 0]] + 0.5 * d[e]
        s = sagitta(1 / abs(k), c[e])
        if s < 3 * pixel_size:
            continue
        checked += 1
        bulge = np.sign(k) * right  # an arc with kappa > 0 bulges to the right
        gainer, loser = net.edge_cells[e] if k > 0 else net.edge_cells[e, ::-1]
        for frac, cell in ((0.5, gainer), (1.0 + 0.5, loser)):
            x, y = (mid + frac * s * bulge) / pixel_size
            ny, nx = report.labels.shape
            if net.box is not None:
                x, y = x % nx, y % ny
            if not (0 <= x < nx and 0 <= y < ny):
                assert cell == -1, (e, frac)  # beyond the border of an open image
                continue
            assert report.labels[int(y), int(x)] == cell + 1, (e, frac)
    assert checked


# ------------------------------------------------------------------ the fit itself
def arc_points(a, b, kappa, n):
    """``n`` points on the minor arc of curvature ``kappa`` (> 0: centre left of a -> b)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    c = np.hypot(*d)
    t, left = d / c, np.array([-d[1], d[0]]) / c
    h = c / 2
    radius = 1 / abs(kappa)
    centre = a + d / 2 + np.sign(kappa) * math.sqrt(radius**2 - h**2) * left
    half = math.asin(h / radius)
    phi = np.linspace(-half, half, n + 2)[1:-1]
    # from the centre, the arc's points lie away from the centre's side of the chord
    out = -np.sign(kappa) * left
    return centre + radius * (np.cos(phi)[:, None] * out + np.sin(phi)[:, None] * t)


def test_fit_recovers_exact_arcs_with_the_sign_convention():
    rng = np.random.default_rng(0)
    pieces, ends, truth = [], [], []
    for e in range(40):
        a = rng.uniform(-50, 50, 2)
        b = a + rng.uniform(15, 40) * np.array([math.cos(e), math.sin(e)])
        c = np.hypot(*(b - a))
        # |kappa| c / 2 in [0.3, 0.95): sagittas of 1.1 px to nearly c / 2; every 4th straight
        kappa = rng.choice([-1, 1]) * rng.uniform(0.3, 0.95) / (c / 2) * (e % 4 != 0)
        pts = arc_points(a, b, kappa, 30) if kappa else a + np.linspace(0.02, 0.98, 30)[
            :, None] * (b - a)
        pieces.append(pts)
        ends.append((a, b))
        truth.append(kappa)
    pts = np.vstack(pieces)
    owner = np.repeat(np.arange(40), 30)
    a, b = (np.array(x) for x in zip(*ends, strict=True))
    fit = extraction_fit(pts[:, 0], pts[:, 1], owner, a, b)
    assert np.allclose(fit.curvatures, truth, rtol=1e-9, atol=1e-12)
    assert np.allclose(fit.residuals, 0.0, atol=1e-9)
    assert (fit.points == 30).all()
    # Reversing every edge (b -> a) flips the sign, as the left and right cells swap.
    back = extraction_fit(pts[:, 0], pts[:, 1], owner, b, a)
    assert np.allclose(back.curvatures, -fit.curvatures, rtol=1e-9, atol=1e-12)
    # Each edge alone gives what it gives among the others (the reductions are per edge).
    one = extraction_fit(pieces[3][:, 0], pieces[3][:, 1], np.zeros(30, int), a[3:4], b[3:4])
    assert one.curvatures[0] == pytest.approx(fit.curvatures[3], rel=1e-12)


def test_points_on_a_major_arc_keep_the_chord():
    """No curvature of the network draws more than a semicircle through the ends."""
    a, b = np.array([0.0, 0.0]), np.array([20.0, 0.0])
    minor = arc_points(a, b, 1 / 15, 40)
    centre = np.array([10.0, math.sqrt(15**2 - 10**2)])  # left of a -> b (y down: below)
    major = 2 * centre - minor  # on the rest of the circle, all on the centre's side (y > 0)
    fit = extraction_fit(major[:, 0], major[:, 1], np.zeros(len(major), int), a[None], b[None])
    assert fit.curvatures[0] == 0.0
    assert fit.residuals[0] == pytest.approx(np.sqrt(np.mean((major[:, 1]) ** 2)))


# ------------------------------------------------------------ label images of circles
@pytest.mark.parametrize("radius", [20.0, 30.0, 45.0, 60.0])
def test_disk_between_four_cells(radius):
    """A disk (cell 5) between four quadrant cells: its four edges are quarter circles of
    radius R between junctions, bulging into the quadrants; the quadrant edges are straight."""
    rng = np.random.default_rng(int(radius))
    for _ in range(3):
        n = int(2 * radius + 30)
        centre = n / 2 + rng.uniform(-3, 3, 2)
        labels = disk_in_quadrants(radius, centre, n)
        net, report = extract_network(labels, pixel_size=0.5, fit_arcs=True)
        h = 0.5
        disk = net.cell_ids.tolist().index(5)
        on_disk = (net.edge_cells == disk).any(axis=1)
        assert on_disk.sum() == 4
        assert (net.edge_curvatures[~on_disk] == 0).all()
        kappa = net.edge_curvatures[on_disk] * h  # [1/px]
        chords = edge_lengths(net)[on_disk] / h
        # Sign: the centre of curvature lies in the disk, so kappa > 0 where the disk is the
        # left cell (the arc bulges into the right cell, a quadrant).
        disk_left = net.edge_cells[on_disk, 0] == disk
        assert (np.sign(kappa) == np.where(disk_left, 1, -1)).all()
        assert (np.abs(np.abs(kappa) * radius - 1) <= tolerance(radius, chords)).all()
        check_bulge_in_image(net, report, h)
        # Areas: with arcs the disk has its pixel count (within 0.05 px per px of
        # perimeter), with chords it misses four circular segments.
        pixels = report.pixel_areas[disk]
        with_arcs = cell_areas(net)[disk] / h**2
        chord_only = cell_areas(straighten(net))[disk] / h**2
        assert abs(with_arcs - pixels) <= 0.05 * 2 * math.pi * radius
        assert abs(with_arcs - pixels) <= abs(chord_only - pixels) / 20
        assert (report.edge_fit_residuals[on_disk] / h <= 0.5).all()
        assert (report.edge_points[on_disk] >= np.floor(chords)).all()


@pytest.mark.parametrize("radius", [15.0, 25.0, 40.0])
def test_round_cell_on_medium(radius):
    """A round cell alone on medium gets three vertices on its outline (degree 2, at
    boundary corners) and three medium edges that are arcs of radius R."""
    rng = np.random.default_rng(int(radius))
    for _ in range(3):
        n = int(2 * radius + 20)
        centre = n / 2 + rng.random(2)
        yy, xx = pixel_centres(n)
        labels = ((xx - centre[0]) ** 2 + (yy - centre[1]) ** 2 < radius**2).astype(int)
        net, report = extract_network(labels, pixel_size=1.0, fit_arcs=True)
        assert net.n_edges == 3 and net.medium_edges.all()
        kappa = net.edge_curvatures
        assert (np.sign(kappa) == np.where(net.edge_cells[:, 0] == 0, 1, -1)).all()
        assert (np.abs(np.abs(kappa) * radius - 1) <= tolerance(radius, edge_lengths(net))).all()
        pixels = report.pixel_areas[0]
        assert abs(cell_areas(net)[0] - pixels) <= abs(cell_areas(straighten(net))[0] - pixels) / 10
        check_bulge_in_image(net, report, 1.0)


def test_curved_tissue_drawn_from_known_arcs():
    """A periodic SPV tissue rasterised with arcs of sagitta 2-4 px on 70 % of its edges:
    the fitted curvatures have the sign of the drawn ones and their sagitta within 1.5 px
    (the end vertices lie within 1 px of the true junctions, 1.5 px where merged), and the
    cell areas with arcs are closer to the exact ones than the polygons'."""
    h = 0.05
    truth = spv.to_network(spv.run(spv.init(100, spv.Params(), rng=1), spv.Params(v0=0), 300))
    rng = np.random.default_rng(7)
    c = edge_lengths(truth)
    s = rng.uniform(2, 4, truth.n_edges) * h * rng.choice([-1, 1], truth.n_edges)
    s[rng.random(truth.n_edges) < 0.3] = 0
    s = np.clip(s, -0.2 * c, 0.2 * c)
    drawn = 8 * s / (c**2 + 4 * s**2)
    labels = curved_label_image(truth, drawn, h)
    net, report = extract_network(labels, pixel_size=h, periodic=True, length_unit="sim",
                                  fit_arcs=True)
    assert net.n_cells == truth.n_cells
    # Match the edges by their cells (cell_ids = truth index + 1), oriented as extracted.
    pairs = {}
    for e, (left, right) in enumerate(truth.edge_cells.tolist()):
        pairs[(left, right)], pairs[(right, left)] = drawn[e], -drawn[e]
    ids = net.cell_ids - 1
    kappa = np.array([pairs.get((ids[left], ids[right]), np.nan)
                      for left, right in net.edge_cells.tolist()])
    found = np.isfinite(kappa)
    assert found.sum() >= net.n_edges - 2  # short true edges may be merged away
    fitted = net.edge_curvatures
    chords = edge_lengths(net)
    curved, straight = found & (kappa != 0), found & (kappa == 0)
    big = curved & (sagitta(1 / np.abs(np.where(curved, kappa, 1)), chords) >= 2 * h)
    hit = curved & (fitted != 0)
    assert hit[big].mean() >= 0.95
    assert (np.sign(fitted[hit]) == np.sign(kappa[hit])).all()
    s_fit = sagitta(1 / np.abs(fitted[hit]), chords[hit]) / h
    s_true = sagitta(1 / np.abs(kappa[hit]), chords[hit]) / h
    assert np.abs(s_fit - s_true).max() <= 1.5
    assert np.median(np.abs(fitted[hit] - kappa[hit]) / np.abs(kappa[hit])) <= 0.15
    assert (fitted[straight] == 0).mean() >= 0.99
    check_bulge_in_image(net, report, h)
    exact = cell_areas(dataclasses.replace(truth, edge_curvatures=drawn))[ids]
    err_arcs = np.abs(cell_areas(net) - exact).mean()
    err_chords = np.abs(cell_areas(straighten(net)) - exact).mean()
    assert err_arcs <= 0.2 * err_chords
    pixels = report.pixel_areas * h**2
    assert np.abs(cell_areas(net) - pixels).mean() <= 0.2 * np.abs(
        cell_areas(straighten(net)) - pixels).mean()
    # Periodic images: the same tissue shifted across the seams gives the same curvatures.
    shifted, _ = extract_network(np.roll(labels, (37, 91), axis=(0, 1)), pixel_size=h,
                                 periodic=True, length_unit="sim", fit_arcs=True)

    def by_pair(n):
        out = {}
        for e, (left, right) in enumerate(n.edge_cells.tolist()):
            out[n.cell_ids[left], n.cell_ids[right]] = n.edge_curvatures[e]
            out[n.cell_ids[right], n.cell_ids[left]] = -n.edge_curvatures[e]
        return out

    a, b = by_pair(net), by_pair(shifted)
    assert a.keys() == b.keys()
    assert all(abs(a[k] - b[k]) <= 1e-9 * max(1.0, abs(a[k])) for k in a)


# ------------------------------------------------------------------ straight interfaces
def test_straight_interfaces_at_many_angles_stay_straight():
    """Two cells split by a straight line at angles 0-178 degrees: the staircase of the
    digital line never passes for an arc, and its midpoints stay within ~0.5 px (RMS) of
    the chord (up to 0.6 px where the border vertices sit half a pixel off the line)."""
    rng = np.random.default_rng(5)
    for n in (40, 120):
        yy, xx = pixel_centres(n)
        for angle in np.deg2rad(np.arange(0, 180, 2)):
            normal = np.array([-math.sin(angle), math.cos(angle)])
            centre = n / 2 + rng.uniform(-0.5, 0.5, 2)
            labels = np.where((xx - centre[0]) * normal[0] + (yy - centre[1]) * normal[1] > 0,
                              1, 2)
            net, report = extract_network(labels, pixel_size=1.0, fit_arcs=True)
            assert not net.edge_curvatures.any()
            interior = (net.edge_cells >= 0).all(axis=1)
            assert interior.sum() == 1
            assert report.edge_fit_residuals[interior][0] <= 0.6
            assert not report.edge_fit_residuals[report.border_edges].any()  # on the border


@pytest.mark.parametrize("pixel_size", [0.05, 0.03])
def test_straight_spv_and_voronoi_tissues_stay_straight(pixel_size):
    """Exact polygon label images (SPV) and nearest-seed images: essentially no edge gets a
    curvature (at most 0.5 %, each with |kappa| chord < 0.5), and the traced boundaries lie
    within 0.35 px RMS of their chords for half the edges, 0.5 px for 90 % and 1 px for all
    (observed 0.31, 0.44 and 0.70 px: the midpoints lie within 0.5 px of a digital line,
    RMS 0.24 px, and the chord's ends up to 0.7 px off it)."""
    truth = spv.to_network(spv.run(spv.init(100, spv.Params(), rng=2), spv.Params(v0=0), 300))
    labels = label_image(truth, pixel_size=pixel_size)
    seeds = np.ones((300, 300), dtype=bool)
    seeds.reshape(-1)[np.random.default_rng(3).choice(300 * 300, 110, replace=False)] = False
    _, (rows, cols) = ndimage.distance_transform_edt(seeds, return_indices=True)
    voronoi = np.flatnonzero(~seeds.reshape(-1))
    ids = np.zeros(300 * 300, dtype=int)
    ids[voronoi] = np.arange(1, voronoi.size + 1)
    voronoi_labels = ids.reshape(300, 300)[rows, cols]
    for lab, periodic, h in ((labels, True, pixel_size), (voronoi_labels, False, 1.0)):
        net, report = extract_network(lab, pixel_size=h, periodic=periodic, fit_arcs=True)
        curved = net.edge_curvatures != 0
        assert curved.mean() <= 0.005
        assert (np.abs(net.edge_curvatures) * edge_lengths(net))[curved].max(initial=0) < 0.5
        residuals = report.edge_fit_residuals / h
        assert np.median(residuals) <= 0.35
        assert np.quantile(residuals, 0.9) <= 0.5 and residuals.max() <= 1.0


def test_criterion_between_arc_and_chord():
    """On exact points: an arc is kept from MIN_SAGITTA on, with MIN_POINTS points or more,
    and not when a straight line beside the chord (ends off a straight membrane) fits."""
    a, b = np.array([0.0, 0.0]), np.array([30.0, 0.0])

    def kept(points):
        fit = extraction_fit(points[:, 0], points[:, 1], np.zeros(len(points), int), a[None],
                             b[None])
        return fit.curvatures[0] != 0

    def arc_with_sagitta(s, n):
        return arc_points(a, b, 8 * s / (30**2 + 4 * s**2), n)

    assert not kept(arc_with_sagitta(0.9 * MIN_SAGITTA, 40))
    assert kept(arc_with_sagitta(1.1 * MIN_SAGITTA, 40))
    assert not kept(arc_with_sagitta(5.0, MIN_POINTS - 1))
    assert kept(arc_with_sagitta(5.0, MIN_POINTS))
    # A straight membrane 1.5 px beside the chord: the best arc has a sagitta of ~1.9 px and
    # halves the RMS distance to the chord, but the line through the points is exact.
    offset = np.column_stack([np.linspace(1, 29, 40), np.full(40, 1.5)])
    assert not kept(offset)
    fit = fit_arcs(a[None], b[None], offset, np.zeros(40, int))  # the best arc, not kept
    assert abs(fit.sagittas[0]) > MIN_SAGITTA and fit.residuals[0] < fit.chord_residuals[0] / 2


def test_outline_bulging_past_a_semicircle_keeps_its_chord():
    """A medium stretch bulging farther than half its chord (a major arc) has no arc
    through its ends in the network (|kappa| <= 2 / chord): it stays a chord, and its
    residual says how far the outline is from it."""
    n = 80
    yy, xx = pixel_centres(n)
    labels = np.zeros((n, n), dtype=int)
    labels[5:35, 5:34] = 1
    labels[35:70, 5:30] = 3
    labels[((xx - 37.3) ** 2 + (yy - 35.2) ** 2 < 16**2) & (labels == 0) & (xx > 30)] = 2
    net, report = extract_network(labels, pixel_size=1.0, fit_arcs=True)
    outline = (net.edge_cells == 1).any(axis=1) & (net.edge_cells == -1).any(axis=1)
    assert outline.sum() == 1
    assert net.edge_curvatures[outline][0] == 0
    assert report.edge_fit_residuals[outline][0] > 10


def test_curved_colony_outline():
    """A round colony of four cells on medium: its outline stretches between the junctions
    are medium edges fitted as arcs of the colony's radius, so the colony's area is its
    pixel count (outline_tolerance is not needed, and its extra vertices, at outer
    boundary corners, would only shorten the arcs)."""
    n, radius = 110, 45.0
    yy, xx = pixel_centres(n)
    centre = np.array([55.3, 54.6])
    labels = np.where((xx - centre[0]) ** 2 + (yy - centre[1]) ** 2 < radius**2,
                      1 + (xx > centre[0]) + 2 * (yy > centre[1]), 0)
    net, report = extract_network(labels, pixel_size=1.0, fit_arcs=True)
    medium = net.medium_edges
    assert medium.sum() == 4
    kappa = net.edge_curvatures[medium]
    assert (np.sign(kappa) == np.where(net.edge_cells[medium, 0] >= 0, 1, -1)).all()
    chords = edge_lengths(net)[medium]
    assert (np.abs(np.abs(kappa) * radius - 1) <= tolerance(radius, chords)).all()
    assert not net.edge_curvatures[~medium].any()  # the cells' straight edges
    pixels = report.pixel_areas.sum()
    assert abs(cell_areas(net).sum() - pixels) <= 0.05 * 2 * math.pi * radius
    assert abs(cell_areas(net).sum() - pixels) <= abs(
        cell_areas(straighten(net)).sum() - pixels) / 20


# ------------------------------------------------------------------ fit_arcs=False
def test_fit_arcs_false_is_the_straight_extraction():
    yy, xx = pixel_centres(90)
    labels = disk_in_quadrants(30.0, (45.2, 44.7), 90)
    default, default_report = extract_network(labels, pixel_size=0.5)
    plain, plain_report = extract_network(labels, pixel_size=0.5, fit_arcs=False)
    arcs, arcs_report = extract_network(labels, pixel_size=0.5, fit_arcs=True)
    for field in dataclasses.fields(default):
        value = getattr(default, field.name)
        if isinstance(value, np.ndarray):
            assert np.array_equal(value, getattr(plain, field.name))
            if field.name != "edge_curvatures":  # the topology and vertices are the same
                assert np.array_equal(value, getattr(arcs, field.name))
        else:
            assert value == getattr(plain, field.name) == getattr(arcs, field.name)
    assert not default.edge_curvatures.any() and arcs.edge_curvatures.any()
    assert default_report.edge_fit_residuals is None and default_report.edge_points is None
    assert plain_report.repairs == default_report.repairs
    assert default_report.repairs["fit_arcs"] is False
    assert default_report.repairs["curved_edges"] == 0
    assert arcs_report.repairs["curved_edges"] == np.count_nonzero(arcs.edge_curvatures) == 4
    assert arcs_report.edge_fit_residuals.shape == (arcs.n_edges,)
    assert arcs_report.edge_fit_residuals.dtype == float
    assert arcs_report.edge_points.shape == (arcs.n_edges,)
    assert arcs_report.edge_points.dtype == np.int64
    for name in ("labels", "pixel_areas", "border_cells", "border_edges", "vertex_added"):
        assert np.array_equal(getattr(default_report, name), getattr(arcs_report, name))


def test_fit_arcs_must_be_a_flag():
    with pytest.raises(ValueError, match="fit_arcs"):
        extract_network(np.ones((8, 8), dtype=int), pixel_size=1.0, fit_arcs="yes")
