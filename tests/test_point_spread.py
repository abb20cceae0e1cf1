"""The TFM point-spread model of the grid operator, and inference through it.

Independent truths: the moments of a Gaussian integrated over square elements
(net force 1, centroid at the point, variance ``psf**2 + h**2 / 12`` by
Sheppard's correction, up to aliasing terms and the 3-sigma cut-off), and
:func:`tfminfer.synthetic.tractions.blurred_grid_tractions`, which blurs the
exact forces on a finer grid by a sampled Gaussian instead of integrating the
Gaussian analytically (it converges to the same field as the grid is refined).
"""

import numpy as np
import pytest

from tests.networks import window_network
from tfminfer import InputError, spv
from tfminfer import inference as inf
from tfminfer import stress as st
from tfminfer.forcebalance import force_points, grid_for, grid_operator, spread_kernel
from tfminfer.grid import Grid
from tfminfer.metrics import r_squared
from tfminfer.point_spread import estimate_psf
from tfminfer.synthetic import experiment as ex
from tfminfer.synthetic import tractions as tr
from tfminfer.traction import TractionField

D = np.sqrt(4 / np.pi)  # mean diameter of unit-area cells


def tissue(n=64, seed=3):
    params = spv.Params(p0=3.8, v0=0.5, dr=0.1)
    net = spv.to_network(spv.run(spv.init(n, params, rng=seed), params, 500))
    return net, st.shape_stress(net, ka=1, kp=1, a0=1, p0=3.8)


def unknowns(truth):
    return np.concatenate([truth.pressure, truth.edge_tension])


def element_grid(net):
    side = net.box[0]
    return grid_for(net, element_size=side / round(side / (0.5 * D)))


def model_field(net, truth, grid, psf):
    """The tractions the point-spread model itself predicts (an inverse crime, on purpose)."""
    forces = (grid_operator(net, grid, psf=psf)[0] @ unknowns(truth)).reshape(*grid.shape, 2)
    return TractionField.from_forces(forces[..., 0], forces[..., 1], element_size=grid.spacing,
                                     length_unit="sim", traction_unit="sim")


@pytest.mark.parametrize("psf_in_elements", [0.7, 1.0, 2.0])
def test_spread_of_a_point_force_has_the_gaussian_moments(psf_in_elements):
    h = 0.5
    grid = Grid((0.0, 0.0), h, (40, 40))
    rng = np.random.default_rng(0)
    points = rng.uniform(8.0, 12.0, size=(20, 2))
    s = psf_in_elements * h
    kernel = spread_kernel(points, grid, s).toarray()
    xs, ys = (c.ravel() for c in np.meshgrid(*grid.centres()))
    # The 3-sigma cut-off is renormalised: force is kept to round-off.
    np.testing.assert_allclose(kernel.sum(axis=0), 1.0, atol=1e-12)
    alias = np.exp(-2 * np.pi**2 * psf_in_elements**2)
    for c, coord in ((0, xs), (1, ys)):
        mean = coord @ kernel
        var = (coord[:, None] - points[:, c]) ** 2
        var = np.sum(var * kernel, axis=0)
        # Element sampling aliases the centroid by ~exp(-2 pi^2 psf^2 / h^2) h; the 3-sigma
        # cut adds ripples of the density there, phi(3) / (2 pi) ~ 7e-4, in h. The cut
        # removes 2.7e-3 of the mass, ~3 % of the variance.
        np.testing.assert_allclose(mean, points[:, c], atol=h * (alias + 1e-3))
        np.testing.assert_allclose(var, s**2 + h**2 / 12, rtol=0.04)


def test_periodic_spread_wraps_and_keeps_the_net_force():
    net, truth = tissue()
    grid = element_grid(net)
    op, outside = grid_operator(net, grid, psf=0.6 * D)
    f = (op @ unknowns(truth)).reshape(-1, 2)
    assert outside.nnz == 0 or np.abs(outside @ unknowns(truth)).max() < 1e-12
    # A periodic tissue exerts no net force, spread or not.
    assert np.abs(f.sum(axis=0)).max() < 1e-12 * np.abs(f).max()


def test_operator_matches_an_independent_blur():
    net, truth = tissue()
    grid = element_grid(net)
    s = 0.5 * D
    model = (grid_operator(net, grid, psf=s)[0] @ unknowns(truth)).reshape(-1, 2)
    errors = []
    for oversample in (8, 16):
        blurred = tr.blurred_grid_tractions(net, truth.pressure, truth.edge_tension,
                                            element_size=grid.spacing, psf=s,
                                            oversample=oversample)
        errors.append(np.linalg.norm(blurred.forces().reshape(-1, 2) - model)
                      / np.linalg.norm(model))
    # The fine-grid blur bins each force at a fine element centre: first order in
    # the fine spacing, so the difference halves as the fine grid halves.
    assert errors[1] < 0.03
    assert errors[1] < 0.65 * errors[0]


def test_force_points_integrate_the_line_loads():
    net, truth = tissue(n=36)
    points = force_points(net, spacing=0.05)
    assert points.n_vertices == net.n_vertices
    lengths = np.bincount(points.edge[points.edge >= 0], weights=points.length[points.edge >= 0],
                          minlength=net.n_edges)
    chord = np.hypot(*(net.vertices[net.edges[:, 1]] - net.vertices[net.edges[:, 0]]).T)
    # Minimum-image chords of the periodic box.
    np.testing.assert_allclose(lengths[chord < net.box[0] / 2], chord[chord < net.box[0] / 2])
    assert np.all((points.positions >= 0) & (points.positions < net.box[0]))


