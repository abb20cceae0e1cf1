"""Cell polygons on pixel grids: the pixel convention and an exact rasteriser.

Everything here lives on one pixel grid, the convention of
:class:`tfminfer.grid.Grid` (``docs/conventions``): arrays are indexed
``(row, col)`` and pixel ``(row, col)`` has its centre at

    x = origin_x + (col + 0.5) * pixel_size,    y = origin_y + (row + 0.5) * pixel_size,

so ``y`` grows downward with the row index. :func:`pixel_to_physical` and
:func:`physical_to_pixel` are that conversion and its inverse, for callers
that have a pixel size rather than a grid.

:func:`label_image` rasterises the cell polygons of a
:class:`~tfminfer.network.CellNetwork` exactly: a pixel gets label
``cell index + 1`` when its centre lies inside the cell, 0 when it lies in no
cell. A centre exactly on an edge or a vertex goes to exactly one cell by the
half-open rule of scanline filling: to the cell that contains the point
``(x + e, y + e**2)`` for an infinitesimal ``e`` (the cell just to its right;
on a horizontal edge, the one just below in the image). The fill walks each
pixel row once: every edge's crossings with the row are computed once, sorted
along ``x``, and the pixels between two crossings take the cell on the ``+x``
side of the left one. Because the two cells that share an edge use the same
crossing, a confluent tissue has no gaps and no overlaps, whatever the
rounding. :func:`label_stack` does the same for a time-lapse on one fixed
grid, and :func:`cells_on_grid` for any regular grid of points, however coarse
(TFM elements).

Lengths (``pixel_size``, ``spacing``, ``origin``) are in the length unit of
the network (simulation units √a0 for SPV, µm for data).

>>> from tfminfer import spv
>>> from tfminfer.raster import label_image
>>> positions, box = spv.hexagonal_lattice(8, 8)
>>> net = spv.to_network(spv.from_positions(positions, box))
>>> labels = label_image(net, pixel_size=0.05)
>>> labels.shape, labels.dtype.name, int(labels.min()), int(labels.max())
((149, 172), 'uint16', 1, 64)
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit

from tfminfer import _checks
from tfminfer.errors import InputError
from tfminfer.grid import Grid
from tfminfer.network import CellNetwork, cell_areas, minimum_image

__all__ = [
    "MAX_PIXELS",
    "MIN_PIXELS_PER_DIAMETER",
    "cells_on_grid",
    "label_image",
    "label_stack",
    "physical_to_pixel",
    "pixel_to_physical",
]

#: Largest image (rows * cols) the rasteriser accepts, 2**28 pixels (512 MiB of uint16).
MAX_PIXELS = 2**28
#: Fewest pixels per mean cell diameter ``sqrt(4 mean_area / pi)`` that :func:`label_image`
#: accepts; coarser grids cannot resolve the cells.
MIN_PIXELS_PER_DIAMETER = 4.0
# Rounding excess tolerated when the box length is a whole number of pixels, in pixels.
_SHAPE_SLACK = 1e-9
_UINT16_MAX = float(np.iinfo(np.uint16).max)


# ------------------------------------------------------------------ pixel <-> physical
def pixel_to_physical(rows, cols, *, pixel_size, origin=(0.0, 0.0)):
    """Physical position of pixel centres (or fractional pixel positions).

    Parameters
    ----------
    rows, cols : array_like
        Row and column indices (may be fractional), broadcast together.
    pixel_size : float
        Side of a square pixel [length].
    origin : (2,) float
        Physical position ``(x, y)`` of the top-left corner of pixel (0, 0) [length].

    Returns
    -------
    x, y : ndarray
        ``x = origin_x + (cols + 0.5) * pixel_size``,
        ``y = origin_y + (rows + 0.5) * pixel_size`` [length]; ``y`` grows with the row.

    Examples
    --------
    >>> pixel_to_physical([0, 1], [0, 2], pixel_size=2.0)
    (array([1., 5.]), array([1., 3.]))
    """
    return Grid(_origin(origin), _pixel_size(pixel_size), (0, 0)).to_physical(rows, cols)


def physical_to_pixel(x, y, *, pixel_size, origin=(0.0, 0.0)):
    """Fractional pixel position of physical points; the inverse of :func:`pixel_to_physical`.

    Parameters
    ----------
    x, y : array_like
        Physical positions [length], broadcast together.
    pixel_size : float
        Side of a square pixel [length].
    origin : (2,) float
        Physical position ``(x, y)`` of the top-left corner of pixel (0, 0) [length].

    Returns
    -------
    rows, cols : ndarray of float
        ``rows = (y - origin_y) / pixel_size - 0.5``, likewise ``cols`` from ``x``.
        The pixel containing the point is ``np.rint(rows), np.rint(cols)``
        (``floor((y - origin_y) / pixel_size)``); integers are pixel centres.

    Examples
    --------
    >>> physical_to_pixel([1.0, 5.0], [3.0, 1.0], pixel_size=2.0)
    (array([1., 0.]), array([0., 2.]))
    """
    return Grid(_origin(origin), _pixel_size(pixel_size), (0, 0)).to_index(x, y)


# ----------------------------------------------------------------------- label images
def label_image(network, *, pixel_size, shape=None, origin=(0.0, 0.0)):
    """Exact label image of the cells of a network, rasterised at pixel centres.

    Parameters
    ----------
    network : CellNetwork
        The tissue; cell polygons counter-clockwise in (x, y), optionally periodic.
    pixel_size : float
        Side of a square pixel [length]. Must give at least
        :data:`MIN_PIXELS_PER_DIAMETER` (4) pixels per mean cell diameter
        ``sqrt(4 mean_area / pi)``.
    shape : (int, int), optional
        ``(ny, nx)`` = (rows, cols). Default: periodic network,
        ``ceil(L / pixel_size)`` per axis, which covers the box (a rounding
        excess below 1e-9 px is ignored, so ``L = m * pixel_size`` gives
        ``m``); open network, ``ceil((max cell-vertex coordinate - origin) /
        pixel_size)`` per axis, which covers the bounding box of the cells'
        vertices from ``origin``.
    origin : (2,) float
        Physical position ``(x, y)`` of the top-left corner of pixel (0, 0)
        [length]; see :func:`pixel_to_physical`.

    Returns
    -------
    labels : (ny, nx) ndarray of uint16, or uint32 for more than 65 535 cells
        ``c + 1`` where the pixel centre lies inside cell ``c``, else 0.

    Notes
    -----
    A centre exactly on an edge or vertex is given to the cell that contains
    ``(x + e, y + e**2)`` for an infinitesimal ``e``: the half-open rule of
    scanline filling (a cell owns its sides facing ``-x``, and its horizontal
    sides facing ``-y``). Each edge's crossing with a pixel row is computed
    once and shared by the cells on both sides, so in a confluent tissue
    every pixel centre inside the tissue gets exactly one cell, whatever the
    rounding. Crossings that meet at a vertex are ordered exactly even when
    rounding ties them; only two distinct vertices closer than rounding
    (~1e-15 relative) to each other and to a pixel row could be mis-ordered.
    For cells that are valid simple, non-overlapping polygons the result is
    the point-in-polygon test of every pixel centre; overlapping polygons are
    not detected.

    Periodic network: the box is ``[0, Lx) x [0, Ly)``, vertices are wrapped
    into it and cells that cross its sides wrap around. Pixels whose centre
    lies outside the box are 0: that is the last row/column when ``L`` is not
    a whole number of pixels (then the image is not exactly periodic), and
    every pixel outside the box for a ``shape``/``origin`` that reaches beyond
    it. Choose ``pixel_size = L / m`` for a seamless periodic image.

    The cost is one pass over the pixels plus one per (edge, row) crossing:
    about 0.15 s for 10 000 cells on a 1773 x 1773 grid (single thread, plus a
    one-time numba compile cached on disk).

    Raises
    ------
    InputError
        ``network`` is not a CellNetwork; ``pixel_size`` is not a positive
        number or gives fewer than 4 px per cell diameter; ``shape`` or
        ``origin`` is malformed; the image has more than :data:`MAX_PIXELS`
        pixels.
    """
    net = _network(network)
    h = _pixel_size(pixel_size)
    _check_resolution(net, h)
    ox, oy = _origin(origin)
    if shape is None:
        shape = _default_shape(net.box, net.vertices[net.cell_vertices], h, (ox, oy))
    else:
        shape = _shape(shape)
    return _rasterise(net, h, shape, (ox, oy))


def cells_on_grid(network, *, spacing, shape, origin=(0.0, 0.0)):
    """Index of the cell containing each point of a regular grid, ``-1`` for none.

    The same exact rasterisation as :func:`label_image` without its minimum
    resolution, for coarse grids such as TFM elements: point ``[iy, ix]`` is
    ``(origin_x + (ix + 0.5) spacing, origin_y + (iy + 0.5) spacing)``.

    Returns
    -------
    (ny, nx) ndarray of int64
    """
    net = _network(network)
    h = _pixel_size(spacing, "spacing")
    return _rasterise(net, h, _shape(shape), _origin(origin)).astype(np.int64) - 1


def label_stack(networks, *, pixel_size, shape=None, origin=(0.0, 0.0)):
    """Label images of a sequence of networks (a time-lapse) on one pixel grid.

    Parameters
    ----------
    networks : sequence of CellNetwork
        The frames, e.g. ``[spv.to_network(s) for s in states]``. Periodic
        networks must share one box.
    pixel_size : float
        Side of a square pixel [length]; checked against every frame as in
        :func:`label_image`.
    shape : (int, int), optional
        ``(ny, nx)``. Default: periodic, the box as in :func:`label_image`;
        open, the bounding box of the vertices of all frames from ``origin``.
    origin : (2,) float
        Physical position ``(x, y)`` of the top-left corner of pixel (0, 0) [length].

    Returns
    -------
    labels : (n_frames, ny, nx) ndarray of uint16 (uint32 when any frame has
        more than 65 535 cells)
        ``labels[k]`` is ``label_image(networks[k], ...)`` on the common grid.

    Raises
    ------
    InputError
        As :func:`label_image`; also for an empty sequence, a mix of periodic
        and open frames, or periodic frames with different boxes.
    """
    if isinstance(networks, CellNetwork) or not isinstance(networks, Sequence):
        raise InputError(
            "networks must be a sequence (list or tuple) of CellNetwork frames; got "
            f"{type(networks).__name__}; wrap a single network as [network] or use label_image"
        )
    if len(networks) == 0:
        raise InputError("networks is empty; pass at least one CellNetwork frame")
    nets = [_network(n, f"networks[{k}]") for k, n in enumerate(networks)]
    h = _pixel_size(pixel_size)
    ox, oy = _origin(origin)
    boxes = {n.box for n in nets}
    if len(boxes) > 1:
        raise InputError(
            "networks must all be open or all periodic with one box; got boxes "
            f"{sorted(map(str, boxes))}; rasterise frames with different boxes separately "
            "with label_image"
        )
    for n in nets:
        _check_resolution(n, h)
    if shape is None:
        vertices = np.concatenate([n.vertices[n.cell_vertices] for n in nets])
        shape = _default_shape(nets[0].box, vertices, h, (ox, oy))
    else:
        shape = _shape(shape)
    _check_size((len(nets), *shape))
    dtype = np.uint32 if max(n.n_cells for n in nets) > _UINT16_MAX else np.uint16
    out = np.empty((len(nets), *shape), dtype=dtype)
    for k, n in enumerate(nets):
        out[k] = _rasterise(n, h, shape, (ox, oy))
    return out


# ------------------------------------------------------------------- input checks
def _network(network, name="network"):
    if not isinstance(network, CellNetwork):
        raise InputError(
            f"{name} must be a tfminfer.network.CellNetwork; got {type(network).__name__}; "
            "build one with CellNetwork.from_polygons or spv.to_network"
        )
    return network


def _pixel_size(pixel_size, name="pixel_size"):
    return _checks.positive_float(pixel_size, name, unit="length per pixel")


def _origin(origin):
    return _checks.finite_pair(origin, "origin", unit="length")


def _shape(shape):
    try:
        s = tuple(shape)
    except TypeError:
        s = ()
    if len(s) != 2 or not all(
        isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n > 0 for n in s
    ):
        raise InputError(f"shape must be two positive integers (ny, nx); got {shape!r}")
    s = (int(s[0]), int(s[1]))
    _check_size(s)
    return s


def _check_size(shape):
    n = math.prod(shape)
    if n > MAX_PIXELS:
        raise InputError(
            f"the image would have shape {tuple(shape)} = {n} pixels, more than the "
            f"{MAX_PIXELS} (2**28) allowed; use a larger pixel_size or a smaller shape"
        )


def _check_resolution(net, h):
    if net.n_cells == 0:
        return
    mean_area = float(np.abs(cell_areas(net)).mean())
    diameter = math.sqrt(4.0 * mean_area / math.pi)
    per_diameter = diameter / h
    largest = diameter / MIN_PIXELS_PER_DIAMETER
    if per_diameter < MIN_PIXELS_PER_DIAMETER:
        raise InputError(
            f"pixel_size={h!r} gives {per_diameter:.3g} px per cell diameter (mean diameter "
            f"sqrt(4 mean_area / pi) = {diameter:.4g}); need at least "
            f"{MIN_PIXELS_PER_DIAMETER:g}: use pixel_size <= {largest:.4g}"
        )


def _default_shape(box, vertices, h, origin):
    """Default ``(ny, nx)``: the periodic box, or the vertices' extent from ``origin``."""
    if box is not None:
        counts = [math.ceil(L / h - _SHAPE_SLACK) for L in (box[1], box[0])]
    else:
        if len(vertices) == 0:
            raise InputError(
                "the network has no cells, so the image has no default extent; pass shape="
            )
        hi = vertices.max(axis=0)
        counts = [math.ceil((hi[1] - origin[1]) / h), math.ceil((hi[0] - origin[0]) / h)]
        if min(counts) < 1:
            raise InputError(
                f"all vertices lie above or left of origin={origin!r} (max x, y = "
                f"{hi.tolist()}), so the default image is empty; pass a smaller origin or shape="
            )
    shape = (int(counts[0]), int(counts[1]))
    _check_size(shape)
    return shape



