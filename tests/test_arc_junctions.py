"""Junctions and arcs fitted together to membrane ridge points (``tfminfer._junctions``,
``arcs_from_points=True``; ``extract_network(fit_arcs=True, subpixel=True, image=...)``).

Truth: Surface Evolver foams (``tests/data/evolver_foams/``, made by the real program), whose
interfaces are circular arcs in equilibrium with known tensions.

Tolerances. On points placed exactly on the true arcs with 0.04 px of noise (the ridge
points' measured RMS error on the foams' membrane images), junctions moved 0.3 px per
coordinate off are recovered to 0.046 px RMS jointly; chords through the same points leave
them at 0.38 px (the foams' sagittas of 0.1-0.5 px pull them) and arcs and junctions fitted
in turn stall at 0.27 px. The tests allow 0.08 px and require the other two above 0.2 px.
Through a membrane image (20 px per cell, default blur and camera noise) the uniform-tension
foam's median tension error was 3.1 % (9.8 % at the pixel corners with arcs on their criterion);
the test allows 5 % and requires the old path to stay above 7 %.
"""

from pathlib import Path

import numpy as np
import pytest

from tfminfer import CellNetwork
from tfminfer import _junctions as junctions
from tfminfer._arc_fit import accept_ridge_arcs
from tfminfer.arcs import _distances, fit_arcs
from tfminfer.extract import extract_network
from tfminfer.io import read_surface_evolver
from tfminfer.network import cell_areas
from tfminfer.raster import label_image
from tfminfer.segment import segment
from tfminfer.shape_inference import infer_from_shape
from tfminfer.synthetic.images import membrane_image

FOAMS = Path(__file__).parent / "data" / "evolver_foams"
PX_PER_DIAMETER = 20.0


def foam_in_pixels(name):
    """The foam's arcs with its vertices in pixels at 20 px per mean cell diameter."""
    net = read_surface_evolver(FOAMS / name).network
    scale = np.sqrt(4 * np.mean(cell_areas(net)) / np.pi) / PX_PER_DIAMETER
    vertices = (net.vertices - net.vertices.min(axis=0)) / scale + 10.0
    return net, vertices, net.edge_curvatures * scale


def arc_points(vertices, edges, kappa, rng, *, spacing=0.7, noise=0.04):
    """Points every ``spacing`` px along each arc (curvature > 0 bulges right), with noise."""
    pts, own = [], []
    for e, (i, j) in enumerate(edges):
        a, b = vertices[i], vertices[j]
        chord = np.hypot(*(b - a))
        t = (b - a) / chord
        u = np.linspace(-chord / 2, chord / 2, max(int(chord / spacing), 2) + 2)[1:-1]
        if kappa[e] != 0:
            radius = 1 / abs(kappa[e])
            off = np.sign(kappa[e]) * (np.sqrt(radius**2 - u**2)
                                       - np.sqrt(radius**2 - chord**2 / 4))
        else:
            off = np.zeros_like(u)
        p = (a + b) / 2 + u[:, None] * t + off[:, None] * np.array([t[1], -t[0]])
        pts.append(p + rng.normal(0.0, noise, p.shape))
        own += [e] * len(p)
    return np.concatenate(pts), np.array(own)


def refined_error(name, arcs_from_points, *, seed=1):
    """RMS error [px] of the refined junctions of a foam from exact arc points."""
    net, truth, kappa = foam_in_pixels(name)
    rng = np.random.default_rng(seed)
    movable = np.bincount(net.edges.ravel(), minlength=net.n_vertices) >= 3
    start = truth + movable[:, None] * rng.normal(0.0, 0.3, truth.shape)
    pts, own = arc_points(truth, net.edges, kappa, rng)
    ends = np.stack([np.column_stack([net.edges[:, k], start[net.edges[:, k]]])
                     for k in (0, 1)], axis=1)
    shape = tuple(int(s) for s in truth.max(axis=0)[::-1] + 20)
    new, _, moved = junctions.refine_junctions(
        start, ends, pts, own, movable, (net.cell_offsets, net.cell_vertices), shape=shape,
        periodic=False, gap=0.2, arcs_from_points=arcs_from_points)
    assert moved[movable].all()
    return float(np.sqrt(np.mean(np.sum((new - truth)[movable] ** 2, axis=1))))


