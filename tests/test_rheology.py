"""Tests for tfminfer.rheology against independent truth.

Truth comes from direct O(n^2) sums, analytic correlation functions (AR(1) /
Ornstein-Uhlenbeck, exponential, linear), the exact free active Brownian
particle MSD and regular hexagons. Statistical tolerances are derived in the
test that uses them.
"""

from __future__ import annotations

import dataclasses
import doctest
import math

import numpy as np
import pytest
from scipy.signal import lfilter

from tests.correlation_reference import direct_autocorrelation
from tfminfer import rheology
from tfminfer.errors import InputError
from tfminfer.rheology import (
    STRESS_THRESHOLD,
    TRACTION_THRESHOLD,
    autocorrelation,
    correlation_time,
    effective_diffusivity,
    free_abp_msd,
    green_kubo_from_correlation,
    green_kubo_viscosity,
    msd,
    shape_index_series,
)

# --------------------------------------------------------------------------- references


def direct_msd(pos, n_lags):
    """O(n^2 N) pooled MSD over all pairs of present frames."""
    present = ~np.isnan(pos).any(axis=2)
    n = pos.shape[0]
    out = np.empty(n_lags)
    for m in range(n_lags):
        d = pos[m:] - pos[: n - m]
        valid = present[m:] & present[: n - m]
        out[m] = (d**2).sum(axis=2)[valid].sum() / valid.sum()
    return out


def simulate_free_abp(rng, n_particles, n_steps, dt, dr, v0):
    """Euler-Maruyama free active Brownian particles: positions (n_steps + 1, N, 2)."""
    theta0 = rng.uniform(0.0, 2.0 * np.pi, n_particles)
    kicks = math.sqrt(2.0 * dr * dt) * rng.standard_normal((n_steps, n_particles))
    theta = theta0 + np.concatenate([np.zeros((1, n_particles)), np.cumsum(kicks, axis=0)])
    steps = v0 * dt * np.stack([np.cos(theta[:-1]), np.sin(theta[:-1])], axis=-1)
    return np.concatenate([np.zeros((1, n_particles, 2)), np.cumsum(steps, axis=0)])


def assert_close_to_scale(actual, expected, rtol):
    """Agreement to rtol relative to the curve's scale max|expected| (per-lag values
    of a zero-mean correlation can be ~0, where a pointwise relative error means nothing)."""
    scale = np.nanmax(np.abs(expected))
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=rtol * scale)


# --------------------------------------------------------------------------- autocorrelation


@pytest.mark.parametrize("subtract_mean", [False, True])
@pytest.mark.parametrize("shape", [(257,), (120, 4, 2)])
def test_autocorrelation_matches_direct_sum(shape, subtract_mean):
    rng = np.random.default_rng(11)
    x = rng.normal(0.3, 1.0, shape)
    got = autocorrelation(x, subtract_mean=subtract_mean)
    want = direct_autocorrelation(x, shape[0], subtract_mean)
    assert got.shape == want.shape == shape
    # FFT round-off is ~1e-15 of the curve's scale C(0).
    assert_close_to_scale(got, want, 1e-12)


@pytest.mark.parametrize("subtract_mean", [False, True])
def test_autocorrelation_nan_gaps_are_masked(subtract_mean):
    rng = np.random.default_rng(12)
    x = rng.normal(0.5, 1.0, (300, 3))
    x[rng.random(x.shape) < 0.2] = np.nan
    x[40:90, 1] = np.nan  # a long gap
    got = autocorrelation(x, subtract_mean=subtract_mean, max_lag=250)
    want = direct_autocorrelation(x, 251, subtract_mean)
    assert_close_to_scale(got, want, 1e-12)


