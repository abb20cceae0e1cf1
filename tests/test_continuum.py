"""BISM continuum stress maps: analytic fields, the first-moment identity, probed posterior
standard deviations against the dense answer, evidence, per-cell averages, bad input."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import scipy.sparse as sp  # noqa: E402
from scipy import stats  # noqa: E402

from tfminfer import continuum as cm  # noqa: E402
from tfminfer.errors import InputError  # noqa: E402
from tfminfer.plot_continuum import side_by_side  # noqa: E402
from tfminfer.traction import TractionField  # noqa: E402

SIDE = 10.0  # [um]


def analytic_stress(x, y, lx, ly):
    """``σ = sym ∇w`` of ``w = (sin²(πx/lx) cos(πy/ly), cos(πx/lx) sin²(πy/ly))``.

    Free on the edges of ``[0, lx] x [0, ly]`` (``σxx = σxy = 0`` at x = 0, lx and
    ``σyy = σxy = 0`` at y = 0, ly), and a symmetric gradient, which is the form
    of the minimum-norm stress of the ridge prior: BISM should return it.
    """
    kx, ky = np.pi / lx, np.pi / ly
    sxx = kx * np.sin(2 * kx * x) * np.cos(ky * y)
    syy = ky * np.cos(kx * x) * np.sin(2 * ky * y)
    sxy = -0.5 * (ky * np.sin(kx * x) ** 2 * np.sin(ky * y)
                  + kx * np.sin(kx * x) * np.sin(ky * y) ** 2)
    return sxx, syy, sxy


def analytic_field(ny, nx, h, *, unit="Pa"):
    """Element-mean tractions ``div σ`` of :func:`analytic_stress`: face fluxes / h².

    Each face integral by 6-point Gauss-Legendre (exact to round-off for these
    smooth fields); the stress is in nN/um, so Pa tractions are 1e3 times it.
    """
    lx, ly = nx * h, ny * h
    g, w = np.polynomial.legendre.leggauss(6)
    xe, ye = np.arange(nx + 1) * h, np.arange(ny + 1) * h
    along_y = ye[:-1, None] + h * (g[None] + 1) / 2  # (ny, 6)
    along_x = xe[:-1, None] + h * (g[None] + 1) / 2  # (nx, 6)
    vertical = [np.sum(c * w, -1) * h / 2 for c in
                analytic_stress(xe[None, :, None], along_y[:, None, :], lx, ly)]
    horizontal = [np.sum(c * w, -1) * h / 2 for c in
                  analytic_stress(along_x[None, :, :], ye[:, None, None], lx, ly)]
    fxx, _, fxy = vertical
    _, gyy, gxy = horizontal
    fx = np.diff(fxx, axis=1) + np.diff(gxy, axis=0)
    fy = np.diff(fxy, axis=1) + np.diff(gyy, axis=0)
    factor = 1e3 if unit == "Pa" else 1.0
    length = "um" if unit == "Pa" else "sim"
    return TractionField.from_grid(factor * fx / h**2, factor * fy / h**2, element_size=h,
                                   length_unit=length, traction_unit=unit)


def max_error(stress_map, field):
    x, y = np.meshgrid(field.x, field.y)
    exact = analytic_stress(x, y, field.x.size * field.element_size,
                            field.y.size * field.element_size)
    scale = max(np.abs(e).max() for e in exact)
    return max(np.abs(m - e).max() for m, e in
               zip((stress_map.sxx, stress_map.syy, stress_map.sxy), exact, strict=True)) / scale


@pytest.mark.parametrize("prior", cm.PRIORS)
def test_an_analytic_free_stress_field_is_recovered_to_second_order(prior):
    errors = []
    for n in (16, 32):
        field = analytic_field(n, n + 4, SIDE / n)
        m = cm.bism(field, boundary="free", weight=1e-6, posterior_std=False, prior=prior)
        errors.append(max_error(m, field))
    # Measured 2.0 % and 0.52 % (ridge), 1.9 % and 0.49 % (smooth) of the peak stress
    # everywhere, boundary included (the trapezoid-weighted priors keep the edge nodes
    # consistent): 1 % at 32 elements, and second order (ratio ~4) so that a first-order
    # slip (ratio ~2) fails.
    assert errors[1] < 0.01
    assert errors[0] / errors[1] > 3.5
    assert m.unit == "nN/µm"


def test_units_and_the_unknown_boundary():
    pa = analytic_field(24, 24, SIDE / 24)
    sim = analytic_field(24, 24, SIDE / 24, unit="sim")
    a = cm.bism(pa, weight=1e-6, posterior_std=False, prior="ridge")
    b = cm.bism(sim, weight=1e-6, posterior_std=False, prior="ridge")
    # Pa -> nN/um^2 is 1e-3 and the analytic field was scaled by 1e3: the same numbers.
    np.testing.assert_allclose(a.sxx, b.sxx, rtol=1e-9, atol=1e-12)
    assert b.unit == "sim"
    # Without the boundary condition the data are explained as well, by another stress: the
    # free field plus a divergence-free one that the prior prefers once the edge nodes are
    # unknowns (a uniform stress, an Airy field with values on the edge). The boundary
    # condition is information: without it the analytic field is missed by ~40 % (measured
    # 41 % of the peak); with it, by 0.5 %.
    u = cm.bism(pa, boundary="unknown", weight=1e-6, posterior_std=False, prior="ridge")
    rms = np.sqrt(np.mean(pa.tx**2 + pa.ty**2))
    assert u.metadata["mean_residual"] < 1e-3 * rms
    assert max_error(u, pa) > 0.2
    assert u.metadata["n_unknowns"] > a.metadata["n_unknowns"]


@pytest.mark.parametrize("prior", cm.PRIORS)
def test_the_free_map_mean_is_minus_the_first_moment_over_the_area(prior):
    rng = np.random.default_rng(3)
    ny, nx, h = 12, 15, 0.8
    yy, xx = np.mgrid[0:ny, 0:nx]
    # Inward (contractile) tractions plus noise: the mean stress must come out tensile.
    tx = -(xx - (nx - 1) / 2) + rng.normal(scale=0.5, size=(ny, nx))
    ty = -(yy - (ny - 1) / 2) + rng.normal(scale=0.5, size=(ny, nx))
    field = TractionField.from_grid(tx, ty, element_size=h, length_unit="um",
                                    traction_unit="Pa")
    for weight in (1e-4, 0.3):
        m = cm.bism(field, weight=weight, posterior_std=False, prior=prior)
        fitted = TractionField.from_grid(m.fitted_tx, m.fitted_ty, element_size=h,
                                         length_unit="um", traction_unit="Pa")
        area = ny * nx * h * h
        moment = fitted.first_moment()
        # Exact discrete identity of the free finite-volume scheme: round-off only.
        np.testing.assert_allclose(m.mean(), -0.5 * (moment + moment.T) / area,
                                   rtol=1e-9, atol=1e-12)
        assert np.trace(m.mean()) > 0
    # With a small weight the fit is close to the data's own first moment: what it cannot
    # fit is the noise's net force and torque, which no free stress carries (measured
    # 1.0e-3 of the largest component).
    m = cm.bism(field, weight=1e-6, posterior_std=False, prior=prior)
    moment = field.first_moment()
    want = -0.5 * (moment + moment.T) / area
    assert np.abs(m.mean() - want).max() < 2e-3 * np.abs(want).max()


def pressure_field(n, side):
    """Tractions ``∇p`` of an isotropic stress ``σ = p I`` on n x n elements (sim units).

    ``p = cos(2πx/L) cos(2πy/L) + sin(2πx/L) / 2``; element means of ``div σ`` from the
    face integrals of ``p`` (6-point Gauss-Legendre). Returns the field and ``p`` at the
    element centres.
    """
    h = side / n

    def p(x, y):
        k = 2 * np.pi / side
        return np.cos(k * x) * np.cos(k * y) + 0.5 * np.sin(k * x)

    g, w = np.polynomial.legendre.leggauss(6)
    edges = np.arange(n + 1) * h
    along = edges[:-1, None] + h * (g[None] + 1) / 2
    vertical = np.sum(p(edges[None, :, None], along[:, None, :]) * w, -1) * h / 2
    horizontal = np.sum(p(along[None, :, :], edges[:, None, None]) * w, -1) * h / 2
    field = TractionField.from_grid(np.diff(vertical, axis=1) / h**2,
                                    np.diff(horizontal, axis=0) / h**2, element_size=h,
                                    length_unit="sim", traction_unit="sim")
    x, y = np.meshgrid(field.x, field.y)
    return field, p(x, y)


@pytest.mark.parametrize("prior", cm.PRIORS)
def test_a_large_deviatoric_weight_recovers_an_isotropic_stress(prior):
    field, p = pressure_field(32, 10.0)
    exact = p - p.mean()
    slopes = {}
    for deviatoric in (1.0, 1e4):
        m = cm.bism(field, boundary="unknown", weight=1e-6, posterior_std=False, prior=prior,
                    deviatoric=deviatoric)
        sn = m.sn - m.sn.mean()  # a uniform stress exerts no traction
        slopes[deviatoric] = np.sum(sn * exact) / np.sum(exact**2)
        error = np.abs(sn - exact).max() / np.abs(exact).max()
    # A pressure field is half a divergence-free (Airy) field: the Frobenius prior keeps
    # about half of σn (measured slope 0.36 ridge, 0.48 smooth); a prior that expects an
    # isotropic stress returns it (measured 0.62-0.67 % of the peak, shear < 3e-4 of it).
    assert slopes[1.0] < 0.55
    assert error < 0.01 and slopes[1e4] == pytest.approx(1.0, abs=0.01)
    assert np.abs(m.sxy).max() < 1e-3 * np.abs(exact).max()


def dense_std(field, boundary, weight, deviatoric=1.0):
    """Posterior standard deviations of the centre values from dense matrices."""
    shape = field.shape
    free = cm._free_unknowns(shape, boundary, None)
    prior = np.kron(cm.component_weights(deviatoric), np.diag(cm._node_areas(shape).ravel()))
    a = cm.divergence_operator(shape).toarray()[:, free]
    d = 1e-3 * field.element_size * np.concatenate([field.tx.ravel(), field.ty.ravel()])
    precision_prior = prior[free][:, free]
    # Noise variance at its maximum-likelihood value, as bism does.
    cov_d = a @ np.linalg.solve(precision_prior, a.T) + weight * np.eye(a.shape[0])
    v = weight * d @ np.linalg.solve(cov_d, d) / d.size
    cov = v * np.linalg.inv(a.T @ a + weight * precision_prior)
    centre = cm.centre_operator(shape).toarray()
    n = centre.shape[1]
    select = np.zeros((3 * n, free.sum()))
    select[np.flatnonzero(free), np.arange(free.sum())] = 1.0
    q = [centre @ select[c * n:(c + 1) * n] for c in range(3)]
    return [np.sqrt(np.diag(qc @ cov @ qc.T)).reshape(shape) for qc in q]


@pytest.mark.parametrize("boundary", ["free", "unknown"])
@pytest.mark.parametrize(("weight", "deviatoric"), [(1e-3, 1.0), (0.1, 1.0)])
def test_probed_standard_deviations_match_the_dense_posterior(boundary, weight, deviatoric):
    rng = np.random.default_rng(0)
    shape = (14, 17)
    field = TractionField.from_grid(rng.normal(size=shape), rng.normal(size=shape),
                                    element_size=0.7, length_unit="um", traction_unit="Pa")
    exact = dense_std(field, boundary, weight, deviatoric)
    m = cm.bism(field, boundary=boundary, weight=weight, probe_spacing=8, prior="ridge",
                deviatoric=deviatoric)
    # Probing misses the covariances between elements of one colour, 8 elements apart:
    # measured at most 5.3 % of the largest std and 3.2 % median per element (free, w = 1e-3).
    for got, want in zip((m.sxx_std, m.syy_std, m.sxy_std), exact, strict=True):
        assert np.abs(got - want).max() < 0.06 * want.max()
        assert np.median(np.abs(got - want) / want) < 0.05
    # sn = (sxx + syy)/2 takes the probed covariance of the two: between their bounds.
    assert np.all(m.sn_std <= 0.5 * (m.sxx_std + m.syy_std) + 1e-15)
    # Coarser probing is visibly worse, so the check above can fail.
    coarse = cm.bism(field, boundary=boundary, weight=weight, probe_spacing=2, prior="ridge",
                     deviatoric=deviatoric)
    assert np.abs(coarse.sxx_std - exact[0]).max() > 0.1 * exact[0].max()


def dense_smooth(field, boundary, weight):
    """Posterior mean, noise variance and centre-value std of the smooth prior, dense."""
    shape = field.shape
    free = cm._free_unknowns(shape, boundary, None)
    a = cm.divergence_operator(shape).toarray()[:, free]
    d = 1e-3 * field.element_size * np.concatenate([field.tx.ravel(), field.ty.ravel()])
    k = a.T @ a + weight * cm.smooth_precision(shape, free).toarray()
    s = np.linalg.solve(k, a.T @ d)
    v = d @ (d - a @ s) / d.size
    cov = v * np.linalg.inv(k)
    centre = cm.centre_operator(shape).toarray()
    n = centre.shape[1]
    select = np.zeros((3 * n, free.sum()))
    select[np.flatnonzero(free), np.arange(free.sum())] = 1.0
    q = [centre @ select[c * n:(c + 1) * n] for c in range(3)]
    return [np.sqrt(np.diag(qc @ cov @ qc.T)).reshape(shape) for qc in q]


@pytest.mark.parametrize("boundary", ["free", "unknown"])
@pytest.mark.parametrize("weight", [1e-3, 0.1])
def test_probed_smooth_prior_standard_deviations_match_the_dense_posterior(boundary, weight):
    rng = np.random.default_rng(0)
    shape = (14, 17)
    field = TractionField.from_grid(rng.normal(size=shape), rng.normal(size=shape),
                                    element_size=0.7, length_unit="um", traction_unit="Pa")
    exact = dense_smooth(field, boundary, weight)
    m = cm.bism(field, boundary=boundary, weight=weight, probe_spacing=8, prior="smooth")
    # The smoothest 27 modes are exact, the rest probed: measured at most 8.6 % of the
    # largest std and 4.1 % median (free), 2.5 % and 0.6 % (unknown). Without the
    # low-rank part the unknown boundary was 110 % off.
    for got, want in zip((m.sxx_std, m.syy_std, m.sxy_std), exact, strict=True):
        assert np.abs(got - want).max() < 0.10 * want.max()
        assert np.median(np.abs(got - want) / want) < 0.05
    coarse = cm.bism(field, boundary=boundary, weight=weight, probe_spacing=2, prior="smooth")
    # Measured 1.5-14 times the error at spacing 8: the check above can fail.
    assert (np.abs(coarse.sxx_std - exact[0]).max()
            > 1.5 * np.abs(m.sxx_std - exact[0]).max())


@pytest.mark.parametrize(("shape", "boundary"), [((1, 1), "unknown"), ((2, 2), "free"),
                                                 ((1, 7), "free"), ((2, 3), "unknown")])
def test_smooth_prior_std_on_grids_of_a_few_nodes(shape, boundary):
    # Some of the 27 smooth modes coincide on so few (free) nodes: the deflation's inverse
    # was singular (numpy LinAlgError). The grid is smaller than the probe spacing, so every
    # element has its own colour and the probed std is the dense one to round-off.
    rng = np.random.default_rng(1)
    field = TractionField.from_grid(rng.normal(size=shape), rng.normal(size=shape),
                                    element_size=1.0, length_unit="um", traction_unit="Pa")
    exact = dense_smooth(field, boundary, 1e-3)
    m = cm.bism(field, boundary=boundary, weight=1e-3, prior="smooth")
    for got, want in zip((m.sxx_std, m.syy_std, m.sxy_std), exact, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-9 * want.max())


def test_smooth_prior_precision_integrates_the_squared_gradient():
    # A linear nodal field x + 2y on 5 x 7 elements of side 1: ∫ |∇σ|² dA = 5 * 7 * 5
    # exactly by the trapezoid rule, and the amplitude term is ε Σ a_k σ_k² (ε = 1/7²).
    shape = (5, 7)
    y, x = np.mgrid[0:6, 0:8].astype(float)
    field = (x + 2 * y).ravel()
    g = cm.gradient_operator(shape)
    assert np.sum((g @ field) ** 2) == pytest.approx(5 * 7 * 5, rel=1e-12)
    free = np.ones(3 * field.size, dtype=bool)
    p = cm.smooth_precision(shape, free)
    stacked = np.concatenate([field, np.zeros(field.size), field])
    amplitude = np.sum(cm._node_areas(shape).ravel() * field**2) / 49
    # Frobenius weights 1 (xx) and 2 (xy).
    assert stacked @ (p @ stacked) == pytest.approx(3 * (175 + amplitude), rel=1e-12)


def test_smooth_prior_evidence_is_the_gaussian_marginal_likelihood():
    rng = np.random.default_rng(6)
    shape = (5, 6)
    field = TractionField.from_grid(rng.normal(size=shape), rng.normal(size=shape),
                                    element_size=1.0, length_unit="sim", traction_unit="sim")
    m = cm.bism(field, boundary="unknown", weight="evidence", posterior_std=False,
                prior="smooth")
    w = m.metadata["weight"]
    free = cm._free_unknowns(shape, "unknown", None)
    a = cm.divergence_operator(shape).toarray()[:, free]
    d = np.concatenate([field.tx.ravel(), field.ty.ravel()])
    # d = D σ + e, σ ~ N(0, (v / w) P⁻¹), e ~ N(0, v I), v at its maximum-likelihood value.
    cov = w * np.eye(d.size) + a @ np.linalg.solve(cm.smooth_precision(shape, free).toarray(),
                                                   a.T)
    v = w * d @ np.linalg.solve(cov, d) / d.size
    want = stats.multivariate_normal(mean=np.zeros(d.size), cov=v / w * cov).logpdf(d)
    assert m.metadata["log_evidence"] == pytest.approx(want, rel=1e-9)


def test_log_evidence_is_the_gaussian_marginal_likelihood():
    rng = np.random.default_rng(1)
    a = sp.random(30, 45, density=0.2, random_state=2, format="csr")
    d = rng.normal(size=30)
    weight = 0.05
    cov = (a @ a.T).toarray() + weight * np.eye(30)
    v = weight * d @ np.linalg.solve(cov, d) / 30
    want = stats.multivariate_normal(mean=np.zeros(30), cov=v / weight * cov).logpdf(d)
    assert cm.log_evidence(a, d, weight) == pytest.approx(want, rel=1e-10)


@pytest.mark.parametrize("prior", cm.PRIORS)
def test_evidence_rule_picks_the_maximum_of_the_scan(prior):
    field = analytic_field(10, 12, 1.0)
    rng = np.random.default_rng(4)
    noisy = TractionField.from_grid(field.tx + rng.normal(scale=50.0, size=field.shape),
                                    field.ty + rng.normal(scale=50.0, size=field.shape),
                                    element_size=1.0, length_unit="um", traction_unit="Pa")
    m = cm.bism(noisy, weight="evidence", posterior_std=False, prior=prior)
    assert m.metadata["weight_rule"] == "evidence" and m.metadata["prior"] == prior
    best = m.metadata["log_evidence"]
    problem = (cm._Ridge if prior == "ridge" else cm._Smooth)(
        *_problem_arguments(noisy))
    lo, hi = cm.WEIGHT_RANGE
    # A third of a decade either way inside the search range is less likely (the ridge
    # prior's maximum is at the top of the range here: only the lower side is checked).
    others = [w for w in (m.metadata["weight"] * 3, m.metadata["weight"] / 3) if lo <= w <= hi]
    assert others
    for other in others:
        fit = problem.fit(other)
        assert (cm._profile_log_evidence(fit.quad, problem.logdet(fit), fit.residual.size)
                < best)
    assert lo <= m.metadata["weight"] <= hi
    assert np.isfinite(best)
    lc = cm.bism(noisy, weight="lcurve", posterior_std=False, prior=prior)
    assert lc.metadata["weight_rule"] == "lcurve" and lo <= lc.metadata["weight"] <= hi


def _problem_arguments(field):
    rows = np.concatenate([field.mask.ravel(), field.mask.ravel()])
    free = cm._free_unknowns(field.shape, "free", None)
    data = 1e-3 * field.element_size * np.concatenate([field.tx.ravel(), field.ty.ravel()])
    return (cm.divergence_operator(field.shape)[rows][:, free], free, field.shape, rows, data,
            1.0)


def _superlu(matrix, supernodes, parents, *, analysis=None):
    """The smooth prior's former factor: SuperLU without pivoting, same elimination order."""
    factor = cm._Spd(matrix, np.concatenate(supernodes))
    factor.analysis = None  # nothing symbolic to share
    return factor