# ------------------------------------------------------------------------ rasteriser
def _rasterise(net, h, shape, origin):
    """Label image of one validated network on a validated grid."""
    dtype = np.uint32 if net.n_cells > _UINT16_MAX else np.uint16
    if net.n_edges == 0:
        return np.zeros(shape, dtype=dtype)
    srce, trgt = net.edges[:, 0], net.edges[:, 1]
    if net.box is None:
        lx = ly = 0.0
        v = net.vertices
        shifts = np.zeros((net.n_edges, 2))
    else:
        lx, ly = net.box
        box = np.array([lx, ly])
        v = np.mod(net.vertices, box)
        v = np.where(v >= box, v - box, v)  # np.mod(-tiny, L) rounds to L
        # The edge ends at the image of trgt nearest srce: wrapped trgt + shifts * box.
        near = v[srce] + minimum_image(v[trgt] - v[srce], box)
        shifts = np.rint((near - v[trgt]) / box)
    a, b = v[srce], v[trgt]
    out = np.empty(shape, dtype=np.int32)
    _scanline(
        np.ascontiguousarray(a[:, 0]), np.ascontiguousarray(a[:, 1]),
        np.ascontiguousarray(b[:, 0]), np.ascontiguousarray(b[:, 1]),
        np.ascontiguousarray(shifts[:, 0]), np.ascontiguousarray(shifts[:, 1]),
        # Label on the +x side: the right cell when srce -> trgt runs towards +y, else the left.
        np.ascontiguousarray(net.edge_cells[:, 1] + 1),
        np.ascontiguousarray(net.edge_cells[:, 0] + 1),
        float(origin[0]), float(origin[1]), h, shape[0], shape[1], net.box is not None,
        float(lx), float(ly), out,
    )
    return out.astype(dtype)