def test_autocorrelation_lag_without_valid_pairs_is_nan():
    x = np.array([1.0, 2.0, np.nan, np.nan, 3.0])
    c = autocorrelation(x)
    # lag 2: pairs (0,2) (1,3) (2,4) all involve a NaN.
    assert np.isnan(c[2])
    np.testing.assert_allclose(c[[0, 1, 3, 4]], [14 / 3, 2.0, 6.0, 3.0], rtol=1e-14)


def test_autocorrelation_max_lag_is_a_prefix_and_constants_are_flat():
    rng = np.random.default_rng(13)
    x = rng.normal(size=500)
    full = autocorrelation(x)
    np.testing.assert_allclose(
        autocorrelation(x, max_lag=37), full[:38], rtol=1e-12, atol=1e-12 * full[0]
    )
    np.testing.assert_allclose(autocorrelation(np.full(64, 3.0)), 9.0, rtol=1e-12)
    assert autocorrelation(x, max_lag=0).shape == (1,)
    np.testing.assert_allclose(
        autocorrelation(x, subtract_mean=True, max_lag=0)[0], x.var(), rtol=1e-12
    )


def test_autocorrelation_of_ou_process_gives_analytic_correlation_time():
    # AR(1) x_{k+1} = a x_k + sqrt(1 - a^2) xi_k with a = exp(-h / tau_c) is an exactly
    # sampled stationary Ornstein-Uhlenbeck process: C(tau) = exp(-tau / tau_c), so
    # tau_m(0.01) = ln(100) tau_c = 4.605 tau_c.
    rng = np.random.default_rng(14)
    tau_c, h, n, n_series = 1.0, 0.1, 20_000, 200
    a = math.exp(-h / tau_c)
    drive = math.sqrt(1 - a * a) * rng.standard_normal((n, n_series))
    drive[0] = rng.standard_normal(n_series)  # stationary start
    x = lfilter([1.0], [1.0, -a], drive, axis=0)
    n_lags = 201
    c = autocorrelation(x, max_lag=n_lags - 1).mean(axis=1)
    result = correlation_time(np.arange(n_lags) * h, c, threshold=STRESS_THRESHOLD)
    assert result.reached
    # Bartlett: at lags where C ~ 0 the estimate r(k) has variance
    # (1 + a^2) / (1 - a^2) / n per series, averaged over n_series series.
    # A ratio error dr shifts the crossing by dr / |d(C/C0)/dtau| = dr tau_c / 0.01.
    sigma_r = math.sqrt((1 + a * a) / (1 - a * a) / (n * n_series))  # 0.0016
    sigma_tau = sigma_r * tau_c / STRESS_THRESHOLD  # 0.16 tau_c
    assert abs(result.value - math.log(100) * tau_c) < 4 * sigma_tau


# --------------------------------------------------------------------------- correlation time


def test_correlation_time_interpolates_linearly():
    t = np.arange(11.0)
    result = correlation_time(t, 2.0 * (1 - t / 10), threshold=0.25)
    assert result.reached and result.value == pytest.approx(7.5, rel=1e-14)
    assert result.threshold == 0.25 and result.max_lag_time == 10.0
    # A sample exactly at the threshold is not "below": the crossing is that sample.
    hit = correlation_time(t, 1 - t / 10, threshold=0.3)
    assert hit.value == pytest.approx(7.0, rel=1e-14)
    # Exponential on a coarse grid: the chord between the bracketing samples.
    tc = np.arange(0.0, 20.0, 0.5)
    c = np.exp(-tc)
    k = np.flatnonzero(c < 0.02)[0]
    want = tc[k - 1] + (c[k - 1] - 0.02) / (c[k - 1] - c[k]) * 0.5
    got = correlation_time(tc, c, threshold=TRACTION_THRESHOLD)
    assert got.value == pytest.approx(want, rel=1e-14)
    assert abs(got.value - math.log(50)) < 0.1  # chord error of a convex curve


def test_correlation_time_not_reached_is_explicit():
    t = np.arange(50.0)
    slow = np.exp(-t / 1000)
    result = correlation_time(t, slow, threshold=0.01)
    assert not result.reached and result.value is None
    assert "not reached" in result.message and result.max_lag_time == 49.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.value = 1.0