@pytest.mark.parametrize("boundary", ["free", "unknown"])
@pytest.mark.parametrize("masked", [False, True])
def test_the_smooth_prior_map_matches_the_superlu_solve(boundary, masked, monkeypatch):
    rng = np.random.default_rng(8)
    shape = (13, 17)
    field = TractionField.from_grid(rng.normal(size=shape), rng.normal(size=shape),
                                    element_size=0.5, length_unit="um", traction_unit="Pa")
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
    tissue = (yy - 6) ** 2 + (xx - 8) ** 2 < 30 if masked else None
    for deviatoric in (1.0, 3.0):
        new = cm.bism(field, boundary=boundary, tissue=tissue, deviatoric=deviatoric,
                      posterior_std=False)
        with monkeypatch.context() as patch:
            patch.setattr(cm, "Cholesky", _superlu)
            old = cm.bism(field, boundary=boundary, tissue=tissue, deviatoric=deviatoric,
                          posterior_std=False)
        # Two direct solves, apart by round-off times the condition number: measured at
        # most 8.9e-11 of the largest stress, except with the unknown boundary and no
        # mask, 4.0e-9, where a uniform stress is held only by w ε (condition ~1e10;
        # both solves are 1-2e-9 from an extended-precision one, next test).
        tolerance = 3e-8 if boundary == "unknown" and not masked else 1e-9
        scale = max(np.nanmax(np.abs(getattr(old, c))) for c in ("sxx", "syy", "sxy"))
        for c in ("sxx", "syy", "sxy"):
            np.testing.assert_array_equal(np.isnan(getattr(new, c)), np.isnan(getattr(old, c)))
            assert np.nanmax(np.abs(getattr(new, c) - getattr(old, c))) < tolerance * scale
        assert new.metadata["n_unknowns"] == old.metadata["n_unknowns"]


