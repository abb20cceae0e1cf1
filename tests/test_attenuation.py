"""The errors-in-variables correction against exact answers.

Ground truth: shape-based pressures and tensions of small periodic SPV tissues and
their blurred tractions (``blurred_grid_tractions``, independent of the inference's
point-spread model). The junction errors are Gaussian noise added to the true
vertices with seeded generators.
"""

import dataclasses
import warnings

import numpy as np
import pytest
import scipy.sparse as sp

from tests.networks import window_network
from tfminfer import InputError, spv
from tfminfer import attenuation as at
from tfminfer import inference as inf
from tfminfer import stress as st
from tfminfer.synthetic import experiment as ex
from tfminfer.synthetic import tractions as tr

D = np.sqrt(4 / np.pi)  # mean diameter of unit-area cells
PSF = 0.25 * D


def tissue(n, seed, p0=3.4, steps=800):
    params = spv.Params(p0=p0, v0=0.5, dr=0.1)
    state = spv.run(spv.init(n, params, rng=seed), params, steps)
    net = spv.to_network(state)
    truth = st.shape_stress(net, ka=1, kp=1, a0=1, p0=p0)
    side = net.box[0]
    h = side / round(side / (0.5 * D))
    field = tr.blurred_grid_tractions(net, truth.pressure, truth.edge_tension, element_size=h,
                                      psf=PSF, oversample=8)
    return net, truth, field


def jitter(net, std, rng):
    return dataclasses.replace(net, vertices=net.vertices + rng.normal(scale=std,
                                                                       size=net.vertices.shape))


@pytest.fixture(scope="module")
def solid():
    return tissue(64, seed=3)


def test_corrected_mean_tension_is_closer_to_the_truth(solid):
    net, truth, field = solid
    # 0.01 cell diameters: 0.2 px at 20 px per cell, where the plain fit loses 5-10 % of the
    # mean tension on this small tissue; four noise draws so that one lucky draw cannot
    # pass. A fixed weight: GCV raises it with the junction noise, and a larger weight of
    # the smoothness prior lowers the mean tension too (not an error in the variables).
    std = 0.01 * D
    plain_err, corrected_err = [], []
    for seed in range(4):
        noisy = jitter(net, std, np.random.default_rng(seed))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", inf.InferenceWarning)
            plain = inf.infer(noisy, field, psf=PSF, regularization=0.03)
            corrected = at.corrected_infer(noisy, field, junction_std=std, psf=PSF,
                                           regularization=0.03)
        plain_err.append(plain.cell_tension.mean() / truth.tension.mean() - 1)
        corrected_err.append(corrected.cell_tension.mean() / truth.tension.mean() - 1)
    plain_err, corrected_err = np.array(plain_err), np.array(corrected_err)
    assert np.all(plain_err < -0.04)  # the attenuation is there to correct
    # Measured: plain -0.087, -0.057, -0.099, -0.047; corrected -0.038, -0.003, -0.050,
    # +0.013 (the draws' scatter on 64 cells). Every draw closer, the mean error below 0.4
    # of the plain one's.
    assert np.all(np.abs(corrected_err) < np.abs(plain_err))
    assert abs(corrected_err.mean()) < 0.4 * abs(plain_err.mean())


def test_shape_prior_correction_moves_kp_and_the_mean_tension_towards_the_truth(solid):
    net, truth, field = solid
    std = 0.01 * D
    for seed in range(3):
        noisy = jitter(net, std, np.random.default_rng(seed))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", inf.InferenceWarning)
            plain = inf.infer(noisy, field, psf=PSF, shape_prior=True)
            corrected = at.corrected_infer(noisy, field, junction_std=std, psf=PSF,
                                           regularization=None, shape_prior=True)
        kp_plain = plain.parameters["shape_model"].parameters["kp"]
        kp_corrected = corrected.parameters["shape_model"].parameters["kp"]
        # Measured (true kp 1): 0.865 -> 0.893, 0.871 -> 0.905, 0.823 -> 0.850. Only part
        # of kp's loss: the shape law's perimeters are noisy too, which is not corrected.
        assert kp_plain < kp_corrected < 1.0
        assert kp_corrected - kp_plain > 0.015
        err = [r.cell_tension.mean() / truth.tension.mean() - 1 for r in (plain, corrected)]
        # Measured: -0.075 -> -0.029, -0.045 -> +0.005, -0.093 -> -0.049.
        assert abs(err[1]) < abs(err[0]) - 0.02