def test_correlation_time_stops_at_undefined_lags():
    t = np.arange(6.0)
    c = np.array([1.0, 0.5, 0.2, np.nan, 0.001, 0.0])
    result = correlation_time(t, c, threshold=0.01)
    assert not result.reached and result.value is None
    assert "undefined" in result.message
    # A crossing before the NaN is still found.
    assert correlation_time(t, c, threshold=0.3).value == pytest.approx(5 / 3)


# --------------------------------------------------------------------------- Green-Kubo


def test_green_kubo_on_exponential_correlation():
    # int_0^tau_m C0 exp(-t / tau_c) dt = tau_c C0 (1 - threshold) at tau_m = tau_c ln(1/thr).
    tau_c, c0, h = 2.0, 3.0, 1e-3
    t = np.arange(0.0, 30.0, h)
    area, v0, dr, mu = 100.0, 0.5, 0.2, 2.0
    r = green_kubo_from_correlation(t, c0 * np.exp(-t / tau_c), area=area, v0=v0, dr=dr, mu=mu)
    exact = tau_c * c0 * (1 - STRESS_THRESHOLD)
    # Trapezoid error ~ (h / tau_c)^2 / 12 relative = 2e-8.
    assert r.reached and r.integral == pytest.approx(exact, rel=1e-6)
    assert r.correlation_time.value == pytest.approx(tau_c * math.log(100), rel=1e-6)
    kbt = v0**2 / (2 * mu * dr)
    assert r.kbt_eff == pytest.approx(kbt, rel=1e-15)
    assert r.viscosity == pytest.approx(area / kbt * exact, rel=1e-6)
    assert not r.lag_times.flags.writeable and not r.correlation.flags.writeable


def test_green_kubo_partial_interval_is_exact_for_a_linear_curve():
    t = np.arange(11.0)
    r = green_kubo_from_correlation(t, 1 - t / 10, area=1.0, v0=1.0, dr=0.5, threshold=0.25)
    # int_0^7.5 (1 - t/10) dt = 7.5 - 7.5^2 / 20; trapezoid is exact on a line.
    assert r.integral == pytest.approx(7.5 - 7.5**2 / 20, rel=1e-14)
    assert r.viscosity == pytest.approx(r.integral, rel=1e-14)  # kB T_eff = 1


def test_green_kubo_viscosity_of_ou_stress_series():
    rng = np.random.default_rng(21)
    tau_c, h, n, c0 = 1.0, 0.1, 200_000, 4.0
    a = math.exp(-h / tau_c)
    drive = math.sqrt(c0 * (1 - a * a)) * rng.standard_normal(n)
    drive[0] = math.sqrt(c0) * rng.standard_normal()
    sigma = lfilter([1.0], [1.0, -a], drive)
    r = green_kubo_viscosity(sigma, interval=h, area=100.0, v0=1.0, dr=1.0, max_lag=400)
    # Same pipeline by hand.
    c = autocorrelation(sigma, max_lag=400)
    by_hand = green_kubo_from_correlation(np.arange(401) * h, c, area=100.0, v0=1.0, dr=1.0)
    assert r.viscosity == pytest.approx(by_hand.viscosity, rel=1e-14)
    np.testing.assert_array_equal(r.correlation, c)
    # The integral of an estimated correlation over ~tau_m has a relative standard error
    # of order sqrt(2 tau_m / T) = sqrt(2 * 4.6 / 20000) = 0.02; allow 4 sigma.
    assert r.integral == pytest.approx(tau_c * c0 * (1 - STRESS_THRESHOLD), rel=0.08)
    assert r.viscosity == pytest.approx(100.0 / 0.5 * r.integral, rel=1e-14)


