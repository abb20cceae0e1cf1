"""How well inferred values agree with the truth.

One definition of the coefficient of determination for the whole package
(the demo's report, validation scripts, comparison plots), so that every R²
tfminfer prints means the same thing: agreement about the line y = x (not the
squared correlation, which forgives a wrong scale), over the pairs where both
values are finite.

>>> r_squared([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
1.0
>>> r_squared([2.0, 4.0, 6.0], [1.0, 2.0, 3.0])  # right correlation, wrong scale
-6.0
"""

from __future__ import annotations

import numpy as np

from tfminfer.errors import InputError

__all__ = ["r_squared"]


def r_squared(predicted, truth) -> float:
    """Coefficient of determination ``1 - SS_res / SS_tot`` of ``predicted`` for ``truth``.

    Parameters
    ----------
    predicted, truth : (n,) array_like of float
        Paired values; pairs where either is NaN or inf are left out.

    Returns
    -------
    float
        1 for perfect agreement, 0 for predicting the mean, negative for worse;
        NaN when fewer than two pairs are finite or the truth does not vary.
    """
    try:
        p = np.asarray(predicted, dtype=float).ravel()
        t = np.asarray(truth, dtype=float).ravel()
    except (TypeError, ValueError):
        raise InputError("predicted and truth must be arrays of numbers") from None
    if p.shape != t.shape:
        raise InputError(f"predicted and truth must pair up; got {p.size} and {t.size} values")
    ok = np.isfinite(p) & np.isfinite(t)
    if ok.sum() < 2:
        return float("nan")
    p, t = p[ok], t[ok]
    ss_tot = np.sum((t - t.mean()) ** 2)
    return float(1.0 - np.sum((p - t) ** 2) / ss_tot) if ss_tot > 0 else float("nan")
