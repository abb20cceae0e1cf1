"""Cell identities across frames: stable track ids from label overlap.

Consecutive label images are matched by their pixel overlap: the
intersection-over-union (IoU) of every pair of overlapping labels is computed
in one pass (``np.unique`` on label pairs), and the Hungarian algorithm
(``scipy.optimize.linear_sum_assignment``) picks the one-to-one matching of
largest total IoU among the pairs of at least ``min_iou``. A cell with no such
partner starts a new track (a division, a cell entering the field of view, or
a segmentation change) and the earlier one's track ends.

The candidate pairs are few per cell (the IoUs of one cell's partners above
``min_iou`` sum to at most ``1 / min_iou``), so the matching is solved on each
connected group of candidates separately: the cost is linear in the number of
cells, not quadratic (a dense 5 000 x 5 000 matrix would take 200 MB).
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.optimize import linear_sum_assignment
from scipy.sparse.csgraph import connected_components

from tfminfer.errors import InputError

__all__ = ["iter_tracks", "match_labels", "track_labels"]


def _check_labels(labels, name):
    labels = np.asarray(labels)
    if labels.ndim != 2 or not np.issubdtype(labels.dtype, np.integer):
        raise InputError(f"{name} must be a 2-D integer label image; got {labels.dtype} "
                         f"with shape {labels.shape}")
    if labels.size and labels.min() < 0:
        raise InputError(f"{name} has negative labels; use 0 for no cell and 1..n for cells")
    return labels


def _dense(labels):
    """Labels ``(N,)`` as small non-negative ids, and the label of each id: themselves
    unless they reach beyond the number of pixels (ids kept from a label file can be
    large), then their ranks (0 stays 0)."""
    if labels.size == 0 or int(labels.max()) <= labels.size:
        return labels, np.arange(int(labels.max(initial=0)) + 1)
    values, ids = np.unique(np.concatenate([[0], labels]), return_inverse=True)
    return ids[1:], values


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
    fa, values_a = _dense(a.ravel())
    fb, values_b = _dense(b.ravel())
    both = (fa > 0) & (fb > 0)
    # Counting instead of sorting the pixels (three sorts of 4 M pixels were 0.2 s a
    # 2048^2 frame): pixel counts by bincount, overlaps by a sparse matrix's summed
    # duplicates, which come out ordered by (previous, current) label as np.unique's.
    counts_a, counts_b = np.bincount(fa), np.bincount(fb)
    la, lb = np.flatnonzero(counts_a[1:]) + 1, np.flatnonzero(counts_b[1:]) + 1
    ia, ib = counts_a[la], counts_b[lb]
    if la.size == 0 or lb.size == 0:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0)
    overlap = sparse.csr_matrix(
        (np.ones(int(both.sum()), dtype=np.int64), (fa[both], fb[both])),
        shape=(counts_a.size, counts_b.size))
    overlap.sum_duplicates()
    pa = np.repeat(np.arange(counts_a.size), np.diff(overlap.indptr))
    pb, inter = overlap.indices, overlap.data
    row = np.searchsorted(la, pa)
    col = np.searchsorted(lb, pb)
    iou = inter / (ia[row] + ib[col] - inter)
    keep = iou >= min_iou
    row, col, iou = row[keep], col[keep], iou[keep]
    # Groups of previous and current labels linked by candidate pairs (previous k is node
    # k, current k is node la.size + k), each matched on its own.
    n = la.size + lb.size
    graph = sparse.coo_matrix((np.ones(row.size), (row, la.size + col)), shape=(n, n))
    _, group = connected_components(graph, directed=False)
    pair_group = group[row]
    # A group of one candidate pair is its own match (most cells: their ~5 000 calls of
    # the assignment below took 0.08 s a 2048^2 frame); the others are matched one by one.
    alone = np.bincount(pair_group, minlength=n)[pair_group] == 1
    matched_r, matched_c, matched_iou = [row[alone]], [col[alone]], [iou[alone]]
    many = np.flatnonzero(~alone)
    order = many[np.argsort(pair_group[many], kind="stable")]
    starts = np.flatnonzero(np.diff(pair_group[order], prepend=-1))
    for chunk in np.split(order, starts[1:]):
        if chunk.size == 0:
            continue
        rows, r_idx = np.unique(row[chunk], return_inverse=True)
        cols, c_idx = np.unique(col[chunk], return_inverse=True)
        cost = np.zeros((rows.size, cols.size))
        cost[r_idx, c_idx] = -iou[chunk]
        r, c = linear_sum_assignment(cost)
        good = cost[r, c] < 0
        matched_r.append(rows[r[good]])
        matched_c.append(cols[c[good]])
        matched_iou.append(-cost[r[good], c[good]])
    r, c, v = (np.concatenate(x) for x in (matched_r, matched_c, matched_iou))
    if r.size == 0:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0)
    first = np.argsort(la[r], kind="stable")
    return np.column_stack([values_a[la[r[first]]], values_b[lb[c[first]]]]), v[first]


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
    return list(iter_tracks(stack, min_iou=min_iou))


def iter_tracks(frames, *, min_iou=0.3):
    """:func:`track_labels` for label images given one at a time (a movie that is not
    held in memory): yields ``tracks[t]`` as frame ``t`` arrives, keeping only the
    previous frame."""
    previous = ids = None
    next_id = 0
    for t, frame in enumerate(frames):
        frame = _check_labels(frame, f"stack[{t}]")
        current = {}
        if previous is not None:
            pairs, _ = match_labels(previous, frame, min_iou=min_iou)
            for old, new in pairs:
                current[int(new)] = ids[int(old)]
        for label in np.unique(frame[frame > 0]):
            if int(label) not in current:
                current[int(label)] = next_id
                next_id += 1
        yield current
        previous, ids = frame, current
