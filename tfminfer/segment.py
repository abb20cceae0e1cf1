"""Cell segmentation: membrane images to confluent label images.

A *label image* is a ``(ny, nx)`` integer array on the image grid of the
project (``docs/conventions``): ``0`` is no cell (outside the tissue, or
beyond what could be segmented) and ``1..n`` are cells, consecutive.
Labels are *confluent*: neighbouring cells touch, with no line of 0 pixels
between them, so that the next step (network extraction) finds every shared
edge. Everything here takes and returns plain arrays.

:func:`segment` makes one from a junction-stain image (E-cadherin, ZO-1,
a membrane dye): bright lines on the cell boundaries. Per frame it

1. removes the background: the level of the cell interiors, estimated by a
   grey opening with a square of side ``d / 2`` (``d`` = ``cell_diameter`` in
   pixels) blurred by a Gaussian of ``d / 2`` (a rolling-ball-like estimate),
   is subtracted, and the result is scaled to median 0 and 99.5th percentile
   1 (the *membrane contrast*), so that the intensity scale (8-bit, 16-bit,
   float) does not matter;
2. enhances the ridges: a Gaussian blur of the line's own width (standard
   deviation ``line_width / 2.3548``; by default the scale of the strongest
   ridge response of the image, see Notes of :func:`segment`), whose crest
   lies on the boundary;
3. finds one seed per cell: the minima of the image blurred at ``d / 10`` whose
   *dynamic* (depth: how far one must climb to reach a deeper minimum) is at
   least ``seed_depth`` standard deviations of its noise, and at least 2 % of
   the membrane contrast, as the h-minima transform would keep;
4. floods the ridge image from the seeds (a seeded watershed, 4-connected,
   without watershed lines: every pixel goes to the basin that reaches it
   first, so neighbours touch and a line two pixels wide is split between
   its two cells);
5. removes regions smaller than ``min_area`` (a quarter of it for regions cut
   by the image border, which can be thin slivers): their seeds are dropped
   and the flood is repeated, so that their pixels go to the neighbours they
   are connected to over the lowest ridge.

Outside the tissue (the medium around a colony) is 0 where ``tissue_mask`` is
False, or where ``detect_outside=True`` finds it: a large area farther than one
cell diameter from any membrane line seeds one extra basin, which is flooded
with the cells (and absorbs the basins of the medium's noise) and is then set
to 0, so the colony's outer membrane is its edge. Without either, the medium
is labelled like cells.

:func:`relabel` renumbers instance labels to ``1..n`` and
:func:`labels_from_boundaries` makes confluent labels from a boundary image (a
1-px skeleton or a mask of thicker lines); :func:`tfminfer.io.read_segmentation`
uses both to import segmentations made by other tools.

>>> import numpy as np
>>> from tfminfer import spv
>>> from tfminfer.raster import label_image
>>> from tfminfer.synthetic.images import membrane_image
>>> positions, box = spv.hexagonal_lattice(6, 6)
>>> net = spv.to_network(spv.from_positions(positions, box))
>>> truth = label_image(net, pixel_size=0.05)
>>> image = membrane_image(truth, pixel_size=0.05, rng=1, periodic=True)
>>> labels = segment(image, pixel_size=0.05, cell_diameter=1.13)
>>> labels.shape == truth.shape, labels.dtype.name, int(labels.min())  # confluent
(True, 'uint16', 1)
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numba import njit
from scipy import ndimage

from tfminfer import _checks
from tfminfer.errors import InputError

__all__ = [
    "MIN_PIXELS_PER_DIAMETER",
    "labels_from_boundaries",
    "relabel",
    "segment",
]

#: Fewest pixels per cell diameter :func:`segment` accepts; coarser images cannot resolve cells.
MIN_PIXELS_PER_DIAMETER = 4.0

_FWHM_PER_SIGMA = 2.0 * math.sqrt(2.0 * math.log(2.0))
# Seeds: blur of the seed image [cell diameters]; smallest dynamic [membrane contrast].
_SEED_SIGMA_PER_DIAMETER = 0.1
_MIN_SEED_DYNAMIC = 0.02
# Background: side of the opening square and blur of the estimate [cell diameters].
_BACKGROUND_SIZE = 0.5
# Default min_area as a fraction of the expected cell area pi d^2 / 4.
_MIN_AREA_FRACTION = 0.1
# Regions cut by the image border need only this fraction of min_area.
_BORDER_AREA_FACTOR = 0.25
# Line-width estimate: scales tried [px, and cell diameters], crop side [px].
_LINE_SIGMA_RANGE_PX = (0.5, 0.15)
_LINE_SIGMA_STEPS = 10
_LINE_CROP_PX = 512
# detect_outside: a membrane line is where the ridge image exceeds this [contrast];
# outside is farther than this from any line [cell diameters].
_OUTSIDE_LINE_LEVEL = 0.3
_OUTSIDE_DISTANCE = 1.0
# ... in connected areas of at least this many expected cell areas; a region joins the
# outside when its boundary with it averages below this ridge level [contrast].
_OUTSIDE_MIN_CELLS = 2.0
_ABSORB_LEVEL = 0.15
# Quantisation of the seed and ridge images for the integer priority queue.
_LEVELS = 65536
# Components of the complement of boundaries larger than this many times their median
# area are outside; smaller than this fraction of it are specks of the boundary.
_OUTSIDE_AREA_FACTOR = 5.0
_SPECK_AREA_FRACTION = 0.05


# ---------------------------------------------------------------------------- segment
def segment(
    image,
    *,
    pixel_size,
    cell_diameter,
    line_width=None,
    min_area=None,
    seed_depth=4.0,
    tissue_mask=None,
    detect_outside=False,
):
    """Confluent label image(s) of the cells in a membrane (junction-stain) image.

    Parameters
    ----------
    image : (ny, nx) or (n_frames, ny, nx) array_like
        Boundary image: bright cell boundaries on a darker background. 8- or
        16-bit integers or float (finite); only the relative intensities
        matter. A stack is segmented frame by frame, independently.
    pixel_size : float
        Side of a square pixel [length] (µm for data, simulation units for
        synthetic images: any unit, the same as ``cell_diameter``).
    cell_diameter : float
        Typical cell diameter ``sqrt(4 A / pi)``, ``A`` the mean cell area
        [length]. Must be at least :data:`MIN_PIXELS_PER_DIAMETER` (4)
        pixels. Sets every default scale. On the synthetic test tissues
        0.6 to 1.25 times the true value recovers as many cells; larger
        values start to merge small cells, so when in doubt err small.
    line_width : float, optional
        Full width at half maximum of the membrane lines as imaged [length].
        Default: estimated from each frame (Notes).
    min_area : float, optional
        Smallest cell area [length²]; smaller regions are merged into their
        neighbours (regions cut by the image border need a quarter of it).
        Default ``0.1 * pi * cell_diameter**2 / 4``.
    seed_depth : float
        Smallest depth (dynamic) of a cell's intensity minimum, in standard
        deviations of the pixel noise after the seed blur; larger values
        give fewer seeds (merge cells with faint boundaries), smaller values
        more (split cells with textured interiors). > 0.
    tissue_mask : (ny, nx) or (n_frames, ny, nx) array_like of bool, optional
        True inside the tissue; pixels outside get 0 and no cell crosses the
        mask's edge. A 2-D mask applies to every frame of a stack.
    detect_outside : bool
        Find the region outside the tissue (a colony's surroundings: a large
        area without membrane lines) and set it to 0 (Notes).

    Returns
    -------
    labels : (ny, nx) or (n_frames, ny, nx) ndarray of uint16 (uint32 if any frame has
        more than 65 535 cells)
        0 outside the tissue (only with ``tissue_mask`` or
        ``detect_outside``), cells ``1..n`` per frame, numbered in raster
        order of their first pixel. Without a mask every pixel belongs to a
        cell. A frame with no contrast at all (constant) is all 0.

    Raises
    ------
    InputError
        ``image`` is not 2-D or 3-D, is empty, not real or not finite, or
        looks like an RGB image; ``pixel_size`` or ``cell_diameter`` is not
        a positive number or they give fewer than 4 pixels per cell
        diameter; ``line_width``, ``min_area`` or ``seed_depth`` is not a
        positive number; ``tissue_mask`` does not match the image.

    Notes
    -----
    The default line width is found by scale selection (Lindeberg 1998):
    for Gaussian blurs ``s`` from 0.5 px to ``0.15 d``, the ridge strength
    ``s**1.5 * max(-lambda_min, 0)`` (``lambda_min`` the smaller Hessian
    eigenvalue) is largest, in its 95th percentile over a central crop of at
    most 512 x 512 px, at the standard deviation of the lines' profile. Pass
    ``line_width`` when lines are much wider than ``0.35 d`` or the image is
    dominated by other ridges.

    Seeds are found at the blur ``d / 10`` (on every ``k``-th pixel,
    ``k = floor(d / 15)``, for speed): a cell much smaller than ``d`` (below
    about ``d / 3`` across) may get no seed of its own and join a
    neighbour, and a cell much longer than ``d``, or with a textured
    interior, may get two. The flood uses the ridge image quantised to
    65 536 levels between its minimum and maximum; pixels of equal level are
    taken first in, first out.

    With ``detect_outside``, membrane lines are the pixels where the ridge
    image exceeds 0.3 of the membrane contrast; connected areas of pixels
    farther than ``d`` from any of them (inside ``tissue_mask``, if given)
    and of at least two expected cell areas seed one "outside" basin, which
    is flooded with the cells; regions whose boundary with it averages below
    0.15 of the contrast (basins of the medium's noise) join it, and it is
    set to 0. A medium narrower than about ``2.5 d`` is not found; a cell
    more than about ``2 d`` across can be taken for medium; a very noisy
    medium (speckle above 0.3 of the lines) can hide it.

    Cost: about 1.5 s of CPU time for a 2048 x 2048 frame of 5 000 cells
    (``benchmarks/segment_speed.py``), plus a one-time numba compilation
    cached on disk.
    """
    frames = _image(image)
    h = _checks.positive_float(pixel_size, "pixel_size", unit="length per pixel")
    diameter = _checks.positive_float(cell_diameter, "cell_diameter", unit="length")
    d_px = diameter / h
    if d_px < MIN_PIXELS_PER_DIAMETER:
        raise InputError(
            f"cell_diameter={cell_diameter!r} with pixel_size={pixel_size!r} gives {d_px:.3g} px "
            f"per cell diameter; segment needs at least {MIN_PIXELS_PER_DIAMETER:g} to resolve "
            f"cells: check that both are in the same unit, or use an image with pixel_size <= "
            f"{diameter / MIN_PIXELS_PER_DIAMETER:.4g}"
        )
    line_px = None
    if line_width is not None:
        line_px = _checks.positive_float(line_width, "line_width", unit="length") / h
    if min_area is None:
        min_area_px = _MIN_AREA_FRACTION * math.pi * d_px * d_px / 4.0
    else:
        min_area_px = _checks.positive_float(min_area, "min_area", unit="length^2") / (h * h)
    depth = _checks.positive_float(seed_depth, "seed_depth", unit="noise standard deviations")
    if not isinstance(detect_outside, (bool, np.bool_)):
        raise InputError(f"detect_outside must be True or False; got {detect_outside!r}")
    masks = _tissue_mask(tissue_mask, frames.shape)
    out = []
    for k, frame in enumerate(frames):
        mask = None if masks is None else masks[min(k, len(masks) - 1)]
        out.append(_segment_frame(frame, d_px, line_px, min_area_px, depth, mask,
                                  bool(detect_outside)))
    dtype = np.uint32 if max(int(o.max()) for o in out) > np.iinfo(np.uint16).max else np.uint16
    if np.ndim(image) == 2:
        return out[0].astype(dtype)
    return np.stack([o.astype(dtype) for o in out])


def _segment_frame(frame, d_px, line_px, min_area_px, depth, mask, detect_outside):
    """Labels (ny, nx) int32 of one validated float32 frame."""
    ny, nx = frame.shape
    corrected = _normalised(_background_corrected(frame, d_px), mask)
    if corrected is None:
        return np.zeros((ny, nx), dtype=np.int32)
    sigma_line = _line_sigma(corrected, d_px) if line_px is None else line_px / _FWHM_PER_SIGMA
    sigma_line = max(sigma_line, _LINE_SIGMA_RANGE_PX[0])
    ridge = _blur(corrected, sigma_line)
    sigma_seed = _SEED_SIGMA_PER_DIAMETER * d_px
    smooth = _blur(corrected, sigma_seed)
    # White noise of standard deviation s_n has s_n / (2 sqrt(pi) s) after a blur of s.
    noise = _noise_sigma(corrected) / (2.0 * math.sqrt(math.pi) * sigma_seed)
    # Every full-frame array is dropped once used: an 8192^2 frame holds 268 MB per
    # float32 image.
    del corrected
    dynamic = max(depth * noise, _MIN_SEED_DYNAMIC)
    inside = np.ones((ny, nx), dtype=bool) if mask is None else mask
    flat_inside = np.ascontiguousarray(inside).reshape(-1).view(np.uint8)
    seeds = _seeds(smooth, inside, sigma_seed, dynamic)
    del smooth
    markers = np.zeros(ny * nx, dtype=np.int32)
    markers[seeds] = np.arange(1, seeds.size + 1, dtype=np.int32)
    outside_label = 0
    if detect_outside:
        far = _far_from_lines(ridge, d_px) & inside
        if far.any():
            outside_label = seeds.size + 1
            flat_far = far.reshape(-1)
            markers[flat_far] = outside_label
    ridge_levels = _quantised(ridge, inside, np.uint16)[0]
    if not outside_label:
        del ridge
    labels = _flood(ridge_levels, markers, flat_inside, ny, nx)
    # Small regions: drop their seeds and flood again.
    areas = np.bincount(labels, minlength=seeds.size + 2)
    limit = np.full(areas.size, min_area_px)
    grid = labels.reshape(ny, nx)
    on_border = np.unique(np.concatenate([grid[0], grid[-1], grid[:, 0], grid[:, -1]]))
    limit[on_border] *= _BORDER_AREA_FACTOR
    small = areas < limit
    small[0] = False
    if outside_label:
        small[outside_label] = False
    if small[markers].any():
        markers[small[markers]] = 0
        del labels, grid
        labels = _flood(ridge_levels, markers, flat_inside, ny, nx)
    del markers, ridge_levels
    if outside_label:
        labels = _absorb_weakly_bounded(labels.reshape(ny, nx), ridge, outside_label)
        labels[labels == outside_label] = 0
    return _raster_order(labels.reshape(-1)).reshape(ny, nx)


def _absorb_weakly_bounded(labels, ridge, outside_label):
    """Merge into the outside every region whose boundary with it has no membrane line.

    A cell meets the medium along its outer membrane, where the ridge image is
    high; a basin of the medium's noise meets the outside region at noise
    level. Regions whose mean ridge level along the shared boundary is below
    0.15 of the membrane contrast join the outside, repeatedly (basins behind
    basins).
    """
    labels = labels.copy()
    top = int(labels.max()) + 1
    for _ in range(100):
        pairs = []
        for a, b, va, vb in (
            (labels[:, :-1], labels[:, 1:], ridge[:, :-1], ridge[:, 1:]),
            (labels[:-1, :], labels[1:, :], ridge[:-1, :], ridge[1:, :]),
        ):
            meet = (a != b) & ((a == outside_label) | (b == outside_label))
            other = np.where(a[meet] == outside_label, b[meet], a[meet])
            pairs.append((other, np.maximum(va[meet], vb[meet])))
        other = np.concatenate([o for o, _ in pairs]).astype(np.int64)
        level = np.concatenate([v for _, v in pairs])
        count = np.bincount(other, minlength=top)
        total = np.bincount(other, weights=level, minlength=top)
        weak = (count > 0) & (total < _ABSORB_LEVEL * count)
        weak[0] = False
        if not weak.any():
            break
        labels[weak[labels]] = outside_label
    return labels.reshape(-1)


# ------------------------------------------------------------------ image processing
def _blur(image, sigma):
    if sigma <= 0:
        return image
    return cv2.GaussianBlur(image, (0, 0), sigmaX=sigma, sigmaY=sigma,
                            borderType=cv2.BORDER_REFLECT)


def _background_corrected(frame, d_px):
    """Frame minus its background: a grey opening by a square of side d/2, blurred by d/2."""
    side = max(3, 2 * int(round(_BACKGROUND_SIZE * d_px / 2.0)) + 1)
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (side, side))
    background = cv2.morphologyEx(frame, cv2.MORPH_OPEN, kernel, borderType=cv2.BORDER_REFLECT)
    blurred = _blur(background, _BACKGROUND_SIZE * d_px)
    del background
    return np.subtract(frame, blurred, out=blurred)


def _subsample(values, mask):
    """At most ~1e6 values of an image (inside ``mask``) for robust statistics."""
    stride = max(1, int(math.sqrt(values.size / 1.0e6)))
    sub = values[::stride, ::stride]
    if mask is not None:
        sub = sub[mask[::stride, ::stride]]
        if sub.size == 0:
            sub = values[mask]
    return sub.reshape(-1)


def _normalised(corrected, mask):
    """Scale to median 0 and 99.5th percentile 1 (inside ``mask``); None without contrast."""
    sample = _subsample(corrected, mask)
    if sample.size == 0:
        return None
    low, high = np.percentile(sample, [50.0, 99.5])
    if not high > low:
        high = float(sample.max())
        if not high > low:
            return None
    # In place: ``corrected`` is the caller's temporary.
    corrected -= np.float32(low)
    corrected *= np.float32(1.0 / (high - low))
    return corrected


def _noise_sigma(image):
    """Pixel noise standard deviation from the median absolute Laplacian (Immerkaer 1996)."""
    kernel = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], dtype=np.float32)
    response = cv2.filter2D(image, -1, kernel, borderType=cv2.BORDER_REFLECT)
    # The kernel has norm 6; the median of |N(0, 1)| is 0.6745.
    return float(np.median(np.abs(_subsample(response, None)))) / (0.6745 * 6.0)


def _line_sigma(image, d_px):
    """Standard deviation [px] of the lines' profile by ridge scale selection (gamma = 3/4)."""
    ny, nx = image.shape
    r0 = max(0, (ny - _LINE_CROP_PX) // 2)
    c0 = max(0, (nx - _LINE_CROP_PX) // 2)
    crop = np.ascontiguousarray(image[r0:r0 + _LINE_CROP_PX, c0:c0 + _LINE_CROP_PX])
    low, frac = _LINE_SIGMA_RANGE_PX
    sigmas = np.geomspace(low, max(1.2 * low, frac * d_px), _LINE_SIGMA_STEPS)
    strengths = []
    for s in sigmas:
        g = _blur(crop, float(s))
        gxx = cv2.Sobel(g, cv2.CV_32F, 2, 0, ksize=3, borderType=cv2.BORDER_REFLECT)
        gyy = cv2.Sobel(g, cv2.CV_32F, 0, 2, ksize=3, borderType=cv2.BORDER_REFLECT)
        gxy = cv2.Sobel(g, cv2.CV_32F, 1, 1, ksize=3, borderType=cv2.BORDER_REFLECT)
        # Sobel's 3x3 second derivatives carry a factor 4 (gxy: 4 as well).
        half_trace = 0.125 * (gxx + gyy)
        radius = np.sqrt((0.125 * (gxx - gyy)) ** 2 + (0.25 * gxy) ** 2)
        lam_min = half_trace - radius
        strengths.append(float(np.percentile(s**1.5 * np.maximum(-lam_min, 0.0), 95.0)))
    return float(sigmas[int(np.argmax(strengths))])


def _far_from_lines(ridge, d_px):
    """Large areas farther than ``d`` from any membrane line (ridge above 0.3 of the contrast).

    Only connected areas of at least two expected cell areas count, so that a
    cell with faint boundaries in a confluent tissue is not taken for medium.
    """
    not_line = (ridge <= _OUTSIDE_LINE_LEVEL).astype(np.uint8)
    distance = cv2.distanceTransform(not_line, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    far = (distance > _OUTSIDE_DISTANCE * d_px).astype(np.uint8)
    n, components, stats, _ = cv2.connectedComponentsWithStats(far, connectivity=8)
    big = stats[:, cv2.CC_STAT_AREA] >= _OUTSIDE_MIN_CELLS * math.pi * d_px * d_px / 4.0
    big[0] = False
    return big[components]


def _seeds(smooth, inside, sigma_seed, dynamic):
    """Flat pixel indices of the seeds: minima of ``smooth`` with at least this dynamic.

    Blurred by ``sigma_seed`` px, the image is searched on every ``k``-th pixel,
    ``k = floor(sigma_seed / 1.5)`` (>= 1), which moves a seed by less than
    ``k`` px inside its cell.
    """
    ny, nx = smooth.shape
    k = max(1, int(sigma_seed / 1.5))
    coarse = np.ascontiguousarray(smooth[::k, ::k])
    coarse_inside = np.ascontiguousarray(inside[::k, ::k])
    levels, step = _quantised(coarse, coarse_inside)
    found = _dynamic_minima(levels, coarse_inside.reshape(-1).view(np.uint8), *coarse.shape,
                            max(1, int(math.ceil(dynamic / step))))
    rows, cols = np.divmod(found, coarse.shape[1])
    return rows * k * nx + cols * k


def _quantised(image, inside, dtype=np.int32):
    """``image`` mapped to integer levels 0..65535 (flattened ``dtype``) and the level step.

    ``np.uint16`` holds every level in half the memory of the default int32.
    """
    values = image[inside] if not inside.all() else image
    low, high = float(values.min()), float(values.max())
    if not high > low:
        return np.zeros(image.size, dtype=dtype), 1.0
    step = (high - low) / (_LEVELS - 1)
    scaled = np.subtract(image, low, dtype=image.dtype)
    scaled *= 1.0 / step
    np.clip(scaled, 0, _LEVELS - 1, out=scaled)
    return scaled.astype(dtype).reshape(-1), step


# ---------------------------------------------------------------------- numba kernels
@njit(cache=True, inline="always")
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


def _dynamic_minima(levels, inside, ny, nx, dynamic):
    """Pixel indices of the minima of ``levels`` whose dynamic is at least ``dynamic``.

    Pixels (8-connected, ``inside`` only) are merged in increasing level into
    components (union-find); when two components meet at level ``v``, the one
    with the higher minimum ``m`` ends, and its minimum is a seed if
    ``v - m >= dynamic``. The deepest minimum of every connected region of
    ``inside`` is a seed. These are the regional minima the h-minima
    transform keeps for ``h = dynamic``.
    """
    # Pixel indices as int32 below 2^31 pixels: half the memory, and the union-find's
    # random accesses miss the cache less on large frames.
    n = ny * nx
    index = np.int32 if n < 2**31 else np.int64
    order = np.empty(int(np.count_nonzero(inside)), dtype=index)
    parent = np.full(n, -1, dtype=index)
    lowest = np.empty(n, dtype=index)
    return _merge_minima(levels, inside, ny, nx, dynamic, order, parent, lowest)


@njit(cache=True)
def _merge_minima(levels, inside, ny, nx, dynamic, order, parent, lowest):
    """:func:`_dynamic_minima` with its work arrays given: ``order (n_inside,)``,
    ``parent (n,)`` all -1 and ``lowest (n,)``."""
    n = ny * nx
    counts = np.zeros(_LEVELS + 1, dtype=np.int64)
    for i in range(n):
        if inside[i]:
            counts[levels[i] + 1] += 1
    for k in range(1, _LEVELS + 1):
        counts[k] += counts[k - 1]
    fill = counts[:_LEVELS].copy()
    for i in range(n):
        if inside[i]:
            order[fill[levels[i]]] = i
            fill[levels[i]] += 1
    is_seed = np.zeros(n, dtype=np.uint8)
    for k in range(order.size):
        p = order[k]
        parent[p] = p
        lowest[p] = p
        root = p
        v = levels[p]
        r = p // nx
        c = p - r * nx
        for dr in range(-1, 2):
            rr = r + dr
            if rr < 0 or rr >= ny:
                continue
            for dc in range(-1, 2):
                cc = c + dc
                if (dr == 0 and dc == 0) or cc < 0 or cc >= nx:
                    continue
                q = rr * nx + cc
                if parent[q] < 0:
                    continue
                a = _find(parent, q)
                if a == root:
                    continue
                la, lb = lowest[a], lowest[root]
                if levels[la] < levels[lb] or (levels[la] == levels[lb] and la < lb):
                    old, young = a, root
                else:
                    old, young = root, a
                if v - levels[lowest[young]] >= dynamic:
                    is_seed[lowest[young]] = 1
                parent[young] = old
                root = old
    for k in range(order.size):
        p = order[k]
        if parent[p] == p:
            is_seed[lowest[p]] = 1
    return np.flatnonzero(is_seed)


def _flood(levels, markers, inside, ny, nx):
    """Seeded watershed without lines: priority flood with a bucket queue (FIFO per level).

    A pixel takes the label of the first labelled 4-neighbour to reach it and
    enters the queue at ``max(its level, current level)``; pixels with
    ``inside == 0`` stay 0, as do regions without a marker.
    """
    # The queue's links are pixel indices: int32 below 2^31 pixels (half the memory).
    nxt = np.full(ny * nx, -1, dtype=np.int32 if ny * nx < 2**31 else np.int64)
    return _flood_queue(levels, markers, inside, ny, nx, nxt)


@njit(cache=True)
def _flood_queue(levels, markers, inside, ny, nx, nxt):
    """:func:`_flood` with the queue's links ``nxt`` (n,), all -1, given."""
    n = ny * nx
    head = np.full(_LEVELS, -1, dtype=np.int64)
    tail = np.full(_LEVELS, -1, dtype=np.int64)
    out = np.zeros(n, dtype=np.int32)
    lowest = _LEVELS
    for i in range(n):
        if markers[i] > 0 and inside[i]:
            out[i] = markers[i]
            lv = np.int64(levels[i])
            if tail[lv] < 0:
                head[lv] = i
            else:
                nxt[tail[lv]] = i
            tail[lv] = i
            lowest = min(lowest, lv)
    cur = lowest
    while cur < _LEVELS:
        p = head[cur]
        if p < 0:
            cur += 1
            continue
        head[cur] = nxt[p]
        if head[cur] < 0:
            tail[cur] = -1
        r = p // nx
        c = p - r * nx
        for k in range(4):
            if k == 0:
                if r == 0:
                    continue
                q = p - nx
            elif k == 1:
                if r == ny - 1:
                    continue
                q = p + nx
            elif k == 2:
                if c == 0:
                    continue
                q = p - 1
            else:
                if c == nx - 1:
                    continue
                q = p + 1
            if out[q] != 0 or not inside[q]:
                continue
            out[q] = out[p]
            lv = max(np.int64(levels[q]), cur)
            nxt[q] = -1
            if tail[lv] < 0:
                head[lv] = q
            else:
                nxt[tail[lv]] = q
            tail[lv] = q
    return out


@njit(cache=True)
def _raster_order(labels):
    """Relabel 1..n in raster order of each label's first pixel; 0 stays 0."""
    top = 0
    for i in range(labels.size):
        top = max(top, labels[i])
    new = np.zeros(top + 1, dtype=np.int32)
    count = 0
    out = np.empty_like(labels)
    for i in range(labels.size):
        lab = labels[i]
        if lab == 0:
            out[i] = 0
            continue
        if new[lab] == 0:
            count += 1
            new[lab] = count
        out[i] = new[lab]
    return out


# ------------------------------------------------------------- labels from labels
def relabel(labels):
    """Relabel an instance label image to consecutive ``1..n``, keeping the original ids.

    Parameters
    ----------
    labels : (ny, nx) or (n_frames, ny, nx) array_like of int (or float holding integers)
        0 = background, any other value an instance; ids need not be
        consecutive. A stack is relabelled with one map for all frames.

    Returns
    -------
    labels : ndarray of uint16 (uint32 above 65 535 cells), the input's shape
        Label ``k`` is the ``k``-th smallest nonzero id of the input.
    original_ids : (n,) ndarray of int64
        The input id of label ``k`` at index ``k - 1``.

    Raises
    ------
    InputError
        Not 2-D or 3-D, empty, not integer-valued, or negative ids.

    Examples
    --------
    >>> new, ids = relabel(np.array([[0, 7], [30, 7]]))
    >>> new.tolist(), ids.tolist()
    ([[0, 1], [2, 1]], [7, 30])
    """
    arr = _integer_labels(np.asarray(labels), "labels")
    ids, inverse = np.unique(arr, return_inverse=True)
    has_background = ids.size > 0 and ids[0] == 0
    new = inverse.reshape(arr.shape) + (0 if has_background else 1)
    original = ids[1:] if has_background else ids
    return new.astype(_label_dtype(original.size)), original.astype(np.int64)


def labels_from_boundaries(boundaries, *, max_gap=0, max_area=None, border_outside=False):
    """Confluent labels from a boundary image: a 1-px skeleton or a mask of thicker lines.

    Parameters
    ----------
    boundaries : (ny, nx) array_like of bool
        True on cell boundaries (including a colony's outline).
    max_gap : int
        Close gaps in the lines up to this many pixels first (a binary closing
        with a disk of radius ``ceil(max_gap / 2)``; it also fills cells
        narrower than about ``max_gap``). 0 for none.
    max_area : float, optional
        Components of the non-boundary pixels larger than this [px] are
        outside (0). Default: 5 times the median component area, which
        catches the medium around a colony but no cell of a confluent field.
    border_outside : bool
        Also treat every component touching the image border as outside
        (for images where the tissue does not reach the border but its
        surroundings are broken up by stray lines).

    Returns
    -------
    labels : (ny, nx) ndarray of uint16 (uint32 above 65 535 cells)
        Cells are the 4-connected components of the non-boundary pixels,
        numbered in raster order; components smaller than 5 % of the median
        area are taken as specks of the boundary. Boundary pixels then go to
        the nearest cell or outside region (Euclidean distance to its nearest
        pixel; ties as ``scipy.ndimage.distance_transform_edt`` breaks
        them), so neighbouring cells touch and a line ``w`` px wide is split
        down its middle. Outside is 0.

    Raises
    ------
    InputError
        Not 2-D, empty, ``max_gap`` not an integer >= 0, ``max_area`` not
        positive.

    Examples
    --------
    >>> b = np.zeros((5, 7), dtype=bool)
    >>> b[:, 3] = True
    >>> labels_from_boundaries(b, max_area=100)[0].tolist()
    [1, 1, 1, 1, 2, 2, 2]
    """
    arr = np.asarray(boundaries)
    if arr.ndim != 2 or arr.size == 0:
        raise InputError(
            f"boundaries must be a non-empty (ny, nx) boolean image; got shape {arr.shape}"
        )
    if not isinstance(max_gap, (int, np.integer)) or isinstance(max_gap, bool) or max_gap < 0:
        raise InputError(f"max_gap must be an integer >= 0 [px]; got {max_gap!r}")
    if max_area is not None:
        max_area = _checks.positive_float(max_area, "max_area", unit="px")
    if not isinstance(border_outside, (bool, np.bool_)):
        raise InputError(f"border_outside must be True or False; got {border_outside!r}")
    lines = arr.astype(bool)
    if max_gap > 0:
        lines = _closed(lines, int(math.ceil(max_gap / 2.0)))
    four = ndimage.generate_binary_structure(2, 1)
    components, n = ndimage.label(~lines, structure=four)
    if n == 0:
        return np.zeros(arr.shape, dtype=np.uint16)
    areas = np.bincount(components.reshape(-1), minlength=n + 1)
    median = float(np.median(areas[1:]))
    limit = _OUTSIDE_AREA_FACTOR * median if max_area is None else max_area
    outside = areas > limit
    if border_outside:
        edge = np.concatenate([components[0], components[-1], components[:, 0],
                               components[:, -1]])
        outside[edge] = True
    outside[0] = False
    speck = (areas < _SPECK_AREA_FRACTION * median) & ~outside
    speck[0] = True
    # One region for all the outside; specks join the boundary; then grow over it.
    region = np.arange(n + 1)
    region[outside] = n + 1
    region[speck] = 0
    grown = region[components]
    unassigned = grown == 0
    if unassigned.all():
        return np.zeros(arr.shape, dtype=np.uint16)
    if unassigned.any():
        _, (rows, cols) = ndimage.distance_transform_edt(unassigned, return_indices=True)
        grown = grown[rows, cols]
    grown[grown == n + 1] = 0
    flat = _raster_order(grown.reshape(-1).astype(np.int32))
    return flat.reshape(arr.shape).astype(_label_dtype(int(flat.max())))


def _closed(lines, radius):
    """Binary closing of a boolean image by a disk (gaps up to ~2 radius px bridged)."""
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    closed = cv2.morphologyEx(lines.astype(np.uint8), cv2.MORPH_CLOSE, disk,
                              borderType=cv2.BORDER_REPLICATE)
    return closed.astype(bool)


# ------------------------------------------------------------------------ input checks
def _image(image):
    """Frames (n_frames, ny, nx) float32 of a validated 2-D image or 3-D stack."""
    arr = np.asarray(image)
    if arr.ndim not in (2, 3) or arr.size == 0:
        raise InputError(
            f"image must be a non-empty (ny, nx) frame or (n_frames, ny, nx) stack; got shape "
            f"{arr.shape}; pass one channel of a multi-channel image"
        )
    if arr.ndim == 3 and arr.shape[-1] in (3, 4) and arr.shape[0] > 4:
        raise InputError(
            f"image has shape {arr.shape}, which looks like an RGB(A) image (ny, nx, channels); "
            "pass the membrane channel only (e.g. image[..., 1]), or a stack as "
            "(n_frames, ny, nx)"
        )
    if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.integer)
                                 or np.issubdtype(arr.dtype, np.floating)):
        raise InputError(f"image must hold real numbers (8/16-bit integers or float); got "
                         f"dtype {arr.dtype}")
    frames = arr.reshape((-1, *arr.shape[-2:])).astype(np.float32)
    if not np.isfinite(frames).all():
        raise InputError("image holds NaN or infinite values; replace them (e.g. with the "
                         "background level) before segmenting")
    if min(frames.shape[1:]) < 2:
        raise InputError(f"image frames must be at least 2 x 2 pixels; got {frames.shape[1:]}")
    return frames


def _tissue_mask(mask, shape):
    """List of (ny, nx) bool masks (one, or one per frame), or None."""
    if mask is None:
        return None
    arr = np.asarray(mask)
    n, ny, nx = shape
    if arr.shape == (ny, nx):
        masks = [arr]
    elif arr.shape == (n, ny, nx):
        masks = list(arr)
    else:
        raise InputError(f"tissue_mask must have the frame shape {(ny, nx)} (or the stack's "
                         f"{(n, ny, nx)}); got {arr.shape}")
    if arr.dtype != bool and not np.isin(np.unique(arr), (0, 1)).all():
        raise InputError("tissue_mask must be boolean (True inside the tissue) or 0/1; got "
                         f"values {np.unique(arr)[:5].tolist()}...")
    return [np.ascontiguousarray(m, dtype=bool) for m in masks]


def _integer_labels(arr, name):
    if arr.ndim not in (2, 3) or arr.size == 0:
        raise InputError(f"{name} must be a non-empty (ny, nx) label image or "
                         f"(n_frames, ny, nx) stack; got shape {arr.shape}")
    if arr.dtype == bool:
        arr = arr.astype(np.uint8)
    if np.issubdtype(arr.dtype, np.floating):
        if not (np.isfinite(arr).all() and (arr == np.round(arr)).all()):
            raise InputError(f"{name} is a float image with non-integer values, which is an "
                             "intensity image rather than labels; segment it with "
                             "tfminfer.segment.segment, or pass integer labels")
        arr = arr.astype(np.int64)
    elif not np.issubdtype(arr.dtype, np.integer):
        raise InputError(f"{name} must hold integer ids; got dtype {arr.dtype}")
    if arr.min() < 0:
        raise InputError(f"{name} has negative ids (min {int(arr.min())}); labels are 0 for "
                         "background and positive ids for cells")
    return arr


def _label_dtype(n):
    return np.uint32 if n > np.iinfo(np.uint16).max else np.uint16
