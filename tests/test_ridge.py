"""Membrane ridges (``tfminfer._ridge``) and the junctions of ``extract_network(subpixel=True,
image=)``, against membranes rendered at known geometry by ``membrane_image(network=)``.

Widths as in the synthetic experiments at ~20 px per cell diameter: line sigma 0.5 px and
PSF sigma 0.8 px (ridge FWHM ~2.3 px), peak 1000 counts over a background of 100.
"""

import math

import numpy as np
import pytest

from tfminfer import InputError, spv
from tfminfer._ridge import ridge_points
from tfminfer.extract import extract_network
from tfminfer.network import CellNetwork, minimum_image
from tfminfer.raster import label_image
from tfminfer.synthetic.images import membrane_image

FWHM = 2 * math.sqrt(2 * math.log(2))
WIDTHS = dict(line_width=0.5 * FWHM, psf_sigma=0.8)  # [px] at pixel_size 1


def render(net, shape, noise, *, periodic=False, h=1.0, rng=1):
    return membrane_image(np.ones(shape, dtype=np.int32), pixel_size=h, rng=rng, network=net,
                          periodic=periodic, dtype=np.float32, poisson=noise,
                          read_noise=5.0 if noise else 0.0,
                          line_width=WIDTHS["line_width"] * h, psf_sigma=WIDTHS["psf_sigma"] * h)


def polygon(points):
    """The points in counter-clockwise order (positive signed area in (x, y))."""
    p = np.asarray(points, dtype=float)
    area = 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
    return p if area > 0 else p[::-1]


@pytest.mark.parametrize("noise", [False, True])
def test_straight_membrane_located_to_a_fraction_of_a_pixel(noise):
    # An inclined straight membrane at x = x0 + y tan(0.3); the points start up to 0.5 px off
    # it (like crack midpoints). Noise-free: every point within 0.05 px (measured RMS 0.010
    # px). With shot and read noise (per pixel ~25 counts on a ~500-count ridge): RMS below
    # 0.1 px (measured 0.05-0.06) and no bias (mean below 0.03 px over 60 points).
    shape, ang = (40, 40), 0.3
    for x0 in (20.0, 20.13, 20.5, 20.77):
        a, b = (x0 - 30 * math.tan(ang), -30.0), (x0 + 70 * math.tan(ang), 70.0)
        far = 40.0
        v = [(-far, -far), a, b, (-far, 40 + far), (40 + far, -far), (40 + far, 40 + far)]
        net = CellNetwork.from_polygons(v, [0, 4, 8], [0, 1, 2, 3, 1, 4, 5, 2])
        image = render(net, shape, noise)
        y = np.arange(5, 35, 0.5) + 0.25
        offset = np.random.default_rng(0).uniform(-0.5, 0.5, y.size)
        points = np.column_stack([x0 + y * math.tan(ang) + offset, y])
        moved, found, fwhm = ridge_points(image, points, np.zeros(y.size, dtype=int),
                                          periodic=False)
        assert found.all()
        # Analytic FWHM of the blurred, pixel-integrated line, across it: 2.3548 *
        # sqrt(0.5**2 + 0.8**2 + 1/12) = 2.31 px (the sampled profile is along the normal).
        assert fwhm == pytest.approx(2.31, abs=0.15)
        dist = (moved[:, 0] - (x0 + moved[:, 1] * math.tan(ang))) * math.cos(ang)
        if noise:
            assert np.sqrt(np.mean(dist**2)) < 0.1 and abs(dist.mean()) < 0.03
        else:
            assert np.abs(dist).max() < 0.05


def star(point, angles, n=60):
    """Labels and network of three sectors around ``point`` [px] split by rays at
    ``angles``; the network's outer edges lie 60 px beyond the image."""
    yy, xx = np.mgrid[0:n, 0:n] + 0.5
    phi = np.mod(np.arctan2(yy - point[1], xx - point[0]) - angles[0], 2 * np.pi)
    rel = np.mod(np.asarray(angles) - angles[0], 2 * np.pi)
    labels = 1 + (phi >= rel[1]).astype(int) + (phi >= rel[2]).astype(int)
    r = 3 * n
    ends = [np.asarray(point) + r * np.array([math.cos(t), math.sin(t)]) for t in angles]
    mids = [np.asarray(point) + 2 * r * np.array([math.cos(t), math.sin(t)])
            for t in angles + 0.5 * np.diff(np.append(angles, angles[0] + 2 * np.pi))]
    verts = [tuple(point)] + [tuple(e) for e in ends] + [tuple(m) for m in mids]
    cells = []
    for k in range(3):
        ids = [0, 1 + k, 4 + k, 1 + (k + 1) % 3]
        pts = polygon([verts[i] for i in ids])
        cells.append(ids if np.allclose(pts[0], verts[ids[0]]) and
                     np.allclose(pts[1], verts[ids[1]]) else ids[::-1])
    net = CellNetwork.from_polygons(verts, [0, 4, 8, 12], np.concatenate(cells))
    return labels, net