def test_green_kubo_not_reached_gives_no_number():
    sigma = 1.0 + 0.01 * np.sin(np.arange(200) / 50)  # a frozen (solid) shear stress
    r = green_kubo_viscosity(sigma, interval=0.5, area=10.0, v0=0.1, dr=1.0)
    assert not r.reached and r.viscosity is None and r.integral is None
    assert r.correlation_time.value is None and "not determined" in r.message
    assert r.lag_times[-1] == pytest.approx(199 * 0.5)


# --------------------------------------------------------------------------- MSD


@pytest.mark.parametrize("d", [2, 3])
def test_msd_matches_direct_sum(d):
    rng = np.random.default_rng(31)
    # Random walks far from the origin: centring keeps the FFT round-off small.
    pos = 50.0 + np.cumsum(rng.normal(size=(240, 7, d)), axis=0)
    lags, got = msd(pos, interval=0.25)
    want = direct_msd(pos, 240)
    np.testing.assert_allclose(lags, 0.25 * np.arange(240), rtol=1e-15)
    assert got[0] == 0.0
    np.testing.assert_allclose(got[1:], want[1:], rtol=1e-10)
    _, short = msd(pos, max_lag=30)
    np.testing.assert_allclose(short, got[:31], rtol=1e-10, atol=1e-300)


def test_msd_with_nan_gaps_matches_masked_direct_sum():
    rng = np.random.default_rng(32)
    pos = 20.0 + np.cumsum(rng.normal(size=(200, 6, 2)), axis=0)
    pos[rng.random((200, 6)) < 0.15] = np.nan
    pos[50:120, 2] = np.nan  # a cell lost for a while
    pos[10, 4, 1] = np.nan  # one NaN coordinate drops the whole position
    _, got = msd(pos, interval=1.0, max_lag=150)
    want = direct_msd(pos, 151)
    np.testing.assert_allclose(got[1:], want[1:], rtol=1e-10)


def test_msd_lag_without_pairs_is_nan():
    pos = np.zeros((4, 1, 2))
    pos[:, 0, 0] = [0.0, 1.0, np.nan, 3.0]
    pos[2] = np.nan
    _, got = msd(pos)
    # lag 2: pairs (0,2), (1,3) -> (1,3) valid: 4; lag 1: (0,1) only: 1; lag 3: 9.
    np.testing.assert_allclose(got, [0.0, 1.0, 4.0, 9.0], rtol=1e-12)
    pos[1] = np.nan
    pos[3] = np.nan
    _, lone = msd(pos)
    assert lone[0] == 0.0 and np.isnan(lone[1:]).all()


@pytest.fixture(scope="module")
def free_abp():
    """200 free ABPs x 20 000 Euler-Maruyama steps, dt 0.01, dr 1, v0 1 (record T = 200).

    The MSD is computed for 10 interleaved groups of 20 particles; their mean is the
    all-particle MSD (equal groups) and their spread gives the statistical error.
    """
    rng = np.random.default_rng(41)
    dt, dr, v0 = 0.01, 1.0, 1.0
    pos = simulate_free_abp(rng, 200, 20_000, dt, dr, v0)
    groups = [msd(pos[:, g::10], interval=dt) for g in range(10)]
    lags = groups[0][0]
    curves = np.array([c for _, c in groups])
    return {"dt": dt, "dr": dr, "v0": v0, "lags": lags, "curves": curves, "pos": pos}


def test_msd_of_free_abp_follows_the_persistent_random_walk(free_abp):
    lags, curves = free_abp["lags"], free_abp["curves"]
    keep = (lags > 0) & (lags <= 20.0)  # 20 persistence times, 10 % of the record
    mean = curves.mean(axis=0)[keep]
    sigma = curves.std(axis=0, ddof=1)[keep] / math.sqrt(curves.shape[0])
    theory = free_abp_msd(lags[keep], v0=free_abp["v0"], dr=free_abp["dr"])
    # Statistical: 5 sigma of the group mean (10 groups). Systematic: Euler-Maruyama
    # moves straight over each step, so its MSD exceeds the continuous one by at most
    # dr dt / 3 = 0.33 % (at the first lag; ~1e-5 at t >> 1/dr); allow 0.4 %.
    assert np.all(np.abs(mean - theory) <= 5 * sigma + 0.004 * theory)
    # And plainly: within 3 % of the formula everywhere up to t = 20.
    assert np.max(np.abs(mean / theory - 1)) < 0.03