def test_joint_fit_recovers_junctions_between_arcs():
    assert refined_error("disc60_curved_h02.dmp", True) < 0.08
    # Chords through curved membranes stay where the bulges pull them.
    assert refined_error("disc60_curved_h02.dmp", False) > 0.2


def test_arcs_fitted_in_turn_with_the_junctions_stall(monkeypatch):
    """The reason for the joint fit: an arc through a misplaced end absorbs its error."""
    real = junctions._fit

    def in_turn(at, vid, pts, own, free, directions, gap, pos, *, arcs=False, start=None,
                prior=0.0):
        shifts = np.zeros(pos.shape)
        for _ in range(6):
            moved = at + shifts[vid]
            kappa, _ = accept_ridge_arcs(fit_arcs(moved[:, 0], moved[:, 1], pts, own))
            on_chords = junctions._onto_chords(pts, own, moved, kappa)
            shifts = real(at, vid, on_chords, own, free, directions, gap, pos)
        return shifts, None

    monkeypatch.setattr(junctions, "_fit", in_turn)
    assert refined_error("disc60_curved_h02.dmp", True) > 0.2


def arc_distance(a, b, w, p):
    """Signed distance of points ``p (P, 2)`` to the arcs ``w (P,)`` through ``a``, ``b``
    (``tfminfer.arcs._distances`` in the chord frame)."""
    d = b - a
    length = np.hypot(*d.T)
    t = d / length[:, None]
    q = p - 0.5 * (a + b)
    u, v = np.einsum("pi,pi->p", q, t), q[:, 1] * t[:, 0] - q[:, 0] * t[:, 1]
    return _distances(w, u, v, 0.25 * length**2)


def central(f, x, step=1e-6):
    """Central differences of ``f`` in each column of ``x``."""
    out = np.empty_like(x)
    for k in range(x.shape[1]):
        e = np.zeros(x.shape[1])
        e[k] = step
        out[:, k] = (f(x + e) - f(x - e)) / (2 * step)
    return out


def reference_blocks(at, vid, pts, own, shifts, root_w, dirs, pencil):
    """The normal blocks and gradients of ``_accumulate_arcs`` in plain numpy, with the
    derivatives by central differences of the distance."""
    a = at[own, 0] + shifts[vid[own, 0]]
    b = at[own, 1] + shifts[vid[own, 1]]
    w = pencil[own]
    r = arc_distance(a, b, w, pts)
    ga = central(lambda x: arc_distance(x, b, w, pts), a)
    gb = central(lambda x: arc_distance(a, x, w, pts), b)
    gw = central(lambda x: arc_distance(a, b, x[:, 0], pts), w[:, None])[:, 0]
    jac = np.stack([np.einsum("pi,pi->p", g, dirs[vid[own, end], k])
                    for end, g in ((0, ga), (1, gb)) for k in (0, 1)] + [gw], axis=1)
    jac *= root_w[:, None]
    n_e = at.shape[0]
    block = np.zeros((n_e, 5, 5))
    np.add.at(block, own, jac[:, :, None] * jac[:, None, :])
    grad = np.zeros((n_e, 5))
    np.add.at(grad, own, jac * (root_w * r)[:, None])
    return block, grad


def test_compiled_arc_blocks_equal_the_numpy_reference():
    rng = np.random.default_rng(3)
    n_e = 6
    at = np.stack([rng.uniform(0, 10, (n_e, 2)), rng.uniform(10, 20, (n_e, 2))], axis=1)
    vid = rng.permutation(2 * n_e).reshape(n_e, 2)
    own = np.repeat(np.arange(n_e), 5)
    pts = 0.5 * (at[own, 0] + at[own, 1]) + rng.normal(0, 1.0, (own.size, 2))
    shifts = rng.normal(0, 0.3, (2 * n_e, 2))
    dirs = np.zeros((2 * n_e, 2, 2))
    dirs[:, 0, 0] = dirs[:, 1, 1] = 1.0
    dirs[0] = 0.0  # a vertex that may not move
    dirs[1, 1] = 0.0  # one on the image border: along x only
    root_w = rng.uniform(0, 1, own.size)
    pencil = rng.uniform(-0.1, 0.1, n_e)
    block, grad = np.zeros((n_e, 5, 5)), np.zeros((n_e, 5))
    junctions._accumulate_arcs(block, grad, at, vid, pts, own, shifts, root_w, dirs, pencil)
    ref_block, ref_grad = reference_blocks(at, vid, pts, own, shifts, root_w, dirs, pencil)
    # Central differences of 1e-6 px on distances of ~1 px: errors ~1e-9.
    np.testing.assert_allclose(block, ref_block, rtol=0, atol=1e-7)
    np.testing.assert_allclose(grad, ref_grad, rtol=0, atol=1e-7)
    assert block[:, 4, 4].min() > 0  # every edge has points: its arc is determined