def test_the_smooth_prior_solve_is_as_accurate_as_its_condition_allows():
    # Against the solution refined with residuals in extended precision (its corrections
    # stall at 1e-12), on the worst-conditioned case of the previous test.
    rng = np.random.default_rng(8)
    shape = (13, 17)
    free = cm._free_unknowns(shape, "unknown", None)
    rows = np.ones(2 * shape[0] * shape[1], dtype=bool)
    data = 5e-4 * rng.normal(size=rows.size)
    problem = cm._Smooth(cm.divergence_operator(shape)[:, free], free, shape, rows, data, 1.0)
    fit = problem.fit(1e-6)
    k = (problem.gram + 1e-6 * problem.precision).tocsr()
    k_long = sp.csr_matrix((k.data.astype(np.longdouble), k.indices, k.indptr), shape=k.shape)
    exact = fit.nodal.copy()
    for _ in range(3):
        exact += fit.lu.solve((problem.rhs - k_long @ exact.astype(np.longdouble))
                              .astype(float))
    # Measured 1.3e-9 of the largest nodal stress (SuperLU's: 2.2e-9).
    assert np.abs(fit.nodal - exact).max() < 1e-8 * np.abs(exact).max()


def test_a_tissue_mask_sets_the_outside_to_nan_and_carries_no_stress_there():
    field = analytic_field(16, 16, SIDE / 16)
    tissue = np.zeros((16, 16), dtype=bool)
    tissue[3:13, 2:14] = True
    m = cm.bism(field, tissue=tissue, weight=1e-3)
    assert np.isnan(m.sxx[~tissue]).all() and np.isfinite(m.sxx[tissue]).all()
    assert np.isnan(m.sn_std[~tissue]).all() and np.isfinite(m.sn_std[tissue]).all()
    # Elements two away from the tissue touch no tissue node: nothing to explain them with.
    far = np.ones((16, 16), dtype=bool)
    far[2:14, 1:15] = False
    assert np.abs(m.fitted_tx[far]).max() == 0.0