def test_effective_diffusivity_of_free_abp_is_one(free_abp):
    lags, curves = free_abp["lags"], free_abp["curves"]
    kw = {"v0": free_abp["v0"], "dr": free_abp["dr"]}
    fit = effective_diffusivity(lags, curves.mean(axis=0), **kw)
    assert fit.fit_from == pytest.approx(20.0) and fit.fit_to == pytest.approx(100.0)
    assert fit.d0 == 0.5 and fit.n_points == 8001
    per_group = [effective_diffusivity(lags, c, **kw).d_eff for c in curves]
    sigma = np.std(per_group, ddof=1) / math.sqrt(len(per_group))  # ~0.03 here
    assert fit.d_eff == pytest.approx(np.mean(per_group), rel=1e-12)
    assert abs(fit.d_eff - 1.0) < 4 * sigma


def test_msd_of_pure_diffusion_is_4dt():
    rng = np.random.default_rng(51)
    n_part, n, dt, diff = 500, 2000, 0.1, 0.7
    pos = np.cumsum(math.sqrt(2 * diff * dt) * rng.normal(size=(n, n_part, 2)), axis=0)
    lags, got = msd(pos, interval=dt, max_lag=200)
    # Time-averaged MSD of 1-D Brownian motion at lag k of n frames has relative variance
    # (4/3)(k/n) to leading order (Qian, Sheetz & Elson 1991); two independent coordinates
    # halve it and n_part particles divide it. Allow 5 sigma (+ 0.1 % for the k/n terms).
    k = np.arange(1, 201)
    sigma_rel = np.sqrt((4 / 3) * (k / n) / 2 / n_part)
    deviation = np.abs(got[1:] / (4 * diff * lags[1:]) - 1)
    np.testing.assert_array_less(deviation, 5 * sigma_rel + 1e-3)


def test_effective_diffusivity_recovers_exact_lines():
    t = np.linspace(0.0, 400.0, 4001)
    line = effective_diffusivity(t, 4 * 0.3 * t + 2.0, v0=1.0, dr=2.0)
    assert line.d_s == pytest.approx(0.3, rel=1e-12)
    assert line.intercept == pytest.approx(2.0, rel=1e-9)
    assert line.d_eff == pytest.approx(0.3 / 0.25, rel=1e-12)
    # Exact free-ABP curve: slope 4 D_0 and intercept -4 D_0 / dr beyond 10 / dr.
    abp = effective_diffusivity(t, free_abp_msd(t, v0=2.0, dr=0.5), v0=2.0, dr=0.5)
    assert abp.fit_from == pytest.approx(40.0) and abp.fit_to == pytest.approx(200.0)
    assert abp.d_eff == pytest.approx(1.0, abs=1e-6)
    assert abp.intercept == pytest.approx(-4 * 4.0 / 0.5, rel=1e-4)
    window = effective_diffusivity(t, 4 * 0.3 * t, v0=1.0, dr=2.0, fit_from=1.0, fit_to=2.0)
    assert window.n_points == 11 and window.d_s == pytest.approx(0.3, rel=1e-12)


