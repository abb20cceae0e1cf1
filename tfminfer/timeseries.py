"""Frame times and per-frame arrays: the sampling of a time series.

Every rheological estimate (:mod:`tfminfer.rheology`) assumes a series sampled
at one uniform ``interval`` [time] between frames. Simulations give that
interval directly; experimental stacks carry frame time stamps, sometimes with
dropped frames, and a long table of tracked cells. This module turns those into
what the estimates need:

* :func:`uniform_interval`: the one interval implied by uniform frame times,
  refusing anything else;
* :func:`regular_series`: a series with dropped frames on its uniform grid,
  NaN at the missing frames (which the correlations and the MSD then mask);
* :func:`track_array`: a per-cell table (the pipeline's ``cells.csv``) as a
  ``[frame, track, ...]`` array;
* :func:`block_mean`: the mean of a correlated series with its block-averaged
  standard error.
"""

from __future__ import annotations

import numpy as np

from tfminfer._checks import positive_float, positive_int
from tfminfer.errors import InputError

__all__ = ["block_mean", "regular_series", "track_array", "uniform_interval"]


def _real_array(name, value):
    """The array as float64 (no copy when it already is); refuses non-real dtypes."""
    a = np.asarray(value)
    if a.dtype == object or not (
        np.issubdtype(a.dtype, np.floating)
        or np.issubdtype(a.dtype, np.integer)
        or a.dtype == np.bool_
    ):
        raise InputError(
            f"{name} must be a real numeric array; got dtype {a.dtype}; "
            "pass floats (take .real or np.abs of complex data first)"
        )
    return a.astype(np.float64, copy=False)


def uniform_interval(times, *, rtol=1e-3):
    """The sampling interval of uniformly spaced frame times; refuses anything else.

    The rheology assumes uniform sampling. Experimental stacks often
    carry time stamps instead of an interval: this checks them and returns
    the one interval they imply. A stack with dropped frames is not uniform;
    put it on its regular grid first with :func:`regular_series`, which marks
    the missing frames with NaN (then masked by the correlations and the MSD).

    Parameters
    ----------
    times : (n_frames,) array_like
        Frame times [time, e.g. s], strictly increasing, finite.
    rtol : float, optional
        Largest accepted deviation of any interval from the mean interval,
        relative to it. Default 1e-3 (time stamps rounded to 0.1 % of a frame).

    Returns
    -------
    float
        The mean time between frames [units of ``times``], to pass as ``interval``.

    Raises
    ------
    InputError
        Fewer than 2 times, non-finite or non-increasing times, or intervals
        that differ by more than ``rtol``; the message names the first
        offending frame.

    Examples
    --------
    >>> uniform_interval([0.0, 30.0, 60.0, 90.0])
    30.0
    """
    rtol = positive_float(rtol, "rtol")
    t = _real_array("times", times)
    if t.ndim != 1 or t.size < 2:
        raise InputError(
            f"times must be a 1-D array of at least 2 frame times; got shape {t.shape}; "
            "pass one time per frame"
        )
    if not np.isfinite(t).all():
        raise InputError(
            "times contain NaN or inf; every frame needs a time (mark a missing "
            "*measurement* with NaN in the values, not in the times)"
        )
    steps = np.diff(t)
    if not (steps > 0).all():
        k = int(np.flatnonzero(steps <= 0)[0])
        raise InputError(
            f"times must be strictly increasing; frame {k + 1} (t = {float(t[k + 1]):g}) does "
            f"not come after frame {k} (t = {float(t[k]):g}); sort the frames or drop duplicates"
        )
    mean = float((t[-1] - t[0]) / (t.size - 1))
    bad = np.flatnonzero(np.abs(steps - mean) > rtol * mean)
    if bad.size:
        k = int(bad[0])
        raise InputError(
            f"frame times are not uniformly spaced: the interval after frame {k} is "
            f"{steps[k]:.6g}, the mean interval {mean:.6g} (intervals range "
            f"{steps.min():.6g}..{steps.max():.6g}); for dropped frames use "
            "regular_series(times, values) to insert NaN frames, otherwise resample the "
            "series onto uniform times"
        )
    return mean