def _membrane_foam(name, rng):
    """A foam's membrane image drawn from its exact pieces, and its segmentation."""
    pieces = read_surface_evolver(FOAMS / name, chords=False).network
    diameter = float(np.sqrt(4 * np.mean(cell_areas(pieces)) / np.pi))
    h = diameter / PX_PER_DIAMETER
    lo = pieces.vertices.min(axis=0) - 2 * diameter
    shifted = CellNetwork(pieces.vertices - lo, pieces.edges, pieces.edge_cells,
                          pieces.cell_offsets, pieces.cell_vertices, pieces.cell_edges,
                          cell_ids=pieces.cell_ids, edge_outside=pieces.edge_outside)
    span = pieces.vertices.max(axis=0) - lo + 2 * diameter
    shape = tuple(int(s) for s in np.ceil(span[::-1] / h))
    truth = label_image(shifted, pixel_size=h, shape=shape)
    image = membrane_image(truth, pixel_size=h, rng=rng, network=shifted)
    labels = segment(image, pixel_size=h, cell_diameter=diameter, detect_outside=True)
    return image, labels, h


@pytest.mark.filterwarnings("ignore::tfminfer.shape_inference.ShapeWarning")
def test_uniform_foam_tensions_through_its_membrane_image():
    image, labels, h = _membrane_foam("disc30_curved_h0.dmp", np.random.default_rng(2017))

    def median_error(**options):
        net, report = extract_network(labels, pixel_size=h, fit_arcs=True, border="medium",
                                      **options)
        t = infer_from_shape(net).edge_tension
        t = t[np.isfinite(t)]
        return float(np.median(np.abs(t / np.mean(t) - 1))), net, report

    err, net, report = median_error(subpixel=True, image=image)
    assert err < 0.05
    # Nearly every interface is an arc now (its sagitta is measured, not rounded to 0).
    assert np.count_nonzero(net.edge_curvatures) >= 0.9 * net.n_edges
    assert report.repairs["junctions_refined"] > 0
    old, _, _ = median_error(subpixel=False)
    assert old > 0.07


def test_edges_of_junctions_left_on_their_corners_keep_the_corner_criterion(monkeypatch):
    """With every junction kept on its corner (no move allowed), the ridge arcs are not
    used: an arc through a misplaced end bends to reach it."""
    image, labels, h = _membrane_foam("disc30_curved_h0.dmp", np.random.default_rng(5))
    corners, _ = extract_network(labels, pixel_size=h, fit_arcs=True, border="medium")
    monkeypatch.setattr(junctions, "MAX_SHIFT", 0.0)
    kept, report = extract_network(labels, pixel_size=h, fit_arcs=True, border="medium",
                                   subpixel=True, image=image)
    assert report.repairs["junctions_refined"] == 0 and report.repairs["ridge_arcs"] == 0
    np.testing.assert_array_equal(kept.vertices, corners.vertices)
    np.testing.assert_array_equal(kept.edge_curvatures, corners.edge_curvatures)


def test_mean_diameter_of_a_periodic_tissue_is_that_of_its_areas():
    """The prior's cell diameter, from polygons that cross the box's seams."""
    from tfminfer import spv

    net = spv.to_network(spv.init(50, spv.Params(), rng=1))
    cell_of = np.repeat(np.arange(net.n_cells), np.diff(net.cell_offsets))
    d = junctions._mean_diameter(net.vertices, net.cell_offsets, net.cell_vertices, cell_of,
                                 np.asarray(net.box))
    assert d == pytest.approx(np.sqrt(4 * np.mean(cell_areas(net)) / np.pi), rel=1e-12)
