"""Synthetic microscope images of a cell network: membrane (junction) stains.

:func:`membrane_image` renders what a junction stain (E-cadherin, ZO-1) looks
like in a widefield or confocal image of a tissue: bright lines of a given
width on the cell boundaries, blurred by a Gaussian point spread function, on a
background, with Poisson shot noise and Gaussian camera read noise; given a
label stack it renders a time-lapse on one fixed grid, with independent noise in
every frame. The lines follow either the pixelated boundaries of the label image
(to +-0.5 pixel) or, given the network the labels were drawn from
(``network=``), its exact edges: each pixel then integrates the line profile of
the true distance to the nearest edge over 4 x 4 sub-pixel samples, so the image
carries the sub-pixel geometry a real membrane image does. The exact label
images it starts from, and the pixel convention, are in :mod:`tfminfer.raster`
(:func:`~tfminfer.raster.label_image`, :func:`~tfminfer.raster.label_stack`).

Lengths (``pixel_size``, ``line_width``, ``psf_sigma``) are in the length unit
of the network (simulation units √a0 for SPV, µm for data); intensities are in
camera counts (photo-electrons, gain 1).

>>> import numpy as np
>>> from tfminfer import spv
>>> from tfminfer.raster import label_image
>>> from tfminfer.synthetic.images import membrane_image
>>> positions, box = spv.hexagonal_lattice(8, 8)
>>> net = spv.to_network(spv.from_positions(positions, box))
>>> labels = label_image(net, pixel_size=0.05)
>>> image = membrane_image(labels, pixel_size=0.05, rng=1)
>>> image.shape, image.dtype.name
((149, 172), 'uint16')

Membranes at the exact edges of a periodic tissue whose box is a whole number of pixels:

>>> tissue = spv.to_network(spv.init(36, spv.Params(), rng=3))     # box 6 x 6
>>> labels = label_image(tissue, pixel_size=0.05)
>>> exact = membrane_image(labels, pixel_size=0.05, rng=1, periodic=True, network=tissue)
>>> exact.shape
(120, 120)
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numba import njit

from tfminfer import _checks
from tfminfer.errors import InputError
from tfminfer.network import CellNetwork, minimum_image

__all__ = [
    "membrane_image",
]

# Default membrane line width (FWHM) and PSF sigma as fractions of the mean cell diameter.
_LINE_WIDTH_PER_DIAMETER = 0.05
_PSF_SIGMA_PER_DIAMETER = 0.025
_FWHM_PER_SIGMA = 2.0 * math.sqrt(2.0 * math.log(2.0))
_UINT16_MAX = float(np.iinfo(np.uint16).max)
#: Sub-pixel samples per pixel side with ``network=``: the line profile is averaged over
#: ``SUBSAMPLES**2`` points of each pixel (pixel integration; 4 x 4 puts the centre of an
#: integrated straight line within ~1e-3 px of the exact one for line sigmas of 0.4 px
#: and more).
SUBSAMPLES = 4
# The line profile is cut where it falls below exp(-_CUT_SIGMAS**2 / 2) = 1.5e-8 of its peak.
_CUT_SIGMAS = 6.0
# Image rows rendered at once (bounds the sub-sample buffer to _BAND_ROWS * nx * 16 floats).
_BAND_ROWS = 64


# -------------------------------------------------------------------- membrane images
def membrane_image(
    labels,
    *,
    pixel_size,
    rng,
    line_width=None,
    psf_sigma=None,
    background=100.0,
    peak=1000.0,
    read_noise=5.0,
    poisson=True,
    periodic=False,
    network=None,
    dtype=np.uint16,
    return_clean=False,
):
    """A junction-stain (membrane) image of a label image (or stack), with camera noise.

    The noise-free image is ``background + PSF * line``: ``line`` is
    ``peak * exp(-d**2 / (2 s**2))`` with ``d`` the distance from the cell
    boundary and ``s = line_width / 2.3548`` (``line_width`` is the full width
    at half maximum), and ``PSF`` a Gaussian of standard deviation
    ``psf_sigma``. Without ``network`` the boundary runs between neighbouring
    pixels (4-connected) of different labels, including 0 (no cell); ``d`` is
    ``0.5`` pixel plus the Euclidean distance transform to the nearest pixel on
    such a pair, so the line is placed to ±0.5 pixel. With ``network`` the
    boundary is the network's edges (straight segments): ``d`` is the exact
    distance to the nearest edge, and ``line`` is averaged over ``4 x 4``
    points of each pixel (``SUBSAMPLES``), so the line is placed exactly.
    Noise: Poisson shot noise of that mean (``poisson=True``), then Gaussian
    read noise of standard deviation ``read_noise``, drawn in that order from
    ``rng``.

    Parameters
    ----------
    labels : (ny, nx) or (n_frames, ny, nx) array_like of int
        Label image, e.g. from :func:`tfminfer.raster.label_image`, or a label
        stack (:func:`tfminfer.raster.label_stack`); 0 is no cell.
    pixel_size : float
        Side of a square pixel [length].
    rng : int, numpy.random.Generator or None
        Source of the noise, normalised by :func:`numpy.random.default_rng`:
        the same seed gives the same image; ``None`` draws fresh OS entropy.
        Frame ``k`` of a stack draws its noise from
        ``np.random.default_rng(rng).spawn(n_frames)[k]``, so one seed
        reproduces the stack and any single frame of it.
    line_width : float, optional
        Full width at half maximum of a membrane line before blurring
        [length]. Default ``0.05 d``, ``d = sqrt(4 mean_area / pi)`` the mean
        cell diameter measured from the labels (of the whole stack, so the
        same in every frame).
    psf_sigma : float, optional
        Standard deviation of the Gaussian point spread function [length];
        0 for none. Default ``0.025 d`` (a diffraction-limited ~0.25 µm for
        10 µm cells).
    background : float
        Mean level of a pixel far from any membrane [counts]; >= 0.
    peak : float
        Height of a membrane line above background before blurring [counts]; >= 0.
    read_noise : float
        Standard deviation of the Gaussian camera read noise [counts]; 0 for none.
    poisson : bool
        Draw Poisson shot noise of the noise-free mean.
    periodic : bool
        Treat the image as periodic (a periodic tissue with ``L = m *
        pixel_size``): boundaries, distances and the blur wrap around.
        Otherwise the image border is no boundary and is extended by
        replicating the edge labels (without ``network``), or the network's
        edges are drawn as they are, also beyond the border (with it).
    network : CellNetwork or sequence of CellNetwork, optional
        The geometry the labels were drawn from, in the length unit of
        ``pixel_size`` (pixel ``(row, col)`` covers ``[col, col + 1) x [row,
        row + 1)`` times ``pixel_size`` in (x, y), as in
        :func:`tfminfer.raster.label_image`); one per frame for a stack. Its
        straight edges are drawn instead of the label boundaries (edges with a
        curvature are refused). With ``periodic=True`` its box must be the
        image, ``(nx, ny) * pixel_size``. The labels still give the shape and
        the default widths.
    dtype : {numpy.uint16, numpy.float32}
        ``uint16``: rounded and clipped to ``[0, 65535]``, like a camera;
        ``float32``: neither rounded nor clipped.
    return_clean : bool
        Also return the noise-free image.

    Returns
    -------
    image : ndarray of ``dtype``, the shape of ``labels``
        [counts]; frame ``k`` of a stack equals ``membrane_image(labels[k],
        rng=child_k, ...)`` with the same (explicit) widths.
    clean : ndarray of float64, the shape of ``labels``
        The noise-free mean [counts]; only when ``return_clean``.

    Raises
    ------
    InputError
        Bad labels (not 2-D integers, negative), pixel size, widths,
        intensities, noise levels or dtype; a network that is not a
        CellNetwork (one per frame for a stack), has curved edges or, with
        ``periodic=True``, a box other than the image.

    Examples
    --------
    >>> labels = np.zeros((40, 40), dtype=np.uint16)
    >>> labels[:, 20:] = 1
    >>> image, clean = membrane_image(labels, pixel_size=1.0, line_width=2.0, psf_sigma=0.0,
    ...                               rng=0, return_clean=True)
    >>> bool(clean[0, 19] > 500 and abs(clean[0, 0] - 100.0) < 1e-9)
    True
    """
    labels = _labels(labels)
    opts = _membrane_options(
        labels, pixel_size, line_width, psf_sigma, background, peak, read_noise, poisson,
        periodic, dtype,
    )
    segments = _network_segments(network, labels, opts, pixel_size)
    if labels.ndim == 2:
        clean = _membrane_signal(labels, opts, segments[0])
        image = _camera(clean, opts, np.random.default_rng(rng))
        return (image, clean) if return_clean else image
    children = np.random.default_rng(rng).spawn(labels.shape[0])
    images = np.empty(labels.shape, dtype=opts["dtype"])
    cleans = np.empty(labels.shape, dtype=float) if return_clean else None
    for k in range(labels.shape[0]):
        clean = _membrane_signal(labels[k], opts, segments[k])
        images[k] = _camera(clean, opts, children[k])
        if return_clean:
            cleans[k] = clean
    return (images, cleans) if return_clean else images


# ------------------------------------------------------------------- input checks
def _labels(labels):
    arr = np.asarray(labels)
    if arr.ndim not in (2, 3) or not np.issubdtype(arr.dtype, np.integer) or arr.size == 0:
        raise InputError(
            f"labels must be a non-empty (ny, nx) integer label image or (n_frames, ny, nx) "
            f"stack; got shape {arr.shape} dtype {arr.dtype}; make one with "
            "tfminfer.raster.label_image/label_stack"
        )
    if np.issubdtype(arr.dtype, np.signedinteger) and arr.min() < 0:
        raise InputError("labels must be >= 0 (0 = no cell); got negative labels")
    return arr


def _mean_diameter_px(labels):
    """Mean cell diameter ``sqrt(4 mean_area / pi)`` in pixels, from a label image or stack."""
    # Cells are counted per frame: a stack's mean area is that of its frames' cells.
    frames = labels.reshape(-1, labels.shape[-2] * labels.shape[-1]).astype(np.int64)
    counts = np.concatenate([np.bincount(frame)[1:] for frame in frames])
    counts = counts[counts > 0]
    if counts.size == 0:
        return None
    return math.sqrt(4.0 * counts.mean() / math.pi)


def _membrane_options(
    labels, pixel_size, line_width, psf_sigma, background, peak, read_noise, poisson, periodic,
    dtype,
):
    h = _checks.positive_float(pixel_size, "pixel_size", unit="length per pixel")
    diameter_px = None
    if line_width is None or psf_sigma is None:
        diameter_px = _mean_diameter_px(labels)
        if diameter_px is None:
            raise InputError(
                "labels hold no cell, so the default line_width/psf_sigma (fractions of the "
                "mean cell diameter) are undefined; pass line_width= and psf_sigma= [length]"
            )
    if line_width is None:
        width_px = _LINE_WIDTH_PER_DIAMETER * diameter_px
    else:
        width_px = _checks.positive_float(line_width, "line_width", unit="length") / h
    if psf_sigma is None:
        psf_px = _PSF_SIGMA_PER_DIAMETER * diameter_px
    else:
        psf_px = _checks.nonnegative_float(psf_sigma, "psf_sigma", unit="length") / h
    if not isinstance(poisson, (bool, np.bool_)):
        raise InputError(f"poisson must be True or False; got {poisson!r}")
    if not isinstance(periodic, (bool, np.bool_)):
        raise InputError(f"periodic must be True or False; got {periodic!r}")
    try:
        dt = np.dtype(dtype)
    except TypeError:
        dt = None
    if dt not in (np.dtype(np.uint16), np.dtype(np.float32)):
        raise InputError(f"dtype must be numpy.uint16 or numpy.float32; got {dtype!r}")
    return {
        "line_sigma_px": width_px / _FWHM_PER_SIGMA,
        "psf_sigma_px": psf_px,
        "background": _checks.nonnegative_float(background, "background", unit="counts"),
        "peak": _checks.nonnegative_float(peak, "peak", unit="counts"),
        "read_noise": _checks.nonnegative_float(read_noise, "read_noise", unit="counts"),
        "poisson": bool(poisson),
        "periodic": bool(periodic),
        "dtype": dt,
    }


def _network_segments(network, labels, opts, pixel_size):
    """Per frame the ``(E, 4)`` edge segments ``(ax, ay, bx, by)`` [px], or None per frame."""
    n_frames = labels.shape[0] if labels.ndim == 3 else 1
    if network is None:
        return [None] * n_frames
    nets = [network] if labels.ndim == 2 else network
    if (labels.ndim == 3 and (isinstance(network, CellNetwork)
                              or not hasattr(network, "__len__") or len(network) != n_frames)):
        raise InputError(
            f"network must be a sequence of {n_frames} CellNetworks (one per frame of the "
            f"label stack); got {type(network).__name__}"
        )
    h = float(pixel_size)
    ny, nx = labels.shape[-2:]
    out = []
    for k, net in enumerate(nets):
        what = "network" if labels.ndim == 2 else f"network[{k}]"
        if not isinstance(net, CellNetwork):
            raise InputError(f"{what} must be a tfminfer.network.CellNetwork; got "
                             f"{type(net).__name__}")
        if np.any(net.edge_curvatures != 0):
            raise InputError(
                f"{what} has {int(np.count_nonzero(net.edge_curvatures))} curved edges; "
                "membrane_image draws straight edges only: pass a network with "
                "edge_curvatures 0 (e.g. an SPV network) or leave network=None"
            )
        if opts["periodic"]:
            image_box = (nx * h, ny * h)
            if net.box is None or not np.allclose(net.box, image_box, rtol=1e-6, atol=0.0):
                raise InputError(
                    f"{what}.box must be the periodic image, (nx, ny) * pixel_size = "
                    f"{image_box}; got {net.box}: render the labels with the network's "
                    "pixel size, or pass periodic=False"
                )
        a = net.vertices[net.edges[:, 0]]
        b = a + minimum_image(net.vertices[net.edges[:, 1]] - a, net.box)
        out.append(np.ascontiguousarray(np.column_stack([a, b]) / h))
    return out


# -------------------------------------------------------------------- membrane model
def _membrane_signal(labels, opts, segments=None):
    """Noise-free membrane image ``(ny, nx)`` float64 [counts] of one label image.

    ``segments (E, 4)`` [px]: the exact edges to draw instead of the label boundaries.
    """
    s_line, s_psf = opts["line_sigma_px"], opts["psf_sigma_px"]
    # Far enough that the truncated line profile and PSF kernel see the true neighbourhood.
    margin = int(math.ceil(6.0 * s_line + 4.0 * s_psf)) + 2
    ny, nx = labels.shape
    if segments is not None:
        return _network_signal(segments, (ny, nx), margin, opts)
    padded = np.pad(labels, margin, mode="wrap" if opts["periodic"] else "edge")
    differ_x = padded[:, 1:] != padded[:, :-1]
    differ_y = padded[1:, :] != padded[:-1, :]
    on_boundary = np.zeros(padded.shape, dtype=bool)
    on_boundary[:, 1:] |= differ_x
    on_boundary[:, :-1] |= differ_x
    on_boundary[1:, :] |= differ_y
    on_boundary[:-1, :] |= differ_y
    # Exact Euclidean distance (in px) from each pixel centre to the nearest boundary pixel.
    dist = cv2.distanceTransform(
        (~on_boundary).view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE
    ).astype(float)
    dist += 0.5
    line = np.exp(dist * dist * (-0.5 / (s_line * s_line)))
    return _blurred(line, (ny, nx), margin, opts)


def _blurred(line, shape, margin, opts):
    """The membrane ``line`` (padded by ``margin``) at its peak, blurred by the PSF,
    cropped to ``shape`` and on the background [counts]."""
    ny, nx = shape
    line *= opts["peak"]
    if opts["psf_sigma_px"] > 0:
        s_psf = opts["psf_sigma_px"]
        line = cv2.GaussianBlur(
            line, (0, 0), sigmaX=s_psf, sigmaY=s_psf, borderType=cv2.BORDER_REFLECT
        )
    clean = line[margin:margin + ny, margin:margin + nx]
    clean += opts["background"]
    return np.ascontiguousarray(clean)


def _network_signal(segments, shape, margin, opts):
    """Noise-free image ``(ny, nx)`` [counts] of the straight edges ``segments (E, 4)`` [px]."""
    ny, nx = shape
    s_line = opts["line_sigma_px"]
    reach = _CUT_SIGMAS * s_line
    if opts["periodic"]:
        line = np.zeros((ny, nx))
        _render_lines(segments, line, reach, 0.5 / (s_line * s_line), SUBSAMPLES, True)
        line = np.pad(line, margin, mode="wrap")
    else:
        # Rendered on the padded grid, so that the blur sees the edges beyond the border.
        line = np.zeros((ny + 2 * margin, nx + 2 * margin))
        _render_lines(segments + float(margin), line, reach, 0.5 / (s_line * s_line),
                      SUBSAMPLES, False)
    return _blurred(line, shape, margin, opts)


@njit(cache=True)
def _render_lines(segments, out, reach, inv_two_s2, sub, wrap):
    """Add to ``out (ny, nx)`` the pixel means of ``exp(-d**2 inv_two_s2)``, ``d`` [px] the
    distance of each of ``sub x sub`` points of a pixel to the nearest segment.

    Pixel ``(i, j)`` covers ``[j, j + 1) x [i, i + 1)`` in the segments' frame; only points
    within ``reach`` of a segment count. ``wrap``: pixels outside the image are those of
    the periodic image. Rows go in bands of ``_BAND_ROWS`` so that the nearest distance of
    every point is held for one band at a time.
    """
    ny, nx = out.shape
    n_sub = sub * sub
    band = min(_BAND_ROWS, ny)
    best = np.empty((band, nx, n_sub))
    reach2 = reach * reach
    # A pixel whose centre is farther than this from a segment has no point within reach.
    pix_reach2 = (reach + 0.7072) ** 2
    for r0 in range(0, ny, band):
        r1 = min(r0 + band, ny)
        best[:] = np.inf
        for e in range(segments.shape[0]):
            ax, ay, bx, by = segments[e, 0], segments[e, 1], segments[e, 2], segments[e, 3]
            dx, dy = bx - ax, by - ay
            l2 = dx * dx + dy * dy
            inv_l2 = 1.0 / l2 if l2 > 0 else 0.0
            i_lo = int(np.floor(min(ay, by) - reach))
            i_hi = int(np.floor(max(ay, by) + reach))
            j_lo = int(np.floor(min(ax, bx) - reach))
            j_hi = int(np.floor(max(ax, bx) + reach))
            for i in range(i_lo, i_hi + 1):
                ii = i % ny if wrap else i
                if ii < r0 or ii >= r1:
                    continue
                for j in range(j_lo, j_hi + 1):
                    jj = j % nx if wrap else j
                    if jj < 0 or jj >= nx:
                        continue
                    qx, qy = j + 0.5 - ax, i + 0.5 - ay
                    t = min(max((qx * dx + qy * dy) * inv_l2, 0.0), 1.0)
                    ex, ey = qx - t * dx, qy - t * dy
                    if ex * ex + ey * ey > pix_reach2:
                        continue
                    for k in range(sub):
                        py = i + (k + 0.5) / sub - ay
                        for m in range(sub):
                            px = j + (m + 0.5) / sub - ax
                            t = min(max((px * dx + py * dy) * inv_l2, 0.0), 1.0)
                            ex, ey = px - t * dx, py - t * dy
                            d2 = ex * ex + ey * ey
                            if d2 < best[ii - r0, jj, k * sub + m]:
                                best[ii - r0, jj, k * sub + m] = d2
        for i in range(r1 - r0):
            for j in range(nx):
                acc = 0.0
                for q in range(n_sub):
                    if best[i, j, q] < reach2:
                        acc += np.exp(-best[i, j, q] * inv_two_s2)
                out[r0 + i, j] += acc / n_sub


def _camera(clean, opts, rng):
    """Shot noise then read noise on a noise-free image, cast to the output dtype."""
    image = rng.poisson(clean).astype(float) if opts["poisson"] else clean.copy()
    if opts["read_noise"] > 0:
        image += rng.normal(0.0, opts["read_noise"], size=image.shape)
    if opts["dtype"] == np.uint16:
        np.rint(image, out=image)
        np.clip(image, 0.0, _UINT16_MAX, out=image)
    return image.astype(opts["dtype"])