def inner_junction(net):
    degree = np.bincount(net.edges.ravel(), minlength=net.n_vertices)
    inner = (degree == 3) & ((net.vertices > 1) & (net.vertices < 59)).all(axis=1)
    assert inner.sum() == 1
    return net.vertices[inner][0]


def test_star_junction_from_the_image():
    # Three straight membranes meeting at a random non-lattice point, at random angles:
    # measured RMS 0.12 px from the labels alone, 0.012 px with the noise-free image and
    # 0.025 px with the noisy one; allowed 0.03 and 0.05 px, and at most a third of the
    # label-only error.
    rng = np.random.default_rng(12)
    labels_only, noisy, clean = [], [], []
    for k in range(12):
        point = 30 + rng.uniform(-0.5, 0.5, 2)
        angles = rng.uniform(0, 2 * np.pi) + np.array([0, 2, 4]) * np.pi / 3
        angles = np.sort(angles + rng.uniform(-0.3, 0.3, 3))
        labels, net = star(point, angles)
        for image, out in ((None, labels_only), (render(net, labels.shape, False), clean),
                           (render(net, labels.shape, True, rng=k), noisy)):
            got, rep = extract_network(labels, pixel_size=1.0, subpixel=True, image=image)
            out.append(np.hypot(*(inner_junction(got) - point)))
        assert rep.repairs["image"] and rep.repairs["ridge_points"] > 100
    rms = [float(np.sqrt(np.mean(np.square(e)))) for e in (labels_only, clean, noisy)]
    assert rms[1] < 0.03 and rms[2] < 0.05
    assert rms[2] < rms[0] / 3


def test_spv_junctions_from_the_image_beat_the_labels():
    # 100 relaxed SPV cells at 20 px per unit length (~22 px per cell diameter), exact
    # labels and the noisy membrane image of the exact edges: RMS junction error (true
    # vertex to nearest extracted vertex) measured 0.233 px from the labels alone and 0.170
    # px with the image (its short edges are within a ridge width of both junctions);
    # allowed 0.2 px and at least 15 % better than the labels.
    state = spv.run(spv.init(100, spv.Params(), rng=1), spv.Params(v0=0), 300)
    truth = spv.to_network(state)
    h = 0.05
    labels = label_image(truth, pixel_size=h)
    image = membrane_image(labels, pixel_size=h, rng=4, periodic=True, network=truth,
                           line_width=WIDTHS["line_width"] * h, psf_sigma=WIDTHS["psf_sigma"] * h)
    rms = []
    for img in (None, image):
        net, rep = extract_network(labels, pixel_size=h, periodic=True, length_unit="sim",
                                   subpixel=True, image=img)
        d = minimum_image(truth.vertices[:, None, :] - net.vertices[None], truth.box)
        rms.append(float(np.sqrt(np.mean((np.hypot(d[..., 0], d[..., 1]).min(1) / h) ** 2))))
    assert rep.repairs["ridge_rejected"] < 0.01 * rep.repairs["ridge_points"]
    assert rms[1] < 0.2 and rms[1] < 0.85 * rms[0]


def test_image_bad_input():
    labels = np.kron([[1, 2], [3, 3]], np.ones((8, 8), dtype=int))
    image = np.zeros(labels.shape)
    with pytest.raises(InputError, match="pass subpixel=True"):
        extract_network(labels, pixel_size=1.0, image=image)
    with pytest.raises(InputError, match=r"image must be the \(ny, nx\) = \(16, 16\)"):
        extract_network(labels, pixel_size=1.0, subpixel=True, image=image[:-1])
    image[3, 3] = np.nan
    with pytest.raises(InputError, match="image must be finite"):
        extract_network(labels, pixel_size=1.0, subpixel=True, image=image)


@pytest.mark.parametrize("mode", ["mirror", "grid-wrap"])
def test_compiled_spline_samples_equal_map_coordinates(mode):
    """The compiled kernel against scipy's own cubic spline, inside the image, near its
    border and beyond it (where map_coordinates takes over): equal to rounding (the two
    sum the same 16 products in different orders)."""
    from scipy import ndimage

    from tfminfer._ridge import spline_samples

    rng = np.random.default_rng(0)
    coeffs = ndimage.spline_filter(rng.normal(size=(60, 80)), order=3, output=np.float64,
                                   mode=mode)
    points = np.column_stack([rng.uniform(-3, 83, 500), rng.uniform(-3, 63, 500)])
    normals = rng.normal(size=(500, 2))
    normals /= np.hypot(*normals.T)[:, None]
    offsets = rng.uniform(-3, 3, (500, 9))
    xy = points[:, None, :] + offsets[:, :, None] * normals[:, None, :]
    expected = ndimage.map_coordinates(coeffs, [xy[..., 1] - 0.5, xy[..., 0] - 0.5], order=3,
                                       mode=mode, prefilter=False)
    found = spline_samples(coeffs, points, normals, offsets, mode=mode)
    np.testing.assert_allclose(found, expected, rtol=0, atol=1e-13 * np.abs(expected).max())