def test_effective_diffusivity_flags_short_records():
    t = np.linspace(0.0, 15.0, 151)  # 15 persistence times at dr = 1 (< 20 needed)
    with pytest.raises(InputError, match="too short to reach the long-time regime"):
        effective_diffusivity(t, free_abp_msd(t, v0=1.0, dr=1.0), v0=1.0, dr=1.0)
    with pytest.raises(InputError, match="holds 1 MSD samples"):
        effective_diffusivity(t, t, v0=1.0, dr=1.0, fit_from=2.0, fit_to=2.05)
    y = 4 * t
    y[100] = np.nan
    with pytest.raises(InputError, match="NaN"):
        effective_diffusivity(t, y, v0=1.0, dr=1.0, fit_from=5.0, fit_to=14.0)


def test_free_abp_msd_limits_and_forms():
    v0, dr = 1.5, 0.4
    tau = 1 / dr
    t = np.array([0.0, 1e-6, 1e-4, 9.99e-4 / dr, 1.001e-3 / dr, 0.3, 2.0, 50.0])
    got = free_abp_msd(t, v0=v0, dr=dr)
    # Second (persistence-time) form of the MSD, evaluated in extended precision.
    tl = t.astype(np.longdouble)
    ref = 2 * v0**2 * tau**2 * (tl / tau - 1 + np.exp(-tl / tau))
    np.testing.assert_allclose(got[3:], ref[3:].astype(float), rtol=1e-9)
    # Small t: ballistic v0^2 t^2 (1 - x / 3 + x^2 / 12), x = dr t (next term x^3 / 60).
    x = dr * t[:3]
    np.testing.assert_allclose(got[:3], v0**2 * t[:3] ** 2 * (1 - x / 3 + x**2 / 12), rtol=1e-12)
    # Large t: 4 D_0 (t - tau).
    assert free_abp_msd(1e6, v0=v0, dr=dr) == pytest.approx(
        4 * v0**2 / (2 * dr) * (1e6 - tau), rel=1e-12
    )
    assert isinstance(free_abp_msd(2.0, v0=v0, dr=dr), float)
    assert free_abp_msd(np.ones((2, 3)), v0=0.0, dr=dr).shape == (2, 3)


# --------------------------------------------------------------------------- shape index


def test_shape_index_of_regular_hexagons():
    side = np.array([[0.5, 1.0, 2.0], [1.0, 1.0, 1.0]])
    areas = 1.5 * math.sqrt(3) * side**2
    perimeters = 6 * side
    q = shape_index_series(areas, perimeters)
    want = 2 * math.sqrt(6 * math.tan(math.pi / 6))
    assert want == pytest.approx(3.72242, abs=5e-6)
    np.testing.assert_allclose(q, want, rtol=1e-14)
    # NaN cells are left out; a unit square (q = 4) mixes in plainly.
    areas = np.array([[areas[0, 0], 1.0, np.nan]])
    perimeters = np.array([[perimeters[0, 0], 4.0, 3.0]])
    np.testing.assert_allclose(shape_index_series(areas, perimeters), [(want + 4) / 2])
    assert shape_index_series(np.zeros((0, 3)), np.zeros((0, 3))).shape == (0,)


# --------------------------------------------------------------------------- errors


def _err(match, func, *args, **kwargs):
    with pytest.raises(InputError, match=match):
        func(*args, **kwargs)


def test_input_errors_autocorrelation():
    x = np.arange(10.0)
    _err("at least 2 frames", autocorrelation, np.array([1.0]))
    _err("at least 2 frames", autocorrelation, np.float64(1.0))
    _err(r"max_lag must lie in 0\.\.9", autocorrelation, x, max_lag=10)
    _err(r"max_lag must be an integer >= 0", autocorrelation, x, max_lag=-1)
    _err("integer number of frames", autocorrelation, x, max_lag=2.5)
    _err("integer number of frames", autocorrelation, x, max_lag=True)
    # an integral float is a whole number of frames (the shared convention of _checks)
    np.testing.assert_array_equal(autocorrelation(x, max_lag=2.0), autocorrelation(x, max_lag=2))
    _err("inf", autocorrelation, np.array([1.0, np.inf, 2.0]))
    _err("real numeric", autocorrelation, x + 1j)
    _err("real numeric", autocorrelation, np.array(["a", "b"]))
    assert issubclass(InputError, ValueError)


