"""FTTC: the kernels against independent solutions, the inversion, options and bad input.

Independent truths used here: the closed-form rectangle integrals of the Boussinesq
kernel checked against numerical quadrature; the exact real-space displacement of a
known load (tfminfer.fttc.halfspace_displacements, no Fourier kernel); Navier's
equations in a bonded layer solved numerically (scipy solve_bvp); the thin-layer
limit u = H t / mu; exact identities (round trips, drift invariance).
"""

import math
import warnings

import numpy as np
import pytest
from scipy import integrate, ndimage

from tfminfer.displacement import DisplacementField
from tfminfer.errors import InputError
from tfminfer.fttc import (
    WeightWarning,
    _eigen_compliances,
    _Gel,
    _rectangle_integrals,
    displacements_from_traction,
    halfspace_displacements,
    traction_from_displacements,
)
from tfminfer.traction import TractionField

E, NU = 1.0e4, 0.45


def field(tx, ty, h=1.0):
    return TractionField.from_grid(tx, ty, element_size=h, length_unit="um", traction_unit="Pa")


def spot(h, fov=64.0):
    """A contractile Gaussian spot of width 4 um at the centre of an fov x fov grid [Pa]."""
    n = int(round(fov / h))
    c = (np.arange(n) + 0.5) * h - fov / 2
    x, y = np.meshgrid(c, c)
    g = np.exp(-(x**2 + y**2) / 32.0)
    return field(-100 * x / 4 * g, -100 * y / 4 * g, h)


def rel(a, b):
    return float(np.sqrt(np.sum((a - b) ** 2) / np.sum(b**2)))


# ---------------------------------------------------------------- the real-space reference


@pytest.mark.parametrize("box", [(1.0, 2.0, 0.5, 3.0), (-3.0, -1.0, -0.5, 0.7)])
def test_rectangle_integrals_match_quadrature(box):
    x0, x1, y0, y1 = box
    closed = _rectangle_integrals(*(np.array(v) for v in box))
    kernels = (lambda y, x: x * x / np.hypot(x, y) ** 3,
               lambda y, x: x * y / np.hypot(x, y) ** 3,
               lambda y, x: y * y / np.hypot(x, y) ** 3)
    for value, kern in zip(closed, kernels, strict=True):
        numeric, _ = integrate.dblquad(kern, x0, x1, y0, y1, epsabs=1e-12, epsrel=1e-11)
        assert float(value) == pytest.approx(numeric, rel=1e-9)  # quadrature accuracy


def test_self_element_integral_is_the_known_square_value():
    # int over a unit square of 1/r from its centre = 4 ln(1 + sqrt 2)
    ixx, ixy, iyy = _rectangle_integrals(*(np.array(v) for v in (-0.5, 0.5, -0.5, 0.5)))
    assert float(ixx + iyy) == pytest.approx(4 * math.log(1 + math.sqrt(2)), rel=1e-13)
    assert float(ixy) == pytest.approx(0.0, abs=1e-15)


def test_sign_a_load_pushes_the_gel_its_way_and_comes_back_positive():
    tx = np.zeros((32, 32))
    tx[16, 16] = 500.0
    tx[16, 24] = -500.0  # zero net force, so the k = 0 mode lost by FTTC holds nothing
    u = halfspace_displacements(field(tx, np.zeros_like(tx)), young=E, poisson=NU)
    assert u.ux[16, 16] > 0 and u.ux[16, 24] < 0
    t = traction_from_displacements(u, young=E, poisson=NU, weight=0.0)
    assert t.tx[16, 16] > 250 and t.tx[16, 24] < -250
    assert t.metadata["convention"] == "traction exerted by the tissue on the substrate"


def test_fourier_forward_model_agrees_with_real_space_closer_on_finer_grids():
    errs = []
    for h in (2.0, 1.0, 0.5):
        t = spot(h, fov=32.0)
        n = t.shape[0]
        real = halfspace_displacements(t, young=E, poisson=NU)
        fourier = displacements_from_traction(t, young=E, poisson=NU, pad=(8 * n, 8 * n))
        errs.append(rel(fourier.ux, real.ux))
    # discretisation of the kernel: second order in h (observed ratio ~3.3 per halving)
    assert errs[0] < 1e-2 and errs[1] < errs[0] / 2.5 and errs[2] < errs[1] / 2.5


