"""Shape-prior inference against exact answers.

Ground truth: SPV tissues whose pressures and tensions are their shape-based
values (:func:`tfminfer.stress.shape_stress`), so the shape law holds exactly
with known ``(ka, a0, kp, p0)``, and the exact vertex or gridded tractions they
exert. With exact data the true parameters and zero deviations make both the
residual and the prior term vanish, so they are the minimiser for every
weight and only round-off remains; with noise the parameters must scatter as
their standard errors say; with heterogeneous moduli the deviations must carry
what the shape law misses.
"""

import dataclasses

import numpy as np
import pytest

from tests.networks import window_network
from tfminfer import InputError, spv
from tfminfer import inference as inf
from tfminfer import shape_prior as shp
from tfminfer import stress as st
from tfminfer.network import cell_areas, cell_perimeters
from tfminfer.synthetic import tractions as tr

D = np.sqrt(4 / np.pi)  # mean diameter of unit-area cells
KA, KP, A0, P0 = 1.0, 1.0, 1.0, 3.8


def spv_network(n, seed, steps=1000):
    params = spv.Params(p0=P0, v0=0.5, dr=0.1)
    return spv.to_network(spv.run(spv.init(n, params, rng=seed), params, steps))


@pytest.fixture(scope="module")
def periodic():
    net = spv_network(36, 1)
    return net, st.shape_stress(net, ka=KA, kp=KP, a0=A0, p0=P0)


@pytest.fixture(scope="module")
def colony():
    """A free colony: the cells of a window of an SPV tissue, medium all around."""
    sub, _ = window_network(spv_network(100, 6), 1.0, np.sqrt(100) - 1.0)
    return sub, st.shape_stress(sub, ka=KA, kp=KP, a0=A0, p0=P0)


def exact_vertex_system(net, truth, model="cell"):
    return inf.vertex_system(net, tr.vertex_tractions(net, truth.pressure, truth.edge_tension),
                             tension_model=model)


def exact_grid_system(net, truth, model="cell"):
    side = net.box[0]
    h = side / round(side / (0.5 * D))
    field = tr.grid_tractions(net, truth.pressure, truth.edge_tension, element_size=h)
    return inf.grid_system(net, field, tension_model=model)


def true_unknowns(system, truth, *, gauge):
    """The truth in the system's column order, with zero mean pressure if ``gauge``."""
    pressure = truth.pressure - (truth.pressure.mean() if gauge else 0.0)
    tension = truth.tension if system.tension_model == "cell" else truth.edge_tension
    return np.concatenate([pressure, tension])


@pytest.mark.parametrize("model", ["cell", "edge"])
@pytest.mark.parametrize("kind", ["vertex", "grid"])
def test_exact_tractions_give_the_parameters(periodic, kind, model):
    net, truth = periodic
    system = (exact_vertex_system if kind == "vertex" else exact_grid_system)(net, truth, model)
    fit = shp.fit_shape_model(system)
    # Round-off only (condition numbers ~1e2-1e3): 1e-9 relative leaves a wide margin.
    assert fit.parameters["ka"] == pytest.approx(KA, rel=1e-9)
    assert fit.parameters["kp"] == pytest.approx(KP, rel=1e-9)
    assert fit.parameters["p0"] == pytest.approx(P0, rel=1e-9)
    np.testing.assert_allclose(fit.theta[[0, 2, 3]], [-2 * KA, 2 * KP, -2 * KP * P0], rtol=1e-9)
    # Periodic box: a uniform pressure exerts no force, so a0 is not identifiable.
    assert np.isnan(fit.parameters["a0"]) and np.isnan(fit.parameter_stderr["a0"])
    assert np.isnan(fit.theta[1]) and "uniform pressure" in fit.undetermined["a0"]
    assert set(fit.undetermined) == {"a0"}
    assert fit.info["gauge"] == "zero mean pressure (uniform pressure exerts no force)"
    expect = true_unknowns(system, truth, gauge=True)
    scale = np.abs(expect).max()
    # An unknown without equations (in the grid edge model: an edge lying in one
    # element, whose tension exerts no net force on it) is NaN, as in solve;
    # the shape model still predicts it.
    ok = fit.info["determined"]
    np.testing.assert_array_equal(np.isfinite(fit.x), ok)
    assert ok.all() == (kind == "vertex" or model == "cell")
    assert np.abs(fit.x[ok] - expect[ok]).max() < 1e-9 * scale
    assert np.abs(fit.predicted - expect).max() < 1e-9 * scale
    assert np.abs(fit.deviations[ok]).max() < 1e-9 * scale
    assert fit.explained == pytest.approx(1.0, abs=1e-12)
    assert fit.explained_full == pytest.approx(1.0, abs=1e-12)
    assert all(np.isfinite(fit.parameter_stderr[k]) for k in ("ka", "kp", "p0"))