def test_deflated_gcv_weight_undoes_the_rise_from_junction_noise():
    net, _, field = tissue(100, seed=3)
    field = ex.add_traction_noise(field, snr=10, rng=4)
    std = 0.005 * D
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", inf.InferenceWarning)
        still = inf.infer(net, field, psf=PSF, regularization="auto").regularization["weight"]
        for seed in (1, 2):
            plain = inf.infer(jitter(net, std, np.random.default_rng(seed)), field, psf=PSF,
                              regularization="auto")
            n = plain.system.shape[1]
            # No junction noise: exactly GCV's own choice (the residuals and the traces of
            # the hat matrix recovered from its scores agree with its decomposition).
            assert at._deflated_weight(plain.system, sp.csr_matrix((n, n)), "smooth") == (
                plain.regularization["weight"])
            gram = at.operator_noise(plain.system, junction_std=std, psf=PSF).gram
            # Measured: GCV 0.0631 with the noise, 0.0398 without and deflated.
            assert plain.regularization["weight"] > still
            assert at._deflated_weight(plain.system, gram, "smooth") == still


def test_noise_gram_equals_a_monte_carlo_estimate():
    net, _, field = tissue(16, seed=5, steps=300)
    system = inf.grid_system(net, field, psf=PSF)
    # Small errors, so that the first order (the Gram) is the whole story.
    std = 1e-3 * D
    gram = at.operator_noise(system, junction_std=std, psf=PSF).gram.toarray()
    # Sampled with the same fixed-quadrature operator, but all vertices moved together
    # and no derivatives: checks the colouring, the column ownership and the first order.
    build, rows_of = at._operator_builder(net, system.grid, PSF), at._system_rows(system)
    base = rows_of(build(net.vertices)).toarray()
    rng = np.random.default_rng(11)
    samples = []
    for _ in range(300):
        err = rows_of(build(net.vertices + rng.normal(scale=std, size=net.vertices.shape)))
        e = err.toarray() - base
        samples.append(e.T @ e)
    samples = np.array(samples)
    mean = samples.mean(axis=0)
    se = samples.std(axis=0, ddof=1) / np.sqrt(len(samples))
    # The difference is the sampling error: its norm within 1.5 times the expected
    # norm of the sampling error (a chi statistic over ~2000 entries: about 1 +- 0.02).
    assert np.linalg.norm(gram - mean) < 1.5 * np.linalg.norm(se)
    assert np.linalg.norm(se) < 0.1 * np.linalg.norm(gram)  # the test has power
    # The quadratic form of the uniform tension, the mode the noise attenuates most.
    u = np.where(system.column_kind == "tension", 1.0, 0.0)
    forms = np.einsum("i,kij,j->k", u, samples, u)
    assert abs(u @ gram @ u - forms.mean()) < 4 * forms.std(ddof=1) / np.sqrt(forms.size)


def test_no_junction_error_gives_the_plain_estimate(solid):
    net, _, field = solid
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", inf.InferenceWarning)
        plain = inf.infer(net, field, psf=PSF, regularization="auto")
        same = at.corrected_infer(net, field, junction_std=0.0, psf=PSF, regularization="auto")
    np.testing.assert_array_equal(same.pressure, plain.pressure)
    np.testing.assert_array_equal(same.cell_tension, plain.cell_tension)
    np.testing.assert_array_equal(same.cell_stress, plain.cell_stress)


def test_mean_operator_error_equals_a_monte_carlo_estimate():
    net, _, field = tissue(16, seed=5, steps=300)
    system = inf.grid_system(net, field, psf=PSF)
    std = 0.01 * D
    mean = at.operator_noise(system, junction_std=std, psf=PSF).mean.toarray()
    build, rows_of = at._operator_builder(net, system.grid, PSF), at._system_rows(system)
    base = rows_of(build(net.vertices)).toarray()
    rng = np.random.default_rng(12)
    # Antithetic pairs cancel the linear term exactly, leaving the second order (the mean)
    # with a sampling error of fourth order.
    samples = []
    for _ in range(100):
        dx = rng.normal(scale=std, size=net.vertices.shape)
        up, down = rows_of(build(net.vertices + dx)), rows_of(build(net.vertices - dx))
        samples.append(0.5 * (up + down).toarray() - base)
    samples = np.array(samples)
    se = samples.std(axis=0, ddof=1) / np.sqrt(len(samples))
    diff = np.linalg.norm(mean - samples.mean(axis=0))
    # Within 1.5 times the expected norm of the sampling error, which is itself small.
    assert diff < 1.5 * np.linalg.norm(se) + 0.03 * np.linalg.norm(mean)
    assert np.linalg.norm(se) < 0.2 * np.linalg.norm(mean)


