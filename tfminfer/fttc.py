"""Fourier-transform traction cytometry (FTTC): substrate displacements to tractions.

A cell layer on an elastic gel displaces the gel's surface by
``u = G * t``, the convolution of the traction ``t`` it exerts ON the substrate
with the gel's surface Green's function ``G``. In Fourier space the convolution
is a 2 x 2 matrix per wave vector ``k`` and is inverted mode by mode with
zeroth-order Tikhonov regularisation (Sabass et al., Biophys J 2008)::

    t(k) = (G(k)^T G(k) + lambda^2 I)^-1 G(k)^T u(k)

For a gel of Young's modulus E and Poisson ratio nu, with ``P_par = k k^T / k^2``
and ``P_perp = I - P_par``, ``G = g_par P_par + g_perp P_perp`` with

* infinite half-space (Boussinesq; Butler et al., Am J Physiol 2002):
  ``g_perp = 2 (1 + nu) / (E k)``, ``g_par = (1 - nu) g_perp``, i.e.
  ``G = 2 (1 + nu) / (E k^3) [[k^2 - nu kx^2, -nu kx ky], [-nu kx ky, k^2 - nu ky^2]]``;
* a gel of thickness H bonded to a rigid base (del Álamo et al., PNAS 2007;
  Trepat et al., Nat Phys 2009, as pyTFM's ``finite_thickness`` mode):
  ``g_perp = 2 (1 + nu) tanh(kH) / (E k)``, ``g_par = 2 (1 + nu)(1 - nu) / (E k gamma)``,
  ``gamma = [(3 - 4 nu) + ((1 - 2 nu)^2 + (kH)^2) / cosh^2(kH)] /
  [(3 - 4 nu) tanh(kH) + kH / cosh^2(kH)]``, which tends to the half-space for
  ``kH -> inf`` and to ``G = H / mu`` (a sheared thin layer, ``mu = E / 2(1 + nu)``)
  for ``kH -> 0``.

At the Nyquist wave numbers of an even-sized grid the off-diagonal element is
set to zero (Butler et al. 2002): there ``kx`` and ``-kx`` are the same mode,
so ``kx ky`` has no defined sign. The ``k = 0`` mode (a uniform traction, which
an infinite gel cannot resist and a finite grid cannot see) is set to zero.

:func:`traction_from_displacements` is the inversion, with the weight given or
chosen by generalised cross-validation (GCV) or by the Bayesian evidence
(Huang et al., Sci Rep 2019); :func:`displacements_from_traction` is the forward
model on the same grid, and :func:`halfspace_displacements` the exact
displacement of a piecewise-constant traction on a half-space, computed in real
space (Love's closed-form integral of the Boussinesq-Cerruti solution over each
element), independent of the Fourier kernel. The module works in µm and Pa (``G`` in µm/Pa); the
weight ``lambda`` is given and reported in m/Pa, the unit of the ImageJ FTTC
plugin's "regularization factor" (λ [m/Pa] = 1e-6 λ [µm/Pa]). See ``docs/fttc.md``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.fft
import scipy.signal
from scipy import ndimage, optimize

from tfminfer import _checks
from tfminfer.displacement import DisplacementField
from tfminfer.errors import InputError
from tfminfer.traction import TractionField, TractionWarning

__all__ = [
    "WEIGHT_CHOICES",
    "FttcOptions",
    "WeightWarning",
    "displacements_from_traction",
    "halfspace_displacements",
    "traction_from_displacements",
]

#: Ways of choosing the Tikhonov weight: generalised cross-validation, Bayesian evidence,
#: the corner of the L-curve.
WEIGHT_CHOICES: tuple[str, ...] = ("gcv", "bayes", "lcurve")

_M_PER_UM = 1e-6
#: Thinnest gel accepted [µm]: thinner is a unit mistake (metres or mm typed as µm).
MIN_THICKNESS_UM = 0.1
#: Largest traction [Pa] FTTC gives without a TractionWarning (cells stay below ~1e4 Pa).
PLAUSIBLE_PA = 1e6
#: Largest median strain (displacement difference over the spacing of neighbouring grid
#: points) accepted: FTTC is linear elasticity, for strains of a few percent; a median
#: above 100 % is not a gel's deformation but a unit mistake.
MAX_MEDIAN_STRAIN = 1.0
_MARGIN_FRACTION = 0.1  # drift="margin": the outer 10 % of each side
_N_BINS = 4096  # log-spaced compliance bins for the weight search
_SEARCH_DECADES = 3.0  # the search spans [g_min / 10^3, g_max * 10^3]


class WeightWarning(UserWarning):
    """The criterion that chooses the Tikhonov weight has its minimum at the end of the
    searched range: the data do not determine the weight; pass one."""


@dataclass(frozen=True)
class _Gel:
    young: float  # [Pa]
    poisson: float
    thickness: float  # [um], math.inf for a half-space


def _check_gel(young, poisson, thickness) -> _Gel:
    e = _checks.positive_float(young, "young", unit="Pa",
                               fix="pass the gel's Young's modulus in Pa, e.g. young=15000")
    nu = _checks.real(poisson)
    if not (math.isfinite(nu) and 0 < nu <= 0.5):
        raise InputError(
            f"poisson must be a Poisson ratio in (0, 0.5]; got {poisson!r}; polyacrylamide and "
            "PDMS gels are 0.45-0.5 (pass poisson=0.49, say)."
        )
    if thickness is None or (_checks.real(thickness) == math.inf):
        h = math.inf
    else:
        h = _checks.positive_float(thickness, "thickness", unit="µm",
                                   fix="pass the gel thickness in µm, or thickness=None for "
                                       "an infinitely thick gel (half-space)")
        if h < MIN_THICKNESS_UM:
            raise InputError(
                f"thickness: {h:g} µm is not a gel (TFM gels are 5-1000 µm thick; below "
                f"{MIN_THICKNESS_UM:g} µm is a unit mistake): pass it in µm, or None for a "
                "half-space.")
    return _Gel(e, nu, h)


@dataclass(frozen=True, kw_only=True)
class FttcOptions:
    """The gel and the FTTC settings of an experiment, checked once
    (:func:`traction_from_displacements` takes them as keywords).

    Parameters
    ----------
    young : float
        Young's modulus of the gel [Pa].
    poisson : float
        Poisson ratio, in (0, 0.5].
    thickness : float, optional
        Gel thickness [µm]; None (or inf): a half-space.
    weight : float or {"gcv", "bayes", "lcurve"}
        Tikhonov weight lambda [m/Pa] or how to choose it, per frame.
    filter_sigma : float, optional
        Gaussian filter of the tractions [µm] (pyTFM's ``filter_size`` x its grid step).
    pad : bool or "square"
        Zero-pad the FFT to about twice the grid (True), not at all (False, as the ImageJ
        FTTC plugin), or to the square of the larger side rounded up to even
        (``"square"``, as pyTFM).
    drift : {None, "mean", "margin"}
        Remove the mean displacement of the whole grid or of its margin.
    """

    young: float
    poisson: float
    thickness: float | None = None
    weight: float | str = "gcv"
    filter_sigma: float | None = None
    pad: bool | str = True
    drift: str | None = None

    def __post_init__(self):
        gel = _check_gel(self.young, self.poisson, self.thickness)
        object.__setattr__(self, "young", gel.young)
        object.__setattr__(self, "poisson", gel.poisson)
        object.__setattr__(self, "thickness", None if gel.thickness == math.inf
                           else gel.thickness)
        object.__setattr__(self, "weight", _check_weight(self.weight))
        if self.filter_sigma is not None:
            object.__setattr__(self, "filter_sigma", _checks.positive_float(
                self.filter_sigma, "filter_sigma", unit="µm"))
        if self.pad != "square":
            _checks.flag(self.pad, "pad")
        if self.drift not in (None, "mean", "margin"):
            raise InputError(f"drift: expected None, 'mean' or 'margin'; got {self.drift!r}")

    def apply(self, field: DisplacementField) -> TractionField:
        """:func:`traction_from_displacements` of ``field`` with these settings."""
        pad = self.pad
        if pad == "square":
            side = max(field.shape) + max(field.shape) % 2
            pad = (side, side)
        return traction_from_displacements(
            field, young=self.young, poisson=self.poisson, thickness=self.thickness,
            weight=self.weight, filter_sigma=self.filter_sigma, pad=pad, drift=self.drift)

    def parameters(self) -> dict:
        """As written to ``metadata.json``, with units in the names."""
        return {"young_Pa": self.young, "poisson": self.poisson,
                "thickness_um": "inf" if self.thickness is None else self.thickness,
                "weight": self.weight, "weight_unit": "m/Pa",
                "filter_sigma_um": self.filter_sigma, "pad": self.pad, "drift": self.drift}


def _wave_vectors(shape: tuple[int, int], h: float) -> tuple[np.ndarray, np.ndarray]:
    """(ky (My, 1), kx (1, Mx // 2 + 1)) [1/µm] of the real FFT of an (My, Mx) grid of step h."""
    my, mx = shape
    ky = 2 * np.pi * scipy.fft.fftfreq(my, d=h)[:, None]
    kx = 2 * np.pi * scipy.fft.rfftfreq(mx, d=h)[None, :]
    return ky, kx


def _eigen_compliances(k: np.ndarray, gel: _Gel) -> tuple[np.ndarray, np.ndarray]:
    """(g_par, g_perp) [µm/Pa] for wave numbers k > 0 [1/µm]."""
    e, nu, thick = gel.young, gel.poisson, gel.thickness
    base = 2 * (1 + nu) / (e * k)
    if math.isinf(thick):
        return (1 - nu) * base, base
    r = k * thick
    t = np.tanh(r)
    # sech computed from exp(-r): cosh overflows above r ~ 710, which thick gels reach
    er = np.exp(-r)
    sech2 = (2 * er / (1 + er * er)) ** 2
    gamma = ((3 - 4 * nu) + ((1 - 2 * nu) ** 2 + r * r) * sech2) / ((3 - 4 * nu) * t + r * sech2)
    return (1 - nu) * base / gamma, base * t


@dataclass
class _Spectrum:
    """The Green's function on the rfft grid of the padded field, in its eigen-form."""

    kx: np.ndarray  # (1, Mx // 2 + 1) [1/µm]
    ky: np.ndarray  # (My, 1)
    k2: np.ndarray  # (My, Mx // 2 + 1), |k|^2 with 1 in place of the k = 0 mode
    g_par: np.ndarray  # compliances [µm/Pa], 0 at k = 0
    g_perp: np.ndarray
    # Nyquist lines of even axes: (index, a, c) where G is the diagonal diag(a, c)
    lines: list


def _spectrum(shape: tuple[int, int], h: float, gel: _Gel) -> _Spectrum:
    ky, kx = _wave_vectors(shape, h)
    k2 = kx * kx + ky * ky
    k2[0, 0] = 1.0
    g_par, g_perp = _eigen_compliances(np.sqrt(k2), gel)
    g_par[0, 0] = g_perp[0, 0] = 0.0
    my, mx = shape
    lines = []
    # Butler et al. 2002: at the Nyquist wave number the sign of kx ky is undefined, so the
    # off-diagonal of G is dropped there and G = diag(a, c)
    for index in ([np.s_[:, -1]] if mx % 2 == 0 else []) + (
            [np.s_[my // 2, :]] if my % 2 == 0 else []):
        kx2 = np.broadcast_to(kx * kx, k2.shape)[index]
        ky2 = np.broadcast_to(ky * ky, k2.shape)[index]
        gp, gq, kk = g_par[index], g_perp[index], k2[index]
        lines.append((index, (gp * kx2 + gq * ky2) / kk, (gp * ky2 + gq * kx2) / kk))
    return _Spectrum(kx, ky, k2, g_par, g_perp, lines)


def _tikhonov(g: np.ndarray, lam2: float) -> np.ndarray:
    """g / (g^2 + lambda^2), the regularised inverse of a compliance (0 where g = 0)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        out = g / (g * g + lam2)
    out[g == 0] = 0.0
    return out


def _apply(spec: _Spectrum, fun, xf: np.ndarray, yf: np.ndarray):
    """f(G) (xf, yf) for the spectral function ``fun`` of the compliance:
    ``f(g_perp) u + (f(g_par) - f(g_perp)) k (k . u) / k^2`` off the Nyquist lines.

    Overwrites and returns ``xf`` and ``yf`` (one pass less over the largest arrays).
    """
    f_perp = fun(spec.g_perp)
    diff = fun(spec.g_par)
    diff -= f_perp
    diff /= spec.k2
    lines = [(index, fun(a) * xf[index], fun(c) * yf[index]) for index, a, c in spec.lines]
    s = spec.kx * xf
    s += spec.ky * yf
    s *= diff
    xf *= f_perp
    yf *= f_perp
    xf += spec.kx * s
    s *= spec.ky
    yf += s
    for index, x_line, y_line in lines:
        xf[index] = x_line
        yf[index] = y_line
    xf[0, 0] = yf[0, 0] = 0.0
    return xf, yf


def _rfft2_padded(a: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """``rfft2(a, s=shape)``, transforming only the rows that hold data along x."""
    return scipy.fft.fft(scipy.fft.rfft(a, n=shape[1], axis=1), n=shape[0], axis=0)


def _irfft2_cropped(f: np.ndarray, shape: tuple[int, int], out: tuple[int, int]) -> np.ndarray:
    """``irfft2(f, s=shape)[:out[0], :out[1]]``, transforming along x only the rows kept."""
    rows = scipy.fft.ifft(f, axis=0)[: out[0]]
    return scipy.fft.irfft(rows, n=shape[1], axis=1)[:, : out[1]]


def _check_pad(pad, shape: tuple[int, int]) -> tuple[int, int]:
    ny, nx = shape
    if isinstance(pad, (bool, np.bool_)):
        if not pad:
            return shape
        return (scipy.fft.next_fast_len(2 * ny, real=True),
                scipy.fft.next_fast_len(2 * nx, real=True))
    ok = (isinstance(pad, Sequence) and len(pad) == 2
          and all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) for n in pad))
    if not ok or pad[0] < ny or pad[1] < nx:
        raise InputError(
            f"pad: expected True (zero-pad to about twice the grid), False (none) or the FFT "
            f"shape (My, Mx) with My >= {ny} and Mx >= {nx}; got {pad!r}."
        )
    return (int(pad[0]), int(pad[1]))


def _drift(drift, ux, uy, mask) -> tuple[str | None, float, float]:
    """(mode, dx, dy): the displacement to subtract [µm]."""
    if drift is None:
        return None, 0.0, 0.0
    if isinstance(drift, str):
        if drift == "mean":
            region = mask
        elif drift == "margin":
            ny, nx = mask.shape
            w = max(1, int(round(_MARGIN_FRACTION * min(ny, nx))))
            region = np.zeros_like(mask)
            region[:w, :] = region[-w:, :] = region[:, :w] = region[:, -w:] = True
            region &= mask
        else:
            raise InputError(
                f"drift: expected None, 'mean', 'margin' or a boolean (ny, nx) mask of the "
                f"background, got {drift!r}."
            )
        mode = drift
    else:
        region = np.asarray(drift)
        if region.dtype != bool or region.shape != mask.shape:
            raise InputError(
                f"drift: a mask must be a boolean array of the grid's shape {mask.shape} "
                f"(True where the substrate is unloaded), got dtype {region.dtype} and shape "
                f"{region.shape}."
            )
        region = region & mask
        mode = "mask"
    if not region.any():
        raise InputError(
            f"drift={mode!r}: the region used to measure the drift holds no valid "
            "displacement; pass another drift mask, or drift=None."
        )
    return mode, float(ux[region].mean()), float(uy[region].mean())


def _check_weight(weight):
    if isinstance(weight, str):
        if weight not in WEIGHT_CHOICES:
            raise InputError(
                f"weight: expected a number >= 0 (lambda [m/Pa], the ImageJ FTTC plugin's "
                f"regularization factor) or one of {', '.join(map(repr, WEIGHT_CHOICES))}, "
                f"got {weight!r}."
            )
        return weight
    return _checks.nonnegative_float(
        weight, "weight", unit="m/Pa",
        fix="pass the Tikhonov weight lambda in m/Pa (0 for none), or weight='gcv'")


def _rfft_weights(shape: tuple[int, int]) -> np.ndarray:
    """(1, Mx//2 + 1): how many full-spectrum modes each rfft column stands for."""
    mx = shape[1]
    w = np.full(mx // 2 + 1, 2.0)
    w[0] = 1.0
    if mx % 2 == 0:
        w[-1] = 1.0
    return w[None, :]


def _choose_weight(kind, uxf, uyf, spec: _Spectrum, shape) -> tuple[float, dict]:
    """lambda^2 [(µm/Pa)^2] optimising the criterion ``kind``, and what the search found."""
    # power of u along the eigenvectors: k and its normal off the Nyquist lines, the axes
    # on them (where G is diagonal)
    total = np.abs(uxf) ** 2
    total += np.abs(uyf) ** 2
    along = spec.kx * uxf
    along += spec.ky * uyf
    p1 = np.abs(along) ** 2
    p1 /= spec.k2
    g1, g2 = spec.g_par.copy(), spec.g_perp.copy()
    for index, a, c in spec.lines:
        g1[index], g2[index] = a, c
        p1[index] = np.abs(uxf[index]) ** 2
    p2 = total - p1
    w = np.broadcast_to(_rfft_weights(shape), spec.k2.shape)
    keep = g1 > 0
    g = np.concatenate([g1[keep], g2[keep]])
    p = np.concatenate([p1[keep], p2[keep]])
    ww = np.concatenate([w[keep], w[keep]])
    # Bin the modes by compliance: both criteria depend on a mode only through g, so the
    # search then costs O(bins) per trial weight (relative bin width ~0.3 %).
    lg = np.log(g)
    lo, hi = float(lg.min()), float(lg.max())
    idx = np.minimum(((lg - lo) * (_N_BINS / max(hi - lo, 1e-300))).astype(np.intp),
                     _N_BINS - 1)
    count = np.bincount(idx, weights=ww, minlength=_N_BINS)
    power = np.bincount(idx, weights=ww * p, minlength=_N_BINS)
    sumg = np.bincount(idx, weights=ww * g, minlength=_N_BINS)
    used = count > 0
    count, power, gb = count[used], power[used], sumg[used] / count[used]
    n = count.sum()
    gb2 = gb * gb

    def criterion(log_lam: float) -> float:
        lam2 = math.exp(2 * log_lam)
        f = lam2 / (gb2 + lam2)  # 1 - filter factor: the residual fraction of each mode
        if kind == "gcv":
            return float(n * np.sum(power * f * f) / np.sum(count * f) ** 2)
        sigma2 = np.sum(power * f) / n
        return float(n * math.log(sigma2) - np.sum(count * np.log(f)))

    lo_lam = lo - _SEARCH_DECADES * math.log(10)
    hi_lam = hi + _SEARCH_DECADES * math.log(10)
    if kind == "lcurve":
        # within the range of the compliances: beyond it the curve is straight but for a
        # spurious bend where the tractions vanish (lambda >> g_max)
        lo_lam, hi_lam = lo, hi
        grid = np.linspace(lo_lam, hi_lam, 481)
        lam2 = np.exp(2 * grid)[:, None]
        f = lam2 / (gb2 + lam2)
        rho = 0.5 * np.log(np.sum(power * f * f, axis=1))  # log residual norm
        eta = 0.5 * np.log(np.sum(power * gb2 / (gb2 + lam2) ** 2, axis=1))  # log |t|
        d_rho, d_eta = np.gradient(rho, grid), np.gradient(eta, grid)
        dd_rho, dd_eta = np.gradient(d_rho, grid), np.gradient(d_eta, grid)
        with np.errstate(divide="ignore", invalid="ignore"):
            curvature = (d_rho * dd_eta - dd_rho * d_eta) / (d_rho**2 + d_eta**2) ** 1.5
        # rho grows and eta falls with lambda: the corner turns clockwise, so its
        # curvature is the most negative
        values = np.nan_to_num(curvature[1:-1], nan=np.inf)
        grid = grid[1:-1]
    else:
        grid = np.linspace(lo_lam, hi_lam, 61)
        values = np.array([criterion(x) for x in grid])
    i = int(np.argmin(values))
    if kind == "lcurve":
        best = float(grid[i])
    elif 0 < i < grid.size - 1:
        res = optimize.minimize_scalar(criterion, bounds=(grid[i - 1], grid[i + 1]),
                                       method="bounded", options={"xatol": 1e-4})
        best = float(res.x)
    else:
        best = float(grid[i])
    if i in (0, grid.size - 1):
        warnings.warn(
            f"weight={kind!r}: the criterion is smallest at the "
            f"{'lower' if i == 0 else 'upper'} end of the searched weights "
            f"({math.exp(grid[i]) * _M_PER_UM:.3g} m/Pa), so the data do not determine the "
            "weight (smooth, nearly noise-free displacements favour no regularisation); pass "
            "weight=<lambda in m/Pa> instead.",
            WeightWarning,
            stacklevel=3,
        )
    info = {
        "weight_search_m_per_Pa": [math.exp(lo_lam) * _M_PER_UM, math.exp(hi_lam) * _M_PER_UM],
        "weight_at_search_bound": bool(i in (0, grid.size - 1)),
        "weight_criterion": {
            "gcv": "generalised cross-validation",
            "bayes": "Bayesian evidence, Gaussian prior on the tractions (Huang et al. 2019)",
            "lcurve": "largest curvature of the L-curve (log residual vs log traction norm)",
        }[kind],
    }
    return math.exp(2 * best), info


def traction_from_displacements(
    field: DisplacementField,
    *,
    young: float,
    poisson: float,
    thickness: float | None = None,
    weight: float | str = "gcv",
    filter_sigma: float | None = None,
    pad: bool | tuple[int, int] = True,
    drift: str | np.ndarray | None = None,
) -> TractionField:
    """Tractions from substrate displacements by regularised FTTC.

    Parameters
    ----------
    field : DisplacementField
        Substrate displacement in µm (``length_unit="um"``) on a regular grid.
    young : float
        Young's modulus E of the gel [Pa].
    poisson : float
        Poisson ratio ν of the gel, in (0, 0.5].
    thickness : float, optional
        Gel thickness H [µm] for a gel bonded to a rigid base; None (default) or
        ``math.inf`` for an infinitely thick gel (Boussinesq half-space).
    weight : float or {"gcv", "bayes", "lcurve"}, optional
        Tikhonov weight λ [m/Pa] in ``(G^T G + λ² I)^-1 G^T u`` with G in m/Pa
        (the ImageJ FTTC plugin's "regularization factor"; 0: none, as pyTFM),
        or how to choose it: ``"gcv"`` (default) minimises generalised
        cross-validation, ``"bayes"`` maximises the evidence of a white Gaussian
        prior on the tractions with white noise (Huang et al. 2019),
        ``"lcurve"`` takes the corner (largest curvature) of the L-curve, all
        over the padded Fourier modes. A criterion whose optimum lies at the end
        of the searched range warns (:class:`WeightWarning`): the data do not
        determine the weight. All three assume white noise; PIV noise is
        smoothed by the interrogation windows, and GCV and the evidence then
        often pick too small a weight (``docs/validation/fttc.md``).
    filter_sigma : float, optional
        Standard deviation [µm] of a Gaussian filter applied to the tractions
        after the inversion, as pyTFM does (its ``filter_size``, 3 µm by
        default there); ``filter_sigma / element_size`` grid elements,
        boundaries reflected. Elements next to holes are averaged over valid
        elements only. Default: no filter.
    pad : bool or (int, int), optional
        True (default): zero-pad each axis to a fast FFT length of at least
        twice the grid, which keeps the periodic images of the field apart;
        False: no padding (the ImageJ FTTC plugin); ``(My, Mx)``: that FFT shape
        (pyTFM: ``(m, m)`` with m the larger side rounded up to even).
    drift : None, "mean", "margin" or (ny, nx) bool array, optional
        Displacement subtracted before the inversion: none (default; the
        ``k = 0`` mode of the padded field is dropped in any case), the mean
        over the valid grid (pyTFM), the mean over the outer 10 % of each side
        ("margin", at least one element), or the mean over a mask of the
        unloaded substrate (True = background).

    Returns
    -------
    TractionField
        Traction exerted BY the tissue ON the substrate, in Pa on the grid of
        ``field`` (µm), ``mask`` the displacement mask. ``metadata`` records the
        method, the gel (``young_Pa``, ``poisson``, ``thickness_um``: a number
        or ``"inf"``), the regularisation and weight (``weight_m_per_Pa``,
        ``weight_choice``), the filter, padding and drift; see ``docs/fttc.md``.

    Raises
    ------
    InputError
        A field not in µm or with no valid displacement; E ≤ 0; ν outside
        (0, 0.5]; H ≤ 0; a bad weight, filter, padding or drift.

    Notes
    -----
    Sign: the gel moves the way it is pushed, so the tractions point along the
    displacement they cause; no sign flip is applied. Holes (``mask=False``)
    are filled with zero displacement after the drift is subtracted (the
    unloaded substrate, as the zero padding) and stay masked in the result.
    Cost: two real FFTs and two inverse FFTs of the padded grid, plus O(M) to
    choose the weight.

    Examples
    --------
    >>> import numpy as np
    >>> from tfminfer.traction import TractionField, TractionWarning
    >>> t = TractionField.from_grid(np.zeros((32, 32)), np.zeros((32, 32)),
    ...                             element_size=1.0, length_unit="um", traction_unit="Pa")
    >>> u = displacements_from_traction(t, young=1e4, poisson=0.5)
    >>> float(np.abs(traction_from_displacements(u, young=1e4, poisson=0.5, weight=0).tx).max())
    0.0
    """
    if not isinstance(field, DisplacementField):
        raise InputError(
            f"field: expected a DisplacementField, got {type(field).__name__}; read one with "
            "tfminfer.io.read_displacements()."
        )
    if field.length_unit != "um":
        raise InputError(
            f"field: displacements in {field.length_unit!r} units; FTTC needs µm (with E in "
            "Pa): read the file with units='px' and pixel_size=..., or units='um'."
        )
    gel = _check_gel(young, poisson, thickness)
    weight = _check_weight(weight)
    if filter_sigma is not None:
        filter_sigma = _checks.positive_float(filter_sigma, "filter_sigma", unit="µm",
                                              fix="or filter_sigma=None for no filter")
    mask = field.mask
    if not mask.any():
        raise InputError(
            "field: no valid displacement (every value is NaN or masked); check the file and "
            "the variables read."
        )
    shape = field.shape
    if min(shape) < 2:
        raise InputError(
            f"field: a grid of {shape[0]} x {shape[1]} elements has no spatial frequencies to "
            "invert; FTTC needs at least 2 x 2 (in practice many more) grid points."
        )
    _check_strain(field, mask)
    fft_shape = _check_pad(pad, shape)
    h = field.element_size
    mode, dx, dy = _drift(drift, field.ux, field.uy, mask)
    ny, nx = shape
    uxf = _rfft2_padded(np.where(mask, field.ux - dx, 0.0), fft_shape)
    uyf = _rfft2_padded(np.where(mask, field.uy - dy, 0.0), fft_shape)
    spec = _spectrum(fft_shape, h, gel)
    meta_weight: dict = {}
    if isinstance(weight, str):
        lam2, meta_weight = _choose_weight(weight, uxf, uyf, spec, fft_shape)
        lam = math.sqrt(lam2) * _M_PER_UM
        choice = weight
    else:
        lam = weight
        lam2 = (weight / _M_PER_UM) ** 2
        choice = "given"
    txf, tyf = _apply(spec, lambda g: _tikhonov(g, lam2), uxf, uyf)
    tx = _irfft2_cropped(txf, fft_shape, shape)
    ty = _irfft2_cropped(tyf, fft_shape, shape)
    if filter_sigma is not None:
        tx, ty = _gaussian(tx, ty, mask, filter_sigma / h)
    meta = {
        "method": "FTTC, " + ("Boussinesq half-space (Butler et al. 2002)"
                              if math.isinf(gel.thickness) else
                              "finite-thickness gel on a rigid base (del Álamo et al. 2007, "
                              "Trepat et al. 2009)"),
        "convention": "traction exerted by the tissue on the substrate",
        "young_Pa": gel.young,
        "poisson": gel.poisson,
        "thickness_um": "inf" if math.isinf(gel.thickness) else gel.thickness,
        "regularisation": "Tikhonov, zeroth order (Sabass et al. 2008)",
        "weight_m_per_Pa": lam,
        "weight_choice": choice,
        # lambda relative to the half-space compliance at the grid scale, 2(1+nu) h / E
        "weight_relative": lam / (2 * (1 + gel.poisson) * h * _M_PER_UM / gel.young),
        **meta_weight,
        "filter": None if filter_sigma is None else "gaussian",
        "filter_sigma_um": filter_sigma,
        "fft_shape": list(fft_shape),
        "drift": mode,
        "drift_um": [dx, dy],
        "holes": int(np.count_nonzero(~mask)),
        "displacement_source": field.metadata.get("source"),
        "displacement_frame": field.metadata.get("frame"),
    }
    peak = float(np.max(np.hypot(tx, ty)[mask])) if mask.any() else 0.0
    if peak > PLAUSIBLE_PA:
        warnings.warn(
            f"{field.metadata.get('source', 'displacements')}: FTTC gives tractions up to "
            f"{peak:.3g} Pa; cell tractions are below ~1e4 Pa, so this usually means a unit "
            "mistake: check the displacements' unit and pixel size, and the gel's Young's "
            "modulus (Pa) and thickness (µm).", TractionWarning, stacklevel=2)
    return TractionField(x=field.x, y=field.y, tx=tx, ty=ty, element_size=h,
                         length_unit="um", traction_unit="Pa", mask=mask, metadata=meta)


def _check_strain(field, mask):
    """InputError when the median strain between valid neighbours exceeds
    :data:`MAX_MEDIAN_STRAIN`."""
    steps = []
    for axis in (0, 1):
        both = np.logical_and(np.delete(mask, 0, axis), np.delete(mask, -1, axis))
        step = np.hypot(np.diff(field.ux, axis=axis), np.diff(field.uy, axis=axis))
        steps.append(step[both])
    steps = np.concatenate(steps)
    if steps.size == 0:
        return
    strain = float(np.median(steps)) / field.element_size
    if strain > MAX_MEDIAN_STRAIN:
        raise InputError(
            f"{field.metadata.get('source', 'displacements')}: neighbouring displacements "
            f"differ by {100 * strain:.3g} % of their spacing ({field.element_size:g} µm) in "
            f"the median; FTTC is linear elasticity, for strains of a few percent, so this is "
            "a unit mistake: check the displacements' unit (units='px' with pixel_size=, or "
            "units='um') and the grid step")


def _gaussian(tx, ty, mask, sigma):
    if mask.all():
        return (ndimage.gaussian_filter(tx, sigma, mode="reflect"),
                ndimage.gaussian_filter(ty, sigma, mode="reflect"))
    m = mask.astype(float)
    norm = ndimage.gaussian_filter(m, sigma, mode="reflect")
    with np.errstate(divide="ignore", invalid="ignore"):
        out = [np.where(mask, ndimage.gaussian_filter(t * m, sigma, mode="reflect") / norm, 0.0)
               for t in (tx, ty)]
    return out[0], out[1]


def displacements_from_traction(
    traction: TractionField,
    *,
    young: float,
    poisson: float,
    thickness: float | None = None,
    pad: bool | tuple[int, int] = True,
) -> DisplacementField:
    """The forward model: substrate displacement caused by a traction field.

    The same Green's function as :func:`traction_from_displacements`, applied in
    Fourier space on the (padded) grid, i.e. the periodic convolution of the
    zero-padded tractions; the ``k = 0`` mode is dropped (zero mean displacement
    over the padded grid). For checks and synthetic data, not for validation of
    the inversion (which needs an independent forward model: ``docs/validation/fttc.md``).

    Parameters
    ----------
    traction : TractionField
        In Pa on a µm grid; masked elements count as zero traction.
    young, poisson, thickness, pad
        As in :func:`traction_from_displacements`.

    Returns
    -------
    DisplacementField
        In µm on the traction grid, all elements valid.
    """
    if not isinstance(traction, TractionField) or traction.length_unit != "um":
        raise InputError(
            "traction: expected a TractionField in µm and Pa, got "
            f"{type(traction).__name__}"
            + (f" in {traction.length_unit!r}" if isinstance(traction, TractionField) else "")
            + "."
        )
    gel = _check_gel(young, poisson, thickness)
    shape = traction.shape
    fft_shape = _check_pad(pad, shape)
    spec = _spectrum(fft_shape, traction.element_size, gel)
    ny, nx = shape
    uxf, uyf = _apply(spec, lambda g: g, _rfft2_padded(traction.tx, fft_shape),
                      _rfft2_padded(traction.ty, fft_shape))
    ux = _irfft2_cropped(uxf, fft_shape, shape)
    uy = _irfft2_cropped(uyf, fft_shape, shape)
    meta = {"method": "FTTC forward model", "young_Pa": gel.young, "poisson": gel.poisson,
            "thickness_um": "inf" if math.isinf(gel.thickness) else gel.thickness,
            "fft_shape": list(fft_shape)}
    return DisplacementField(x=traction.x, y=traction.y, ux=ux, uy=uy,
                             element_size=traction.element_size, length_unit="um",
                             metadata=meta)


def _rectangle_integrals(x0, x1, y0, y1):
    """Closed-form integrals over the rectangle [x0, x1] x [y0, y1] (the load) seen from
    the origin: (∫∫ x²/r³, ∫∫ x y/r³, ∫∫ y²/r³) dA [length]."""

    def log_sum(a, b, r):
        # ln(a + r) with r = hypot(a, b), without the cancellation of a + r for a < 0
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(a >= 0, np.log(a + r), np.log(b * b) - np.log(r - a))

    def corner(x, y):
        r = np.hypot(x, y)
        # antiderivatives F with d²F/dx dy = integrand; y ln(x + r) -> 0 as y -> 0
        with np.errstate(invalid="ignore"):
            fxx = np.where(y != 0, y * log_sum(x, y, r), 0.0)
            fyy = np.where(x != 0, x * log_sum(y, x, r), 0.0)
        return fxx, -r, fyy

    out = [0.0, 0.0, 0.0]
    for x, y, s in ((x1, y1, 1.0), (x0, y1, -1.0), (x1, y0, -1.0), (x0, y0, 1.0)):
        for i, f in enumerate(corner(x, y)):
            out[i] = out[i] + s * f
    return out


def halfspace_displacements(
    traction: TractionField, *, young: float, poisson: float
) -> DisplacementField:
    """Exact surface displacement of an elastic half-space under a piecewise-constant traction.

    Each element carries a uniform tangential traction over its square; the
    Boussinesq-Cerruti point-load solution ``u_i(r) = (1 + ν) / (π E r³)
    [(1 - ν) r² δ_ij + ν r_i r_j] F_j`` is integrated over the square in closed
    form (``∫∫ x²/r³ = [y ln(x + r)]``, ``∫∫ x y/r³ = [-r]``, corners summed) and the
    elements are summed by a linear (not periodic) convolution, so the result is
    the displacement of the loaded grid alone on an infinite gel, at the element
    centres. Independent of the Fourier kernel of :func:`traction_from_displacements`;
    used to validate it.

    Parameters
    ----------
    traction : TractionField
        In Pa on a µm grid; masked elements carry no load.
    young : float
        Young's modulus [Pa].
    poisson : float
        Poisson ratio in (0, 0.5].

    Returns
    -------
    DisplacementField
        [µm] on the traction grid.

    Notes
    -----
    Cost: one FFT convolution of the (2ny, 2nx) kernel table.
    """
    if not isinstance(traction, TractionField) or traction.length_unit != "um":
        raise InputError("traction: expected a TractionField in µm and Pa.")
    gel = _check_gel(young, poisson, None)
    e, nu = gel.young, gel.poisson
    h = traction.element_size
    ny, nx = traction.shape
    dy = h * np.arange(-(ny - 1), ny)[:, None]
    dx = h * np.arange(-(nx - 1), nx)[None, :]
    # load square centred at (dx, dy) from the evaluation point: [dx - h/2, dx + h/2]
    ixx, ixy, iyy = _rectangle_integrals(dx - h / 2, dx + h / 2, dy - h / 2, dy + h / 2)
    inv_r = ixx + iyy  # ∫∫ 1/r dA
    pre = (1 + nu) / (np.pi * e)
    kxx = pre * ((1 - nu) * inv_r + nu * ixx)
    kyy = pre * ((1 - nu) * inv_r + nu * iyy)
    kxy = pre * nu * ixy
    tx, ty = traction.tx, traction.ty

    def conv(kern, t):
        return scipy.signal.fftconvolve(t, kern, mode="full")[ny - 1:2 * ny - 1, nx - 1:2 * nx - 1]

    ux = conv(kxx, tx) + conv(kxy, ty)
    uy = conv(kxy, tx) + conv(kyy, ty)
    meta = {"method": "half-space, closed-form integral of the Boussinesq-Cerruti solution "
                      "over each element (real space)",
            "young_Pa": e, "poisson": nu, "thickness_um": "inf"}
    return DisplacementField(x=traction.x, y=traction.y, ux=ux, uy=uy, element_size=h,
                             length_unit="um", metadata=meta)
