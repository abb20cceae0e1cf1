"""Rheology from time series: correlations, Green-Kubo viscosity, MSD, diffusivity.

The paper characterises the tissue's rheology from how fast its stresses and
tractions forget their past, and from how far cells wander:

* the time autocorrelation ``C(tau) = <x(t0) x(t0 + tau)>_t0`` of a series
  (Eq. corr for the interaction shear stress, SI for tractions),
  :func:`autocorrelation`;
* the correlation time ``tau_m``, where ``C(tau_m) / C(0)`` first drops below a
  threshold (1 % for stress, 2 % for traction), :func:`correlation_time`;
* the effective viscosity of Eq. green_kubo,
  ``eta_eff = A_T / (kB T_eff) int_0^tau_m C_ss(tau) dtau`` with
  ``kB T_eff = v0^2 / (2 mu dr)``, :func:`green_kubo_viscosity`;
* the time-origin averaged mean-square displacement of cell tracks,
  :func:`msd`, and the effective diffusivity ``D_eff = D_s / D_0`` with
  ``D_0 = v0^2 / (2 dr)``, :func:`effective_diffusivity`;
* the exact MSD of free active Brownian particles, :func:`free_abp_msd`, and the
  shape index ``q(t) = <P_i / sqrt(A_i)>``, :func:`shape_index_series`;
The SI's patch-averaged traction correlation ``C_tt`` is built on
:func:`autocorrelation` in :mod:`tfminfer.traction_patches`.

All functions are pure: plain ndarrays in, ndarrays or small frozen result
dataclasses out, no plotting and no global state. Time enters explicitly, as
the sampling ``interval`` (time between samples [time]) or as the frame
``times`` of an experimental stack, which must be uniform; frame times, dropped
frames, per-cell tables and block errors are handled in
:mod:`tfminfer.timeseries`. ``interval`` is never the SPV integration step
``dt``: a run sampled every ``k`` steps has ``interval = k * dt``. Results are
in the units of the inputs (simulation units for SPV runs, s / um / nN for
experiments). A quantity that is not determined by the record (a correlation
that never decays within it) is reported as ``None`` with a message, never as
a made-up number. Missing samples (NaN) are handled by masking: only pairs of
valid samples enter a correlation or an MSD.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft

from tfminfer._checks import nonnegative_float, positive_float, positive_int
from tfminfer.errors import InputError
from tfminfer.timeseries import _real_array, _sampling_interval

__all__ = [
    "STRESS_THRESHOLD",
    "TRACTION_THRESHOLD",
    "CorrelationTime",
    "DiffusivityFit",
    "GreenKuboViscosity",
    "autocorrelation",
    "correlation_time",
    "effective_diffusivity",
    "free_abp_msd",
    "green_kubo_from_correlation",
    "green_kubo_viscosity",
    "msd",
    "shape_index_series",
]

#: Threshold on ``C(tau) / C(0)`` defining the stress correlation time (paper, 1 %).
STRESS_THRESHOLD = 0.01
#: Threshold on ``C(tau) / C(0)`` defining the traction correlation time (SI, 2 %).
TRACTION_THRESHOLD = 0.02


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class CorrelationTime:
    """Where a normalised correlation first drops below a threshold.

    Attributes
    ----------
    value : float or None
        The correlation time ``tau_m`` [units of ``lag_times``], linearly
        interpolated between the two samples that bracket the crossing; ``None``
        when the crossing is not within the record.
    reached : bool
        True when ``C(tau) / C(0)`` drops below ``threshold`` within the record.
    threshold : float
        The threshold on ``C(tau) / C(0)`` that was used.
    max_lag_time : float
        The longest lag time searched [units of ``lag_times``].
    message : str
        One sentence saying what was found.
    """

    value: float | None
    reached: bool
    threshold: float
    max_lag_time: float
    message: str


@dataclass(frozen=True, eq=False)
class GreenKuboViscosity:
    """Effective viscosity from the Green-Kubo integral of a stress correlation.

    Attributes
    ----------
    viscosity : float or None
        ``eta_eff = A_T / (kB T_eff) int_0^tau_m C_ss dtau`` [stress x length^2 x
        time / energy; a 2D shear viscosity, e.g. nN s / um]; ``None`` when
        ``tau_m`` is not reached within the record (the viscosity diverges or
        exceeds what the record can resolve).
    reached : bool
        Whether the correlation time was reached within the record.
    correlation_time : CorrelationTime
        The correlation time ``tau_m`` and its status.
    integral : float or None
        ``int_0^tau_m C_ss dtau`` [stress^2 x time]; ``None`` when not reached.
    kbt_eff : float
        ``kB T_eff = v0^2 / (2 mu dr)`` [energy].
    lag_times : (n_lags,) ndarray
        Lag times of the correlation curve [time], read-only.
    correlation : (n_lags,) ndarray
        ``C_ss(tau)`` [stress^2], read-only.
    message : str
        One sentence saying what was found.
    """

    viscosity: float | None
    reached: bool
    correlation_time: CorrelationTime
    integral: float | None
    kbt_eff: float
    lag_times: np.ndarray
    correlation: np.ndarray
    message: str


@dataclass(frozen=True)
class DiffusivityFit:
    """Long-time self-diffusion from a straight-line fit ``MSD = 4 D_s t + c``.

    Attributes
    ----------
    d_eff : float
        ``D_s / D_0`` [dimensionless]; 1 for free active particles, 0 for a solid.
    d_s : float
        Long-time self-diffusion constant ``slope / 4`` [length^2 / time].
    d0 : float
        Free-particle diffusion constant ``v0^2 / (2 dr)`` [length^2 / time].
    slope : float
        Fitted slope of the MSD [length^2 / time].
    intercept : float
        Fitted intercept ``c`` [length^2] (``-4 D_0 / dr`` for free particles).
    fit_from, fit_to : float
        The fit window actually used [time].
    n_points : int
        Number of MSD samples in the window.
    """

    d_eff: float
    d_s: float
    d0: float
    slope: float
    intercept: float
    fit_from: float
    fit_to: float
    n_points: int


# --------------------------------------------------------------------------- checks


def _threshold(value):
    t = positive_float(value, "threshold")
    if not t < 1:
        raise InputError(
            f"threshold must lie in (0, 1) (a fraction of C(0)); got {t!r}; "
            f"use e.g. STRESS_THRESHOLD = {STRESS_THRESHOLD} or "
            f"TRACTION_THRESHOLD = {TRACTION_THRESHOLD}"
        )
    return t


def _n_lags(max_lag, n, name="series"):
    """Number of lags 0..max_lag for a record of n frames."""
    if max_lag is None:
        return n
    max_lag = positive_int(max_lag, "max_lag", minimum=0,
                           fix="pass an integer number of frames, e.g. max_lag=n_frames // 2")
    if not 0 <= max_lag < n:
        raise InputError(
            f"max_lag must lie in 0..{n - 1} (the {name} has {n} frames, so lags up to "
            f"n_frames - 1); got {max_lag}; pass a smaller max_lag or a longer record"
        )
    return max_lag + 1


def _curve(lag_times, values, what):
    """Validate a sampled curve: 1-D, same length, finite increasing lags from >= 0."""
    t = _real_array("lag_times", lag_times)
    y = _real_array(what, values)
    if t.ndim != 1 or y.ndim != 1 or t.shape != y.shape:
        raise InputError(
            f"lag_times and {what} must be 1-D arrays of the same length (n_lags,); "
            f"got shapes {t.shape} and {y.shape}; pass the two arrays one function returned"
        )
    if t.size < 2:
        raise InputError(
            f"lag_times and {what} need at least 2 samples; got {t.size}; "
            "compute the curve over more lags"
        )
    if not np.isfinite(t).all() or not (np.diff(t) > 0).all() or t[0] < 0:
        raise InputError(
            "lag_times must be finite, >= 0 and strictly increasing; "
            f"got {t[:5].tolist()}...; pass lag times in increasing order"
        )
    if np.isinf(y).any():
        raise InputError(f"{what} contains inf; pass finite values (NaN marks undefined lags)")
    return t, y


# --------------------------------------------------------------------------- FFT core


def _xcorr(a, b, n_lags):
    """``c[tau] = sum_t a[t] b[t + tau]`` along axis 0 for tau in 0..n_lags-1.

    Zero-padded to a fast length >= n + n_lags - 1 so the circular correlation
    has no wrap-around at the lags returned.
    """
    n = a.shape[0]
    size = scipy.fft.next_fast_len(n + n_lags - 1, real=True)
    fa = scipy.fft.rfft(a, n=size, axis=0)
    fb = fa if b is a else scipy.fft.rfft(b, n=size, axis=0)
    return scipy.fft.irfft(np.conj(fa) * fb, n=size, axis=0)[:n_lags]


def _power_sum_last(x, n_lags):
    """``sum_k sum_t x[t, ..., k] x[t + tau, ..., k]``: autocorrelation summed over axis -1."""
    n = x.shape[0]
    size = scipy.fft.next_fast_len(n + n_lags - 1, real=True)
    # Time last and contiguous: the transforms run over contiguous memory.
    xt = np.ascontiguousarray(np.moveaxis(x, 0, -1))
    f = scipy.fft.rfft(xt, n=size, axis=-1)
    power = (f.real**2 + f.imag**2).sum(axis=-2)
    return np.moveaxis(scipy.fft.irfft(power, n=size, axis=-1)[..., :n_lags], -1, 0)


# --------------------------------------------------------------------------- correlations


def autocorrelation(series, *, subtract_mean=False, max_lag=None):
    """Unbiased time autocorrelation ``C(tau) = <x(t0) x(t0 + tau)>_t0`` by FFT.

    For each component of ``series`` (each index of the trailing axes) the
    correlation is taken along axis 0 (time) and normalised per lag by the
    number of time origins, ``n - tau`` (the unbiased estimator). Components
    are *not* combined: average or sum the result over trailing axes yourself,
    e.g. ``autocorrelation(t)[:, :, 0].mean(axis=1)`` for the x component of
    tractions ``t`` of shape (n, N, 2).

    Missing samples (NaN) are masked: with ``m`` the validity mask and ``x``
    set to 0 where invalid, ``C(tau) = sum_t m x(t) m x(t + tau) / sum_t m(t)
    m(t + tau)``, i.e. the average over the pairs of valid samples at that lag.
    Both sums use the same zero-padded FFT. A lag with no valid pair is NaN.

    Parameters
    ----------
    series : (n,) or (n, ...) array_like
        Uniformly sampled real series [any unit u], time along axis 0. NaN marks
        a missing sample; inf is refused.
    subtract_mean : bool, optional
        Subtract each component's mean over its valid samples before
        correlating (the autocovariance). Default False, as in the paper's
        ``C_ss`` whose shear stress averages to zero.
    max_lag : int or None, optional
        Largest lag in frames, ``0 <= max_lag < n``. Default None: ``n - 1``.
        The last lags average few time origins and are noisy.

    Returns
    -------
    (n_lags, ...) ndarray
        ``C`` at lags ``0 .. n_lags - 1`` frames [u^2], same trailing shape as
        ``series``. Multiply ``np.arange(n_lags)`` by the sampling ``interval`` to get
        lag times.

    Raises
    ------
    InputError
        Fewer than 2 frames, ``max_lag`` outside ``0 .. n - 1``, inf or
        non-real values.

    Examples
    --------
    >>> import numpy as np
    >>> autocorrelation(np.array([1.0, 2.0, 3.0]))
    array([4.66666667, 4.        , 3.        ])
    >>> autocorrelation(np.array([1.0, np.nan, 3.0]))
    array([ 5., nan,  3.])
    """
    x = _real_array("series", series)
    if x.ndim < 1 or x.shape[0] < 2:
        raise InputError(
            f"series must have at least 2 frames along axis 0 (time); got shape {x.shape}; "
            "pass a time series of shape (n_frames,) or (n_frames, ...)"
        )
    n = x.shape[0]
    n_lags = _n_lags(max_lag, n)
    if np.isinf(x).any():
        raise InputError(
            "series contains inf; pass finite values, with NaN marking missing samples"
        )
    if x.size == 0:
        return np.zeros((n_lags, *x.shape[1:]))
    mask = ~np.isnan(x)
    gaps = not mask.all()
    if subtract_mean:
        if gaps:
            counts = mask.sum(axis=0)
            sums = np.where(mask, x, 0.0).sum(axis=0)
            mean = np.divide(sums, counts, out=np.zeros_like(sums), where=counts > 0)
        else:
            mean = x.mean(axis=0)
        x = x - mean
    x0 = np.where(mask, x, 0.0) if gaps else x
    num = _xcorr(x0, x0, n_lags)
    if not gaps:
        pairs = (n - np.arange(n_lags)).reshape((n_lags,) + (1,) * (x.ndim - 1))
        return num / pairs
    m = mask.astype(np.float64)
    pairs = np.rint(_xcorr(m, m, n_lags))
    out = np.full(num.shape, np.nan)
    np.divide(num, pairs, out=out, where=pairs > 0)
    return out


def correlation_time(lag_times, correlation, *, threshold):
    """First lag time at which ``C(tau) / C(0)`` drops below ``threshold``.

    The crossing is located at the first sample ``k`` with
    ``C[k] / C[0] < threshold`` and linearly interpolated between samples
    ``k - 1`` and ``k``. If no sample drops below the threshold within the
    record, or the curve becomes undefined (NaN: no valid pairs) first, the
    result says so with ``value=None`` and ``reached=False``.

    Parameters
    ----------
    lag_times : (n_lags,) array_like
        Lag times [time], strictly increasing, starting at 0.
    correlation : (n_lags,) array_like
        Correlation ``C(tau)`` [any unit], with ``C(0) > 0``.
    threshold : float
        Fraction of ``C(0)`` in (0, 1), keyword-required: use
        :data:`STRESS_THRESHOLD` (0.01, paper) or :data:`TRACTION_THRESHOLD`
        (0.02, SI).

    Returns
    -------
    CorrelationTime
        ``value`` [units of ``lag_times``] or None, ``reached``, ``threshold``,
        ``max_lag_time`` and a ``message``.

    Raises
    ------
    InputError
        Mismatched or non-1-D arrays, lags not strictly increasing from 0,
        ``C(0)`` not a positive number, ``threshold`` outside (0, 1).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(11.0)
    >>> correlation_time(t, 1 - t / 10, threshold=0.25).value
    7.5
    >>> correlation_time(t, np.ones(11), threshold=0.25).reached
    False
    """
    thr = _threshold(threshold)
    t, c = _curve(lag_times, correlation, "correlation")
    if t[0] != 0:
        raise InputError(
            f"lag_times must start at lag 0 (C(0) normalises the curve); got {t[0]!r}; "
            "pass the curve from lag 0"
        )
    if not (np.isfinite(c[0]) and c[0] > 0):
        raise InputError(
            f"correlation[0] = C(0) must be a positive number; got {c[0]!r}; "
            "an autocorrelation of a non-zero series has C(0) > 0"
        )
    ratio = c / c[0]
    below = np.flatnonzero(ratio < thr)
    undefined = np.flatnonzero(np.isnan(ratio))
    first_nan = undefined[0] if undefined.size else t.size
    span = float(t[-1])
    if below.size and below[0] < first_nan:
        k = below[0]
        r0, r1 = ratio[k - 1], ratio[k]
        value = float(t[k - 1] + (r0 - thr) / (r0 - r1) * (t[k] - t[k - 1]))
        return CorrelationTime(
            value=value,
            reached=True,
            threshold=thr,
            max_lag_time=span,
            message=f"C/C(0) drops below {thr:g} at lag time {value:.6g}",
        )
    if first_nan < t.size:
        msg = (
            f"C/C(0) stays above {thr:g} until lag time {float(t[first_nan - 1]):.6g}, "
            "after which C is undefined (no valid pairs); not reached within the record"
        )
    else:
        msg = (
            f"C/C(0) stays above {thr:g} up to the last lag time {span:.6g} "
            f"(its minimum is {float(np.min(ratio)):.3g}); the correlation time is longer "
            "than the record: not reached"
        )
    return CorrelationTime(value=None, reached=False, threshold=thr, max_lag_time=span, message=msg)


def green_kubo_from_correlation(
    lag_times, correlation, *, area, v0, dr, mu=1.0, threshold=STRESS_THRESHOLD
):
    """Green-Kubo effective viscosity from a given stress correlation curve.

    ``eta_eff = A_T / (kB T_eff) int_0^tau_m C_ss(tau) dtau`` with
    ``kB T_eff = v0^2 / (2 mu dr)`` (paper, Eq. green_kubo). The integral is the
    trapezoid rule over the samples up to ``tau_m``, plus the last partial
    interval up to the interpolated ``tau_m`` (where ``C = threshold C(0)``).

    Parameters
    ----------
    lag_times : (n_lags,) array_like
        Lag times [time], strictly increasing from 0.
    correlation : (n_lags,) array_like
        ``C_ss(tau)`` [stress^2], ``C(0) > 0``.
    area : float
        Total tissue area ``A_T`` [length^2] (``N`` cells x ``A0`` in SPV units).
    v0 : float
        Self-propulsion speed [length / time], > 0.
    dr : float
        Rotational diffusion rate [1 / time], > 0.
    mu : float, optional
        Mobility [length / (time x force)], > 0. Default 1 (SPV units).
    threshold : float, optional
        Defines ``tau_m`` by ``C(tau_m) / C(0) = threshold``. Default
        :data:`STRESS_THRESHOLD` = 0.01, as in the paper.

    Returns
    -------
    GreenKuboViscosity
        ``viscosity`` [stress x length^2 x time / energy] or None when ``tau_m``
        is not reached, with ``tau_m``, the integral, ``kB T_eff`` and the curve.

    Raises
    ------
    InputError
        As :func:`correlation_time`, and non-positive ``area``, ``v0``, ``dr``
        or ``mu``.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 10.0, 10001)
    >>> r = green_kubo_from_correlation(t, np.exp(-t), area=1.0, v0=1.0, dr=0.5,
    ...                                 threshold=0.01)
    >>> round(r.integral, 6), round(r.viscosity, 6)
    (0.99, 0.99)
    """
    a_t = positive_float(area, "area", unit="length^2")
    v0 = positive_float(v0, "v0", unit="length / time")
    dr = positive_float(dr, "dr", unit="1 / time")
    mu = positive_float(mu, "mu", unit="length / (time x force)")
    ct = correlation_time(lag_times, correlation, threshold=threshold)
    t, c = _curve(lag_times, correlation, "correlation")
    t = t.copy()
    c = c.copy()
    t.setflags(write=False)
    c.setflags(write=False)
    kbt = v0**2 / (2.0 * mu * dr)
    if not ct.reached:
        return GreenKuboViscosity(
            viscosity=None,
            reached=False,
            correlation_time=ct,
            integral=None,
            kbt_eff=kbt,
            lag_times=t,
            correlation=c,
            message="effective viscosity not determined: " + ct.message,
        )
    k = int(np.searchsorted(t, ct.value, side="left"))  # t[k - 1] < tau_m <= t[k]
    full = float(np.sum(0.5 * (c[1:k] + c[: k - 1]) * np.diff(t[:k])))
    c_m = ct.threshold * c[0]
    partial = 0.5 * (c[k - 1] + c_m) * (ct.value - t[k - 1])
    integral = full + float(partial)
    eta = a_t / kbt * integral
    return GreenKuboViscosity(
        viscosity=eta,
        reached=True,
        correlation_time=ct,
        integral=integral,
        kbt_eff=kbt,
        lag_times=t,
        correlation=c,
        message=f"eta_eff = {eta:.6g} from tau_m = {ct.value:.6g}",
    )


def green_kubo_viscosity(
    shear_stress,
    *,
    interval=None,
    times=None,
    area,
    v0,
    dr,
    mu=1.0,
    threshold=STRESS_THRESHOLD,
    subtract_mean=False,
    max_lag=None,
):
    """Green-Kubo effective viscosity of a tissue from its mean shear stress series.

    Computes ``C_ss(tau) = <sigma_s(t0) sigma_s(t0 + tau)>_t0`` with
    :func:`autocorrelation` (paper Eq. corr; no mean removal by default, as in
    the paper, where ``sigma_s`` averages to zero), then
    :func:`green_kubo_from_correlation`.

    Parameters
    ----------
    shear_stress : (n_frames,) array_like
        Tissue-mean interaction shear stress ``sigma_s`` per frame [stress,
        e.g. nN / um], uniformly sampled; NaN frames are masked.
    interval : float
        Time between samples [time], > 0; or give ``times``.
    times : (n_frames,) array_like, optional
        Frame times [time] instead of ``interval``; must be uniform
        (:func:`tfminfer.timeseries.uniform_interval`; dropped frames:
        :func:`tfminfer.timeseries.regular_series`).
    area : float
        Total tissue area ``A_T`` [length^2].
    v0, dr, mu : float
        Self-propulsion speed [length / time], rotational diffusion rate
        [1 / time] and mobility [length / (time x force)], all > 0; they set
        ``kB T_eff = v0^2 / (2 mu dr)``.
    threshold : float, optional
        Fraction of ``C(0)`` defining ``tau_m``. Default 0.01 (paper).
    subtract_mean : bool, optional
        Correlate ``sigma_s - mean(sigma_s)`` instead. Default False.
    max_lag : int or None, optional
        Largest lag in frames. Default None: the whole record, ``n_frames - 1``
        (late lags average few time origins and are noisy).

    Returns
    -------
    GreenKuboViscosity
        ``viscosity`` [e.g. nN s / um] or None (``reached=False``) when
        ``C_ss / C_ss(0)`` does not drop below ``threshold`` within the record.

    Raises
    ------
    InputError
        A series that is not 1-D or has fewer than 2 frames, ``interval`` <= 0,
        neither or both of ``interval`` and ``times``, non-uniform ``times``,
        ``max_lag`` out of range, an all-zero series (``C(0) = 0``), and the
        errors of :func:`green_kubo_from_correlation`.
    """
    s = _real_array("shear_stress", shear_stress)
    if s.ndim != 1 or s.size < 2:
        raise InputError(
            f"shear_stress must be a 1-D series of at least 2 frames; got shape {s.shape}; "
            "pass the tissue-mean shear stress per frame, shape (n_frames,)"
        )
    step = _sampling_interval(interval, times, s.size, "green_kubo_viscosity")
    n_lags = _n_lags(max_lag, s.size, name="shear_stress")
    c = autocorrelation(s, subtract_mean=subtract_mean, max_lag=n_lags - 1)
    if not (np.isfinite(c[0]) and c[0] > 0):
        raise InputError(
            f"shear_stress has C_ss(0) = {float(c[0])!r}: it is zero (or has no valid frames); "
            "pass a fluctuating shear stress series"
        )
    return green_kubo_from_correlation(
        np.arange(n_lags) * step, c, area=area, v0=v0, dr=dr, mu=mu, threshold=threshold
    )


# --------------------------------------------------------------------------- motion


def msd(displacements, *, interval=None, times=None, max_lag=None):
    """Time-origin averaged mean-square displacement of tracks, by FFT.

    ``MSD(tau) = < |r_i(t0 + tau) - r_i(t0)|^2 >`` averaged over time origins
    ``t0`` and particles ``i``, computed per particle with the FFT algorithm of
    Calandrini et al. (as in freud): ``MSD(m) = S1(m) - 2 S2(m)``, ``S2`` the
    positional autocorrelation from a zero-padded FFT and ``S1`` from cumulative
    sums of ``|r|^2``. Each particle's track is centred on its mean position
    first (the MSD does not change, the round-off does).

    Missing positions (NaN in any coordinate of ``r_i(t)``) are masked: only
    pairs of frames where the particle is present contribute, and the average
    is over all such pairs of all particles (each pair counts once, as
    trackpy's ensemble MSD does); the masked sums of ``|r|^2`` and of
    ``r(t) . r(t + m)`` are then all FFT correlations with the mask. Without
    gaps this is the plain average over the ``N (n - m)`` pairs. A lag with no
    valid pair is NaN.

    Parameters
    ----------
    displacements : (n_frames, N, d) array_like
        Unwrapped positions of N particles in d dimensions [length], or
        displacements from a fixed reference frame (``r_i(t) - r_i(0)``) — not
        per-frame increments. For periodic simulations unwrap first. For one
        particle pass ``track[:, None, :]``.
    interval : float, optional
        Time between samples [time], > 0. Default: 1 (lags in frames) unless
        ``times`` is given.
    times : (n_frames,) array_like, optional
        Frame times [time] instead of ``interval``; must be uniform
        (:func:`tfminfer.timeseries.uniform_interval`; dropped frames:
        :func:`tfminfer.timeseries.regular_series`).
    max_lag : int or None, optional
        Largest lag in frames, ``0 <= max_lag < n_frames``. Default None:
        ``n_frames - 1``.

    Returns
    -------
    lag_times : (n_lags,) ndarray
        ``m * interval`` for ``m = 0 .. n_lags - 1`` [time].
    msd : (n_lags,) ndarray
        Mean-square displacement [length^2]; ``msd[0] = 0``.

    Raises
    ------
    InputError
        Input not 3-D, fewer than 2 frames, no particle, inf values,
        ``interval`` <= 0, non-uniform ``times``, ``max_lag`` out of range.

    Examples
    --------
    >>> import numpy as np
    >>> x = np.arange(4.0)[:, None, None] * np.ones((1, 1, 2))  # speed sqrt(2)
    >>> msd(x, interval=0.5)
    (array([0. , 0.5, 1. , 1.5]), array([ 0.,  2.,  8., 18.]))
    """
    x = _real_array("displacements", displacements)
    if x.ndim != 3 or x.shape[0] < 2 or x.shape[1] < 1 or x.shape[2] < 1:
        raise InputError(
            f"displacements must have shape (n_frames >= 2, N >= 1, d >= 1); got {x.shape}; "
            "pass unwrapped positions indexed [frame, particle, coordinate] "
            "(track[:, None, :] for a single particle)"
        )
    n, n_part, _ = x.shape
    step = 1.0 if interval is None and times is None else _sampling_interval(
        interval, times, n, "msd")
    n_lags = _n_lags(max_lag, n, name="displacements")
    if np.isinf(x).any():
        raise InputError(
            "displacements contain inf; pass finite positions, with NaN marking missing frames"
        )
    lag_times = np.arange(n_lags) * step
    present = ~np.isnan(x).any(axis=2)  # (n, N)
    lags = np.arange(n_lags)
    if present.all():
        x = x - x.mean(axis=0)
        sq = np.einsum("tik,tik->ti", x, x)
        csum = np.concatenate([np.zeros((1, n_part)), np.cumsum(sq, axis=0)])
        # sum_{t < n - m} |r(t)|^2 + sum_{t >= m} |r(t)|^2
        s1 = csum[n - lags] + (csum[n] - csum[lags])
        s2 = _power_sum_last(x, n_lags)
        out = (s1 - 2.0 * s2).sum(axis=1) / (n_part * (n - lags))
        out[0] = 0.0
        return lag_times, out
    counts = present.sum(axis=0)
    sums = np.where(present[..., None], x, 0.0).sum(axis=0)
    centre = np.divide(sums, counts[:, None], out=np.zeros_like(sums), where=counts[:, None] > 0)
    x0 = np.where(present[..., None], x - centre, 0.0)
    m = present.astype(np.float64)
    sq = np.einsum("tik,tik->ti", x0, x0)
    s1 = _xcorr(sq, m, n_lags) + _xcorr(m, sq, n_lags)
    s2 = _power_sum_last(x0, n_lags)
    pairs = np.rint(_xcorr(m, m, n_lags)).sum(axis=1)
    num = (s1 - 2.0 * s2).sum(axis=1)
    out = np.full(n_lags, np.nan)
    np.divide(num, pairs, out=out, where=pairs > 0)
    if pairs[0] > 0:
        out[0] = 0.0
    return lag_times, out


def effective_diffusivity(lag_times, msd, *, v0, dr, fit_from=None, fit_to=None):
    """Effective diffusivity ``D_eff = D_s / D_0`` from the long-time slope of a 2D MSD.

    Fits ``MSD(t) = 4 D_s t + c`` by least squares over the window
    ``fit_from <= t <= fit_to`` (a free intercept absorbs the ballistic offset
    ``-4 D_0 / dr`` of persistent walkers) and divides by the free-particle
    ``D_0 = v0^2 / (2 dr)``. Two dimensions only (``MSD = 4 D t``).

    Default window, for a curve over the whole record as :func:`msd` returns
    with ``max_lag=None`` (``T = lag_times[-1]``): from
    ``max(10 / dr, 0.1 T)`` (ten persistence times, where the free-particle
    slope is within 5e-5 of its limit) to ``0.5 T`` (each MSD value there
    averages at least half the record's time origins). If that window is empty
    — the record is shorter than ``20 / dr`` and cannot reach ``t >> 1/dr`` —
    an InputError says so; pass a longer record or an explicit window.

    Parameters
    ----------
    lag_times : (n_lags,) array_like
        Lag times [time], strictly increasing from >= 0.
    msd : (n_lags,) array_like
        Mean-square displacement [length^2]; must be finite inside the window.
    v0 : float
        Self-propulsion speed [length / time], > 0.
    dr : float
        Rotational diffusion rate [1 / time], > 0.
    fit_from, fit_to : float or None, optional
        Explicit window bounds [time]; None uses the defaults above.

    Returns
    -------
    DiffusivityFit
        ``d_eff`` [dimensionless], ``d_s`` and ``d0`` [length^2 / time], the fit
        and the window used.

    Raises
    ------
    InputError
        Bad curves (as :func:`correlation_time`), ``v0`` or ``dr`` <= 0, a
        window with fewer than 3 samples (record too short), NaN in the window.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 100.0, 1001)
    >>> fit = effective_diffusivity(t, free_abp_msd(t, v0=1.0, dr=1.0), v0=1.0, dr=1.0)
    >>> round(fit.d_eff, 6), fit.fit_from, fit.fit_to
    (1.0, 10.0, 50.0)
    """
    t, y = _curve(lag_times, msd, "msd")
    v0 = positive_float(v0, "v0", unit="length / time")
    dr = positive_float(dr, "dr", unit="1 / time")
    span = float(t[-1])
    if fit_from is None:
        lo = max(10.0 / dr, 0.1 * span)
    else:
        lo = nonnegative_float(fit_from, "fit_from", unit="time")
    hi = 0.5 * span if fit_to is None else positive_float(fit_to, "fit_to", unit="time")
    sel = (t >= lo) & (t <= hi)
    if sel.sum() < 3:
        if fit_from is None and fit_to is None and 10.0 / dr > 0.5 * span:
            raise InputError(
                f"the record is too short to reach the long-time regime t >> 1/dr: the "
                f"default fit window starts at 10/dr = {10.0 / dr:.6g} but must end at half "
                f"the longest lag, {0.5 * span:.6g}; record at least 20/dr = "
                f"{20.0 / dr:.6g} (longer runs) or pass fit_from and fit_to explicitly"
            )
        raise InputError(
            f"the fit window [{lo:.6g}, {hi:.6g}] holds {int(sel.sum())} MSD samples; "
            "expected at least 3; widen fit_from / fit_to or sample more lags"
        )
    if np.isnan(y[sel]).any():
        raise InputError(
            f"msd is NaN (no valid pairs) inside the fit window [{lo:.6g}, {hi:.6g}]; "
            "pass fit_to below the first NaN lag"
        )
    ts, ys = t[sel], y[sel]
    design = np.column_stack([ts, np.ones_like(ts)])
    (slope, intercept), *_ = np.linalg.lstsq(design, ys, rcond=None)
    d0 = v0**2 / (2.0 * dr)
    d_s = float(slope) / 4.0
    return DiffusivityFit(
        d_eff=d_s / d0,
        d_s=d_s,
        d0=d0,
        slope=float(slope),
        intercept=float(intercept),
        fit_from=float(ts[0]),
        fit_to=float(ts[-1]),
        n_points=int(ts.size),
    )


def free_abp_msd(t, *, v0, dr):
    """Exact MSD of a free 2D active Brownian particle (persistent random walk).

    ``MSD(t) = 4 D_0 [t - (1 - exp(-dr t)) / dr]`` with ``D_0 = v0^2 / (2 dr)``,
    equal to ``2 v0^2 tau^2 (t / tau - 1 + exp(-t / tau))``, ``tau = 1 / dr``:
    ballistic ``v0^2 t^2`` for ``t << tau``, diffusive ``4 D_0 t`` for
    ``t >> tau``. Evaluated without cancellation at small ``dr t``.

    Parameters
    ----------
    t : float or array_like
        Lag times [time], >= 0.
    v0 : float
        Self-propulsion speed [length / time], >= 0.
    dr : float
        Rotational diffusion rate [1 / time], > 0.

    Returns
    -------
    float or ndarray
        MSD [length^2], shaped like ``t`` (a float for a scalar ``t``).

    Raises
    ------
    InputError
        Negative or non-finite ``t``, ``v0`` < 0, ``dr`` <= 0.

    Examples
    --------
    >>> round(free_abp_msd(1.0, v0=1.0, dr=1.0), 12)  # 2 (1 - 1 + e^-1)
    0.735758882343
    """
    v0 = nonnegative_float(v0, "v0", unit="length / time")
    dr = positive_float(dr, "dr", unit="1 / time")
    tt = _real_array("t", t)
    if not np.isfinite(tt).all() or (tt < 0).any():
        raise InputError(
            "t must hold finite lag times >= 0; got values outside that range; "
            "pass non-negative lag times"
        )
    x = dr * tt
    small = x < 1e-3
    xs = np.where(small, x, 0.0)
    series = xs**2 / 2 - xs**3 / 6 + xs**4 / 24 - xs**5 / 120
    g = np.where(small, series, x + np.expm1(-np.where(small, 0.0, x)))  # x - 1 + e^-x
    out = 2.0 * v0**2 / dr**2 * g
    return float(out) if out.ndim == 0 else out


def shape_index_series(areas, perimeters):
    """Mean cell shape index per frame, ``q(t) = <P_i / sqrt(A_i)>_i``.

    NaN-aware: a cell whose area or perimeter is NaN in a frame (absent,
    unsegmented) is left out of that frame's mean.

    Parameters
    ----------
    areas : (n_frames, N) array_like
        Cell areas [length^2], > 0 where present, NaN where absent.
    perimeters : (n_frames, N) array_like
        Cell perimeters [length], >= 0 where present, NaN where absent.

    Returns
    -------
    (n_frames,) ndarray
        Mean shape index per frame [dimensionless]; 3.72242 for regular
        hexagons, 3.813 marks the SPV solid-liquid crossover.

    Raises
    ------
    InputError
        Shapes that differ or are not 2-D, inf, areas <= 0, negative
        perimeters, or a frame with no cell present.

    Examples
    --------
    >>> import numpy as np
    >>> s = 1.0  # regular hexagon of side s
    >>> a, p = 1.5 * np.sqrt(3) * s**2, 6 * s
    >>> shape_index_series(np.array([[a, a, np.nan]]), np.array([[p, p, 4.0]])).round(5)
    array([3.72242])
    """
    a = _real_array("areas", areas)
    p = _real_array("perimeters", perimeters)
    if a.ndim != 2 or a.shape != p.shape:
        raise InputError(
            f"areas and perimeters must both have shape (n_frames, N); got {a.shape} and "
            f"{p.shape}; pass per-frame, per-cell arrays (x[None, :] for a single frame)"
        )
    if np.isinf(a).any() or np.isinf(p).any():
        raise InputError("areas and perimeters contain inf; mark absent cells with NaN")
    present = ~(np.isnan(a) | np.isnan(p))
    if (a[present] <= 0).any():
        raise InputError(
            "areas must be > 0 for present cells; got a zero or negative area; "
            "mark degenerate or absent cells with NaN"
        )
    if (p[present] < 0).any():
        raise InputError(
            "perimeters must be >= 0 for present cells; got a negative perimeter; "
            "mark absent cells with NaN"
        )
    counts = present.sum(axis=1)
    empty = np.flatnonzero(counts == 0)
    if empty.size:
        raise InputError(
            f"frames {empty[:5].tolist()} have no cell with both area and perimeter; "
            "q is undefined there: drop those frames"
        )
    safe_a = np.where(present, a, 1.0)
    q = np.where(present, np.where(present, p, 0.0) / np.sqrt(safe_a), 0.0)
    return q.sum(axis=1) / counts