def test_predicted_bias_equals_the_monte_carlo_bias(solid):
    # The leading-order bias of the estimate, at a fixed weight, against the mean change of
    # the mean tension over noise draws (the attenuation itself).
    net, _, field = solid
    std = 0.005 * D
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", inf.InferenceWarning)
        plain = inf.infer(net, field, psf=PSF, regularization=0.03)
        rng = np.random.default_rng(21)
        draws = [inf.infer(jitter(net, std, rng), field, psf=PSF, regularization=0.03)
                 for _ in range(8)]
    c = net.n_cells
    x = np.concatenate([plain.pressure, plain.cell_tension])
    solve = at._smooth_solver(plain, "smooth")
    bias = -solve(at._bias_gradient(plain.system, np.full(net.n_vertices, std), PSF, x,
                                    solve)[:, None])[:, 0]
    t = plain.cell_tension.mean()
    changes = np.array([d.cell_tension.mean() - t for d in draws]) / t
    predicted = bias[c:].mean() / t
    assert predicted < -0.01  # there is an attenuation to predict
    assert abs(predicted - changes.mean()) < 3 * changes.std(ddof=1) / np.sqrt(changes.size)


def test_a_free_colony_with_first_moment_rows_is_corrected():
    # The moment rows of a free colony are part of the operator and are differentiated too
    # (operator_noise refuses a system it cannot rebuild to round-off).
    net, truth, _ = tissue(64, seed=3)
    sub, _ = window_network(net, 1.0, net.box[0] - 1.0)
    truth = st.shape_stress(sub, ka=1, kp=1, a0=1, p0=3.4)
    origin = sub.vertices.min(axis=0) - 3.0
    shape = tuple(int(s) for s in np.ceil((sub.vertices.max(axis=0) - origin + 3.0) / 0.5))
    field = ex.smooth_tractions(
        tr.grid_tractions(sub, truth.pressure, truth.edge_tension, element_size=0.5,
                          origin=origin, shape=shape[::-1]), sigma=PSF, periodic=False)
    std = 0.01 * D
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", inf.InferenceWarning)
        exact = inf.infer(sub, field, outside="medium", psf=PSF, regularization=0.03)
        for seed in (0, 1):
            noisy = jitter(sub, std, np.random.default_rng(seed))
            plain = inf.infer(noisy, field, outside="medium", psf=PSF, regularization=0.03)
            noise = at.operator_noise(plain.system, junction_std=std, psf=PSF)
            fixed = at.corrected_infer(noisy, field, junction_std=std, psf=PSF,
                                       outside="medium", regularization=0.03)
            assert "moment_rows" in plain.system.diagnostics
            assert abs(noise.mean[plain.system.row_index < 0]).max() > 0
            eig = np.linalg.eigvalsh(noise.gram.toarray())
            assert eig.min() > -1e-9 * eig.max()
            # Against the fit of the exact geometry (this 24-cell colony's own bias, +11 %
            # on the mean tension, is not the junctions'). Measured: the noise moves the
            # mean tension by -2.8 and -3.6 % of the truth, the corrected one by -0.2, -1.0.
            t = truth.tension.mean()
            moved = [abs(r.cell_tension.mean() - exact.cell_tension.mean()) / t
                     for r in (plain, fixed)]
            assert moved[0] > 0.02
            assert moved[1] < 0.5 * moved[0]


def test_bad_inputs_are_clear(solid):
    net, _, field = solid
    with pytest.raises(InputError, match="junction_std"):
        at.corrected_infer(net, field, junction_std=-0.1, psf=PSF)
    with pytest.raises(InputError, match="junction_std"):
        at.corrected_infer(net, field, junction_std=np.zeros(3), psf=PSF)
    with pytest.raises(InputError, match="field"):
        at.corrected_infer(net, None, junction_std=0.01)
    system = inf.grid_system(net, field, psf=PSF)
    with pytest.raises(InputError, match="psf the system was built with"):
        at.operator_noise(system, junction_std=0.01, psf=2 * PSF)