def test_cell_averages_of_a_linear_map():
    h = 1.0
    shape = (10, 12)
    field = TractionField.from_grid(np.zeros(shape), np.zeros(shape), element_size=h,
                                    length_unit="um", traction_unit="Pa")
    base = cm.bism(field, weight=1.0, posterior_std=True)
    x, y = np.meshgrid(field.x, field.y)
    linear = 2.0 * x + 0.5 * y
    stress_map = cm.StressMap(
        sxx=linear, syy=np.ones(shape), sxy=-linear, sn=0.5 * (linear + 1), ss=base.ss,
        sxx_std=np.ones(shape), syy_std=base.syy_std, sxy_std=base.sxy_std,
        sn_std=base.sn_std, ss_std=base.ss_std, fitted_tx=base.fitted_tx,
        fitted_ty=base.fitted_ty, grid=base.grid, length_unit="um", tissue=base.tissue,
        metadata={})
    pixel = 0.25
    labels = np.zeros((48, 60), dtype=np.int32)
    labels[4:20, 8:24] = 3    # x in [2, 6), y in [1, 5): inside the map
    labels[24:40, 40:60] = 7  # x in [10, 15): the last 3 um are off the 12 um map
    got = cm.cell_averages(stress_map, labels, pixel_size=pixel)
    np.testing.assert_array_equal(got.labels, [3, 7])
    # Bilinear interpolation is exact for a linear field between element centres; the
    # first cell lies between centres 0.5 .. 11.5 (x) and 0.5 .. 9.5 (y).
    assert got.sxx[0] == pytest.approx(2.0 * 4.0 + 0.5 * 3.0, rel=1e-12)
    assert got.sxy[0] == pytest.approx(-(2.0 * 4.0 + 0.5 * 3.0), rel=1e-12)
    assert got.syy[0] == pytest.approx(1.0) and got.sxx_std[0] == pytest.approx(1.0)
    assert got.coverage[0] == 1.0 and got.n_pixels[0] == 256
    assert got.coverage[1] == pytest.approx(8 / 20)
    # Pixels in the last half element before an edge take the edge value (x = 11.5, y = 9.5).
    xs = (np.arange(40, 48) + 0.5) * pixel
    ys = (np.arange(24, 40) + 0.5) * pixel
    want = 2.0 * np.minimum(xs, 11.5).mean() + 0.5 * np.minimum(ys, 9.5).mean()
    assert got.sxx[1] == pytest.approx(want, rel=1e-12)