@pytest.mark.parametrize("model", ["cell", "edge"])
@pytest.mark.parametrize("kind", ["vertex", "grid"])
def test_a_medium_boundary_fixes_a0(colony, kind, model):
    sub, truth = colony
    if kind == "vertex":
        system = exact_vertex_system(sub, truth, model)
    else:
        origin = sub.vertices.min(axis=0) - 3.0
        shape = np.ceil((sub.vertices.max(axis=0) - origin + 3.0) / 0.5).astype(int)
        field = tr.grid_tractions(sub, truth.pressure, truth.edge_tension, element_size=0.5,
                                  origin=origin, shape=(int(shape[1]), int(shape[0])))
        system = inf.grid_system(sub, field, tension_model=model)
        assert (system.row_index < 0).sum() == 3  # the free colony's first-moment rows
    fit = shp.fit_shape_model(system)
    assert fit.info["gauge"] == "medium pressure 0 at the tissue edge"
    assert fit.undetermined == {}
    for name, value in (("ka", KA), ("a0", A0), ("kp", KP), ("p0", P0)):
        assert fit.parameters[name] == pytest.approx(value, rel=1e-9)
    # Absolute pressures: no gauge shift. In the edge model an outer edge's
    # tension is its one cell's, c P + d: the medium side adds nothing.
    expect = true_unknowns(system, truth, gauge=False)
    ok = fit.info["determined"]
    assert np.abs(fit.x[ok] - expect[ok]).max() < 1e-9 * np.abs(expect).max()
    assert np.abs(fit.predicted - expect).max() < 1e-9 * np.abs(expect).max()


def test_noisy_parameters_scatter_as_their_standard_errors(periodic):
    net, truth = periodic
    vt = tr.vertex_tractions(net, truth.pressure, truth.edge_tension)
    sigma = 0.1 * np.sqrt(np.mean(vt**2))  # noise per component, 10 % of the rms force
    expect = true_unknowns(exact_vertex_system(net, truth), truth, gauge=True)
    z, zx, noise = [], [], []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        system = inf.vertex_system(net, vt + rng.normal(scale=sigma, size=vt.shape))
        fit = shp.fit_shape_model(system)
        z.append([(fit.parameters[k] - v) / fit.parameter_stderr[k]
                  for k, v in (("ka", KA), ("kp", KP), ("p0", P0))])
        zx.append((fit.x - expect) / fit.stderr)
        noise.append(fit.noise)
    z, zx = np.array(z), np.array(zx)
    # 20 realisations: the rms of 20 standard normals lies in [0.6, 1.4] with
    # probability > 99 % (measured 0.90, 1.20, 1.25); no single error beyond 4 sigma.
    rms = np.sqrt(np.mean(z**2, axis=0))
    assert np.all((rms > 0.6) & (rms < 1.4)), rms
    assert np.abs(z).max() < 4.0
    # The unknowns' errors too (measured rms 0.84 for pressures, 0.98 for tensions).
    assert 0.6 < np.sqrt(np.mean(zx**2)) < 1.4
    # The noise estimate: sigma from 144 rows, minus what the deviations absorb (~6 %).
    assert np.mean(noise) == pytest.approx(sigma, rel=0.15)


def heterogeneous():
    """Half the cells with ka doubled; truth per cell from its own ka (shape_stress broadcasts)."""
    net = spv_network(64, 1)
    stiff = np.random.default_rng(0).permutation(net.n_cells) < net.n_cells // 2
    ka = np.where(stiff, 2 * KA, KA)
    truth = st.shape_stress(net, ka=ka, kp=KP, a0=A0, p0=P0)
    # Independent check of the truth: the per-cell law itself.
    np.testing.assert_allclose(truth.pressure, -2 * ka * (cell_areas(net) - A0), rtol=1e-12)
    extra = -2 * (ka - KA) * (cell_areas(net) - A0)  # what the stiff cells add
    return net, truth, stiff, extra


