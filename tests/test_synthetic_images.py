"""Synthetic membrane images against their noise model, stacks, and input checks."""

import dataclasses
import math

import numpy as np
import pytest

from tfminfer import InputError, spv
from tfminfer.network import CellNetwork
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


# ------------------------------------------------------- membranes at the exact edges
FWHM = 2 * math.sqrt(2 * math.log(2))  # full width at half maximum / sigma of a Gaussian


def two_cells(a, b, shape, h):
    """Two cells split by the straight edge a -> b (x, y) [px], their outer edges 20 px
    beyond every side of the ``shape`` image (out of reach of line and PSF); lengths in
    units of ``h`` per pixel."""
    ny, nx = shape
    far = 20.0
    v = np.array([(-far, -far), a, b, (-far, ny + far), (nx + far, -far), (nx + far, ny + far)])
    return CellNetwork.from_polygons(v * h, [0, 4, 8], [0, 1, 2, 3, 1, 4, 5, 2])


def subsampled_line(shape, a, b, sigma, sub=4):
    """Pixel means of exp(-d**2 / 2 sigma**2) over sub x sub points, d the distance [px] to
    the segment a -> b, by brute force over the whole image."""
    ny, nx = shape
    offs = (np.arange(sub) + 0.5) / sub
    y = (np.arange(ny)[:, None] + offs[None, :]).ravel()
    x = (np.arange(nx)[:, None] + offs[None, :]).ravel()
    q = np.stack(np.meshgrid(x, y), axis=-1) - np.asarray(a)
    d = np.asarray(b) - np.asarray(a)
    t = np.clip(q @ d / (d @ d), 0.0, 1.0)
    dist2 = ((q - t[..., None] * d) ** 2).sum(axis=-1)
    val = np.exp(-dist2 / (2 * sigma**2))
    return val.reshape(ny, sub, nx, sub).mean(axis=(1, 3))


def test_network_membrane_is_the_subsampled_line_of_the_exact_edge():
    # An inclined edge at a non-integer position, no PSF: every pixel is the mean of the
    # line profile over its 4 x 4 points (to rounding; the cut at 6 sigma is 1.5e-8).
    shape, h, s = (40, 44), 0.5, 0.6  # s: line sigma [px]
    a, b = (13.37, -20.0), (29.81, 60.0)
    net = two_cells(a, b, shape, h)
    labels = np.ones(shape, dtype=np.int32)
    _, clean = membrane_image(labels, pixel_size=h, rng=0, network=net, line_width=s * FWHM * h,
                              psf_sigma=0.0, background=10.0, peak=1000.0, return_clean=True)
    truth = 10.0 + 1000.0 * subsampled_line(shape, a, b, s)
    np.testing.assert_allclose(clean, truth, rtol=0, atol=1e-4)


def test_network_membrane_profile_is_the_analytic_gaussian():
    # A vertical edge at x0 = 20.37 px, line sigma s = 0.5 px, PSF sigma 1 px: across it the
    # blurred, pixel-integrated line is a Gaussian of variance s**2 + psf**2 + 1/12 (the
    # pixel's box) and area sqrt(2 pi) s peak. Within 0.5 % of the peak (the 4-point
    # pixel integration and cv2's sampled kernel deviate by ~1e-3); centre within 0.005 px.
    shape, h, s, psf, x0 = (30, 41), 0.25, 0.5, 1.0, 20.37
    net = two_cells((x0, -20.0), (x0, 50.0), shape, h)
    _, clean = membrane_image(np.ones(shape, dtype=np.int32), pixel_size=h, rng=0, network=net,
                              line_width=s * FWHM * h, psf_sigma=psf * h,
                              background=0.0, peak=1000.0, return_clean=True)
    sigma = np.sqrt(s**2 + psf**2 + 1 / 12)
    x = np.arange(shape[1]) + 0.5
    gauss = 1000.0 * s / sigma * np.exp(-((x - x0) ** 2) / (2 * sigma**2))
    for row in clean:
        np.testing.assert_allclose(row, gauss, rtol=0, atol=5.0)
    profile = clean[15]
    assert abs((profile * x).sum() / profile.sum() - x0) < 0.005


def test_network_membrane_wraps_periodic_boxes():
    # Translating a periodic tissue by whole pixels rolls its image: edges across the seams
    # are drawn on both sides (to rounding), and every label boundary carries a line.
    tissue = spv.to_network(spv.init(36, spv.Params(), rng=3))  # box 6 x 6: 120 x 120 px
    h, shift = 0.05, np.array([37, -52])  # (columns, rows)
    kw = dict(pixel_size=h, rng=0, periodic=True, return_clean=True, background=0.0)
    labels = label_image(tissue, pixel_size=h)
    _, clean = membrane_image(labels, network=tissue, **kw)
    moved = dataclasses.replace(tissue, vertices=np.mod(tissue.vertices + shift * h, 6.0))
    _, rolled = membrane_image(np.roll(labels, shift[::-1], axis=(0, 1)), network=moved, **kw)
    np.testing.assert_allclose(rolled, np.roll(clean, shift[::-1], axis=(0, 1)), atol=1e-6)
    # Boundary pixels lie within 0.71 px of an edge: at least exp(-0.5 * 1.2**2) ~ 0.5 of the
    # line's maximum (line sigma 0.5 px and PSF 0.6 px at ~22 px per cell).
    assert clean[boundary_mask(labels)].min() > 0.3 * clean.max()


def test_label_path_unchanged():
    # Without a network the image is that of the pixelated boundaries, as before the network
    # option existed (numbers recorded from that version).
    yy, xx = np.mgrid[0:30, 0:36] + 0.5
    labels = (1 + (xx > 13.3 + 0.4 * yy) + 2 * (yy > 17.6)).astype(np.int32)
    for periodic, total in ((False, 216601.54191116864), (True, 316595.8658409057)):
        _, clean = membrane_image(labels, pixel_size=0.5, rng=4, line_width=0.8, psf_sigma=0.4,
                                  periodic=periodic, return_clean=True)
        assert clean.sum() == pytest.approx(total, rel=1e-12)
        assert clean[10, 17] == pytest.approx(676.4348136453824, rel=1e-12)


def test_network_membrane_stacks_and_bad_networks(spv_tissue, spv_labels):
    kw = dict(pixel_size=0.05, rng=3, periodic=True)
    one = membrane_image(spv_labels, network=spv_tissue, **kw)
    stack = membrane_image(np.stack([spv_labels] * 2), network=[spv_tissue] * 2, **kw)
    # Frame k is the single image with the k-th spawned generator; the default widths are
    # fractions of the frames' mean cell diameter, the same for the stack and one frame.
    child = np.random.default_rng(3).spawn(2)[1]
    np.testing.assert_array_equal(stack[1], membrane_image(spv_labels, network=spv_tissue,
                                                           **(kw | dict(rng=child))))
    assert one.shape == spv_labels.shape
    with pytest.raises(InputError, match="sequence of 2 CellNetworks"):
        membrane_image(np.stack([spv_labels] * 2), network=spv_tissue, **kw)
    with pytest.raises(InputError, match="must be a tfminfer.network.CellNetwork"):
        membrane_image(spv_labels, network=spv_tissue.vertices, **kw)
    with pytest.raises(InputError, match=r"box must be the periodic image"):
        membrane_image(spv_labels[:-1], network=spv_tissue, **kw)
    curved = dataclasses.replace(spv_tissue, edge_curvatures=np.full(spv_tissue.n_edges, 0.1))
    with pytest.raises(InputError, match="curved edges"):
        membrane_image(spv_labels, network=curved, **kw)