@njit(cache=True, inline="always")
def _row_y(r, oy, h):
    """Physical y of the centre of pixel row ``r`` (the one formula, as pixel_to_physical)."""
    return oy + (r + 0.5) * h


@njit(cache=True)
def _row_range(ylo, yhi, oy, h, ny, periodic, ly):
    """Rows ``[r0, r1)`` whose centre y satisfies ``ylo <= y < yhi`` (and ``0 <= y < ly``)."""
    r0 = math.ceil((ylo - oy) / h - 0.5)
    r0 = min(max(r0, 0), ny)
    while r0 > 0 and _row_y(r0 - 1, oy, h) >= ylo:
        r0 -= 1
    while r0 < ny and _row_y(r0, oy, h) < ylo:
        r0 += 1
    r1 = math.ceil((yhi - oy) / h - 0.5)
    r1 = min(max(r1, r0), ny)
    while r1 > r0 and _row_y(r1 - 1, oy, h) >= yhi:
        r1 -= 1
    while r1 < ny and _row_y(r1, oy, h) < yhi:
        r1 += 1
    if periodic:
        while r0 < r1 and _row_y(r0, oy, h) < 0.0:
            r0 += 1
        while r1 > r0 and _row_y(r1 - 1, oy, h) >= ly:
            r1 -= 1
    return r0, r1


