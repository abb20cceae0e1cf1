"""Traction patches: the SI's traction autocorrelation over circular patches.

The SI measures how fast tractions forget their past on 7 circular patches of
radius ``0.1 L``: the points of a traction map (network vertices, TFM grid
points) inside each patch, :func:`patch_members`; their mean traction per
frame, :func:`patch_means`; and the patch-averaged
``C_tt(tau) = <t_x(t0) t_x(t0 + tau)>_t0``, :func:`traction_autocorrelation`.
A patch is fixed in space (Eulerian: members recomputed every frame) or follows
the cells first inside it (Lagrangian: members fixed from the first frame).
Its correlation time is :func:`tfminfer.rheology.correlation_time` with
:data:`tfminfer.rheology.TRACTION_THRESHOLD`.
"""

from __future__ import annotations

import numpy as np

from tfminfer._checks import positive_float
from tfminfer.errors import InputError
from tfminfer.network import minimum_image
from tfminfer.rheology import autocorrelation
from tfminfer.timeseries import _real_array

__all__ = ["patch_means", "patch_members", "traction_autocorrelation"]


def patch_members(points, centres, radius, *, box=None):
    """Indices of the points inside each circular patch.

    Parameters
    ----------
    points : (N, 2) array_like
        Positions [length]: vertices of a network, TFM grid points, cell centres.
    centres : (P, 2) array_like
        Patch centres [length].
    radius : float
        Patch radius [length], > 0 (SI: ``R = 0.1 L``).
    box : (2,) array_like, optional
        Periodic box [length]; distances then use the minimum image.

    Returns
    -------
    list of (n_k,) ndarray of int
        For each patch, the indices of the points within ``radius`` (inclusive).

    Examples
    --------
    >>> [m.tolist() for m in patch_members([[0.0, 0.0], [0.9, 0.0]], [[0.0, 0.0]], 0.5,
    ...                                     box=[1.0, 1.0])]
    [[0, 1]]
    """
    p = _real_array("points", points)
    c = _real_array("centres", centres)
    r = positive_float(radius, "radius", unit="length")
    if p.ndim != 2 or p.shape[1] != 2 or c.ndim != 2 or c.shape[1] != 2:
        raise InputError(
            f"points and centres must have shape (n, 2); got {p.shape} and {c.shape}"
        )
    if box is not None:
        b = _real_array("box", box)
        if b.shape != (2,) or not (np.isfinite(b).all() and (b > 0).all()):
            raise InputError(
                f"box must be the two positive side lengths (Lx, Ly) of the periodic box; "
                f"got {np.asarray(box).tolist()}"
            )
    out = []
    for centre in c:
        d = minimum_image(p - centre, box)
        out.append(np.flatnonzero(np.einsum("ij,ij->i", d, d) <= r * r))
    return out


def patch_means(values, members):
    """Mean of ``values`` over each patch's members, ``(P, ...)``.

    NaN members (a point without a value) are left out; a patch with no valid
    member is NaN.

    Parameters
    ----------
    values : (N, ...) array_like
        Per-point values, e.g. vertex tractions ``(N, 2)`` [force] or grid
        tractions [stress].
    members : list of int arrays
        Indices per patch, from :func:`patch_members` (Eulerian, recomputed
        per frame) or fixed from the first frame (Lagrangian).
    """
    v = _real_array("values", values)
    out = np.full((len(members), *v.shape[1:]), np.nan)
    for k, idx in enumerate(members):
        chosen = v[np.asarray(idx, dtype=np.int64)]
        valid = ~np.isnan(chosen)
        counts = valid.sum(axis=0)
        mean = np.full(counts.shape, np.nan)
        np.divide(np.where(valid, chosen, 0.0).sum(axis=0), counts, out=mean, where=counts > 0)
        out[k] = mean
    return out


def traction_autocorrelation(patch_tractions, *, component=0, subtract_mean=False,
                             max_lag=None):
    """Patch-averaged traction autocorrelation ``C_tt(tau)`` of the SI.

    ``C_tt(tau) = <t_x(t0) t_x(t0 + tau)>_t0`` of each patch's mean traction,
    averaged over the patches (SI "Autocorrelation of traction forces": 7
    patches of radius 0.1 L, Eulerian or Lagrangian). The paper removes no
    mean; ``subtract_mean=True`` gives the autocovariance instead.

    Parameters
    ----------
    patch_tractions : (n_frames, P, 2) or (n_frames, P) array_like
        Mean traction of each patch per frame [force or stress], uniformly
        sampled; NaN (an empty patch) is masked.
    component : int, optional
        Which traction component for 3-D input: 0 = x (paper), 1 = y; 2-D
        input is one component already.
    subtract_mean, max_lag :
        As in :func:`tfminfer.rheology.autocorrelation`.

    Returns
    -------
    (n_lags,) ndarray
        ``C_tt`` at lags 0 .. n_lags - 1 frames [unit^2], averaged over the
        patches with a value at that lag.
    """
    t = _real_array("patch_tractions", patch_tractions)
    if isinstance(component, (bool, np.bool_)) or component not in (0, 1):
        raise InputError(f"component must be 0 (x) or 1 (y); got {component!r}")
    if t.ndim == 3:
        if t.shape[2] != 2:
            raise InputError(
                f"patch_tractions of shape {t.shape} need a last axis of 2 (x, y); pass "
                "(n_frames, P, 2) patch tractions or one component (n_frames, P)"
            )
        t = t[:, :, component]
    if t.ndim != 2 or t.shape[1] < 1:
        raise InputError(
            f"patch_tractions must have shape (n_frames, P, 2) or (n_frames, P); got {t.shape}"
        )
    c = autocorrelation(t, subtract_mean=subtract_mean, max_lag=max_lag)
    valid = ~np.isnan(c)
    counts = valid.sum(axis=1)
    out = np.full(c.shape[0], np.nan)
    np.divide(np.where(valid, c, 0.0).sum(axis=1), counts, out=out, where=counts > 0)
    return out