def test_input_errors_correlation_time():
    t = np.arange(5.0)
    c = np.exp(-t)
    _err("threshold must lie in", correlation_time, t, c, threshold=1.0)
    _err("threshold must be a positive finite number", correlation_time, t, c, threshold=0.0)
    _err("threshold must be a positive finite number; got '0.01'", correlation_time, t, c,
         threshold="0.01")
    _err("threshold must be a positive finite number; got nan", correlation_time, t, c,
         threshold=math.nan)
    _err("same length", correlation_time, t, c[:4], threshold=0.1)
    _err("same length", correlation_time, t[:, None], c[:, None], threshold=0.1)
    _err("at least 2 samples", correlation_time, t[:1], c[:1], threshold=0.1)
    _err("strictly increasing", correlation_time, t[::-1], c, threshold=0.1)
    _err("strictly increasing", correlation_time, np.array([0, 1, 1, 2, 3.0]), c, threshold=0.1)
    _err("start at lag 0", correlation_time, t + 1, c, threshold=0.1)
    _err("C\\(0\\) must be a positive", correlation_time, t, -c, threshold=0.1)
    _err("C\\(0\\) must be a positive", correlation_time, t, np.r_[np.nan, c[1:]], threshold=0.1)
    _err("inf", correlation_time, t, np.r_[c[:4], np.inf], threshold=0.1)
    with pytest.raises(TypeError):
        correlation_time(t, c, 0.01)  # threshold is keyword-only


def test_input_errors_green_kubo():
    s = np.random.default_rng(61).normal(size=50)
    kw = {"interval": 0.1, "area": 1.0, "v0": 1.0, "dr": 1.0}
    positive = "must be a positive finite number"
    _err(rf"interval {positive} \[time\]", green_kubo_viscosity, s, **{**kw, "interval": 0.0})
    _err(f"interval {positive}", green_kubo_viscosity, s, **{**kw, "interval": -1.0})
    _err(f"area {positive}", green_kubo_viscosity, s, **{**kw, "area": 0.0})
    _err(f"v0 {positive}", green_kubo_viscosity, s, **{**kw, "v0": 0.0})
    _err(f"dr {positive}", green_kubo_viscosity, s, **{**kw, "dr": -1.0})
    _err(f"mu {positive}", green_kubo_viscosity, s, **{**kw, "mu": 0.0})
    with pytest.raises(TypeError):
        green_kubo_viscosity(s, dt=0.1, area=1.0, v0=1.0, dr=1.0)  # dt is the SPV step only
    _err("1-D series", green_kubo_viscosity, s.reshape(10, 5), **kw)
    _err("1-D series", green_kubo_viscosity, s[:1], **kw)
    _err(r"max_lag must lie in 0\.\.49", green_kubo_viscosity, s, **kw, max_lag=50)
    _err("C_ss\\(0\\) = 0", green_kubo_viscosity, np.zeros(20), **kw)
    _err("C_ss\\(0\\)", green_kubo_viscosity, np.full(20, np.nan), **kw)
    _err("threshold", green_kubo_viscosity, s, **kw, threshold=2.0)


def test_input_errors_msd():
    pos = np.zeros((10, 3, 2))
    _err(r"shape \(n_frames >= 2, N >= 1, d >= 1\)", msd, pos[:, 0])
    _err(r"shape \(n_frames >= 2", msd, pos[:1])
    _err(r"shape \(n_frames >= 2", msd, pos[:, :0])
    _err("interval must be a positive finite number", msd, pos, interval=0.0)
    _err("interval must be a positive finite number", msd, pos, interval=np.ones(10))
    _err(r"max_lag must lie in 0\.\.9", msd, pos, max_lag=10)
    bad = pos.copy()
    bad[3, 1, 0] = np.inf
    _err("inf", msd, bad)


