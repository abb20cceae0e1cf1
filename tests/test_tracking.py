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