@njit(cache=True)
def _scanline(
    ax, ay, bx, by, sbx, sby, plus_x_up, plus_x_down, ox, oy, h, ny, nx, periodic, lx, ly, out
):
    """Fill ``out (ny, nx)`` with the label (cell + 1, 0 outside) of every pixel centre.

    Edge ``e`` runs from ``(ax, ay)`` to ``(bx + sbx * lx, by + sby * ly)``
    (``sbx, sby`` integer periodic shifts, 0 if open); ``plus_x_up[e]`` /
    ``plus_x_down[e]`` is the label on its ``+x`` side when it runs towards
    ``+y`` / ``-y``. An edge crosses row ``y`` when ``ylo <= y < yhi``. The
    crossing's ``x`` is computed from the endpoint nearer in ``y``, in that
    vertex's own (wrapped) coordinates, as ``x_v + t`` with ``t = (y - y_v) *
    dx/dy``; crossings are sorted by ``(x, t, dx/dy)``, which orders the edges
    meeting at a vertex exactly as the half-open rule does even when rounding
    ties their ``x``. Pixel ``(r, c)`` takes the label of the last crossing
    with ``x <= x_c`` (periodic: of the row's last crossing when there is
    none; open: 0).
    """
    n_edges = ax.size
    n_images = 3 if periodic else 1
    counts = np.zeros(ny + 1, dtype=np.int64)
    # Pass 1: crossings per row.
    for e in range(n_edges):
        for k in range(n_images):
            ky = k - 1 if periodic else 0
            ya = ay[e] + ky * ly
            yb = by[e] + (sby[e] + ky) * ly
            if ya == yb:
                continue
            r0, r1 = _row_range(min(ya, yb), max(ya, yb), oy, h, ny, periodic, ly)
            for r in range(r0, r1):
                counts[r + 1] += 1
    starts = np.cumsum(counts)
    xs = np.empty(starts[ny])
    ts = np.empty(starts[ny])
    slopes = np.empty(starts[ny])
    labs = np.empty(starts[ny], dtype=np.int64)
    fill = starts[:ny].copy()
    # Pass 2: the crossings themselves.
    for e in range(n_edges):
        bxs = bx[e] + sbx[e] * lx
        for k in range(n_images):
            ky = k - 1 if periodic else 0
            ya = ay[e] + ky * ly
            yb = by[e] + (sby[e] + ky) * ly
            if ya == yb:
                continue
            slope = (bxs - ax[e]) / (yb - ya)
            lab = plus_x_up[e] if yb > ya else plus_x_down[e]
            ylo, yhi = min(ya, yb), max(ya, yb)
            r0, r1 = _row_range(ylo, yhi, oy, h, ny, periodic, ly)
            for r in range(r0, r1):
                y = _row_y(r, oy, h)
                # Base at the endpoint nearer in y (lower one on a tie).
                if (y - ylo) <= (yhi - y):
                    base_low = True
                else:
                    base_low = False
                if base_low == (ya < yb):
                    t = (y - ya) * slope
                    x = ax[e] + t
                else:
                    t = (y - yb) * slope
                    x = bx[e] + t
                if periodic:
                    if x < 0.0:
                        x += lx
                    if x >= lx:
                        x -= lx
                i = fill[r]
                fill[r] += 1
                xs[i] = x
                ts[i] = t
                slopes[i] = slope
                labs[i] = lab
    # Pass 3: sort each row's crossings and paint.
    for r in range(ny):
        s0, s1 = starts[r], starts[r + 1]
        # Insertion sort: rows hold a few dozen crossings.
        for i in range(s0 + 1, s1):
            xi, ti, si, li = xs[i], ts[i], slopes[i], labs[i]
            j = i - 1
            while j >= s0 and (
                xs[j] > xi
                or (xs[j] == xi and (ts[j] > ti or (ts[j] == ti and slopes[j] > si)))
            ):
                xs[j + 1], ts[j + 1], slopes[j + 1], labs[j + 1] = xs[j], ts[j], slopes[j], labs[j]
                j -= 1
            xs[j + 1], ts[j + 1], slopes[j + 1], labs[j + 1] = xi, ti, si, li
        y = _row_y(r, oy, h)
        row_in_box = (not periodic) or (0.0 <= y < ly)
        current = 0
        if periodic and s1 > s0:
            current = labs[s1 - 1]
        j = s0
        for c in range(nx):
            x = ox + (c + 0.5) * h
            while j < s1 and xs[j] <= x:
                current = labs[j]
                j += 1
            if not row_in_box or (periodic and not (0.0 <= x < lx)):
                out[r, c] = 0
            else:
                out[r, c] = current