def test_input_errors_effective_diffusivity_and_free_abp():
    t = np.linspace(0.0, 100.0, 101)
    _err("v0 must be a positive finite number", effective_diffusivity, t, t, v0=0.0, dr=1.0)
    _err("dr must be a positive finite number", effective_diffusivity, t, t, v0=1.0, dr=0.0)
    _err("same length", effective_diffusivity, t, t[:-1], v0=1.0, dr=1.0)
    _err("fit_to must be a positive finite number", effective_diffusivity, t, t, v0=1.0,
         dr=1.0, fit_to=-1.0)
    _err("fit_from must be a finite number >= 0", effective_diffusivity, t, t, v0=1.0,
         dr=1.0, fit_from=-1.0)
    _err("t must hold finite lag times >= 0", free_abp_msd, -1.0, v0=1.0, dr=1.0)
    _err("t must hold finite", free_abp_msd, np.array([1.0, np.nan]), v0=1.0, dr=1.0)
    _err("v0 must be a finite number >= 0", free_abp_msd, 1.0, v0=-1.0, dr=1.0)
    _err("dr must be a positive finite number", free_abp_msd, 1.0, v0=1.0, dr=0.0)


def test_input_errors_shape_index():
    a = np.ones((2, 3))
    _err("both have shape", shape_index_series, a, np.ones((2, 4)))
    _err("both have shape", shape_index_series, a[0], a[0])
    _err("areas must be > 0", shape_index_series, np.r_[[[1.0, 0.0, 1.0]]], a[:1])
    _err("perimeters must be >= 0", shape_index_series, a, -a)
    _err("inf", shape_index_series, a, np.full((2, 3), np.inf))
    empty = a.copy()
    empty[1] = np.nan
    _err(r"frames \[1\] have no cell", shape_index_series, empty, a)


# --------------------------------------------------------------------------- docs


def test_docstring_examples_run():
    result = doctest.testmod(rheology, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0


# --------------------------------------------------------------------------- time axes


def test_times_give_the_same_results_as_the_interval():
    rng = np.random.default_rng(21)
    pos = np.cumsum(rng.normal(size=(120, 5, 2)), axis=0)
    times = 30.0 + 15.0 * np.arange(120)  # an experiment: frames every 15 s from t = 30 s
    lt, mt = msd(pos, times=times)
    lf, mf = msd(pos, interval=15.0)
    np.testing.assert_array_equal(lt, lf)
    np.testing.assert_array_equal(mt, mf)
    sigma = lfilter([1.0], [1.0, -0.8], rng.normal(size=4000))
    a = green_kubo_viscosity(sigma, times=2.0 * np.arange(4000), area=1.0, v0=1.0, dr=1.0)
    b = green_kubo_viscosity(sigma, interval=2.0, area=1.0, v0=1.0, dr=1.0)
    assert a.viscosity == b.viscosity and a.reached


def test_non_uniform_or_ambiguous_times_are_refused():
    with pytest.raises(InputError, match="not uniformly spaced"):
        msd(np.zeros((5, 2, 2)), times=np.array([0.0, 10.0, 20.0, 35.0, 40.0]))
    with pytest.raises(InputError, match="4 entries but the series has 5"):
        msd(np.zeros((5, 2, 2)), times=[0.0, 1.0, 2.0, 3.0])
    with pytest.raises(InputError, match="not both"):
        msd(np.zeros((5, 2, 2)), times=np.arange(5.0), interval=1.0)
    with pytest.raises(InputError, match=r"time between frames \(interval="):
        green_kubo_viscosity(np.ones(5), area=1.0, v0=1.0, dr=1.0)
    with pytest.raises(InputError, match="give interval or times"):
        green_kubo_viscosity(np.ones(5), interval=1.0, times=np.arange(5.0), area=1.0, v0=1.0,
                             dr=1.0)
