"""Label image -> CellNetwork: vertices where three or more regions meet, edges between.

:func:`extract_network` turns a label image (``0`` = no cell / medium, any
other integer = one cell) into a :class:`~tfminfer.network.CellNetwork` in
physical units, with the outside of every outer edge typed in
``network.edge_outside`` (medium next to label 0, unknown along the image
border), and an :class:`ExtractionReport` of the repaired label image, the
pixel areas and every repair made on the way. Edges are straight chords, or
with ``fit_arcs=True`` circular arcs fitted to their traced boundaries
(``network.edge_curvatures``). Vertices are found on pixel corners:
corner ``(r, c)`` is at ``(x, y) = (c, r) * pixel_size``, so pixel centres are
at ``(col + 0.5, row + 0.5) * pixel_size`` (``docs/conventions``; y grows
downward); with ``subpixel=True`` the junctions then move to where the traced
boundaries of their edges meet, a fraction of a pixel from the truth.

``docs/extract.md`` describes the algorithm step by step (gap closing, tiny
and split cells, tracing, holes, vertices, polygons, merging, validation and
its repairs), the outside edges, periodic images, the sub-pixel junctions, the
arc fits, the area accuracy and the cost. The work is done by private modules
named for their concept: :mod:`tfminfer._crack_trace` (boundary loops along
pixel sides), :mod:`tfminfer._label_repairs` (changes to the labels),
:mod:`tfminfer._cell_polygons` (polygons from the loops),
:mod:`tfminfer._junctions` (junctions fitted to the traced boundaries) and
:mod:`tfminfer._arc_fit` (arcs through the vertices of each edge).

>>> import numpy as np
>>> labels = np.kron([[1, 2], [3, 3]], np.ones((4, 4), dtype=int))  # 8 x 8 pixels
>>> net, report = extract_network(labels, pixel_size=0.5)
>>> net.n_cells, net.n_vertices, net.n_edges
(3, 8, 10)
>>> net.vertices[net.cell_vertices[:4]].tolist()  # cell 1: positive signed area in (x, y)
[[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]
>>> net.cell_ids.tolist(), net.boundary.tolist()
([1, 2, 3], [True, True, True])
>>> int(report.border_edges.sum()), bool(net.medium_edges.any()), report.pixel_areas.tolist()
(7, False, [16, 16, 32])
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from tfminfer import _checks
from tfminfer._arc_fit import accept_arcs, accept_ridge_arcs, stretch_points
from tfminfer._cell_polygons import PendingRepairs, build_polygons
from tfminfer._cell_polygons import outline_tolerance as default_outline_tolerance
from tfminfer._crack_trace import BORDER, trace_loops
from tfminfer._junctions import refine_junctions
from tfminfer._label_repairs import (
    apply_merges,
    fill_holes,
    medium_holes,
    merge_tiny_and_split,
)
from tfminfer._label_repairs import close_gaps as close_label_gaps
from tfminfer._ridge import junction_gap, ridge_points
from tfminfer.arcs import fit_arcs
from tfminfer.errors import InputError
from tfminfer.network import CellNetwork, Outside, cell_areas, minimum_image

__all__ = ["DEFAULT_AREA_TOLERANCE", "DEFAULT_MERGE_DISTANCE", "DEFAULT_MIN_PIECE_PIXELS",
           "ExtractionReport", "extract_network"]

#: Default ``merge_distance`` [px]: sides shorter than this are contracted to one vertex.
DEFAULT_MERGE_DISTANCE = 2.0
#: Default ``min_piece_pixels`` (a pixel count): smaller pieces are merged into a neighbour.
DEFAULT_MIN_PIECE_PIXELS = 10
#: Default ``area_tolerance``: cells whose area (arcs included) differs from their pixel
#: count by more than this fraction are flagged ``misshapen``.
DEFAULT_AREA_TOLERANCE = 0.25
# Label-level repairs (hole filling, degenerate or invalid cells) redo the tracing; a
# pathological image that still needs repairs after this many passes is an error.
_MAX_PASSES = 20
_BORDERS = ("unknown", "medium")
# Pixels counted at once by _compact (bounds its int64 work array to 32 MB).
_COUNT_CHUNK = 1 << 22


@dataclass(frozen=True, eq=False)
class ExtractionReport:
    """What :func:`extract_network` saw and changed, alongside the network it returns.

    Attributes
    ----------
    labels : (ny, nx) ndarray of int32
        The repaired label image: cell index + 1, 0 = medium, as
        :func:`tfminfer.raster.label_image` numbers cells (row ``c`` of a cell
        table is label ``c + 1``).
    pixel_areas : (C,) ndarray of int64
        Pixels of each cell in ``labels`` [px].
    border_cells : (C,) ndarray of bool
        Cells with a pixel on the image border (all False for a periodic
        image): cut by the field of view when ``border="unknown"``.
    border_edges : (E,) ndarray of bool
        Outer edges along the image border. With ``border="unknown"`` they are
        exactly the ``UNKNOWN`` edges of ``network.edge_outside``; with
        ``border="medium"`` they are ``MEDIUM`` there, and this flag is what
        still tells them from the edges next to label 0.
    vertex_added : (V,) ndarray of bool
        Vertices added on a boundary stretch (``outline_tolerance``,
        degenerate cells, repairs; degree 2) rather than found at a junction.
    repairs : dict
        The options and everything changed, as plain ints, floats, strings,
        None and lists of dicts (JSON-serialisable); keys in
        ``docs/extract.md`` ("The report").
    edge_fit_residuals : (E,) ndarray of float, or None
        With ``fit_arcs=True``: RMS distance [length] of each edge's traced
        boundary points (the midpoints of its pixel sides) to its fitted arc,
        or to its chord where it was kept straight. None without ``fit_arcs``.
    edge_points : (E,) ndarray of int64, or None
        With ``fit_arcs=True``: the number of traced points each edge was
        fitted to (its pixel sides). None without ``fit_arcs``.
    vertex_shift : (V, 2) ndarray of float
        How far each vertex was moved from its pixel corner by the sub-pixel
        junction refinement [length]: ``network.vertices - vertex_shift`` are
        the corners (modulo the box if periodic). Zero for vertices that kept
        their corner (degree-2 outline vertices, ill-conditioned junctions,
        ``subpixel=False``).
    area_mismatch : (C,) ndarray of float
        ``(A - pixel_areas) / pixel_areas`` per cell: the relative difference
        between the cell's area in the network (polygon with its arcs) and its
        pixel count.
    misshapen : (C,) ndarray of bool
        Cells with ``|area_mismatch| > area_tolerance``: their polygon does
        not represent the segmented cell (e.g. a cell on a curved colony edge
        drawn as a chord, a sliver).
    """

    labels: np.ndarray
    pixel_areas: np.ndarray
    border_cells: np.ndarray
    border_edges: np.ndarray
    vertex_added: np.ndarray
    repairs: dict
    vertex_shift: np.ndarray
    area_mismatch: np.ndarray
    misshapen: np.ndarray
    edge_fit_residuals: np.ndarray | None = None
    edge_points: np.ndarray | None = None


# ------------------------------------------------------------------------ public API
def extract_network(
    labels,
    *,
    pixel_size,
    length_unit="um",
    periodic=False,
    border="unknown",
    merge_distance=DEFAULT_MERGE_DISTANCE,
    min_piece_pixels=DEFAULT_MIN_PIECE_PIXELS,
    close_gaps=True,
    outline_tolerance=None,
    fit_arcs=False,
    subpixel=False,
    image=None,
    area_tolerance=DEFAULT_AREA_TOLERANCE,
) -> tuple[CellNetwork, ExtractionReport]:
    """The cell network of a 2-D label image, in physical units, and what was repaired.

    Parameters
    ----------
    labels : (ny, nx) array_like of int
        Label image: 0 = no cell (medium), any positive integer = one cell
        (ids need not be contiguous). Rows are ``y`` (downward), columns ``x``.
    pixel_size : float
        Side of a square pixel [length]; corner ``(r, c)`` of the pixel grid is
        at ``(x, y) = (c, r) * pixel_size``.
    length_unit : {"um", "sim"}
        Unit of ``pixel_size`` (µm, or simulation units), stored as the
        network's ``length_unit`` (:mod:`tfminfer.units`).
    periodic : bool
        The image is one period of a periodic tissue: the lattice wraps and
        the network gets ``box = (nx, ny) * pixel_size``. Every edge must be
        shorter than half the box (as for any periodic CellNetwork).
    border : {"unknown", "medium"}
        What lies beyond the image border of an open image: ``"unknown"``
        (the field of view cuts the tissue; border edges get
        ``Outside.UNKNOWN``) or ``"medium"`` (border edges get
        ``Outside.MEDIUM``, like the edges next to label 0). Ignored when
        ``periodic``.
    merge_distance : float
        Polygon sides shorter than this are contracted to one vertex [px];
        0 disables merging. The default 2 px merges digital four-fold
        junctions and staircase corners while keeping edges of 2 px and more.
    min_piece_pixels : float
        Pieces (4-connected parts of a label) with fewer pixels than this are
        merged into a neighbour; 0 keeps all. A pixel count, for digitisation
        fragments; the smallest plausible *cell* is ``segment(min_area=)``, an
        area in length².
    close_gaps : bool
        Close one- and two-pixel gaps between labels (``docs/extract.md``, step 1).
    outline_tolerance : float, optional
        How closely [px] the stretches next to the medium follow the traced
        outline, with extra vertices (degree 2, Douglas-Peucker), so that cells
        on a curved colony edge keep their area. None (default):
        ``DEFAULT_OUTLINE_TOLERANCE`` (1 px), or with ``fit_arcs`` none (the
        arcs follow the outline; extra vertices would cut them into pieces too
        flat to fit). Image-border stretches are straight and get none. For the
        straight junction-to-junction chords of earlier versions pass a
        tolerance larger than any stretch, e.g. ``1e9``. Cell-cell edges always
        join their two junctions.
    fit_arcs : bool
        False (default): every edge is the straight chord between its
        vertices. True: every edge (interior, medium and border) gets the
        circular arc through its two vertices that best fits its traced
        boundary, in ``network.edge_curvatures``, where the arc is clearly
        better than a straight line: a sagitta of 1 px or more, the RMS
        distance of the traced points lowered 1.3-fold against both the
        chord and their best straight line, 8 points or more, at most a
        semicircle. The others stay straight. ``report.edge_fit_residuals``
        and ``report.edge_points`` say how well each edge fits. The method,
        the criterion and the accuracy are in ``docs/extract.md`` ("Curved
        membranes (fit_arcs)"). The arcs end at the refined junctions.
    subpixel : bool
        True: every junction (a vertex where three or more cells, the medium
        or the border meet) is moved from its pixel corner to where the chords
        of its edges best fit their traced boundaries (all junctions at once;
        curved membranes straightened by their arcs first); vertices on the
        border of an open image move along it, image corners and degree-2
        outline vertices stay. Ill-conditioned junctions, moves beyond 2.5 px
        and moves that would make a cell invalid keep the corner.
        ``report.vertex_shift`` gives the moves. RMS distance to the true
        junctions at 20 px per cell diameter: 0.47 -> 0.23 px on exact label
        images, 0.81 -> 0.36 px on segmented membrane images
        (``docs/extract.md``, "Sub-pixel junctions"). False (default): every
        vertex on its pixel corner, as before; the downstream inferences have
        not all been re-validated with refined junctions (same section).
    image : (ny, nx) array_like of float, optional
        With ``subpixel=True``: the membrane (boundary) image the labels were
        segmented from, on the same pixel grid, membranes bright. Before the
        junction fit, every traced point of an edge (except those along the
        image border) is moved along the edge's normal onto the centre of
        the image's intensity ridge (:mod:`tfminfer._ridge`); points without
        a clear ridge within 1.5 px are left out of the fit. RMS distance to
        the true junctions at 20 px per cell diameter on segmented synthetic
        membrane images drawn at the exact edges: 0.36 px from the labels,
        0.18 px with the image (``docs/extract.md``, "Junctions from the
        membrane image"). None (default): the traced label boundaries alone.
    area_tolerance : float
        Cells whose area (with arcs) differs from their pixel count by more
        than this fraction of it are flagged in ``report.misshapen``
        (``report.area_mismatch`` holds the relative differences). >= 0.

    Returns
    -------
    network : CellNetwork
        Cells ordered by ``cell_ids`` (the labels; split-off pieces get new ids
        above the largest label), polygons counter-clockwise in (x, y),
        ``-1`` for the outside, ``edge_outside`` = ``MEDIUM`` next to label 0
        and ``UNKNOWN`` along the image border (``MEDIUM`` with
        ``border="medium"``), so that :func:`tfminfer.inference.infer` reads
        it with ``outside=None``. ``metadata`` is ``{"source":
        "extract_network"}``. ``edge_curvatures`` are 0 unless ``fit_arcs``;
        then positive where the edge bulges into its right cell
        (``edge_cells[:, 1]``), as ``docs/conventions`` defines them.
    report : ExtractionReport
        The repaired label image, pixel areas, border cells and edges, added
        vertices and every repair.

    Notes
    -----
    The steps, the repairs and their report, the area accuracy and the cost
    are in ``docs/extract.md``. In short: a polygon's area differs from its
    pixel count by at most 0.5 px² per boundary pixel side without vertex
    merging and 0.75 with the default merging (straight cell edges); a
    2048 x 2048 image of 5 000 cells takes about 0.5-1 s on one core after a
    one-time numba compilation of the tracer, cached on disk, and the arc fits
    add about 0.06 s.

    Raises
    ------
    InputError
        ``labels`` is not a 2-D integer array, has negative values or no cell
        (also after removing tiny pieces); ``pixel_size`` is not a positive
        number; another option is malformed; a periodic image has a cell that
        wraps around the box (touches its own image) or an edge longer than
        half the box; the repairs do not converge (a pathological image).

    Examples
    --------
    >>> from tfminfer import spv
    >>> from tfminfer.raster import label_image
    >>> state = spv.run(spv.init(36, spv.Params(), rng=3), spv.Params(v0=0), 50)
    >>> truth = spv.to_network(state)
    >>> labels = label_image(truth, pixel_size=0.05)
    >>> net, report = extract_network(labels, pixel_size=0.05, periodic=True,
    ...                               length_unit="sim")
    >>> net.n_cells, net.box, report.repairs["passes"]
    (36, (6.0, 6.0), 1)

    A disk of radius 20 px (label 5) between four cells: its four edges are arcs
    whose centre of curvature lies in the disk, so they bulge into the other cells.

    >>> import numpy as np
    >>> yy, xx = np.mgrid[0:80, 0:80] + 0.5                  # pixel centres
    >>> labels = 1 + (xx > 40) + 2 * (yy > 40)
    >>> labels[(xx - 40.3) ** 2 + (yy - 39.6) ** 2 < 20**2] = 5
    >>> net, report = extract_network(labels, pixel_size=1.0, fit_arcs=True)
    >>> kappa = net.edge_curvatures
    >>> np.round(1 / np.abs(kappa[kappa != 0]), 1).tolist()   # radii [px]
    [19.7, 18.9, 21.7, 20.2]
    >>> disk_left = net.edge_cells[kappa != 0, 0] == 4        # the disk is cell 4
    >>> bool((np.sign(kappa[kappa != 0]) == np.where(disk_left, 1, -1)).all())
    True
    """
    arr = _check_labels(labels)
    h = _checks.positive_float(pixel_size, "pixel_size", unit="length per pixel")
    periodic = _checks.flag(periodic, "periodic")
    close_gaps = _checks.flag(close_gaps, "close_gaps")
    fit_arcs = _checks.flag(fit_arcs, "fit_arcs")
    subpixel = _checks.flag(subpixel, "subpixel")
    image = _check_image(image, arr.shape, subpixel)
    area_tol = _checks.nonnegative_float(area_tolerance, "area_tolerance",
                                         unit="fraction of the pixel area")
    border = _checks.choice(border, "border", _BORDERS)
    merge_px = _checks.nonnegative_float(merge_distance, "merge_distance", unit="px")
    min_area = _checks.nonnegative_float(min_piece_pixels, "min_piece_pixels", unit="pixels")
    outline_px = None
    if outline_tolerance is not None:
        outline_px = _checks.nonnegative_float(outline_tolerance, "outline_tolerance", unit="px")
    outline_px = default_outline_tolerance(outline_px, fit_arcs=fit_arcs)
    if not isinstance(length_unit, str):
        raise InputError(f"length_unit must be a string such as 'um'; got {length_unit!r}")

    repairs = _new_repairs(arr.shape, h, length_unit, periodic, border, merge_px, min_area,
                           close_gaps, outline_px, fit_arcs)
    repairs.update(subpixel=subpixel, image=image is not None, area_tolerance=area_tol)
    lab, ids = _compact(arr)
    repairs["n_labels"] = int(ids.size)
    if close_gaps:
        lab, n_gap = close_label_gaps(lab, periodic)
        repairs["gap_pixels_closed"] = int(n_gap)
    lab, cell_ids = merge_tiny_and_split(lab, ids, min_area, periodic, repairs)
    if lab.max() == 0:
        raise InputError(
            f"labels hold no cell after removing pieces below "
            f"min_piece_pixels={min_piece_pixels!r}; lower min_piece_pixels"
        )

    pending = PendingRepairs()
    for npass in range(1, _MAX_PASSES + 1):
        repairs["passes"] = npass
        loops = trace_loops(lab, periodic)
        if fill_holes(lab, loops, cell_ids, periodic, repairs):
            continue
        built = build_polygons(lab, loops, cell_ids, periodic, merge_px, outline_px, repairs,
                               pending)
        if built is None:  # repairs to apply, then trace again
            if pending.merges:
                lab = apply_merges(lab, pending.merges)
                pending.merges = {}
            continue
        break
    else:
        raise InputError(
            f"could not extract a valid network after {_MAX_PASSES} repair passes; the label "
            "image has many degenerate cells: clean the segmentation (e.g. raise "
            "min_piece_pixels)"
        )
    return _network(built, loops, lab, cell_ids, h, periodic, border, length_unit, repairs,
                    image)


def _new_repairs(shape, h, length_unit, periodic, border, merge_px, min_area, close_gaps,
                 outline_px, fit_arcs):
    """The report's ``repairs`` dict: the options, and nothing changed yet."""
    return {
        "shape": [int(shape[0]), int(shape[1])],
        "pixel_size": h,
        "length_unit": length_unit,
        "periodic": periodic,
        "border": border,
        "merge_distance_px": merge_px,
        "min_piece_pixels": min_area,
        "close_gaps": close_gaps,
        "fit_arcs": fit_arcs,
        "n_labels": 0,
        "gap_pixels_closed": 0,
        "tiny_merged": [],
        "tiny_dropped": [],
        "split": [],
        "holes_filled": [],
        "degenerate_merged": [],
        "invalid_repaired": [],
        "parallel_edges_split": 0,
        "vertices_added": [],
        "outline_tolerance_px": outline_px,
        "outline_vertices": 0,
        "raw_vertices": 0,
        "vertices_merged": 0,
        "medium_holes": 0,
        "passes": 0,
        "curved_edges": 0,
        "junctions_refined": 0,
        "junctions_kept": 0,
        "ridge_points": 0,
        "ridge_rejected": 0,
        "ridge_fwhm_px": None,
        "ridge_arcs": 0,
        "misshapen_cells": 0,
    }


# ------------------------------------------------------------------------- checks
def _check_image(image, shape, subpixel):
    if image is None:
        return None
    if not subpixel:
        raise InputError(
            "image is used only by the sub-pixel junctions; pass subpixel=True with it, or "
            "leave image=None"
        )
    arr = np.asarray(image)
    if arr.shape != tuple(shape) or not (np.issubdtype(arr.dtype, np.integer)
                                         or np.issubdtype(arr.dtype, np.floating)):
        raise InputError(
            f"image must be the (ny, nx) = {tuple(shape)} membrane image the labels were "
            f"segmented from (real numbers, same pixel grid); got shape {arr.shape} dtype "
            f"{arr.dtype}: pass one frame of the boundary image"
        )
    # Kept in its own dtype: the ridge fit reads it once, into float64 spline coefficients
    # (a float64 copy here took 8 bytes per pixel, 0.5 GB on an 8192^2 frame).
    if arr.dtype in (np.float16, np.longdouble):  # types scipy.ndimage does not take
        arr = arr.astype(float)
    if np.issubdtype(arr.dtype, np.floating) and not np.isfinite(arr).all():
        raise InputError(
            f"image must be finite; got {int((~np.isfinite(arr)).sum())} NaN or infinite "
            "pixels: fill them (e.g. with the background level) before extracting"
        )
    return arr


def _check_labels(labels):
    arr = np.asarray(labels)
    if arr.ndim != 2 or arr.size == 0:
        raise InputError(
            f"labels must be a non-empty 2-D (ny, nx) label image; got shape {arr.shape}; "
            "pass one frame at a time"
        )
    if arr.dtype == bool or not np.issubdtype(arr.dtype, np.integer):
        raise InputError(
            f"labels must hold integers (0 = no cell, 1, 2, ... = cells); got dtype {arr.dtype}; "
            "convert a mask with skimage.measure.label or cast integral floats with astype(int)"
        )
    if np.issubdtype(arr.dtype, np.signedinteger) and arr.min() < 0:
        raise InputError(
            f"labels must be >= 0 (0 = no cell); got minimum {arr.min()}; "
            "map background to 0 before extracting"
        )
    if not arr.any():
        raise InputError(
            "labels hold no cell (all pixels are 0); need at least one positive label"
        )
    if arr.dtype == np.uint64 and int(arr.max()) > np.iinfo(np.int64).max:
        raise InputError(
            f"labels must fit in int64 (cell_ids are int64); got maximum {arr.max()}; "
            "renumber the labels"
        )
    return arr



def _compact(arr):
    """Labels as int32 ``0..n`` (0 kept) and the original label of each ``1..n``."""
    flat = arr.reshape(-1)
    top = int(flat.max())
    if top <= 2 * flat.size + 2**16:
        # Counted in chunks: an int64 copy of the labels took 8 bytes per pixel.
        counts = np.zeros(top + 1, dtype=np.int64)
        for lo in range(0, flat.size, _COUNT_CHUNK):
            counts += np.bincount(flat[lo:lo + _COUNT_CHUNK].astype(np.int64), minlength=top + 1)
        present = np.flatnonzero(counts)
        ids = present[present > 0].astype(np.int64)
        lut = np.zeros(top + 1, dtype=np.int32)
        lut[ids] = np.arange(1, ids.size + 1, dtype=np.int32)
        lab = lut[flat]
    else:
        uniq, inverse = np.unique(flat, return_inverse=True)
        has_zero = uniq[0] == 0
        ids = uniq[1:].astype(np.int64) if has_zero else uniq.astype(np.int64)
        lab = (inverse + (0 if has_zero else 1)).astype(np.int32)
    return np.ascontiguousarray(lab.reshape(arr.shape)), ids



# ------------------------------------------------------------------ the network
def _network(built, loops, lab, cell_ids, h, periodic, border, length_unit, repairs, image):
    """The CellNetwork of the polygons (ordered by cell id) and the report beside it.

    The traced ``loops`` give every edge its boundary points: for the sub-pixel
    junctions (``repairs["subpixel"]``, moved onto the ridges of ``image`` if given)
    and the arcs (``repairs["fit_arcs"]``).
    """
    ny, nx = lab.shape
    values = built.values
    order = np.argsort(cell_ids[values], kind="stable")
    sizes = np.diff(built.offsets)
    starts = built.offsets[:-1]
    idx = np.concatenate([np.arange(starts[k], starts[k] + sizes[k]) for k in order])
    corners = built.corners[idx]
    side_nb = built.side_nb[idx]
    offsets = np.concatenate([[0], np.cumsum(sizes[order])])
    values = values[order]
    box = (nx * h, ny * h) if periodic else None
    pixel_areas = np.bincount(lab.reshape(-1), minlength=int(lab.max()) + 1)[values]
    repairs["medium_holes"] = medium_holes(lab, periodic)
    side_outside = np.full(side_nb.shape, Outside.MEDIUM, dtype=np.int8)
    if border != "medium":
        side_outside[side_nb == BORDER] = Outside.UNKNOWN
    net = CellNetwork.from_polygons(
        built.vertices * h, offsets, corners, box=box, cell_ids=cell_ids[values],
        side_outside=side_outside, length_unit=length_unit,
        metadata={"source": "extract_network"},
    )
    border_edges = np.zeros(net.n_edges, dtype=bool)
    border_edges[net.cell_edges[side_nb == BORDER]] = True
    box_px = np.array([nx, ny], dtype=float) if periodic else None
    sides = (built.side_start[idx], built.side_steps[idx], np.repeat(order, sizes[order]))
    shift = np.zeros((net.n_vertices, 2))
    residuals = points = None
    if repairs["subpixel"] or repairs["fit_arcs"]:
        ends, traced, owner, forward, origins = _edge_traces(net, built.vertices, loops, sides,
                                                             box_px)
    on_ridges = repairs["subpixel"] and image is not None
    if repairs["subpixel"]:
        fit_points, fit_owner, gap = traced, owner, 0.0
        if on_ridges:
            fit_points, fit_owner, fwhm = _onto_ridges(image, traced, owner, origins,
                                                       border_edges, periodic, repairs)
            gap = junction_gap(fwhm)
        vertices_px, shift, moved = refine_junctions(
            built.vertices, ends, fit_points, fit_owner, ~built.added, (offsets, corners),
            shape=(ny, nx), periodic=periodic, gap=gap,
            arcs_from_points=on_ridges and repairs["fit_arcs"])
        net = dataclasses.replace(net, vertices=vertices_px * h)
        vid = ends[:, :, 0].astype(np.int64)
        ends[:, :, 1:] += shift[vid]
        kept = ~built.added & ~moved  # junctions left on their pixel corners
        repairs["junctions_refined"] = int(moved.sum())
        repairs["junctions_kept"] = int(kept.sum())
    if repairs["fit_arcs"]:
        fit = fit_arcs(ends[:, 0, 1:], ends[:, 1, 1:], traced, owner)
        curvatures, residuals = accept_arcs(fit)
        points = fit.points
        if on_ridges:
            # The arcs through the fitted junctions, fitted to the ridge points away from
            # the ends (where the other edges' ridges bend them); an edge with a junction
            # the fit left on its pixel corner keeps the corners' criterion, since an arc
            # through a misplaced end bends to reach it.
            far = ~_near_ends(fit_points, fit_owner, ends, gap)
            ridge = fit_arcs(ends[:, 0, 1:], ends[:, 1, 1:], fit_points[far], fit_owner[far])
            ridge_curvatures, ridge_residuals = accept_ridge_arcs(ridge)
            settled = ~kept[vid].any(axis=1)
            curvatures = np.where(settled, ridge_curvatures, curvatures)
            residuals = np.where(settled, ridge_residuals, residuals)
            points = np.where(settled, ridge.points, points)
            repairs["ridge_arcs"] = int(settled.sum())
        kappa = np.where(forward, curvatures, -curvatures) / h
        residuals = residuals * h
        net = dataclasses.replace(net, edge_curvatures=kappa)
        repairs["curved_edges"] = int(np.count_nonzero(kappa))
    # The report's label image only now, after the ridge fit's spline coefficients are gone.
    lut = np.zeros(int(lab.max()) + 1, dtype=np.int32)
    lut[values] = np.arange(1, values.size + 1, dtype=np.int32)
    cells = lut[lab]
    border_cells = np.zeros(values.size + 1, dtype=bool)
    if not periodic:
        border_cells[np.concatenate([cells[0], cells[-1], cells[:, 0], cells[:, -1]])] = True
    pixel_areas = pixel_areas.astype(np.int64)
    mismatch = cell_areas(net) / h**2 / pixel_areas - 1.0
    misshapen = np.abs(mismatch) > repairs["area_tolerance"]
    repairs["misshapen_cells"] = int(misshapen.sum())
    report = ExtractionReport(
        labels=cells,
        pixel_areas=pixel_areas,
        border_cells=border_cells[1:],
        border_edges=border_edges,
        vertex_added=built.added,
        repairs=repairs,
        vertex_shift=shift * h,
        area_mismatch=mismatch,
        misshapen=misshapen,
        edge_fit_residuals=residuals,
        edge_points=points,
    )
    return net, report


def _edge_traces(net, vertices_px, loops, sides, box_px):
    """The traced boundary points of every edge [px] and its ends in their frame.

    ``vertices_px``: the network's vertices in pixels; ``sides``: the traced stretch of
    every polygon side in the network's CSR order (first loop entry, cracks, loop);
    ``box_px``: the periodic box in pixels, or None. Each edge is taken once, along the
    first side that lists it. Returns ``ends (E, 2, 3)``: per edge its first and last
    end along the trace as (vertex id, x, y), the ends placed by minimum image relative
    to the path so that the points (crack midpoints) run continuously between them; the
    points ``(P, 2)``, their edge ``(P,)``, whether the trace runs ``srce -> trgt`` and
    the origin ``(E, 2)`` of each edge's frame (its first traced corner, (x, y) [px]).
    """
    start, steps, loop = sides
    _, first = np.unique(net.cell_edges, return_index=True)  # one side per edge, by edge id
    start, steps, loop = start[first], steps[first], loop[first]
    x, y, owner, end = stretch_points(loops.path_i, loops.path_j, loops.loop_off, loop, start,
                                      steps)
    cell = net.cell_of_corner[first]
    after = np.where(first + 1 == net.cell_offsets[cell + 1], net.cell_offsets[cell], first + 1)
    va, vb = net.cell_vertices[first], net.cell_vertices[after]
    origin = np.column_stack([loops.path_j[start], loops.path_i[start]]).astype(float)
    a = minimum_image(vertices_px[va] - origin, box_px)
    b = end + minimum_image(vertices_px[vb] - (origin + end), box_px)
    ends = np.stack([np.column_stack([va, a]), np.column_stack([vb, b])], axis=1)
    return ends, np.column_stack([x, y]), owner, va == net.edges[:, 0], origin


def _onto_ridges(image, traced, owner, origins, border_edges, periodic, repairs):
    """The traced points moved onto the membrane ridges of ``image``, rejected ones left out.

    ``traced (P, 2)``: the points relative to their edge's ``origins (E, 2)`` [px].
    Points along the image border keep their place: the border is no membrane.
    Returns the points (same frame), their edges and the ridges' width (FWHM) [px].
    """
    inner = ~border_edges[owner]
    moved, found, fwhm = ridge_points(image, traced[inner] + origins[owner[inner]],
                                      owner[inner], periodic=periodic)
    keep = ~inner
    keep[inner] = found
    points = traced.copy()
    points[inner] = moved - origins[owner[inner]]
    repairs["ridge_points"] = int(found.sum())
    repairs["ridge_rejected"] = int((~found).sum())
    repairs["ridge_fwhm_px"] = None if np.isnan(fwhm) else float(fwhm)
    return points[keep], owner[keep], 0.0 if np.isnan(fwhm) else fwhm


def _near_ends(points, owner, ends, gap):
    """Which ``points (P, 2)`` lie within ``gap`` [px] of an end of their edge (same frame
    as ``ends (E, 2, 3)``)."""
    return np.minimum(np.hypot(*(points - ends[owner, 0, 1:]).T),
                      np.hypot(*(points - ends[owner, 1, 1:]).T)) < gap