@pytest.mark.parametrize("noise", [0.0, 0.05])
def test_deviations_carry_heterogeneous_moduli(noise):
    net, truth, stiff, extra = heterogeneous()
    c = net.n_cells
    vt = tr.vertex_tractions(net, truth.pressure, truth.edge_tension)
    rng = np.random.default_rng(1)
    vt = vt + rng.normal(scale=noise * np.sqrt(np.mean(vt**2)), size=vt.shape)
    fit = shp.fit_shape_model(inf.vertex_system(net, vt))
    p_true = truth.pressure - truth.pressure.mean()
    # The shape law with one ka misses the stiff cells' extra pressure...
    assert fit.explained < 0.99  # measured 0.981 (tension forces dominate the rows)
    assert fit.explained_full > fit.explained
    assert 1.2 < fit.parameters["ka"] < 1.7  # between the two moduli (measured 1.42, 1.41)
    # ...which the deviations carry: among the stiff cells their deviation is
    # the extra pressure less the fitted ka's share, a linear function of it.
    r = np.corrcoef(fit.deviations[:c][stiff], extra[stiff])[0, 1]
    assert r > (0.999 if noise == 0 else 0.9)  # measured 1.000 and 0.962
    # The full fit reproduces the true pressures far better than the shape law alone.
    err_full = np.abs(fit.x[:c] - p_true).max()
    err_shape = np.abs(fit.predicted[:c] - p_true).max()
    if noise == 0:
        # Exact data: the evidence leaves the deviations to the tractions
        # (weight at its lower bound; measured error ratio 2e-5).
        assert fit.info["regularization"]["at_bound"] and fit.weight < 0.01
        assert err_full < 1e-3 * err_shape
        # Tensions follow the shape law exactly here, and the fit keeps them.
        assert np.abs(fit.x[c:] - truth.tension).max() < 1e-4 * np.abs(truth.tension).max()
    else:
        assert err_full < 0.5 * err_shape  # measured 0.31


def test_scores_and_errors_match_a_direct_computation(periodic):
    # Recomputed from their definitions with dense matrices: the scores of the
    # weight grid (the restricted marginal likelihood of
    # rhs ~ N(C theta, s2 (I + F F^T / w^2)) with theta flat and s2 at its
    # maximum; GCV from the hat matrix of the joint ridge problem), and the
    # posterior mean and covariance of the unknowns at a fixed weight.
    net, truth = periodic
    vt = tr.vertex_tractions(net, truth.pressure, truth.edge_tension)
    rng = np.random.default_rng(3)
    system = inf.vertex_system(net, vt + rng.normal(scale=0.05, size=vt.shape))
    a, b = system.matrix.toarray(), system.rhs
    m, n = a.shape
    c = net.n_cells
    norms = np.linalg.norm(a, axis=0)
    w = np.r_[np.full(c, np.sqrt(np.mean(norms[:c] ** 2))),
              np.full(c, np.sqrt(np.mean(norms[c:] ** 2)))]
    f = a / w
    basis = np.zeros((n, 3))  # (a, c, d); b exerts no force in the periodic box
    basis[:c, 0] = cell_areas(net)
    basis[c:, 1] = cell_perimeters(net)
    basis[c:, 2] = 1.0
    cm = a @ basis

    def reml(w2):
        cov = np.eye(m) + f @ f.T / w2
        ci = np.linalg.inv(cov)
        g = cm.T @ ci @ cm
        theta = np.linalg.solve(g, cm.T @ ci @ b)
        res = b - cm @ theta
        s2 = res @ ci @ res / (m - 3)
        return 0.5 * (np.linalg.slogdet(cov)[1] + (m - 3) * np.log(s2) + np.linalg.slogdet(g)[1])

    def gcv(w2):
        gj = np.hstack([cm, f])
        penalty = np.diag(np.r_[np.zeros(3), np.ones(n)])
        hat = gj @ np.linalg.solve(gj.T @ gj + w2 * penalty, gj.T)
        res = hat @ b - b
        return m * (res @ res) / (m - np.trace(hat)) ** 2

    for rule, direct in (("evidence", reml), ("gcv", gcv)):
        reg = shp.fit_shape_model(system, weight=rule).info["regularization"]
        weights2 = np.asarray(reg["weights"]) ** 2
        pick = [2, 6, 10]  # weights^2 of 1e-4, 1, 1e4
        found = np.asarray(reg["scores"])[pick]
        expect = np.array([direct(w2) for w2 in weights2[pick]])
        if rule == "evidence":  # equal up to a constant
            found, expect = found - found[0], expect - expect[0]
        np.testing.assert_allclose(found, expect, rtol=1e-7, atol=1e-7 * np.abs(expect).max())

    weight = 0.5
    fit = shp.fit_shape_model(system, weight=weight)
    gj = np.hstack([cm, f])
    k = gj.T @ gj + weight**2 * np.diag(np.r_[np.zeros(3), np.ones(n)])
    z = np.linalg.solve(k, gj.T @ b)
    objective = np.sum((gj @ z - b) ** 2) + weight**2 * np.sum(z[3:] ** 2)
    cov_z = objective / (m - 3) * np.linalg.inv(k)
    to_x = np.hstack([basis, np.diag(1 / w)])
    gauge = np.eye(n)
    gauge[:c, :c] -= 1.0 / c  # zero mean pressure
    x = gauge @ to_x @ z
    cov_x = gauge @ to_x @ cov_z @ to_x.T @ gauge.T
    np.testing.assert_allclose(fit.x, x, rtol=0, atol=1e-10 * np.abs(x).max())
    np.testing.assert_allclose(fit.stderr, np.sqrt(np.diag(cov_x)), rtol=1e-7)
    dev = gauge @ np.diag(1 / w)
    np.testing.assert_allclose(fit.deviation_stderr,
                               np.sqrt(np.diag(dev @ cov_z[3:, 3:] @ dev.T)), rtol=1e-7)
    assert fit.parameter_stderr["ka"] == pytest.approx(0.5 * np.sqrt(cov_z[0, 0]), rel=1e-7)
    assert fit.noise == pytest.approx(np.sqrt(objective / (m - 3)), rel=1e-9)


