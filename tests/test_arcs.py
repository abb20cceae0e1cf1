"""fit_arcs against circles drawn with a known curvature, in tfminfer's sign convention."""

import numpy as np
import pytest

from tests.test_arc_fit import arc_points
from tfminfer import InputError
from tfminfer.arcs import fit_arcs


def test_curvatures_of_many_arcs_at_once_and_their_sign():
    rng = np.random.default_rng(1)
    n_edges = 50
    a = rng.uniform(-5, 5, (n_edges, 2))
    b = a + rng.uniform(1, 3, (n_edges, 1)) * np.column_stack(
        [np.cos(phi := rng.uniform(0, 2 * np.pi, n_edges)), np.sin(phi)])
    chord = np.hypot(*(b - a).T)
    kappa = rng.uniform(-1.9, 1.9, n_edges) / chord
    pts = [arc_points(a[k], b[k], kappa[k], 7) for k in range(n_edges)]
    owner = np.repeat(np.arange(n_edges), 7)
    perm = rng.permutation(owner.size)  # any order of the points
    got, residual, *_ = fit_arcs(a, b, np.concatenate(pts)[perm], owner[perm])
    np.testing.assert_allclose(got, kappa, rtol=1e-9)
    np.testing.assert_allclose(residual, 0.0, atol=1e-9)
    # Positive: the right of a -> b, e.g. a -> b along +x bulges towards -y.
    k, *_ = fit_arcs([[0, 0]], [[2, 0]], [[1, -0.5]], [0])
    assert k[0] > 0


def test_noise_straight_lines_and_periodic_images():
    rng = np.random.default_rng(2)
    pts = arc_points([0, 0], [10, 0], 0.1, 200)
    noisy = pts + rng.normal(0, 0.05, pts.shape)
    k, residual, *_ = fit_arcs([[0, 0]], [[10, 0]], noisy, np.zeros(200, int))
    # 200 points with 0.05 noise on a sagitta of 1.3: curvature to ~1 %.
    assert k[0] == pytest.approx(0.1, rel=0.02) and residual[0] == pytest.approx(0.05, rel=0.2)
    line = np.column_stack([np.linspace(1, 9, 5), np.zeros(5)])
    k, residual, *_ = fit_arcs([[0, 0]], [[10, 0]], line, np.zeros(5, int))
    assert k[0] == 0.0 and residual[0] == 0.0
    # The same arc across a periodic box side: points and end wrapped into [0, 9).
    box = np.array([9.0, 9.0])
    pts = arc_points([6, 1], [10, 1], -0.3, 9)
    k, *_ = fit_arcs([[6, 1]], [np.mod([10, 1], box)], np.mod(pts, box), np.zeros(9, int),
                    box=box)
    assert k[0] == pytest.approx(-0.3, rel=1e-9)
    # No interior point: straight.
    k, residual, *_ = fit_arcs([[0, 0]], [[1, 0]], np.zeros((0, 2)), np.zeros(0, int))
    assert k[0] == 0.0 and residual[0] == 0.0


def test_more_than_a_half_circle_is_flagged_and_given_the_half_circle():
    phi = np.linspace(0.1, 2 * np.pi - 1.0, 30)  # 300 degrees of the unit circle
    pts = np.column_stack([np.cos(phi), np.sin(phi)])
    a, b = pts[0], pts[-1]
    fit = fit_arcs([a], [b], pts[1:-1], np.zeros(28, int))
    h = 0.5 * np.hypot(*(b - a))
    # The points lie on the unit circle (residual 0), which no edge curvature can draw:
    # not minor, and the closest representable arc is the half circle on their side.
    assert not fit.minor[0] and fit.residuals[0] < 1e-9
    assert abs(fit.curvatures[0]) == pytest.approx(1 / h)
    rel = pts[1:-1] - a
    side = np.mean((b - a)[0] * rel[:, 1] - (b - a)[1] * rel[:, 0])  # > 0: on the left
    assert np.sign(fit.curvatures[0]) == -np.sign(side)


def test_bad_input():
    with pytest.raises(InputError, match="point_edge"):
        fit_arcs([[0, 0]], [[1, 0]], [[0.5, 0.1]], [3])
    with pytest.raises(InputError, match="starts and ends"):
        fit_arcs([[0, 0]], [[1, 0], [2, 0]], [[0.5, 0.1]], [0])