def _sampling_interval(interval, times, n_frames, name):
    """The time between samples from ``interval`` or from frame ``times`` (exactly one given)."""
    if times is None:
        if interval is None:
            raise InputError(
                f"{name}: give the time between frames (interval=...) or the frame times "
                "(times=...)"
            )
        return positive_float(interval, "interval", unit="time")
    if interval is not None:
        raise InputError(
            f"{name}: give interval or times, not both; the interval follows from the times"
        )
    step = uniform_interval(times)
    if np.size(times) != n_frames:
        raise InputError(
            f"{name}: times has {np.size(times)} entries but the series has {n_frames} "
            "frames; pass one time per frame"
        )
    return step


def regular_series(times, values, *, interval=None, rtol=1e-3):
    """Put a series with dropped frames on its uniform time grid, NaN where missing.

    Parameters
    ----------
    times : (n,) array_like
        Times of the frames present [time], strictly increasing; each must lie
        on ``times[0] + k * interval`` (within ``rtol * interval``).
    values : (n, ...) array_like
        The samples at those times [any unit].
    interval : float, optional
        Time between frames of the grid [time], > 0. Default: the smallest interval in ``times``,
        refined over the whole record (jittered time stamps stay on the grid).
    rtol : float, optional
        Tolerance on the grid positions, relative to the interval. Default 1e-3.

    Returns
    -------
    grid_times : (n_frames,) ndarray
        ``times[0] + k * interval`` for ``k = 0 .. n_frames - 1`` [time].
    series : (n_frames, ...) ndarray
        ``values`` at their grid frames, NaN at missing frames.

    Raises
    ------
    InputError
        Times not increasing, a time off the grid (a truly non-uniform
        series), or values whose first axis does not match ``times``.

    Examples
    --------
    >>> t, s = regular_series([0.0, 10.0, 30.0], [1.0, 2.0, 4.0])
    >>> t.tolist(), s.tolist()
    ([0.0, 10.0, 20.0, 30.0], [1.0, 2.0, nan, 4.0])
    """
    rtol = positive_float(rtol, "rtol")
    t = _real_array("times", times)
    v = _real_array("values", values)
    if t.ndim != 1 or t.size < 2 or v.ndim < 1 or v.shape[0] != t.size:
        raise InputError(
            f"times must be 1-D with at least 2 entries and values must have one row per "
            f"time; got shapes {t.shape} and {v.shape}"
        )
    if not np.isfinite(t).all() or not (np.diff(t) > 0).all():
        raise InputError(
            "times must be finite and strictly increasing; sort the frames and drop "
            "duplicates or frames without a time stamp"
        )
    if interval is None:
        # the smallest step is a first guess; refitting over the whole record keeps
        # time-stamp jitter from adding up along it
        guess = float(np.diff(t).min())
        k = np.rint((t - t[0]) / guess).astype(np.int64)
        step = float((t[-1] - t[0]) / k[-1])
    else:
        step = positive_float(interval, "interval", unit="time")
    k = np.rint((t - t[0]) / step).astype(np.int64)
    off = np.abs(t - t[0] - k * step)
    if (off > rtol * step).any():
        j = int(np.flatnonzero(off > rtol * step)[0])
        raise InputError(
            f"frame time {float(t[j]):g} (entry {j}) is not on the uniform grid "
            f"t0 + k * {step:.6g}; "
            "the series is not uniformly sampled with missing frames: resample it, or pass "
            "the right interval="
        )
    if np.unique(k).size != k.size:
        raise InputError(
            f"two frame times fall on the same grid frame with interval {step:.6g}; "
            "pass a smaller interval="
        )
    out = np.full((int(k[-1]) + 1, *v.shape[1:]), np.nan)
    out[k] = v
    return t[0] + np.arange(out.shape[0]) * step, out


