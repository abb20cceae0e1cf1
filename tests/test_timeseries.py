"""Tests for tfminfer.timeseries: frame times, dropped frames, cell tables, block errors."""


import numpy as np
import pytest
from scipy.signal import lfilter

from tests.correlation_reference import direct_autocorrelation
from tfminfer import timeseries
from tfminfer.errors import InputError
from tfminfer.rheology import autocorrelation


def test_uniform_interval_refuses_non_uniform_times_naming_the_frame():
    with pytest.raises(InputError, match="not uniformly spaced.*after frame 2"):
        timeseries.uniform_interval(np.array([0.0, 10.0, 20.0, 35.0, 40.0]))
    with pytest.raises(InputError, match="strictly increasing.*frame 2"):
        timeseries.uniform_interval([0.0, 1.0, 1.0])
    with pytest.raises(InputError, match="NaN"):
        timeseries.uniform_interval([0.0, np.nan, 2.0])
    with pytest.raises(InputError, match="rtol must be a positive finite number"):
        timeseries.uniform_interval([0.0, 1.0], rtol=0.0)
    # jitter of time stamps within the tolerance is accepted (rounded stamps)
    assert timeseries.uniform_interval([0.0, 10.004, 20.0, 29.997]) == pytest.approx(29.997 / 3)


def test_regular_series_masks_dropped_frames_in_the_correlation():
    rng = np.random.default_rng(22)
    full = lfilter([1.0], [1.0, -0.7], rng.normal(size=300))
    keep = np.sort(rng.choice(300, size=240, replace=False))
    keep[0], keep[-1] = 0, 299
    keep = np.unique(keep)
    t, s = timeseries.regular_series(5.0 * keep, full[keep])
    np.testing.assert_allclose(t, 5.0 * np.arange(300))
    gappy = np.full(300, np.nan)
    gappy[keep] = full[keep]
    np.testing.assert_array_equal(s, gappy)
    np.testing.assert_allclose(autocorrelation(s, max_lag=20),
                               direct_autocorrelation(gappy, 21), rtol=1e-10, atol=1e-12)
    # time stamps rounded to 1 ms on a 10/3 s interval: no frame is dropped, and the
    # rounding must not add up to a frame slip along the 1000 frames
    stamps = np.round(np.arange(1000) * 10 / 3, 3)
    t, s = timeseries.regular_series(stamps, np.arange(1000.0))
    assert t.size == 1000 and not np.isnan(s).any()
    assert timeseries.uniform_interval(stamps) == pytest.approx(10 / 3, rel=1e-6)
    with pytest.raises(InputError, match="not on the uniform grid"):
        timeseries.regular_series([0.0, 10.0, 25.0], [1.0, 2.0, 3.0])
    with pytest.raises(InputError, match="same grid frame"):
        timeseries.regular_series([0.0, 10.0, 20.0, 21.0], np.ones(4), interval=10.0, rtol=0.2)


def test_track_array_lays_out_a_cell_table():
    # two tracks, track 5 missing from frame 1, an untracked row (-1) ignored
    frames = np.array([0, 0, 1, 2, 2, 1])
    tracks = np.array([5, 8, 8, 5, 8, -1])
    xy = np.arange(12.0).reshape(6, 2)
    ids, arr = timeseries.track_array(frames, tracks, xy)
    assert ids.tolist() == [5, 8] and arr.shape == (3, 2, 2)
    np.testing.assert_array_equal(arr[0], xy[[0, 1]])
    assert np.isnan(arr[1, 0]).all()
    np.testing.assert_array_equal(arr[1, 1], xy[2])
    np.testing.assert_array_equal(arr[2], xy[[3, 4]])
    # pandas reads a track column with gaps as floats: NaN and -1.0 are untracked, and a
    # last frame holding only untracked cells still counts
    ids_f, arr_f = timeseries.track_array([0, 0, 1, 2], [5.0, np.nan, 5.0, -1.0],
                                        [1.0, 2.0, 3.0, 4.0])
    assert ids_f.tolist() == [5.0] and arr_f[:, 0].tolist()[:2] == [1.0, 3.0]
    assert arr_f.shape == (3, 1) and np.isnan(arr_f[2, 0])
    ids_s, _ = timeseries.track_array([0, 1], np.array(["b", "a"], dtype=object), [1.0, 2.0])
    assert ids_s.tolist() == ["a", "b"]
    assert timeseries.track_array([], [], np.zeros((0, 2)))[1].shape == (0, 0, 2)
    with pytest.raises(InputError, match="all numbers or all strings"):
        timeseries.track_array([0, 1], np.array(["a", None], dtype=object), [1.0, 2.0])
    with pytest.raises(InputError, match="twice in one frame"):
        timeseries.track_array([0, 0], [1, 1], [1.0, 2.0])
    with pytest.raises(InputError, match="one entry per row"):
        timeseries.track_array([0, 1], [1], [1.0, 2.0])


def test_block_mean_error_matches_the_standard_error_of_white_noise():
    # 400 independent records of 1000 N(0, 1) samples: the block error estimates
    # 1/sqrt(1000) = 0.0316; its mean over records is within 3 % of it (5 blocks give
    # a chi(4)-distributed estimate, mean c4(5) = 0.940 of the truth, sd 0.34: 400
    # records put the mean at 0.940 +- 0.017), and the mean is the plain mean.
    rng = np.random.default_rng(23)
    x = rng.normal(size=(400, 1000))
    got = np.array([timeseries.block_mean(r) for r in x])
    np.testing.assert_allclose(got[:, 0], x.mean(axis=1), rtol=1e-12)
    assert got[:, 1].mean() / (1 / np.sqrt(1000)) == pytest.approx(0.940, abs=0.03)
    with pytest.raises(InputError, match="n_blocks"):
        timeseries.block_mean(np.ones(3))
    with pytest.raises(InputError, match="n_blocks must be an integer"):
        timeseries.block_mean(np.ones(30), n_blocks=1)
    with pytest.raises(InputError, match="inf"):
        timeseries.block_mean(np.r_[np.ones(29), np.inf])
