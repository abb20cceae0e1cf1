"""Tests for tfminfer.traction_patches: patch membership, patch means, the SI's C_tt."""


import numpy as np
import pytest

from tests.correlation_reference import direct_autocorrelation
from tfminfer import traction_patches
from tfminfer.errors import InputError


def test_patch_members_use_the_minimum_image():
    rng = np.random.default_rng(24)
    box = np.array([10.0, 8.0])
    pts = rng.random((500, 2)) * box
    centres = np.array([[0.5, 0.5], [5.0, 4.0], [9.8, 7.9]])
    members = traction_patches.patch_members(pts, centres, 1.5, box=box)
    for c, m in zip(centres, members, strict=True):
        # brute force over the nine periodic images
        shifts = np.array([[i, j] for i in (-1, 0, 1) for j in (-1, 0, 1)]) * box
        d = np.min(np.linalg.norm(pts[:, None, :] + shifts[None] - c, axis=2), axis=1)
        assert m.tolist() == np.flatnonzero(d <= 1.5).tolist()
    open_members = traction_patches.patch_members(pts, centres[:1], 1.5)
    assert set(open_members[0]) < set(members[0])
    means = traction_patches.patch_means(pts, members + [np.array([], int)])
    np.testing.assert_allclose(means[1], pts[members[1]].mean(axis=0))
    assert np.isnan(means[3]).all()
    # a member without a value (NaN) is left out of its patch's mean
    gappy = pts.copy()
    gappy[members[1][0]] = np.nan
    np.testing.assert_allclose(traction_patches.patch_means(gappy, members)[1],
                               pts[members[1][1:]].mean(axis=0))
    with pytest.raises(InputError, match="box must be"):
        traction_patches.patch_members(pts, centres, 1.5, box=[10.0, 0.0])


def test_traction_autocorrelation_is_the_patch_average_of_direct_sums():
    rng = np.random.default_rng(25)
    t = rng.normal(size=(200, 7, 2)) + 0.5
    t[50:60, 3] = np.nan  # a patch empty for a while
    got = traction_patches.traction_autocorrelation(t, max_lag=30)
    want = np.nanmean(direct_autocorrelation(t[:, :, 0], 31), axis=1)
    np.testing.assert_allclose(got, want, rtol=1e-10)
    got_y = traction_patches.traction_autocorrelation(t, component=1, subtract_mean=True,
                                                      max_lag=30)
    want_y = np.nanmean(direct_autocorrelation(t[:, :, 1], 31, subtract_mean=True), axis=1)
    np.testing.assert_allclose(got_y, want_y, rtol=1e-10, atol=1e-12)
    for bad in (2, True, 0.5):
        with pytest.raises(InputError, match="component"):
            traction_patches.traction_autocorrelation(t, component=bad)