def test_zero_tractions_give_zero_stress_and_bad_input_is_refused():
    field = TractionField.from_grid(np.zeros((6, 6)), np.zeros((6, 6)), element_size=1.0,
                                    length_unit="um", traction_unit="Pa")
    m = cm.bism(field, weight=1.0, posterior_std=False)
    assert np.abs(m.sxx).max() == 0.0 and m.sxx_std is None
    with pytest.raises(InputError, match="TractionField"):
        cm.bism(np.zeros((3, 3)))
    with pytest.raises(InputError, match="boundary"):
        cm.bism(field, boundary="periodic")
    with pytest.raises(InputError, match="weight"):
        cm.bism(field, weight="gcv")
    with pytest.raises(InputError, match="weight"):
        cm.bism(field, weight=-1.0)
    with pytest.raises(InputError, match="tissue"):
        cm.bism(field, tissue=np.ones((5, 6), dtype=bool))
    with pytest.raises(InputError, match="prior"):
        cm.bism(field, prior="laplacian")
    with pytest.raises(InputError, match="deviatoric"):
        cm.bism(field, deviatoric=0.0)
    with pytest.raises(InputError, match="probe_spacing"):
        cm.bism(field, probe_spacing=1)
    masked = TractionField.from_grid(np.full((6, 6), np.nan), np.zeros((6, 6)),
                                     element_size=1.0, length_unit="um", traction_unit="Pa")
    with pytest.raises(InputError, match="no element has valid traction"):
        cm.bism(masked)
    with pytest.raises(InputError, match="labels"):
        cm.cell_averages(m, np.zeros((4, 4)), pixel_size=1.0)
    with pytest.raises(InputError, match="pixel_size"):
        cm.cell_averages(m, np.zeros((4, 4), dtype=int), pixel_size=0.0)