def test_halfspace_inversion_error_shrinks_with_refinement():
    errs = []
    for h in (4.0, 2.0, 1.0):
        t = spot(h)
        u = halfspace_displacements(t, young=E, poisson=NU)
        r = traction_from_displacements(u, young=E, poisson=NU, weight=0.0)
        n = t.shape[0]
        q = np.s_[n // 4: 3 * n // 4, n // 4: 3 * n // 4]  # away from the cut field of view
        errs.append(rel(np.stack([r.tx[q], r.ty[q]]), np.stack([t.tx[q], t.ty[q]])))
    # measured 3.2e-2, 1.4e-2, 5.1e-3 (docs/validation/fttc.md)
    assert errs[0] < 0.05 and errs[1] < 0.6 * errs[0] and errs[2] < 0.6 * errs[1]
    assert errs[2] < 0.01


# ---------------------------------------------------------------- finite thickness


def _layer_par_compliance(kh, nu):
    """g_par E k of a bonded layer, k = 1: Navier's equations solved numerically in z."""
    mu = 1.0 / (2 * (1 + nu))
    lam = nu / ((1 + nu) * (1 - 2 * nu))
    m = lam + 2 * mu
    z = np.linspace(-kh, 0.0, 40)

    def rhs(_z, y):
        u, w, du, dw = y
        return np.vstack([du, dw, (m * u - (lam + mu) * dw) / mu, (mu * w + (lam + mu) * du) / m])

    def bc(bottom, top):  # bonded base; shear traction 1 and no normal stress on top
        return np.array([bottom[0], bottom[1], mu * (top[2] + top[1]) - 1.0,
                         -lam * top[0] + m * top[3]])

    sol = integrate.solve_bvp(rhs, bc, z, np.zeros((4, z.size)), tol=1e-10, max_nodes=20000)
    assert sol.success
    return float(sol.sol(0.0)[0])


@pytest.mark.parametrize("nu", [0.3, 0.49])
@pytest.mark.parametrize("kh", [0.1, 1.0, 4.0])
def test_finite_thickness_kernel_matches_navier_in_the_layer(nu, kh):
    g_par, g_perp = _eigen_compliances(np.array([1.0]), _Gel(1.0, nu, kh))
    assert g_par[0] == pytest.approx(_layer_par_compliance(kh, nu), rel=1e-8)  # BVP tol
    # the antiplane mode solves mu (u'' - k^2 u) = 0 in closed form: tanh(kH) / (mu k)
    assert g_perp[0] == pytest.approx(2 * (1 + nu) * math.tanh(kh), rel=1e-14)


def test_thin_and_thick_gel_limits():
    nu = 0.49
    k = np.array([1e-3, 1e-2])
    g_par, g_perp = _eigen_compliances(k, _Gel(1.0, nu, 1.0))
    h_over_mu = 2 * (1 + nu)  # H = E = 1
    # corrections are O((kH)^2): 1e-4 relative at kH = 1e-2
    np.testing.assert_allclose(g_par, h_over_mu, rtol=2e-4)
    np.testing.assert_allclose(g_perp, h_over_mu, rtol=1e-4)
    k = np.array([30.0, 300.0, 3000.0])  # kH up to 3000: no overflow in cosh
    thick = _eigen_compliances(k, _Gel(1.0, nu, 1.0))
    half = _eigen_compliances(k, _Gel(1.0, nu, math.inf))
    np.testing.assert_allclose(thick, half, rtol=1e-12)


def test_thin_gel_inversion_is_shear_of_the_layer():
    # long wavelengths on a 1 um gel: t = mu u / H to O((kH)^2)
    n, h, thick = 64, 4.0, 1.0
    c = (np.arange(n) + 0.5) * h
    x, y = np.meshgrid(c, c)
    ux = 0.1 * np.sin(2 * np.pi * x / (n * h)) * np.cos(2 * np.pi * y / (n * h))
    uy = 0.05 * np.cos(2 * np.pi * x / (n * h))
    u = DisplacementField.from_grid(ux, uy, element_size=h, length_unit="um")
    t = traction_from_displacements(u, young=E, poisson=NU, thickness=thick, weight=0.0,
                                    pad=False)
    mu = E / (2 * (1 + NU))
    kh = 2 * np.pi * math.sqrt(2) / (n * h) * thick
    np.testing.assert_allclose(t.tx, mu * ux / thick, atol=kh**2 * mu * 0.1 / thick)
    np.testing.assert_allclose(t.ty, mu * uy / thick, atol=kh**2 * mu * 0.1 / thick)
    assert t.metadata["thickness_um"] == thick


# ---------------------------------------------------------------- inversion and options


def test_round_trip_through_the_forward_model_is_exact_without_padding():
    rng = np.random.default_rng(3)
    tx, ty = rng.standard_normal((2, 24, 30)) * 50
    tx -= tx.mean()
    ty -= ty.mean()
    t = field(tx, ty, 1.5)
    for thick in (None, 20.0):
        u = displacements_from_traction(t, young=E, poisson=NU, thickness=thick, pad=False)
        back = traction_from_displacements(u, young=E, poisson=NU, thickness=thick,
                                           weight=0.0, pad=False)
        # the Nyquist lines of the even axis lose their off-diagonal coupling (Butler)
        assert rel(back.tx, tx) < 0.05 and rel(back.ty, ty) < 0.05


def test_round_trip_is_exact_on_odd_grids():
    rng = np.random.default_rng(4)
    tx, ty = rng.standard_normal((2, 25, 31)) * 50
    tx -= tx.mean()
    ty -= ty.mean()
    t = field(tx, ty)
    u = displacements_from_traction(t, young=E, poisson=0.5, pad=False)
    back = traction_from_displacements(u, young=E, poisson=0.5, weight=0.0, pad=False)
    np.testing.assert_allclose(back.tx, tx, atol=1e-9 * 50)
    np.testing.assert_allclose(back.ty, ty, atol=1e-9 * 50)


def test_given_weight_is_tikhonov_mode_by_mode():
    # a single shear-free Fourier mode: t = g / (g^2 + lambda^2) u, g = (1 - nu) 2(1+nu)/(E k)
    n, h = 32, 1.0
    k = 2 * np.pi * 4 / (n * h)
    x = (np.arange(n) + 0.5) * h
    ux = np.tile(0.01 * np.cos(k * x), (n, 1))
    u = DisplacementField.from_grid(ux, np.zeros_like(ux), element_size=h, length_unit="um")
    lam = 2e-11  # m/Pa
    t = traction_from_displacements(u, young=E, poisson=NU, weight=lam, pad=False)
    g = (1 - NU) * 2 * (1 + NU) / (E * k)  # um/Pa
    lam_um = lam * 1e6
    np.testing.assert_allclose(t.tx, g / (g * g + lam_um**2) * ux, rtol=1e-10, atol=1e-12)
    assert t.metadata["weight_m_per_Pa"] == lam and t.metadata["weight_choice"] == "given"


@pytest.mark.parametrize("kind", ["gcv", "bayes"])
def test_weight_choice_is_near_the_best_weight_for_white_tractions(kind):
    rng = np.random.default_rng(20260513)
    n = 64
    tx, ty = rng.standard_normal((2, n, n)) * 100
    t = field(tx, ty)
    u = displacements_from_traction(t, young=E, poisson=NU, pad=False)
    s = 0.1 * float(np.std(u.ux))
    un = DisplacementField.from_grid(u.ux + s * rng.standard_normal((n, n)),
                                     u.uy + s * rng.standard_normal((n, n)),
                                     element_size=1.0, length_unit="um")
    errs = [rel(np.stack([r.tx, r.ty]), np.stack([tx, ty])) for r in (
        traction_from_displacements(un, young=E, poisson=NU, weight=w, pad=False)
        for w in np.logspace(-12, -9, 13))]
    chosen = traction_from_displacements(un, young=E, poisson=NU, weight=kind, pad=False)
    got = rel(np.stack([chosen.tx, chosen.ty]), np.stack([tx, ty]))
    # within 3 % of the best of 13 weights: the criteria's model (white prior, white noise)
    assert got < 1.03 * min(errs)
    assert chosen.metadata["weight_choice"] == kind
    assert not chosen.metadata["weight_at_search_bound"]


def test_weight_choice_warns_when_the_data_do_not_determine_it():
    t = spot(1.0, fov=32.0)
    u = displacements_from_traction(t, young=E, poisson=NU, pad=False)  # noise-free
    with pytest.warns(WeightWarning, match="end of the searched weights"):
        r = traction_from_displacements(u, young=E, poisson=NU, weight="gcv", pad=False)
    assert r.metadata["weight_at_search_bound"]


def test_lcurve_weight_is_the_corner_of_the_brute_force_curve():
    rng = np.random.default_rng(5)
    t = spot(1.0)
    u = displacements_from_traction(t, young=E, poisson=NU, pad=False)
    s = 0.05 * float(np.std(u.ux))
    un = DisplacementField.from_grid(u.ux + s * rng.standard_normal(u.shape),
                                     u.uy + s * rng.standard_normal(u.shape),
                                     element_size=1.0, length_unit="um")
    with warnings.catch_warnings():
        warnings.simplefilter("error", WeightWarning)
        chosen = traction_from_displacements(un, young=E, poisson=NU, weight="lcurve",
                                             pad=False).metadata["weight_m_per_Pa"]
    # the L-curve from actual inversions: residual of the forward model, traction norm
    logs = np.linspace(np.log(1e-10), np.log(3e-9), 141)
    rho, eta = [], []
    for w in np.exp(logs):
        r = traction_from_displacements(un, young=E, poisson=NU, weight=w, pad=False)
        back = displacements_from_traction(r, young=E, poisson=NU, pad=False)
        res = [b - (a - a.mean()) for a, b in ((un.ux, back.ux), (un.uy, back.uy))]
        rho.append(0.5 * np.log(sum(np.sum(x**2) for x in res)))
        eta.append(0.5 * np.log(np.sum(r.tx**2 + r.ty**2)))
    d_rho, d_eta = np.gradient(rho, logs), np.gradient(eta, logs)
    curv = (d_rho * np.gradient(d_eta, logs) - np.gradient(d_rho, logs) * d_eta) / (
        d_rho**2 + d_eta**2) ** 1.5
    corner = math.exp(logs[1:-1][np.argmin(curv[1:-1])])
    # both on grids of ~2.5 % steps in lambda; the compliance binning adds < 1 %
    assert chosen == pytest.approx(corner, rel=0.06)


def test_drift_removal_makes_a_uniform_offset_irrelevant():
    t = spot(2.0)
    u = halfspace_displacements(t, young=E, poisson=NU)
    shifted = DisplacementField.from_grid(u.ux + 0.3, u.uy - 0.2, element_size=2.0,
                                          length_unit="um")
    background = np.zeros(u.shape, dtype=bool)
    background[:3, :] = True
    for drift in ("mean", "margin", background):
        a = traction_from_displacements(u, young=E, poisson=NU, weight=0.0, drift=drift)
        b = traction_from_displacements(shifted, young=E, poisson=NU, weight=0.0, drift=drift)
        np.testing.assert_allclose(b.tx, a.tx, atol=1e-9)
        np.testing.assert_allclose(b.ty, a.ty, atol=1e-9)
    b = traction_from_displacements(shifted, young=E, poisson=NU, weight=0.0, drift="mean")
    assert b.metadata["drift_um"][0] == pytest.approx(0.3 + float(u.ux.mean()), abs=1e-12)
    # without drift removal the zero padding turns the offset into edge tractions
    c = traction_from_displacements(shifted, young=E, poisson=NU, weight=0.0)
    assert np.abs(c.tx - a.tx).max() > 10.0


def test_padding_options():
    t = spot(2.0, fov=32.0)
    u = halfspace_displacements(t, young=E, poisson=NU)
    assert traction_from_displacements(u, young=E, poisson=NU, weight=0.0,
                                       pad=False).metadata["fft_shape"] == [16, 16]
    assert traction_from_displacements(u, young=E, poisson=NU, weight=0.0,
                                       pad=(18, 20)).metadata["fft_shape"] == [18, 20]
    auto = traction_from_displacements(u, young=E, poisson=NU, weight=0.0).metadata
    assert auto["fft_shape"][0] >= 32 and auto["fft_shape"][1] >= 32


def test_filter_sigma_is_in_micrometres():
    t = spot(2.0)
    u = halfspace_displacements(t, young=E, poisson=NU)
    plain = traction_from_displacements(u, young=E, poisson=NU, weight=0.0)
    filtered = traction_from_displacements(u, young=E, poisson=NU, weight=0.0, filter_sigma=3.0)
    np.testing.assert_allclose(filtered.tx, ndimage.gaussian_filter(plain.tx, 1.5), atol=1e-12)
    assert filtered.metadata["filter_sigma_um"] == 3.0


def test_nan_holes_are_masked_not_propagated():
    t = spot(1.0)
    u = halfspace_displacements(t, young=E, poisson=NU)
    ux = np.array(u.ux)
    ux[5:8, 50:53] = np.nan  # a hole far (~24 um) from the spot
    holed = DisplacementField.from_grid(ux, u.uy, element_size=1.0, length_unit="um")
    for sigma in (None, 2.0):
        r = traction_from_displacements(holed, young=E, poisson=NU, weight=0.0,
                                        filter_sigma=sigma)
        full = traction_from_displacements(u, young=E, poisson=NU, weight=0.0,
                                           filter_sigma=sigma)
        assert not r.mask[5:8, 50:53].any() and r.mask.sum() == r.mask.size - 9
        assert np.all(np.isfinite(r.tx)) and np.all(np.isfinite(r.ty))
        assert r.metadata["holes"] == 9
        # the spot itself barely changes: the hole's displacement is ~1 % of the peak
        q = np.s_[24:40, 24:40]
        assert rel(r.tx[q], full.tx[q]) < 0.02


def test_metadata_records_gel_regularisation_and_method():
    t = spot(2.0, fov=32.0)
    u = halfspace_displacements(t, young=E, poisson=NU)
    m = traction_from_displacements(u, young=E, poisson=NU, weight=1e-11).metadata
    assert m["young_Pa"] == E and m["poisson"] == NU and m["thickness_um"] == "inf"
    assert "Boussinesq" in m["method"] and "Tikhonov" in m["regularisation"]
    assert m["weight_relative"] == pytest.approx(1e-11 / (2 * (1 + NU) * 2e-6 / E))
    m = traction_from_displacements(u, young=E, poisson=NU, thickness=50.0,
                                    weight=1e-11).metadata
    assert m["thickness_um"] == 50.0 and "finite-thickness" in m["method"]


# ---------------------------------------------------------------- bad input


def _u():
    return DisplacementField.from_grid(np.zeros((8, 8)), np.zeros((8, 8)), element_size=1.0,
                                       length_unit="um")


@pytest.mark.parametrize("kwargs, match", [
    (dict(poisson=0.0), "poisson must be a Poisson ratio in \\(0, 0.5\\]"),
    (dict(poisson=0.6), "poisson must be a Poisson ratio in \\(0, 0.5\\]"),
    (dict(poisson=-0.3), "poisson"),
    (dict(young=0.0), "young must be a positive finite number \\[Pa\\]"),
    (dict(young=-5.0), "young"),
    (dict(thickness=0.0), "thickness must be a positive finite number \\[µm\\]"),
    (dict(thickness=-10.0), "thickness"),
    (dict(weight="best"), "weight: expected a number >= 0"),
    (dict(weight=-1e-10), "weight must be a finite number >= 0 \\[m/Pa\\]"),
    (dict(filter_sigma=0.0), "filter_sigma"),
    (dict(pad=(4, 4)), "pad: expected True"),
    (dict(drift="edges"), "drift: expected None, 'mean', 'margin'"),
    (dict(drift=np.ones((3, 3), dtype=bool)), "drift: a mask must be a boolean array"),
    (dict(drift=np.zeros((8, 8), dtype=bool)), "holds no valid displacement"),
])
def test_bad_parameters_are_named(kwargs, match):
    args = dict(young=E, poisson=NU, weight=0.0)
    args.update(kwargs)
    with pytest.raises(InputError, match=match):
        traction_from_displacements(_u(), **args)


def test_bad_fields_are_refused():
    with pytest.raises(InputError, match="no valid displacement"):
        traction_from_displacements(
            DisplacementField.from_grid(np.full((4, 4), np.nan), np.zeros((4, 4)),
                                        element_size=1.0, length_unit="um"),
            young=E, poisson=NU)
    sim = DisplacementField.from_grid(np.zeros((4, 4)), np.zeros((4, 4)), element_size=1.0,
                                      length_unit="sim")
    with pytest.raises(InputError, match="FTTC needs µm"):
        traction_from_displacements(sim, young=E, poisson=NU)
    with pytest.raises(InputError, match="expected a DisplacementField"):
        traction_from_displacements(np.zeros((4, 4)), young=E, poisson=NU)
    with pytest.raises(InputError, match="needs at least 2 x 2"):
        traction_from_displacements(
            DisplacementField.from_grid(np.ones((1, 5)), np.ones((1, 5)), element_size=1.0,
                                        length_unit="um"), young=E, poisson=NU)
    with pytest.raises(InputError, match="the grid is not regular"):
        DisplacementField(x=[0.0, 1.0, 3.0], y=[0.0, 1.0], ux=np.zeros((2, 3)),
                          uy=np.zeros((2, 3)), element_size=1.0, length_unit="um")