def test_sparse_algebra_agrees_with_dense(monkeypatch):
    net, truth, stiff, _ = heterogeneous()
    vt = tr.vertex_tractions(net, truth.pressure, truth.edge_tension)
    rng = np.random.default_rng(2)
    system = inf.vertex_system(net, vt + rng.normal(scale=0.05 * np.sqrt(np.mean(vt**2)),
                                                    size=vt.shape))
    dense = shp.fit_shape_model(system)
    assert dense.info["method"] == "shape-prior dense" and dense.info["stderr_method"] == "exact"
    monkeypatch.setattr(shp, "DENSE_LIMIT", 0)
    exact = shp.fit_shape_model(system, uncertainty="exact")
    approx = shp.fit_shape_model(system)
    assert exact.info["method"] == "shape-prior sparse"
    # Same model, two factorisations: agreement to round-off.
    assert exact.weight == pytest.approx(dense.weight, rel=1e-8)
    np.testing.assert_allclose(exact.x, dense.x, rtol=0, atol=1e-10 * np.abs(dense.x).max())
    np.testing.assert_allclose(exact.stderr, dense.stderr, rtol=1e-8)
    np.testing.assert_allclose(exact.deviation_stderr, dense.deviation_stderr, rtol=1e-8)
    for k in ("ka", "kp", "p0"):
        assert exact.parameter_stderr[k] == pytest.approx(dense.parameter_stderr[k], rel=1e-8)
    # The default above the limit: approximate errors, exact parameters' errors.
    assert approx.info["stderr_method"] == "diagonal"
    assert np.all(np.isfinite(approx.stderr)) and np.all(approx.stderr > 0)
    assert approx.parameter_stderr["kp"] == pytest.approx(dense.parameter_stderr["kp"], rel=1e-8)
    with pytest.raises(InputError, match="gcv"):
        shp.fit_shape_model(system, weight="gcv")


def test_fit_stands_in_for_solve(periodic):
    net, truth = periodic
    system = exact_grid_system(net, truth)
    x, info = inf.solve(system, method="pinv")
    fit = shp.fit_shape_model(system, weight=1.0)
    assert set(info) <= set(fit.info)
    assert fit.weight == 1.0 and fit.info["regularization"]["rule"] == "fixed"
    assert fit.info["stderr_method"] == "exact" and fit.info["rank"] == info["rank"]
    # Exact data: both give the truth, in the same gauge.
    assert np.abs(fit.x - x).max() < 1e-9 * np.abs(x).max()
    np.testing.assert_array_equal(fit.info["determined"], info["determined"])
    assert fit.info["residual"].shape == info["residual"].shape
    none = shp.fit_shape_model(system, uncertainty="none")
    assert none.info["stderr_method"] == "none" and np.isnan(none.stderr).all()


def test_bad_input_is_clear(periodic):
    net, truth = periodic
    system = exact_vertex_system(net, truth)
    with pytest.raises(InputError, match="ForceBalanceSystem"):
        shp.fit_shape_model(system.matrix)
    with pytest.raises(InputError, match="tension_model"):
        shp.fit_shape_model(dataclasses.replace(system, tension_model="junction"))
    for bad in (0.0, -1.0, np.nan, np.inf, "magic", True, None):
        with pytest.raises(InputError, match="weight"):
            shp.fit_shape_model(system, weight=bad)
    with pytest.raises(InputError, match="uncertainty"):
        shp.fit_shape_model(system, uncertainty="maybe")
    with pytest.raises(InputError, match="all zero"):
        shp.fit_shape_model(inf.vertex_system(net))
