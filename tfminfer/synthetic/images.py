"""Synthetic microscope images of a cell network: membrane (junction) stains.

:func:`membrane_image` renders what a junction stain (E-cadherin, ZO-1) looks
like in a widefield or confocal image of a tissue: bright lines of a given
width on the boundaries of a label image, blurred by a Gaussian point spread
function, on a background, with Poisson shot noise and Gaussian camera read
noise; given a label stack it renders a time-lapse on one fixed grid, with
independent noise in every frame. The exact label images it starts from, and
the pixel convention, are in :mod:`tfminfer.raster`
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
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from tfminfer import _checks
from tfminfer.errors import InputError

__all__ = [
    "membrane_image",
]

# Default membrane line width (FWHM) and PSF sigma as fractions of the mean cell diameter.
_LINE_WIDTH_PER_DIAMETER = 0.05
_PSF_SIGMA_PER_DIAMETER = 0.025
_FWHM_PER_SIGMA = 2.0 * math.sqrt(2.0 * math.log(2.0))
_UINT16_MAX = float(np.iinfo(np.uint16).max)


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
    dtype=np.uint16,
    return_clean=False,
):
    """A junction-stain (membrane) image of a label image (or stack), with camera noise.

    The noise-free image is ``background + PSF * line``: ``line`` is
    ``peak * exp(-d**2 / (2 s**2))`` with ``d`` the distance from the cell
    boundary and ``s = line_width / 2.3548`` (``line_width`` is the full width
    at half maximum), and ``PSF`` a Gaussian of standard deviation
    ``psf_sigma``. The boundary runs between neighbouring pixels (4-connected)
    of different labels, including 0 (no cell); ``d`` is ``0.5`` pixel plus
    the Euclidean distance transform to the nearest pixel on such a pair, so
    the line is placed to ±0.5 pixel. Noise: Poisson shot noise of that mean
    (``poisson=True``), then Gaussian read noise of standard deviation
    ``read_noise``, drawn in that order from ``rng``.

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
        replicating the edge labels.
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
        intensities, noise levels or dtype.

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
    if labels.ndim == 2:
        clean = _membrane_signal(labels, opts)
        image = _camera(clean, opts, np.random.default_rng(rng))
        return (image, clean) if return_clean else image
    children = np.random.default_rng(rng).spawn(labels.shape[0])
    images = np.empty(labels.shape, dtype=opts["dtype"])
    cleans = np.empty(labels.shape, dtype=float) if return_clean else None
    for k in range(labels.shape[0]):
        clean = _membrane_signal(labels[k], opts)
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
    counts = np.bincount(labels.reshape(-1).astype(np.int64))[1:]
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


# -------------------------------------------------------------------- membrane model
def _membrane_signal(labels, opts):
    """Noise-free membrane image ``(ny, nx)`` float64 [counts] of one label image."""
    s_line, s_psf = opts["line_sigma_px"], opts["psf_sigma_px"]
    # Far enough that the truncated line profile and PSF kernel see the true neighbourhood.
    margin = int(math.ceil(6.0 * s_line + 4.0 * s_psf)) + 2
    ny, nx = labels.shape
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
    line *= opts["peak"]
    if s_psf > 0:
        line = cv2.GaussianBlur(
            line, (0, 0), sigmaX=s_psf, sigmaY=s_psf, borderType=cv2.BORDER_REFLECT
        )
    clean = line[margin:margin + ny, margin:margin + nx]
    clean += opts["background"]
    return np.ascontiguousarray(clean)


def _camera(clean, opts, rng):
    """Shot noise then read noise on a noise-free image, cast to the output dtype."""
    image = rng.poisson(clean).astype(float) if opts["poisson"] else clean.copy()
    if opts["read_noise"] > 0:
        image += rng.normal(0.0, opts["read_noise"], size=image.shape)
    if opts["dtype"] == np.uint16:
        np.rint(image, out=image)
        np.clip(image, 0.0, _UINT16_MAX, out=image)
    return image.astype(opts["dtype"])