def track_array(frames, track_ids, values):
    """Per-frame rows of tracked cells as an array ``(n_frames, n_tracks, ...)``.

    Turns a long table (one row per cell and frame, as the pipeline's
    ``cells.csv`` with its ``frame`` and ``track_id`` columns) into the
    ``[frame, track, ...]`` layout of :func:`tfminfer.rheology.msd` and
    :func:`tfminfer.rheology.shape_index_series`; a track absent from a frame is NaN there.

    Parameters
    ----------
    frames : (n_rows,) array_like of int
        Frame index of each row, >= 0.
    track_ids : (n_rows,) array_like
        Track identity of each row (integers, floats or strings of one kind;
        sorted order defines the track axis). Rows with a negative or NaN id
        (untracked; pandas reads a column with gaps as floats) are skipped.
    values : (n_rows, ...) array_like
        What to lay out, e.g. the centroid ``(n_rows, 2)`` [length] or the area.

    Returns
    -------
    ids : (n_tracks,) ndarray
        The track ids along axis 1.
    array : (max(frames) + 1, n_tracks, ...) ndarray
        ``values`` per frame and track, NaN where a track is absent.

    Raises
    ------
    InputError
        Lengths that differ, negative frames, or a track appearing twice in
        one frame.

    Examples
    --------
    >>> ids, a = track_array([0, 0, 1], [7, 9, 9], [1.0, 2.0, 3.0])
    >>> ids.tolist(), a.tolist()
    ([7, 9], [[1.0, 2.0], [nan, 3.0]])
    """
    f = np.asarray(frames)
    ids = np.asarray(track_ids)
    v = _real_array("values", values)
    if f.ndim != 1 or ids.shape != f.shape or v.ndim < 1 or v.shape[0] != f.size:
        raise InputError(
            f"frames, track_ids and values need one entry per row; got shapes {f.shape}, "
            f"{ids.shape} and {v.shape}"
        )
    if f.size and (not np.issubdtype(f.dtype, np.integer) or f.min() < 0):
        raise InputError("frames must be integer frame indices >= 0 (the 'frame' column)")
    f = f.astype(np.int64)
    n_frames = int(f.max()) + 1 if f.size else 0  # frames with untracked cells only count
    if ids.dtype == object and all(isinstance(i, str) for i in ids):
        ids = ids.astype(str)  # pandas holds string columns as objects
    if ids.dtype == object or not (np.issubdtype(ids.dtype, np.number)
                                   or np.issubdtype(ids.dtype, np.str_)):
        raise InputError(
            f"track_ids must be all numbers or all strings; got dtype {ids.dtype}; "
            "convert the column first, e.g. table['track_id'].astype(int)"
        )
    if np.issubdtype(ids.dtype, np.number):
        keep = ~np.isnan(ids) & (ids >= 0) if np.issubdtype(ids.dtype, np.floating) \
            else ids >= 0
        f, ids, v = f[keep], ids[keep], v[keep]
    uniq, col = np.unique(ids, return_inverse=True)
    flat = f * max(uniq.size, 1) + col
    if np.unique(flat).size != flat.size:
        raise InputError(
            "a track appears twice in one frame; track ids must be unique per frame "
            "(check the tracking, or drop duplicate rows)"
        )
    out = np.full((n_frames, uniq.size, *v.shape[1:]), np.nan)
    out[f, col] = v
    return uniq, out


def block_mean(series, *, n_blocks=5):
    """Mean of a correlated series and its standard error by block averaging.

    The record is cut into ``n_blocks`` contiguous blocks (the last samples
    that do not fill a block are dropped for the error only); the error is the
    standard error of the mean of the block means, ``std(ddof=1) / sqrt(n_blocks)``.
    It is honest when a block is much longer than
    the correlation time; for a frozen (solid) record it only measures the
    fluctuations about the frozen state, not the sample-to-sample scatter of
    independent runs.

    Parameters
    ----------
    series : (n,) array_like
        Samples in time order [any unit]; NaN samples are ignored.
    n_blocks : int, optional
        Number of blocks, >= 2. Default 5.

    Returns
    -------
    mean, error : float
        The mean of the valid samples and its standard error [unit of the series].

    Raises
    ------
    InputError
        Fewer samples than blocks, inf, or a block with no valid sample.

    Examples
    --------
    >>> block_mean([1.0, 1.0, 3.0, 3.0], n_blocks=2)
    (2.0, 1.0)
    """
    x = _real_array("series", series)
    n_blocks = positive_int(n_blocks, "n_blocks", minimum=2)
    if x.ndim != 1 or x.size < n_blocks:
        raise InputError(
            f"series must be 1-D with at least n_blocks = {n_blocks} samples; got shape "
            f"{x.shape}; pass a longer series or fewer blocks"
        )
    if np.isinf(x).any():
        raise InputError("series contains inf; pass finite values (NaN marks missing samples)")
    size = x.size // n_blocks
    blocks = x[: size * n_blocks].reshape(n_blocks, size)
    valid = ~np.isnan(blocks)
    if not valid.any(axis=1).all():
        raise InputError("a block of the series has no valid sample; use fewer blocks")
    means = np.nansum(blocks, axis=1) / valid.sum(axis=1)
    return float(np.nanmean(x)), float(np.std(means, ddof=1) / np.sqrt(n_blocks))
