"""Boundary points moved onto the intensity ridge of a membrane image.

Used by :func:`tfminfer.extract.extract_network` (``subpixel=True, image=...``;
``docs/extract.md``, "Junctions from the membrane image"). Everything here is in
pixel units, on the corner lattice of the extraction: pixel ``(row, col)`` covers
``[col, col + 1) x [row, row + 1)`` in (x, y), so its centre is at
``(col + 0.5, row + 0.5)``.

A label boundary knows its membrane to half a pixel; the image it was segmented
from knows it better, because a membrane is a bright ridge whose blurred profile
is sampled by several pixels on either side. Each traced point of an edge is
moved along the edge's local normal to the centre of that ridge:

0. the ridges' width (median FWHM over up to 2000 points' profiles) sets the
   sampling: profiles over ``+-max(HALF_WIDTH, FWHM)``, windows over
   ``+-max(WINDOW, FWHM / 2)``;
1. the image is sampled along the normal in steps of ``STEP`` (cubic spline
   interpolation, on the spline coefficients of the whole image), the profile lightly smoothed
   (``[1, 2, 1] / 4``) and its maximum taken, refined by the parabola through
   it and its two neighbours;
2. then, ``_ITERATIONS`` times, the image is sampled on the window around
   the current centre and the centre moved to the vertex of the least-squares
   parabola of those samples. For a profile symmetric about its ridge the
   linear term of a window centred on the ridge vanishes, so the iteration
   stops at the centre of symmetry whatever the profile's width or shape:
   a blurred Gaussian line is located without bias;
3. a point is rejected (left out) where there is no clear ridge: the maximum
   at the end of the profile, a parabola that does not open downwards, a ridge
   that rises less than ``MIN_PROMINENCE`` times the median rise of all points
   above the lowest sample of its profile, or a move of more than ``MAX_SHIFT``
   px from the traced point.

The junction fit then leaves out the points within ``junction_gap(FWHM)`` of their
edge's ends, where the neighbouring edges' ridges bend the profiles.
The normal comes from the points ``TANGENT_SPAN`` steps before and after along
the same edge (the edge's chord where it has no two such points); its error
moves a located point along the ridge, not across it.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy import ndimage

#: Least half-length of the profile sampled across the membrane [px].
HALF_WIDTH = 2.0
#: Spacing of the profile samples [px].
STEP = 0.25
#: Least half-width of the window the ridge centre is refined on [px].
WINDOW = 1.0
#: A point moves at most this far onto its ridge [px]; farther, it is rejected.
MAX_SHIFT = 1.5
#: A ridge must rise at least this fraction of the median rise of all points.
MIN_PROMINENCE = 0.3
#: Points this many steps apart along an edge give its local tangent.
TANGENT_SPAN = 3
#: Near a junction the other edges' ridges pull a profile's centre towards them, over
#: about one ridge width (FWHM): the junction fit leaves out points nearer to an end than
#: ``FWHM - GAP_OFFSET`` [px]. On segmented SPV images at 10/20/40 px per cell diameter
#: (FWHM 1.3/2.5/4.6 px) this offset gave junction RMS 0.25/0.18/0.29 px, against
#: 0.25/0.19/0.27 without a gap and 0.27/0.20/0.27 with a gap of half the FWHM.
GAP_OFFSET = 1.5
# Points whose profiles give the ridge width, and how far those profiles reach [px].
_WIDTH_POINTS = 2000
_WIDTH_REACH = 6.0
# Points sampled at once (bounds the work arrays: a 4096^2 frame has ~10^6 points).
_CHUNK = 1 << 15
# Re-centring passes of the window (each converges the centre ~5-10-fold on blurred lines).
_ITERATIONS = 3


def ridge_points(image, points, owner, *, periodic):
    """The traced points moved onto the image's ridge, which were found, and its width.

    Parameters
    ----------
    image : (ny, nx) ndarray
        Membrane (boundary) image, bright membranes [any intensity unit].
    points : (P, 2) ndarray
        Traced boundary points ``(x, y)`` [px], on the corner lattice; the points of
        one edge consecutive and in order along it (unwrapped in a periodic image).
    owner : (P,) ndarray of int
        The edge of each point (non-decreasing).
    periodic : bool
        The image wraps around; otherwise it is mirrored beyond its border.

    Returns
    -------
    moved : (P, 2) ndarray
        The points on their ridges [px] (unchanged where not found).
    found : (P,) ndarray of bool
        Points with a clear ridge within ``MAX_SHIFT`` px.
    fwhm : float
        The ridges' median full width at half maximum [px] (``_ridge_width``); NaN
        without points.
    """
    n_p = points.shape[0]
    found = np.zeros(n_p, dtype=bool)
    if n_p == 0:
        return points.copy(), found, float("nan")
    normals = _normals(points, owner)
    mode = "grid-wrap" if periodic else "mirror"
    # float64 coefficients straight from the image's own dtype (no float64 copy of it).
    coeffs = ndimage.spline_filter(np.asarray(image), order=3, output=np.float64, mode=mode)

    def sample(offsets, which):
        """Image at ``points[which] + offsets * normals[which]``, ``offsets (P', K)`` [px]
        -> ``(P', K)``."""
        return spline_samples(coeffs, points[which], normals[which], offsets, mode=mode)

    fwhm = _ridge_width(sample, n_p)
    # Wide ridges (strong blur, fine pixels) are sampled in proportion to their width.
    half = max(HALF_WIDTH, fwhm)
    half_window = max(WINDOW, 0.5 * fwhm)
    grid = np.arange(-half, half + 0.5 * STEP, STEP)
    window = np.linspace(-half_window, half_window, 2 * int(np.ceil(half_window / STEP)) + 1)
    centre, rise = np.zeros(n_p), np.zeros(n_p)
    # Point by point, in chunks, so that the work arrays stay small (a 4096^2 frame has
    # ~10^6 points: its profiles whole took 2 GB).
    for lo in range(0, n_p, _CHUNK):
        which = np.arange(lo, min(lo + _CHUNK, n_p))
        centre[which], rise[which], found[which] = _ridge_centres(
            lambda offsets, which=which: sample(offsets, which), which.size, grid, window)
    ok = found & (np.abs(centre) <= MAX_SHIFT)
    if ok.any():
        ok &= rise >= MIN_PROMINENCE * np.median(rise[ok])
    moved = points + np.where(ok, centre, 0.0)[:, None] * normals
    return moved, ok, fwhm


def _ridge_centres(sample, n, grid, window):
    """Ridge offsets along the normals of ``n`` points, their rise above the profile's
    lowest sample, and which have a clear peak (``sample(offsets (n, K)) -> (n, K)``)."""
    profile = sample(np.broadcast_to(grid, (n, grid.size)))
    smooth = profile.copy()
    smooth[:, 1:-1] = 0.25 * profile[:, :-2] + 0.5 * profile[:, 1:-1] + 0.25 * profile[:, 2:]
    top = np.argmax(smooth[:, 1:-1], axis=1) + 1
    rows = np.arange(n)
    lo, mid, hi = smooth[rows, top - 1], smooth[rows, top], smooth[rows, top + 1]
    interior = (mid >= lo) & (mid >= hi) & (mid > np.maximum(smooth[:, 0], smooth[:, -1]))
    curvature = lo - 2.0 * mid + hi
    safe = np.where(curvature < 0, curvature, -1.0)
    centre = grid[top] + STEP * np.clip(0.5 * (lo - hi) / safe, -0.5, 0.5)
    half_window = window[-1]
    w2 = window**2 - np.mean(window**2)
    ok = interior & (curvature < 0)
    peak = mid
    for _ in range(_ITERATIONS):
        values = sample(centre[:, None] + window[None, :])
        b1 = values @ window / (window @ window)
        b2 = values @ w2 / (w2 @ w2)
        ok &= b2 < 0
        b2 = np.where(b2 < 0, b2, -1.0)
        move = np.clip(-b1 / (2.0 * b2), -0.5 * half_window, 0.5 * half_window)
        centre = centre + move
        peak = values.mean(axis=1) - b2 * np.mean(window**2) - b1**2 / (4.0 * b2)
    return centre, peak - profile.min(axis=1), ok


def spline_samples(coeffs, points, normals, offsets, *, mode):
    """The cubic spline of ``coeffs`` at ``points + offsets * normals`` [px, corner lattice].

    ``points, normals (P, 2)``, ``offsets (P, K)`` -> ``(P, K)``: what
    ``ndimage.map_coordinates(coeffs, ..., order=3, mode=mode, prefilter=False)`` gives (to
    rounding), by a compiled kernel wherever the sample's 4 x 4 coefficients lie inside the
    image, and by ``map_coordinates`` itself for the few near its border (whose mirrored or
    wrapped coefficients it handles). ``map_coordinates`` spent 1.6 of the 6.2 s that the
    extraction of 10 000 cells from their membrane image took.
    """
    offsets = np.ascontiguousarray(offsets, dtype=np.float64)
    out = np.empty(offsets.shape)
    border = np.zeros(offsets.shape, dtype=np.bool_)
    _interior_spline(coeffs, np.ascontiguousarray(points, dtype=np.float64),
                     np.ascontiguousarray(normals, dtype=np.float64), offsets, out, border)
    if border.any():
        rows, cols = np.nonzero(border)
        xy = points[rows] + offsets[rows, cols, None] * normals[rows]
        out[rows, cols] = ndimage.map_coordinates(coeffs, [xy[:, 1] - 0.5, xy[:, 0] - 0.5],
                                                  order=3, mode=mode, prefilter=False)
    return out


@njit(cache=True, nogil=True)
def _interior_spline(coeffs, points, normals, offsets, out, border):  # pragma: no cover
    """Cubic B-spline samples (``spline_samples``) of the samples away from the border;
    ``border`` marks the others (``out`` unset there)."""
    ny, nx = coeffs.shape
    for i in range(offsets.shape[0]):
        for k in range(offsets.shape[1]):
            col = points[i, 0] + offsets[i, k] * normals[i, 0] - 0.5
            row = points[i, 1] + offsets[i, k] * normals[i, 1] - 0.5
            c0 = int(np.floor(col))
            r0 = int(np.floor(row))
            if c0 < 1 or r0 < 1 or c0 + 2 > nx - 1 or r0 + 2 > ny - 1:
                border[i, k] = True
                continue
            tc = col - c0
            tr = row - r0
            wc0, wc1, wc2, wc3 = _cubic_weights(tc)
            wr0, wr1, wr2, wr3 = _cubic_weights(tr)
            acc = 0.0
            for j, wr in ((0, wr0), (1, wr1), (2, wr2), (3, wr3)):
                line = coeffs[r0 - 1 + j]
                acc += wr * (wc0 * line[c0 - 1] + wc1 * line[c0] + wc2 * line[c0 + 1]
                             + wc3 * line[c0 + 2])
            out[i, k] = acc


@njit(cache=True, inline="always")
def _cubic_weights(t):  # pragma: no cover
    """The four cubic B-spline weights of the coefficients at ``floor - 1 .. floor + 2``."""
    u = 1.0 - t
    t2 = t * t
    return (u * u * u / 6.0, (3.0 * t2 * t - 6.0 * t2 + 4.0) / 6.0,
            (-3.0 * t2 * t + 3.0 * t2 + 3.0 * t + 1.0) / 6.0, t2 * t / 6.0)


def junction_gap(fwhm):
    """Distance from an edge's ends [px] within which its ridge points are left out."""
    return max(0.0, fwhm - GAP_OFFSET)


def _ridge_width(sample, n_p):
    """Median full width at half maximum [px] of the ridge across ``_WIDTH_POINTS`` points.

    ``sample(offsets (P', K), which)`` samples the image across the points ``which``.
    Each profile, over
    ``+-_WIDTH_REACH`` px, is taken above its lowest sample; the width is the distance
    between the half-maximum crossings on either side of its highest sample within
    ``MAX_SHIFT`` px of the point (linearly interpolated); profiles without both
    crossings are left out. Without any: ``HALF_WIDTH``.
    """
    pick = np.unique(np.linspace(0, n_p - 1, min(n_p, _WIDTH_POINTS)).astype(np.int64))
    grid = np.arange(-_WIDTH_REACH, _WIDTH_REACH + 0.5 * STEP, STEP)
    prof = sample(np.broadcast_to(grid, (pick.size, grid.size)), pick)
    prof -= prof.min(axis=1, keepdims=True)
    near = np.abs(grid) <= MAX_SHIFT
    top = np.flatnonzero(near)[np.argmax(prof[:, near], axis=1)]
    rows = np.arange(pick.size)
    half = 0.5 * prof[rows, top]
    below = prof < half[:, None]
    idx = np.arange(grid.size)
    left = np.where(below & (idx < top[:, None]), idx, -1).max(axis=1)
    right = np.where(below & (idx > top[:, None]), idx, grid.size).min(axis=1)
    good = (left >= 0) & (right < grid.size) & (half > 0)
    if not good.any():
        return HALF_WIDTH
    rows, left, right, half = rows[good], left[good], right[good], half[good]

    def crossing(i, j):
        """Offset where the profile passes half between samples i and j."""
        pi, pj = prof[rows, i], prof[rows, j]
        return grid[i] + (grid[j] - grid[i]) * (half - pi) / (pj - pi)

    return float(np.median(crossing(right - 1, right) - crossing(left, left + 1)))


def _normals(points, owner):
    """Unit normals ``(P, 2)`` of the points, from their edge's points ``TANGENT_SPAN`` away."""
    n_p = points.shape[0]
    idx = np.arange(n_p)
    starts = np.searchsorted(owner, owner, side="left")
    stops = np.searchsorted(owner, owner, side="right") - 1
    after = np.minimum(idx + TANGENT_SPAN, stops)
    before = np.maximum(idx - TANGENT_SPAN, starts)
    tangent = points[after] - points[before]
    chord = points[stops] - points[starts]
    short = (after - before) < 2
    tangent[short] = chord[short]
    length = np.hypot(tangent[:, 0], tangent[:, 1])
    # A lone point has no direction: any normal, and the ridge test decides.
    tangent[length == 0] = (1.0, 0.0)
    length[length == 0] = 1.0
    tangent /= length[:, None]
    return np.column_stack([-tangent[:, 1], tangent[:, 0]])
