"""The width of the TFM point spread, estimated from the data.

A traction field from PIV and FTTC is the true traction blurred by the method
(PIV windows, the regularisation), and the inference models that blur as a
Gaussian of standard deviation ``psf`` (:mod:`tfminfer.forcebalance`). The
width depends on the TFM settings and is rarely known; a wrong width biases
every cell (on synthetic tissues 20 % off costs most of the per-cell
agreement, ``docs/validation/pipeline.md``). The data say which width fits:
each candidate's force-balance system is solved with a smoothness prior whose
weight generalised cross-validation picks, and the width whose best GCV score
(the predicted error of the fit on left-out rows) is lowest is the estimate.
A coarse scan in units of the traction element finds the basin, a bounded
scalar search refines it. For a network and a traction field::

    from tfminfer.point_spread import estimate_psf

    est = estimate_psf(network, field)
    est.psf, est.table  # the width [length] and every width tried with its score
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd
import scipy.optimize
from tqdm.auto import tqdm

from tfminfer import inference
from tfminfer.errors import InputError
from tfminfer.network import CellNetwork
from tfminfer.traction import TractionField

__all__ = ["PSF_SCAN", "PsfEstimate", "estimate_psf"]

#: Widths scanned first, in traction elements.
PSF_SCAN = (0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0)
#: Precision of the refined width, in traction elements.
PSF_TOLERANCE = 0.02
#: The default scan widens up to this width while the score falls, in traction elements
#: (each force spreads over (6 PSF_MAX + 1)^2 elements: memory grows with the width).
PSF_MAX = 5.0


@dataclass(frozen=True)
class PsfEstimate:
    """The point-spread width that fits a traction field best.

    Attributes
    ----------
    psf : float
        Estimated standard deviation of the Gaussian point spread [length].
    weight : float
        The regularisation weight GCV chose at that width.
    at_bound : bool
        The best width is the largest scanned (given candidates, or
        :data:`PSF_MAX` elements): the blur may be wider still, or the
        geometry does not match the tractions.
    table : pandas.DataFrame
        Every width tried (``psf``, ``psf_elements``, ``gcv``, ``weight``,
        ``rows``), sorted by width.
    """

    psf: float
    weight: float
    at_bound: bool
    table: pd.DataFrame


def estimate_psf(network: CellNetwork, field: TractionField, *, candidates=None,
                 tension_model="cell", outside=None, medium_reach=None, moment_weight=10.0,
                 moment_area=None, prior="smooth", progress=False) -> PsfEstimate:
    """Estimate the TFM point-spread width of a traction field by cross-validation.

    Parameters
    ----------
    network : CellNetwork
    field : TractionField
        In the network's length unit.
    candidates : sequence of float, optional
        Widths to scan [length]; default :data:`PSF_SCAN` traction elements,
        widened by factors of 1.5 up to :data:`PSF_MAX` while the widest is
        best. The best is then refined between its neighbours.
    tension_model, outside, medium_reach, moment_weight, moment_area, prior
        As in :func:`tfminfer.inference.infer`.
    progress : bool
        Show a progress bar (each width is one system assembly and one GCV).

    Returns
    -------
    PsfEstimate
    """
    if not isinstance(field, TractionField):
        raise InputError(f"field must be a TractionField; got {type(field).__name__}")
    h = field.element_size
    if candidates is None:
        widths = np.asarray(PSF_SCAN) * h
    else:
        try:
            widths = np.unique(np.asarray(candidates, dtype=float).ravel())
        except (TypeError, ValueError):
            widths = np.array([np.nan])
        if widths.size < 2 or not np.all(np.isfinite(widths)) or widths.min() < 0:
            raise InputError(f"candidates must be at least two widths >= 0 [length]; got "
                             f"{candidates!r}")
    tried = {}

    def score(psf):
        psf = float(psf) if psf >= inference.MIN_PSF * h else 0.0  # as grid_system reads it
        if psf not in tried:
            system = inference.grid_system(
                network, field, tension_model=tension_model, outside=outside, psf=psf,
                medium_reach=medium_reach, moment_weight=moment_weight, moment_area=moment_area)
            if system.shape[0] <= system.shape[1] // 4:
                # So wide a spread leaves out nearly every element next to an unknown
                # outside (a small field of view): no width to choose from.
                tried[psf] = (np.inf, np.nan, system.shape[0])
                return np.inf
            prior_rows = inference._prior_matrix(system, prior)
            with warnings.catch_warnings():
                # A rank-deficient candidate is simply a poor one; its score says so.
                warnings.simplefilter("ignore", inference.InferenceWarning)
                weight, info = inference._choose_weight(system, prior_rows, "gcv")
            tried[psf] = (float(min(info["scores"])), weight, system.shape[0])
        return tried[psf][0]

    scan = [score(w) for w in tqdm(widths, disable=not progress, desc="psf scan")]
    if candidates is None:
        # Wider than the scan: keep widening while the score still falls.
        while np.argmin(scan) == widths.size - 1 and widths[-1] < PSF_MAX * h:
            widths = np.append(widths, min(1.5 * widths[-1], PSF_MAX * h))
            scan.append(score(widths[-1]))
    if not np.isfinite(scan).any():
        raise InputError(
            f"no point-spread width of {widths.min():g} to {widths.max():g} "
            f"{field.length_unit} leaves enough traction elements to compare (the field of "
            "view is too small for its tractions to be told apart); give psf explicitly")
    best = int(np.argmin(scan))
    if best < widths.size - 1:
        lo, hi = widths[max(best - 1, 0)], widths[best + 1]
        scipy.optimize.minimize_scalar(score, bounds=(lo, hi), method="bounded",
                                       options={"xatol": PSF_TOLERANCE * h})
    psf = min(tried, key=lambda w: tried[w][0])
    table = pd.DataFrame([{"psf": w, "psf_elements": w / h, "gcv": s, "weight": lam,
                           "rows": rows} for w, (s, lam, rows) in sorted(tried.items())])
    return PsfEstimate(psf=psf, weight=tried[psf][1], at_bound=best == widths.size - 1,
                       table=table)