def test_nested_dissection_is_a_permutation():
    for shape in [(1, 1), (3, 1), (5, 7), (40, 33)]:
        order = cm._nested_dissection(shape)
        np.testing.assert_array_equal(np.sort(order), np.arange(shape[0] * shape[1]))


def test_side_by_side_draws_both_panels_on_one_scale():
    field = analytic_field(8, 8, 1.0)
    m = cm.bism(field, posterior_std=False)
    labels = np.zeros((16, 16), dtype=np.int32)
    labels[:8] = 1
    labels[8:] = 2
    fig = side_by_side(m, labels, [0.5, np.nan], pixel_size=0.5, vmax=2.0)
    left, right = fig.axes[:2]
    assert left.images[0].get_clim() == right.images[0].get_clim() == (-2.0, 2.0)
    drawn = right.images[0].get_array()
    assert drawn[0, 0] == 0.5 and drawn.mask[-1, -1]  # NaN drawn as "bad" (grey)
    plt.close(fig)
    with pytest.raises(InputError, match="component"):
        side_by_side(m, labels, [0.5, 1.0], pixel_size=0.5, component="trace")


@pytest.mark.parametrize("prior", ["ridge", "smooth"])
def test_frames_of_one_grid_share_the_unit_covariances(prior, monkeypatch):
    # The posterior covariance does not depend on the tractions: a second frame on the
    # same grid re-uses the first one's probing and gets exactly what it would alone.
    first = analytic_field(12, 14, 1.5)
    rng = np.random.default_rng(3)
    second = TractionField(x=first.x, y=first.y, tx=first.tx + rng.normal(0, 5, first.shape),
                           ty=first.ty + rng.normal(0, 5, first.shape),
                           element_size=first.element_size, length_unit="um",
                           traction_unit="Pa")
    monkeypatch.setattr(cm, "_COVARIANCES", {})
    alone = cm.bism(second, boundary="unknown", prior=prior)
    cm._COVARIANCES.clear()
    cm.bism(first, boundary="unknown", prior=prior)
    calls = []
    real = cm._posterior_variances
    monkeypatch.setattr(cm, "_posterior_variances",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    shared = cm.bism(second, boundary="unknown", prior=prior)
    assert calls == []
    for name in ("sxx_std", "syy_std", "sxy_std", "sn_std"):
        np.testing.assert_array_equal(getattr(shared, name), getattr(alone, name))
    # Another weight is another posterior.
    cm.bism(second, boundary="unknown", prior=prior, weight=1e-3)
    assert calls == [1]


def test_frames_of_one_grid_share_the_smooth_factors_analysis(monkeypatch):
    # The symbolic analysis depends on the grid, the data rows and the free unknowns: a
    # second frame re-uses the first one's and gets exactly what it would alone.
    first = analytic_field(12, 14, 1.5)
    rng = np.random.default_rng(9)
    second = TractionField.from_grid(first.tx + rng.normal(0, 5, first.shape),
                                     first.ty + rng.normal(0, 5, first.shape),
                                     element_size=first.element_size, length_unit="um",
                                     traction_unit="Pa")
    monkeypatch.setattr(cm, "_ANALYSES", {})
    alone = cm.bism(second, posterior_std=False)
    cm._ANALYSES.clear()
    cm.bism(first, posterior_std=False)
    (analysis,) = cm._ANALYSES.values()
    shared = cm.bism(second, posterior_std=False)
    assert list(cm._ANALYSES.values()) == [analysis]
    for name in ("sxx", "syy", "sxy"):
        np.testing.assert_array_equal(getattr(shared, name), getattr(alone, name))
    # Another boundary is another pattern: a second entry.
    cm.bism(second, boundary="unknown", posterior_std=False)
    assert len(cm._ANALYSES) == 2