def test_inference_through_the_point_spread():
    net, truth = tissue(n=100, seed=4)
    grid = element_grid(net)
    s = 0.25 * D
    # With the model's own blur the inversion is exact (to the solver's tolerance)...
    own = model_field(net, truth, grid, s)
    r = inf.infer(net, own, psf=s, method="direct")
    assert np.abs(r.cell_tension - truth.tension).max() < 1e-8
    # ...and on an independently blurred field it recovers the cells, where the
    # exact-element model (psf = 0) does not.
    blurred = tr.blurred_grid_tractions(net, truth.pressure, truth.edge_tension,
                                        element_size=grid.spacing, psf=s, oversample=16)
    with_psf = inf.infer(net, blurred, psf=s, method="direct")
    without = inf.infer(net, blurred, method="direct")
    normal_true = st.stress_components(truth.stress)[0] - truth.pressure.mean()
    def sigma_n(res):
        return st.stress_components(res.cell_stress)[0] - res.pressure.mean()
    assert r_squared(sigma_n(with_psf), normal_true) > 0.97
    assert r_squared(with_psf.cell_tension, truth.tension) > 0.9
    assert r_squared(sigma_n(without), normal_true) < 0.5
    assert with_psf.parameters["psf"] == s


def test_point_spread_near_an_unknown_outside_leaves_out_what_it_reaches():
    net, truth = tissue(n=144, seed=5)
    grid = element_grid(net)
    s = 0.2 * D
    field = model_field(net, truth, grid, s)
    sub, keep = window_network(net, 1.0, net.box[0] - 1.0)
    sharp = inf.grid_system(sub, field, outside="unknown")
    spread = inf.infer(sub, field, outside="unknown", psf=s, method="direct")
    dropped = spread.system.diagnostics["elements_dropped_unknown_outside"]
    assert dropped > sharp.diagnostics["elements_dropped_unknown_outside"]
    # Elements receiving at least UNKNOWN_SHARE (a tenth) of what the nearest element
    # gets of a force from beyond the field of view are left out; the rest of the tail
    # leaks into the cells next to the border ring (up to 0.26 here, exact data), while
    # the cells beyond them are within 4.5 % of the largest tension (measured 3.7 %)
    # and the median error is 1.5 % of it.
    inner = ~spread.uncertain & np.isfinite(spread.cell_tension)
    cells = sub.edge_cells[(sub.edge_cells >= 0).all(axis=1)]
    second = np.zeros(sub.n_cells, dtype=bool)
    for a, b in ((cells[:, 0], cells[:, 1]), (cells[:, 1], cells[:, 0])):
        second[b[spread.uncertain[a] & ~spread.uncertain[b]]] = True
    err = np.abs(spread.cell_tension - truth.tension[keep])
    scale = np.abs(truth.tension).max()
    assert (inner & ~second).sum() > 10
    assert err[inner & ~second].max() < 0.045 * scale
    assert np.median(err[inner]) < 0.02 * scale


def test_a_wider_point_spread_leaves_out_a_wider_band():
    # The share is relative to each force's nearest element, so the band keeps growing
    # with the spread (an absolute share would fall below any threshold once the
    # spread covers many elements, and leave out nothing).
    net, truth = tissue(n=400, seed=5)
    grid = element_grid(net)
    field = tr.grid_tractions(net, truth.pressure, truth.edge_tension,
                              element_size=grid.spacing)
    sub, _ = window_network(net, 1.0, net.box[0] - 1.0)
    dropped = [inf.grid_system(sub, field, outside="unknown", psf=m * grid.spacing)
               .diagnostics["elements_dropped_unknown_outside"] for m in (0, 0.5, 1, 2, 4)]
    assert np.all(np.diff(dropped) > 0)
    # A spread that reaches past the whole window leaves nothing to use, and says so.
    small, _ = window_network(net, 6.0, 12.0)
    with pytest.raises(InputError, match="no traction element over the tissue"):
        inf.grid_system(small, field, outside="unknown", psf=4 * grid.spacing)


def test_bad_psf_is_refused():
    net, truth = tissue(n=36)
    grid = element_grid(net)
    for bad in (-1.0, np.nan, "wide"):
        with pytest.raises(InputError, match="psf"):
            grid_operator(net, grid, psf=bad)
    with pytest.raises(InputError, match="psf"):
        spread_kernel(np.zeros((1, 2)), grid, 0.0)


@pytest.mark.parametrize("blur", [0.0, 0.3])
def test_the_point_spread_width_is_estimated_from_the_data(blur):
    net, truth = tissue(n=100, seed=4)
    grid = element_grid(net)
    field = tr.blurred_grid_tractions(net, truth.pressure, truth.edge_tension,
                                      element_size=grid.spacing, psf=blur * D)
    field = ex.add_traction_noise(field, snr=10, rng=np.random.default_rng(5))
    est = estimate_psf(net, field)
    # GCV on 100 cells locates the width to a few percent of a cell diameter;
    # exact-element data (blur 0) are best modelled without spread.
    assert est.psf == pytest.approx(blur * D, abs=0.03 * D)
    assert not est.at_bound
    assert set(est.table.columns) >= {"psf", "psf_elements", "gcv", "weight", "rows"}
    assert est.table["gcv"].min() == pytest.approx(
        est.table.loc[est.table["psf"] == est.psf, "gcv"].iloc[0])


def test_bad_candidates_are_refused():
    net, truth = tissue(n=36)
    field = tr.grid_tractions(net, truth.pressure, truth.edge_tension,
                              element_size=element_grid(net).spacing)
    with pytest.raises(InputError, match="candidates"):
        estimate_psf(net, field, candidates=[0.5])
    with pytest.raises(InputError, match="candidates"):
        estimate_psf(net, field, candidates=[-1.0, 0.5])
    with pytest.raises(InputError, match="TractionField"):
        estimate_psf(net, "field.csv")
