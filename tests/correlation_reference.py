"""Reference sums for correlation tests: slow and obvious, to check the FFT estimators."""

import numpy as np


def direct_autocorrelation(x, n_lags, subtract_mean=False):
    """O(n^2) masked unbiased autocorrelation along axis 0."""
    x = np.asarray(x, dtype=float)
    mask = ~np.isnan(x)
    if subtract_mean:
        x = x - np.nanmean(x, axis=0)
    x0 = np.where(mask, x, 0.0)
    m = mask.astype(float)
    n = x.shape[0]
    out = np.empty((n_lags, *x.shape[1:]))
    for tau in range(n_lags):
        num = (x0[: n - tau] * x0[tau:]).sum(axis=0)
        den = (m[: n - tau] * m[tau:]).sum(axis=0)
        out[tau] = num / den
    return out
