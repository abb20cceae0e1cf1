"""Tracking: identities follow cells through SPV label stacks; new cells get new ids."""

import numpy as np
import pytest

from tfminfer import InputError, spv
from tfminfer.raster import label_image
from tfminfer.tracking import match_labels, track_labels


def spv_stack(n_frames=4, every=40):
    params = spv.Params(p0=3.9, v0=0.5, dr=0.5)
    state = spv.run(spv.init(64, params, rng=3), params, 500)
    frames = []
    for _ in range(n_frames):
        frames.append(spv.to_network(state))
        state = spv.run(state, params, every)
    side = state.box[0]
    return np.stack([label_image(net, pixel_size=side / 160) for net in frames])


def test_tracks_follow_spv_cells():
    stack = spv_stack()
    tracks = track_labels(stack)
    # In an SPV stack label k is particle k - 1 in every frame: ids must be constant.
    for frame in tracks:
        assert all(frame[label] == tracks[0][label] for label in frame)
    assert len(tracks[0]) == 64


def test_shuffled_labels_are_recovered():
    stack = spv_stack(n_frames=2)
    perm = np.random.default_rng(0).permutation(64) + 1
    relabelled = stack.copy()
    relabelled[1] = np.where(stack[1] > 0, perm[np.maximum(stack[1], 1) - 1], 0)
    tracks = track_labels(relabelled)
    for label in range(1, 65):
        assert tracks[1][int(perm[label - 1])] == tracks[0][label]


def test_new_and_vanished_cells():
    a = np.zeros((20, 20), dtype=np.uint16)
    a[2:8, 2:8] = 1
    a[10:18, 10:18] = 2
    b = np.zeros_like(a)
    b[3:9, 2:8] = 5  # cell 1 moved by one row: IoU 5/7
    b[0:4, 14:18] = 9  # a new cell; cell 2 vanished
    pairs, iou = match_labels(a, b)
    np.testing.assert_array_equal(pairs, [[1, 5]])
    assert iou[0] == pytest.approx(30 / 42)
    tracks = track_labels(np.stack([a, b]))
    assert tracks[1][5] == tracks[0][1]
    assert tracks[1][9] not in tracks[0].values()


def test_bad_stacks():
    with pytest.raises(InputError, match="shape"):
        match_labels(np.zeros((3, 3), int), np.zeros((4, 3), int))
    with pytest.raises(InputError, match="integer"):
        track_labels(np.zeros((2, 3, 3)))
    with pytest.raises(InputError, match=r"\(T, Y, X\)"):
        track_labels(np.zeros((3, 3), int))


@pytest.mark.parametrize("scale", [1, 1_000_003])
def test_matching_equals_one_global_assignment_on_the_iou_matrix(scale):
    """Against the brute force: the whole IoU matrix, one Hungarian assignment (the groups
    of candidate pairs are independent, so matching them one by one gives the same); label
    ids far beyond the pixel count (kept from label files) are matched as well."""
    from scipy.optimize import linear_sum_assignment

    stack = spv_stack(n_frames=2, every=200)
    a = stack[0].astype(np.int64)
    b = np.roll(stack[1], 3, axis=1).astype(np.int64)  # ambiguous overlaps
    b = np.where(b > 0, b * scale + 5 * (scale > 1), 0)
    la, lb = np.unique(a[a > 0]), np.unique(b[b > 0])
    inter = np.array([[np.sum((a == i) & (b == j)) for j in lb] for i in la], dtype=float)
    size_a = np.array([np.sum(a == i) for i in la], dtype=float)
    size_b = np.array([np.sum(b == j) for j in lb], dtype=float)
    iou = inter / (size_a[:, None] + size_b[None, :] - inter)
    cost = np.where(iou >= 0.1, -iou, 0.0)
    r, c = linear_sum_assignment(cost)
    good = cost[r, c] < 0
    expected = np.column_stack([la[r[good]], lb[c[good]]])
    pairs, found_iou = match_labels(a, b, min_iou=0.1)
    np.testing.assert_array_equal(pairs, expected[np.argsort(expected[:, 0])])
    np.testing.assert_allclose(found_iou, -cost[r[good], c[good]][np.argsort(expected[:, 0])])
