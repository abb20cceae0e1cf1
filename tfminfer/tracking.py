"""Cell identities across frames: stable track ids from label overlap.

Consecutive label images are matched by their pixel overlap: the
intersection-over-union (IoU) of every pair of overlapping labels is computed
in one pass (``np.unique`` on label pairs), and the Hungarian algorithm
(``scipy.optimize.linear_sum_assignment``) picks the one-to-one matching of
largest total IoU. A pair below ``min_iou`` is not a match: the cell of the
later frame starts a new track (a division, a cell entering the field of
view, or a segmentation change) and the earlier one's track ends.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from tfminfer.errors import InputError

__all__ = ["match_labels", "track_labels"]


def _check_labels(labels, name):
    labels = np.asarray(labels)
    if labels.ndim != 2 or not np.issubdtype(labels.dtype, np.integer):
        raise InputError(f"{name} must be a 2-D integer label image; got {labels.dtype} "
                         f"with shape {labels.shape}")
    if labels.size and labels.min() < 0:
        raise InputError(f"{name} has negative labels; use 0 for no cell and 1..n for cells")
    return labels


def match_labels(previous, current, *, min_iou=0.3):
    """One-to-one matching of the labels of two frames by overlap.

    Parameters
    ----------
    previous, current : (Y, X) ndarray of int
        Label images (0 = no cell) of the same shape.
    min_iou : float
        Smallest intersection-over-union that counts as the same cell.

    Returns
    -------
    pairs : (K, 2) ndarray of int
        ``(previous label, current label)`` matched pairs.
    iou : (K,) ndarray
        Their IoU.
    """
    a = _check_labels(previous, "previous")
    b = _check_labels(current, "current")
    if a.shape != b.shape:
        raise InputError(f"label images of consecutive frames differ in shape: {a.shape} and "
                         f"{b.shape}; segment every frame on the same pixel grid")
    if not 0 < min_iou <= 1:
        raise InputError(f"min_iou must be in (0, 1]; got {min_iou!r}")
    fa, fb = a.ravel(), b.ravel()
    both = (fa > 0) & (fb > 0)
    la, ia = np.unique(fa[fa > 0], return_counts=True)
    lb, ib = np.unique(fb[fb > 0], return_counts=True)
    if la.size == 0 or lb.size == 0:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0)
    key = fa[both].astype(np.int64) * (int(fb.max()) + 1) + fb[both]
    pairs, inter = np.unique(key, return_counts=True)
    pa, pb = pairs // (int(fb.max()) + 1), pairs % (int(fb.max()) + 1)
    row = np.searchsorted(la, pa)
    col = np.searchsorted(lb, pb)
    iou = inter / (ia[row] + ib[col] - inter)
    cost = np.zeros((la.size, lb.size))
    cost[row, col] = -iou
    r, c = linear_sum_assignment(cost)
    keep = -cost[r, c] >= min_iou
    return np.column_stack([la[r[keep]], lb[c[keep]]]), -cost[r[keep], c[keep]]


def track_labels(stack, *, min_iou=0.3):
    """Stable track ids for the labels of every frame of a stack.

    Parameters
    ----------
    stack : (T, Y, X) array_like of int
        Label images, 0 = no cell.
    min_iou : float
        See :func:`match_labels`.

    Returns
    -------
    list of dict
        ``tracks[t][label] = track_id`` for every label of frame ``t``; track
        ids are 0, 1, 2, ... in order of first appearance (by label within a
        frame), and a cell keeps its id while it is matched frame to frame.
    """
    stack = np.asarray(stack)
    if stack.ndim != 3:
        raise InputError(f"stack must be (T, Y, X) label images; got shape {stack.shape}")
    tracks = []
    next_id = 0
    for t in range(stack.shape[0]):
        frame = _check_labels(stack[t], f"stack[{t}]")
        labels = np.unique(frame[frame > 0])
        current = {}
        if t:
            pairs, _ = match_labels(stack[t - 1], frame, min_iou=min_iou)
            for old, new in pairs:
                current[int(new)] = tracks[-1][int(old)]
        for label in labels:
            if int(label) not in current:
                current[int(label)] = next_id
                next_id += 1
        tracks.append(current)
    return tracks
