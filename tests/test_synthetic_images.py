"""Synthetic membrane images against their noise model, stacks, and input checks."""

import math

import numpy as np
import pytest

from tfminfer import InputError
from tfminfer.raster import label_image
from tfminfer.synthetic.images import membrane_image


# --------------------------------------------------------------- membrane images
@pytest.fixture(scope="module")
def spv_labels(spv_tissue):
    return label_image(spv_tissue, pixel_size=0.05)


def boundary_mask(labels):
    b = np.zeros(labels.shape, dtype=bool)
    for axis in (0, 1):
        d = np.diff(labels.astype(np.int64), axis=axis) != 0
        if axis == 0:
            b[1:] |= d
            b[:-1] |= d
        else:
            b[:, 1:] |= d
            b[:, :-1] |= d
    return b


def interior_mask(labels, margin):
    from scipy.ndimage import distance_transform_edt

    return distance_transform_edt(~boundary_mask(labels)) > margin


def test_membrane_bright_on_boundaries_and_background_elsewhere(spv_labels):
    background, read_noise = 100.0, 5.0
    image = membrane_image(spv_labels, pixel_size=0.05, rng=7, background=background,
                           peak=1000.0, read_noise=read_noise)
    assert image.shape == spv_labels.shape and image.dtype == np.uint16
    on = image[boundary_mask(spv_labels)].mean()
    # > 4 px from a boundary: line (s = 0.48 px) and PSF (0.56 px) tails add < 1e-4 counts.
    far = interior_mask(spv_labels, 4.0)
    assert on > background + 300 and on > 3 * image[far].mean()
    # Mean level far from membranes: within 4 standard errors of the background.
    n = far.sum()
    assert n > 30_000
    assert abs(image[far].mean() - background) < 4 * math.sqrt((background + read_noise**2) / n)


def test_membrane_line_width_in_physical_units(spv_labels):
    # Same physical widths on a pixel grid twice as fine: the bright band, in length units,
    # is about the same (the profile FWHM is line_width, to +-0.5 px).
    kw = dict(line_width=0.2, psf_sigma=0.0, rng=0, poisson=False, read_noise=0.0,
              dtype=np.float32, background=0.0, peak=1.0)
    coarse = membrane_image(spv_labels, pixel_size=0.05, **kw)
    fine = membrane_image(np.repeat(np.repeat(spv_labels, 2, 0), 2, 1), pixel_size=0.025, **kw)
    band = [(im > 0.5).mean() for im in (coarse, fine)]
    assert band[1] == pytest.approx(band[0], rel=0.3)


def test_membrane_seeded_and_dtypes(spv_labels):
    kw = dict(pixel_size=0.05)
    a = membrane_image(spv_labels, rng=11, **kw)
    np.testing.assert_array_equal(a, membrane_image(spv_labels, rng=11, **kw))
    same = membrane_image(spv_labels, rng=np.random.default_rng(11), **kw)
    np.testing.assert_array_equal(a, same)
    assert (a != membrane_image(spv_labels, rng=12, **kw)).mean() > 0.5
    f, clean = membrane_image(spv_labels, rng=11, dtype=np.float32, return_clean=True, **kw)
    assert f.dtype == np.float32 and clean.dtype == np.float64 and f.shape == spv_labels.shape
    # The float image is the uint16 one before rounding and clipping.
    assert np.abs(f - a.astype(float)).max() <= 0.5 + 1e-3
    quiet = membrane_image(spv_labels, rng=None, poisson=False, read_noise=0.0,
                           dtype=np.float32, **kw)
    np.testing.assert_allclose(quiet, clean, rtol=1e-6)
    bright = membrane_image(spv_labels, rng=0, background=65_000.0, peak=5000.0, **kw)
    assert bright.max() == 65535  # clipped like a saturated camera


def test_membrane_noise_variance(spv_labels):
    # Var(image - clean) = mean Poisson rate + read_noise^2 + 1/12 (rounding to integers).
    # 160 000 pixels: the sample variance has relative standard error ~ sqrt(2 / n) = 0.4%;
    # we allow 3%.
    read_noise = 8.0
    image, clean = membrane_image(spv_labels, pixel_size=0.05, rng=5, read_noise=read_noise,
                                  return_clean=True)
    residual = image.astype(float) - clean
    assert abs(residual.mean()) < 0.1
    assert residual.var() == pytest.approx(clean.mean() + read_noise**2 + 1 / 12, rel=0.03)
    gauss = membrane_image(spv_labels, pixel_size=0.05, rng=5, read_noise=read_noise,
                           poisson=False, dtype=np.float32)
    assert (gauss - clean).var() == pytest.approx(read_noise**2, rel=0.03)


def test_periodic_membrane_is_translation_equivariant(spv_labels):
    kw = dict(pixel_size=0.05, rng=0, periodic=True, return_clean=True)
    _, clean = membrane_image(spv_labels, **kw)
    _, shifted = membrane_image(np.roll(spv_labels, (123, -77), axis=(0, 1)), **kw)
    np.testing.assert_allclose(shifted, np.roll(clean, (123, -77), axis=(0, 1)), atol=1e-3)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(pixel_size=-1.0), "pixel_size must be a positive"),
        (dict(line_width=0.0), "line_width must be a positive"),
        (dict(psf_sigma=-0.1), "psf_sigma must be a finite number >= 0"),
        (dict(read_noise=float("nan")), "read_noise must be a finite number >= 0"),
        (dict(dtype=np.int8), "dtype must be numpy.uint16 or numpy.float32"),
        (dict(poisson="yes"), "poisson must be True or False"),
    ],
)
def test_membrane_bad_input(spv_labels, kwargs, message):
    kw = dict(pixel_size=0.05, rng=0) | kwargs
    with pytest.raises(InputError, match=message):
        membrane_image(spv_labels, **kw)


def test_membrane_bad_labels():
    with pytest.raises(InputError, match=r"labels must be a non-empty \(ny, nx\) integer"):
        membrane_image(np.zeros((4, 4)), pixel_size=1.0, rng=0)
    with pytest.raises(InputError, match="labels hold no cell"):
        membrane_image(np.zeros((4, 4), dtype=int), pixel_size=1.0, rng=0)


# ------------------------------------------------------------------------- stacks
def test_label_stacks_give_independent_reproducible_frames(spv_labels):
    labels = np.stack([spv_labels, spv_labels, spv_labels])
    kw = dict(pixel_size=0.05, line_width=0.06, psf_sigma=0.03)
    images, clean = membrane_image(labels, rng=3, return_clean=True, **kw)
    assert images.shape == labels.shape and images.dtype == np.uint16
    np.testing.assert_array_equal(images, membrane_image(labels, rng=3, **kw))
    # Frame k is membrane_image with the k-th spawned generator.
    child = np.random.default_rng(3).spawn(3)[2]
    np.testing.assert_array_equal(images[2], membrane_image(spv_labels, rng=child, **kw))
    # Same signal, independent noise: residuals of different frames are uncorrelated
    # (|r| < 0.02, ~8 standard errors of 1/sqrt(160 000)).
    r = [(images[k].astype(float) - clean[k]).ravel() for k in range(3)]
    assert abs(np.corrcoef(r[0], r[1])[0, 1]) < 0.02
    assert abs(np.corrcoef(r[1], r[2])[0, 1]) < 0.02
    with pytest.raises(InputError, match=r"\(n_frames, ny, nx\)"):
        membrane_image(labels[None], rng=0, **kw)
