"""Label image -> CellNetwork: vertices where three or more regions meet, straight edges.

A label image (``0`` = no cell / medium, any other integer = one cell) is
turned into a :class:`~tfminfer.network.CellNetwork` in physical units by
working on the *pixel-corner lattice*: pixel ``(row, col)`` covers the square
between corners ``(row, col)`` and ``(row + 1, col + 1)``, and corner ``(r, c)``
sits at

    x = c * pixel_size,    y = r * pixel_size,

so that pixel centres are at ``(col + 0.5, row + 0.5) * pixel_size``, the
image convention of the project (``docs/conventions``; y grows downward).

The pipeline (:func:`extract_network`), in this order:

1. **Gap closing** (``close_gaps=True``). A 0-pixel is a *gap pixel* when
   (a) it lies in no 3 x 3 window made only of 0-pixels -- it belongs to a
   0-structure at most two pixels wide, not to a large 0-region -- and (b) at
   least two different cell labels occur among its 8 neighbours. Gap pixels
   take the neighbouring label with the highest score (2 per 4-neighbour, 1 per
   diagonal neighbour; ties go to the smaller label), all decided at once;
   this is repeated on the result until no 0-pixel passes (a) and (b)
   (filling never changes which pixels pass (a)). It closes the one- and
   two-pixel membrane or watershed lines of a segmentation; wider gaps, 0-lines
   next to a single cell and large 0-regions stay medium. Outside the image
   counts as 0 for (a) (a thin 0-line along the image border is medium).
2. **Pieces**. Each label is split into its 4-connected pieces.
3. **Tiny cells**. Pieces smaller than ``min_cell_area`` pixels are merged,
   smallest first, into the neighbouring cell they share the longest boundary
   with (pixel sides counted, 0 and the border excluded); a tiny piece with no
   neighbouring cell is dropped (set to 0).
4. **Non-contiguous labels** are *split*: every surviving piece becomes its
   own cell. The largest piece keeps the label as its ``cell_id``; the others
   get new ids ``max(label) + 1, + 2, ...`` in scan order, listed in
   ``metadata["extraction"]["split"]``.
5. **Tracing**. Each cell's boundary is followed along pixel sides (cracks),
   the cell on the left, so outer boundaries come out with positive signed
   area in (x, y) and holes with negative area. Where a cell touches itself
   diagonally the trace crosses over (the cell is 8-connected there), which
   keeps every outer boundary a simple curve.
6. **Holes**. A hole of a cell (a 0-region or other cells entirely enclosed by
   that one cell) is filled: the cell keeps its outer boundary, the enclosed
   0-pixels and cells become part of it (reported). 0-regions enclosed by
   several cells are *not* holes of a cell: they stay medium, the outside
   (``-1``) of the network, like the medium around a colony.
7. **Vertices**: every pixel corner whose 2 x 2 block holds at least three
   distinct values among the cell labels, 0 (medium) and "beyond the image
   border" (border, open images only), plus the four image corners when they
   belong to a cell. Medium and border count as different values, so an
   outside stretch of boundary is split where the medium meets the image
   border and every outside edge is either "medium" or "border".
8. **Polygons**: the vertices met in order along each cell's outer boundary.
   Between two consecutive vertices the boundary separates the cell from one
   single neighbour (a cell, the medium or the border), so each polygon side
   is one edge of the network and both cells list it. Where two different
   stretches join the same two vertices (a thin 0-channel between two cells
   ending at two junctions), each gets an extra vertex at its corner farthest
   from the chord, so that they stay two edges.
9. **Degenerate cells**: a cell meeting fewer than three vertices gets extra
   vertices on its outside (medium or border) stretches, at the boundary point
   farthest from the chord, until it has three (such vertices have degree 2).
   A cell with fewer than three vertices and no outside stretch (a cell
   squeezed between two others) is merged into its neighbour with the longest
   shared boundary (reported).
10. **Vertex merging**: polygon sides shorter than ``merge_distance`` pixels
    are contracted, shortest first, so a four-fold junction or a staircase of
    junction corners becomes one vertex at the mean position of the merged
    corners (of those on the image border, if any, and of an image corner if
    one is merged, so border vertices stay on the border). A contraction is
    skipped when it would reduce a cell below three vertices, make a polygon
    touch itself, join two vertices that have a common neighbour (which would
    double an edge) or join border vertices on two different image sides.
11. **Validation**: a cell whose straight-sided polygon is not simple or not
    positively oriented (a thin or strongly non-convex cell) is repaired and
    the extraction redone, trying in turn: no vertex merging on that cell;
    extra vertices along its whole boundary (Douglas-Peucker, 1 px; they are
    lattice corners, so the neighbours share them and may get degree-2
    vertices); vertices at every turn of its boundary (the pixel outline,
    always a simple polygon); as a last resort, merging it into its
    longest-boundary neighbour. All reported.

Outside edges (``-1`` in ``edge_cells``) are recorded in
``network.metadata["edge_outside"]`` (``(E,)`` str: ``"medium"`` next to
label 0, ``"border"`` along the image border, ``""`` for interior edges) and
``network.metadata["medium_edges"]`` (``(E,)`` bool: the medium edges, plus the
border edges when ``border="medium"``), which is what
:func:`tfminfer.inference.infer` takes as ``outside=``. ``network.boundary``
flags every cell with a pixel on the image border or next to a 0-pixel;
``metadata["border_cells"]`` flags the cells cut by the image border.
Everything changed on the way (gaps closed, pieces split, cells merged,
dropped or given extra vertices, holes filled, vertices merged) is listed in
``network.metadata["extraction"]``.

``periodic=True`` reads the image as one period of a periodic tissue whose
box is ``(nx, ny) * pixel_size`` (an SPV label image with ``L = m *
pixel_size``): the lattice wraps, there is no border, and the network is
periodic with that ``box``.

>>> import numpy as np
>>> labels = np.kron([[1, 2], [3, 3]], np.ones((4, 4), dtype=int))  # 8 x 8 pixels
>>> net = extract_network(labels, pixel_size=0.5)
>>> net.n_cells, net.n_vertices, net.n_edges
(3, 8, 10)
>>> net.vertices[net.cell_vertices[:4]].tolist()  # cell 1: positive signed area in (x, y)
[[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]
>>> net.cell_ids.tolist(), net.boundary.tolist()
([1, 2, 3], [True, True, True])
>>> net.metadata["edge_outside"].tolist().count("border"), bool(net.metadata["medium_edges"].any())
(7, False)
"""

from __future__ import annotations

import heapq
import math
import numbers
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy import ndimage

from tfminfer.errors import InputError
from tfminfer.network import CellNetwork, Outside

__all__ = ["DEFAULT_MERGE_DISTANCE", "DEFAULT_MIN_CELL_AREA", "extract_network"]

#: Default ``merge_distance`` [px]: sides shorter than this are contracted to one vertex.
DEFAULT_MERGE_DISTANCE = 2.0
#: Default ``min_cell_area`` [px]: smaller pieces are merged into a neighbour.
DEFAULT_MIN_CELL_AREA = 10
# Label-level repairs (hole filling, degenerate or invalid cells) redo the tracing; a
# pathological image that still needs repairs after this many passes is an error.
_MAX_PASSES = 20
_BORDER = -1  # value of the pixels beyond the image border (open images)
_BORDERS = ("unknown", "medium")


# ------------------------------------------------------------------------ public API
def extract_network(
    labels,
    *,
    pixel_size,
    length_unit="um",
    periodic=False,
    border="unknown",
    merge_distance=DEFAULT_MERGE_DISTANCE,
    min_cell_area=DEFAULT_MIN_CELL_AREA,
    close_gaps=True,
    outline_tolerance=None,
) -> CellNetwork:
    """The cell network of a 2-D label image, in physical units.

    Parameters
    ----------
    labels : (ny, nx) array_like of int
        Label image: 0 = no cell (medium), any positive integer = one cell
        (ids need not be contiguous). Rows are ``y`` (downward), columns ``x``.
    pixel_size : float
        Side of a square pixel [length]; corner ``(r, c)`` of the pixel grid is
        at ``(x, y) = (c, r) * pixel_size``.
    length_unit : str
        Unit of ``pixel_size``, stored as the network's ``length_unit``.
    periodic : bool
        The image is one period of a periodic tissue: the lattice wraps and
        the network gets ``box = (nx, ny) * pixel_size``. Every edge must be
        shorter than half the box (as for any periodic CellNetwork).
    border : {"unknown", "medium"}
        What lies beyond the image border of an open image: ``"unknown"``
        (the field of view cuts the tissue; border edges are not medium) or
        ``"medium"`` (border edges count as medium in
        ``metadata["medium_edges"]``). Ignored when ``periodic``.
    merge_distance : float
        Polygon sides shorter than this are contracted to one vertex [px];
        0 disables merging. The default 2 px merges digital four-fold
        junctions and staircase corners while keeping edges of 2 px and more.
    min_cell_area : int
        Pieces with fewer pixels are merged into a neighbour [px]; 0 keeps all.
    close_gaps : bool
        Close one-pixel gaps between labels (module docstring, step 1).
    outline_tolerance : float, optional
        None (default): the outside of the tissue is drawn, like every other
        boundary, with straight edges between junction vertices. A number
        [px]: medium and border stretches get extra vertices (degree 2) so that
        they follow the traced outline within this distance (Douglas-Peucker),
        e.g. 1 for a curved colony edge. Interior edges stay straight.

    Returns
    -------
    CellNetwork
        Cells ordered by ``cell_ids`` (the labels; split-off pieces get new ids
        above the largest label), polygons counter-clockwise in (x, y),
        ``-1`` for the outside, ``boundary`` = cells with a pixel on the image
        border or next to (4-adjacent to) a 0-pixel.
        ``metadata`` holds:

        - ``"edge_outside"`` ``(E,)`` str: ``"medium"``, ``"border"`` or ``""``;
        - ``"medium_edges"`` ``(E,)`` bool: pass as ``outside=`` to the inference;
        - ``"border_cells"`` ``(C,)`` bool: cells cut by the image border (a pixel
          on it), i.e. next to the unknown outside when ``border="unknown"``;
        - ``"vertex_added"`` ``(V,)`` bool: vertices added on a boundary stretch
          (``outline_tolerance``, degenerate cells, repairs; degree 2) rather
          than found at a junction;
        - ``"pixel_areas"`` ``(C,)`` int: pixels of each cell after the repairs [px];
        - ``"labels"`` ``(ny, nx)`` int32: the repaired label image, cell index
          + 1 (0 = medium), as :func:`tfminfer.raster.label_image` numbers cells;
        - ``"extraction"`` dict: options and everything changed (see Notes).

    Notes
    -----
    ``metadata["extraction"]`` lists, as plain ints, strings and lists of dicts:
    ``gap_pixels_closed``; ``tiny_merged`` (``label``, ``pixels``, ``into``,
    ``fragment`` = the label survives as another piece) and ``tiny_dropped``;
    ``split`` (``label``, ``new_id``, ``pixels``); ``holes_filled``
    (``cell_id``, ``medium_pixels``, ``enclosed_cells``, ``enclosed_pixels``);
    ``degenerate_merged`` (``cell_id``, ``into``, ``pixels``; ``into`` None =
    dropped); ``invalid_repaired`` (``cell_id``, ``action``: "vertices not
    merged", "vertices added along the boundary" or "vertices at every boundary
    turn" (with ``count``), or "merged" (with ``into``, ``pixels``));
    ``vertices_added`` (``cell_id``,
    ``count``); ``raw_vertices`` and ``vertices_merged`` (corners before merging
    and how many were merged away); ``medium_holes`` (4-connected 0-regions
    enclosed by the tissue, i.e. not reaching the image border: each is a
    bounded outside face, so ``V - E + C = components - medium_holes``);
    ``parallel_edges_split`` (boundary stretches given an extra vertex because
    two different stretches joined the same two vertices); ``passes`` (tracing
    passes needed).

    Area accuracy: a polygon joins vertices that lie on the crack boundary, so
    its area differs from the pixel count only where the boundary between two
    vertices is not straight (digital staircases, curved outlines) and where
    vertices were merged. For straight cell edges (Voronoi or SPV tissues) the
    tests bound it by 0.5 px^2 per boundary pixel side without merging and 0.75
    with the default merging (observed at most 0.29 and 0.45); a curved medium
    outline drawn as one chord needs ``outline_tolerance`` for that bound.

    The cost is a few passes over the pixels plus one over the boundary: for
    2048 x 2048 pixels and 5 000 cells about 0.9 s for confluent labels and
    1.8 s with one-pixel lines between them (``benchmarks/extract_speed.py``,
    one core), after a one-time numba compilation of the tracer (~5 s) cached
    on disk.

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
    >>> net = extract_network(labels, pixel_size=0.05, periodic=True, length_unit="sim")
    >>> net.n_cells, net.box
    (36, (6.0, 6.0))
    """
    arr = _check_labels(labels)
    h = _check_pixel_size(pixel_size)
    periodic = _check_flag(periodic, "periodic")
    close_gaps = _check_flag(close_gaps, "close_gaps")
    if border not in _BORDERS:
        raise InputError(
            f"border must be one of {_BORDERS} (what lies beyond the image border); "
            f"got {border!r}"
        )
    merge_px = _check_nonnegative(merge_distance, "merge_distance", "px")
    min_area = _check_nonnegative(min_cell_area, "min_cell_area", "px")
    outline_px = None
    if outline_tolerance is not None:
        outline_px = _check_nonnegative(outline_tolerance, "outline_tolerance", "px")
    if not isinstance(length_unit, str):
        raise InputError(f"length_unit must be a string such as 'um'; got {length_unit!r}")

    ny, nx = arr.shape
    report = {
        "shape": [int(ny), int(nx)],
        "pixel_size": h,
        "length_unit": length_unit,
        "periodic": periodic,
        "border": border,
        "merge_distance_px": merge_px,
        "min_cell_area_px": min_area,
        "close_gaps": close_gaps,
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
    }
    lab, ids = _compact(arr)
    report["n_labels"] = int(ids.size)
    if close_gaps:
        lab, n_gap = _close_gaps(lab, periodic)
        report["gap_pixels_closed"] = int(n_gap)
    lab, cell_ids = _pieces_and_tiny(lab, ids, min_area, periodic, report)
    if lab.max() == 0:
        raise InputError(
            f"labels hold no cell after removing pieces below min_cell_area={min_cell_area!r} "
            "px; lower min_cell_area"
        )

    repairs = _Repairs()
    for npass in range(1, _MAX_PASSES + 1):
        report["passes"] = npass
        tr = _trace(lab, periodic)
        if _fill_holes(lab, tr, cell_ids, periodic, report):
            continue
        built = _build(lab, tr, cell_ids, periodic, merge_px, outline_px, report, repairs)
        if built is None:  # repairs to apply, then trace again
            if repairs.merges:
                lab = _apply_merges(lab, repairs.merges)
                repairs.merges = {}
            continue
        break
    else:
        raise InputError(
            f"could not extract a valid network after {_MAX_PASSES} repair passes; the label "
            "image has many degenerate cells: clean the segmentation (e.g. raise "
            "min_cell_area)"
        )
    return _network(built, lab, cell_ids, h, periodic, border, length_unit, report)


# ------------------------------------------------------------------------- checks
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


def _real(value):
    """``value`` as a float if it is a real number (not a bool or a string), else NaN."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        return float("nan")
    return float(value)


def _check_pixel_size(pixel_size):
    h = _real(pixel_size)
    if not (math.isfinite(h) and h > 0):
        raise InputError(
            f"pixel_size must be a positive finite number [length per pixel]; got {pixel_size!r}"
        )
    return h


def _check_nonnegative(value, name, unit):
    v = _real(value)
    if not (math.isfinite(v) and v >= 0):
        raise InputError(f"{name} must be a finite number >= 0 [{unit}]; got {value!r}")
    return v


def _check_flag(value, name):
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(f"{name} must be True or False; got {value!r}")
    return bool(value)


def _compact(arr):
    """Labels as int32 ``0..n`` (0 kept) and the original label of each ``1..n``."""
    flat = arr.reshape(-1)
    top = int(flat.max())
    if top <= 2 * flat.size + 2**16:
        present = np.flatnonzero(np.bincount(flat.astype(np.int64), minlength=top + 1))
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


# ------------------------------------------------------------------ numba tracer
# Headings on the corner lattice: 0 = +col (E), 1 = +row (S), 2 = -col (W), 3 = -row (N).
# The crack leaving corner (i, j) with heading d has on its left in (x, y) = (col, row),
# i.e. inside the cell being traced, the pixel (i + _LEFT_R[d], j + _LEFT_C[d]), and on its
# right the pixel (i + _RIGHT_R[d], j + _RIGHT_C[d]).
_DI = np.array([0, 1, 0, -1])
_DJ = np.array([1, 0, -1, 0])
_LEFT_R = np.array([0, 0, -1, -1])
_LEFT_C = np.array([0, -1, -1, 0])
_RIGHT_R = np.array([-1, 0, 0, -1])
_RIGHT_C = np.array([0, 0, -1, -1])


def _trace(lab, periodic):
    """Every boundary loop of every cell (see :func:`_trace_kernel`)."""
    if periodic:
        pad = np.pad(lab, 1, mode="wrap")
    else:
        pad = np.pad(lab, 1, constant_values=_BORDER)
    return _trace_kernel(pad.astype(np.int64), periodic, _DI, _DJ, _LEFT_R, _LEFT_C,
                         _RIGHT_R, _RIGHT_C)


@njit(cache=True)
def _trace_kernel(pad, periodic, di, dj, left_r, left_c, right_r, right_c):
    """Every boundary loop of every cell, along pixel sides with the cell on the left.

    ``pad[r + 1, c + 1]`` is the value of pixel ``(r, c)`` for ``r`` in ``-1..ny``
    (``-1`` beyond the border of an open image, wrapped if periodic). Returns
    the corners of all loops in order (unwrapped row, col; loop ``k`` is
    ``off[k]:off[k + 1]``), the value on the right of the crack leaving each
    corner (a cell, 0, or -1 for the border), and per loop its cell, twice its
    signed area in (col, row) and whether it closed without wrapping the box.
    Loops start at the top side of their first pixel in raster order. Where the
    cell touches itself diagonally the trace turns right first (crosses over),
    so outer loops are simple curves.
    """
    ny, nx = pad.shape[0] - 2, pad.shape[1] - 2
    total = 0
    for r in range(1, ny + 1):
        for c in range(1, nx + 1):
            a = pad[r, c]
            if a > 0:
                total += ((pad[r - 1, c] != a) + (pad[r + 1, c] != a)
                          + (pad[r, c - 1] != a) + (pad[r, c + 1] != a))
    path_i = np.empty(total, dtype=np.int64)
    path_j = np.empty(total, dtype=np.int64)
    path_nb = np.empty(total, dtype=np.int64)
    max_loops = total // 4 + 1
    loop_cell = np.empty(max_loops, dtype=np.int64)
    loop_off = np.zeros(max_loops + 1, dtype=np.int64)
    loop_area2 = np.empty(max_loops, dtype=np.int64)
    loop_closed = np.empty(max_loops, dtype=np.bool_)
    visited = np.zeros((ny, nx), dtype=np.uint8)  # bit d: crack with heading d done
    n = 0
    n_loops = 0
    for r in range(ny):
        for c in range(nx):
            a = pad[r + 1, c + 1]
            if a <= 0 or (visited[r, c] & 1) or pad[r, c + 1] == a:
                continue
            ui, uj, d = r, c, 0
            i, j = r, c
            area2 = 0
            while True:
                pr, pc = i + left_r[d], j + left_c[d]
                if periodic:
                    pr, pc = pr % ny, pc % nx
                visited[pr, pc] |= np.uint8(1 << d)
                path_i[n] = ui
                path_j[n] = uj
                path_nb[n] = pad[i + right_r[d] + 1, j + right_c[d] + 1]
                n += 1
                vi, vj = ui + di[d], uj + dj[d]
                area2 += uj * vi - vj * ui
                ui, uj = vi, vj
                i, j = ui, uj
                if periodic:
                    i, j = ui % ny, uj % nx
                # Right turn, straight on, left turn: the first crack with the cell on its left.
                for turn in range(3):
                    e = (d + 3 + turn) % 4
                    if (pad[i + left_r[e] + 1, j + left_c[e] + 1] == a
                            and pad[i + right_r[e] + 1, j + right_c[e] + 1] != a):
                        d = e
                        break
                if d == 0 and i == r and j == c:
                    break
            loop_cell[n_loops] = a
            loop_area2[n_loops] = area2
            loop_closed[n_loops] = ui == r and uj == c
            n_loops += 1
            loop_off[n_loops] = n
    return (path_i, path_j, path_nb, loop_cell[:n_loops], loop_off[:n_loops + 1],
            loop_area2[:n_loops], loop_closed[:n_loops])


# ------------------------------------------------------------ numpy pixel passes
_STEPS = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))
_WEIGHTS = np.array([1, 2, 1, 2, 2, 1, 2, 1], dtype=np.int16)  # 4-neighbours count double


def _close_gaps(lab, periodic):
    """Give one-pixel gaps between labels to a neighbouring label (module docstring, step 1)."""
    zero = lab == 0
    if not zero.any():
        return lab, 0
    ny, nx = lab.shape
    square = np.ones((3, 3), dtype=bool)
    # A pixel is in a large 0-region when some all-zero 3 x 3 window covers it; outside the
    # image counts as 0.
    zp = np.pad(zero, 2, mode="wrap") if periodic else np.pad(zero, 2, constant_values=True)
    full = ndimage.binary_erosion(zp, structure=square, border_value=1)
    covered = ndimage.binary_dilation(full, structure=square)[2:-2, 2:-2]
    rows, cols = np.nonzero(zero & ~covered)
    out = lab.copy()
    n_closed = 0
    # Filling thin pixels never uncovers or covers another pixel, so the thin set is fixed
    # and the assignment can be repeated until nothing changes.
    while rows.size:
        lp = np.pad(out, 1, mode="wrap") if periodic else np.pad(out, 1, constant_values=0)
        nb = np.stack([lp[rows + 1 + dr, cols + 1 + dc] for dr, dc in _STEPS], axis=1)
        srt = np.sort(nb, axis=1)
        distinct = ((srt[:, 1:] != srt[:, :-1]) & (srt[:, 1:] > 0)).sum(axis=1)
        distinct += srt[:, 0] > 0
        gap = distinct >= 2
        if not gap.any():
            break
        nb = nb[gap]
        score = np.zeros(nb.shape, dtype=np.int16)
        for q in range(8):
            score += _WEIGHTS[q] * (nb[:, q:q + 1] == nb)
        score[nb == 0] = -1
        best_score = score.max(axis=1, keepdims=True)
        big = np.iinfo(np.int32).max
        best = np.where(score == best_score, nb, big).min(axis=1)
        out[rows[gap], cols[gap]] = best
        n_closed += int(gap.sum())
        rows, cols = rows[~gap], cols[~gap]
    return out, n_closed


def _vertex_map(lab, periodic):
    """Vertex id of every pixel corner (``-1`` for none) and the vertices' corner (row, col).

    Corner ``(i, j)`` is shared by pixels ``(i - 1, j - 1), (i - 1, j), (i, j - 1), (i, j)``;
    it is a vertex when they hold three or more distinct values (beyond the border of an
    open image counts as one more value), or when it is an image corner of a cell.
    """
    if periodic:
        pad = np.pad(lab, ((1, 0), (1, 0)), mode="wrap")
    else:
        pad = np.pad(lab, 1, constant_values=_BORDER)
    a, b = pad[:-1, :-1], pad[:-1, 1:]
    c, d = pad[1:, :-1], pad[1:, 1:]
    ab = a != b
    distinct = 1 + ab.astype(np.int8)
    distinct += (c != a) & (c != b)
    distinct += (d != a) & (d != b) & (d != c)
    is_v = distinct >= 3
    if not periodic:
        ny, nx = lab.shape
        is_v[0, 0] |= lab[0, 0] > 0
        is_v[0, nx] |= lab[0, nx - 1] > 0
        is_v[ny, 0] |= lab[ny - 1, 0] > 0
        is_v[ny, nx] |= lab[ny - 1, nx - 1] > 0
    idx = np.flatnonzero(is_v)
    vmap = np.full(is_v.shape, -1, dtype=np.int32)
    vmap.reshape(-1)[idx] = np.arange(idx.size, dtype=np.int32)
    rows, cols = np.divmod(idx, is_v.shape[1])
    return vmap, rows, cols


def _orient(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


def _on_segment(px, py, ax, ay, bx, by):
    return ((np.minimum(ax, bx) <= px) & (px <= np.maximum(ax, bx))
            & (np.minimum(ay, by) <= py) & (py <= np.maximum(ay, by)))


def _not_simple(poly, offsets):
    """Cells whose polygon (``poly (S, 2)`` corners in CSR ``offsets``) is not simple.

    Non-adjacent sides must not share a point, adjacent sides must not fold back.
    """
    sizes = np.diff(offsets)
    bad = np.zeros(sizes.size, dtype=bool)
    for m in np.unique(sizes).tolist():
        cells = np.flatnonzero(sizes == m)
        corner = offsets[cells][:, None] + np.arange(m)[None, :]
        x, y = poly[corner, 0], poly[corner, 1]  # (n, m)
        x1, y1 = np.roll(x, -1, axis=1), np.roll(y, -1, axis=1)
        x2, y2 = np.roll(x, -2, axis=1), np.roll(y, -2, axis=1)
        ux, uy, vx, vy = x1 - x, y1 - y, x2 - x1, y2 - y1
        fold = ((ux * vy - uy * vx) == 0) & ((ux * vx + uy * vy) < 0)
        bad[cells] |= fold.any(axis=1)
        ia, ib = np.triu_indices(m, k=2)
        keep = ~((ia == 0) & (ib == m - 1))
        ia, ib = ia[keep], ib[keep]
        if ia.size == 0:
            continue
        ax, ay, bx, by = x[:, ia], y[:, ia], x1[:, ia], y1[:, ia]
        cx, cy, dx, dy = x[:, ib], y[:, ib], x1[:, ib], y1[:, ib]
        d1, d2 = _orient(cx, cy, dx, dy, ax, ay), _orient(cx, cy, dx, dy, bx, by)
        d3, d4 = _orient(ax, ay, bx, by, cx, cy), _orient(ax, ay, bx, by, dx, dy)
        cross = (((d1 > 0) & (d2 < 0)) | ((d1 < 0) & (d2 > 0))) & (
            ((d3 > 0) & (d4 < 0)) | ((d3 < 0) & (d4 > 0)))
        touch = ((d1 == 0) & _on_segment(ax, ay, cx, cy, dx, dy)) | (
            (d2 == 0) & _on_segment(bx, by, cx, cy, dx, dy)) | (
            (d3 == 0) & _on_segment(cx, cy, ax, ay, bx, by)) | (
            (d4 == 0) & _on_segment(dx, dy, ax, ay, bx, by))
        bad[cells] |= (cross | touch).any(axis=1)
    return bad


# ----------------------------------------------------------------- label repairs
def _pieces(lab, periodic):
    """4-connected pieces of equal value (0 stays 0), wrapped across the seams if periodic."""
    from skimage.measure import label as sk_label

    pieces = sk_label(lab, background=0, connectivity=1).astype(np.int32)
    if periodic and pieces.max() > 0:
        a = np.concatenate([pieces[:, -1], pieces[-1, :]])
        b = np.concatenate([pieces[:, 0], pieces[0, :]])
        va = np.concatenate([lab[:, -1], lab[-1, :]])
        vb = np.concatenate([lab[:, 0], lab[0, :]])
        join = (va == vb) & (va > 0) & (a != b)
        if join.any():
            import scipy.sparse as sp
            from scipy.sparse.csgraph import connected_components

            n = int(pieces.max()) + 1
            g = sp.coo_matrix((np.ones(join.sum()), (a[join], b[join])), shape=(n, n))
            _, comp = connected_components(g, directed=False)
            # Renumber the components so that the background (node 0, isolated) stays 0.
            inv = np.unique(comp, return_inverse=True)[1].reshape(-1)
            z = inv[0]
            new = np.where(inv == z, 0, np.where(inv < z, inv + 1, inv)).astype(np.int32)
            pieces = new[pieces]
    return pieces


def _neighbour_pairs(img, periodic):
    """The two views ``(a, b)`` of vertically, then horizontally adjacent pixels."""
    if periodic:
        return [(img, np.roll(img, -1, axis=0)), (img, np.roll(img, -1, axis=1))]
    return [(img[:-1, :], img[1:, :]), (img[:, :-1], img[:, 1:])]


def _pair_counts(img, periodic, mask=None):
    """Unordered pairs ``(a, b)`` of 4-adjacent pixels with ``a != b`` and their counts."""
    pairs = []
    for a, b in _neighbour_pairs(img, periodic):
        sel = a != b
        if mask is not None:
            sel &= mask[a] | mask[b]
        pairs.append(np.stack([a[sel], b[sel]], axis=1))
    pairs = np.concatenate(pairs).astype(np.int64)
    pairs.sort(axis=1)
    if pairs.size == 0:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0, dtype=np.int64)
    uniq, counts = np.unique(pairs, axis=0, return_counts=True)
    return uniq, counts


def _pieces_and_tiny(lab, ids, min_area, periodic, report):
    """Merge tiny pieces, split non-contiguous labels; values ``1..C`` and their cell ids."""
    pieces = _pieces(lab, periodic)
    n_pieces = int(pieces.max())
    piece_value = np.zeros(n_pieces + 1, dtype=np.int64)
    piece_value[pieces.reshape(-1)] = lab.reshape(-1)
    areas = np.bincount(pieces.reshape(-1), minlength=n_pieces + 1).astype(np.int64)
    tiny = areas < min_area
    tiny[0] = False
    if tiny.any():
        target = _merge_tiny(pieces, areas, tiny, min_area, periodic)
        survivors = np.unique(target[target > 0])
        alive_values = set(piece_value[survivors].tolist())
        for p in np.flatnonzero(tiny).tolist():
            label = int(ids[piece_value[p] - 1])
            if target[p] == 0:
                report["tiny_dropped"].append({"label": label, "pixels": int(areas[p])})
            elif target[p] != p:
                report["tiny_merged"].append({
                    "label": label,
                    "pixels": int(areas[p]),
                    "into": int(ids[piece_value[target[p]] - 1]),
                    "fragment": bool(piece_value[p] in alive_values),
                })
        # Merged pieces take the target's label; re-cut the pieces of the repaired labels.
        lab = piece_value[target][pieces].astype(np.int32)
        pieces = _pieces(lab, periodic)
        n_pieces = int(pieces.max())
        piece_value = np.zeros(n_pieces + 1, dtype=np.int64)
        piece_value[pieces.reshape(-1)] = lab.reshape(-1)
        areas = np.bincount(pieces.reshape(-1), minlength=n_pieces + 1).astype(np.int64)
    # Non-contiguous labels: the largest piece keeps the label, the others get new ids.
    cell_ids = np.zeros(n_pieces + 1, dtype=np.int64)
    cell_ids[1:] = ids[piece_value[1:] - 1]
    order = np.lexsort((np.arange(n_pieces), -areas[1:], piece_value[1:])) + 1
    first = np.ones(order.size, dtype=bool)
    first[1:] = piece_value[order[1:]] != piece_value[order[:-1]]
    next_id = int(ids.max()) + 1
    for p in np.sort(order[~first]).tolist():
        report["split"].append(
            {"label": int(cell_ids[p]), "new_id": next_id, "pixels": int(areas[p])}
        )
        cell_ids[p] = next_id
        next_id += 1
    return pieces, cell_ids


def _merge_tiny(pieces, areas, tiny, min_area, periodic):
    """Target piece of every piece (itself, a neighbour, or 0 = dropped), smallest first."""
    n = areas.size
    uniq, counts = _pair_counts(pieces, periodic, mask=tiny)
    adj = {}
    for (a, b), k in zip(uniq.tolist(), counts.tolist(), strict=True):
        if a == 0:
            continue
        if tiny[a]:
            adj.setdefault(a, {})[b] = k
        if tiny[b]:
            adj.setdefault(b, {})[a] = k
    parent = np.arange(n)

    def find(x):
        root = x
        while parent[root] != root:
            root = parent[root]
        while parent[x] != root:
            parent[x], x = root, parent[x]
        return root

    area = areas.copy()
    members = {}
    heap = [(int(area[p]), int(p)) for p in np.flatnonzero(tiny)]
    heapq.heapify(heap)
    dropped = set()
    while heap:
        a_p, p = heapq.heappop(heap)
        if find(p) != p or p in dropped or area[p] != a_p:
            continue
        shared = {}
        for m in members.get(p, [p]):
            for q, k in adj.get(m, {}).items():
                rq = find(q)
                if rq != p and rq not in dropped:
                    shared[rq] = shared.get(rq, 0) + k
        if not shared:
            dropped.add(p)
            continue
        best = min(shared, key=lambda q: (-shared[q], q))
        parent[p] = best
        area[best] += area[p]
        members[best] = members.get(best, [best]) + members.pop(p, [p])
        if tiny[best] and area[best] < min_area:
            heapq.heappush(heap, (int(area[best]), int(best)))
    target = np.array([find(p) for p in range(n)])
    for p in dropped:
        target[target == p] = 0
    target[0] = 0
    return target


def _fill_holes(lab, tr, cell_ids, periodic, report):
    """Fill the holes of cells in place (module docstring, step 6); True if any was filled."""
    path_i, path_j, _, loop_cell, loop_off, loop_area2, loop_closed = tr
    # A cell that wraps around the periodic box has an unclosed loop, or only loops
    # around the box (never traced: they have no top side), so no positive outer loop.
    present = np.zeros(cell_ids.size, dtype=bool)
    present[lab.reshape(-1)] = True
    present[0] = False
    outer_ok = np.zeros(cell_ids.size, dtype=bool)
    outer_ok[loop_cell[(loop_area2 > 0) & loop_closed]] = True
    bad = np.unique(np.concatenate([loop_cell[~loop_closed],
                                    np.flatnonzero(present & ~outer_ok)]))
    if bad.size:
        raise InputError(
            f"cells {cell_ids[bad][:5].tolist()} wrap around the whole periodic box; such a "
            "tiling has no polygon network: use a larger image or periodic=False"
        )
    holes = np.flatnonzero(loop_area2 < 0)
    if holes.size == 0:
        return False
    ny, nx = lab.shape
    outer = {int(loop_cell[k]): k for k in np.flatnonzero(loop_area2 > 0)}
    for v in np.unique(loop_cell[holes]).tolist():
        k = outer[v]
        si, sj = path_i[loop_off[k]:loop_off[k + 1]], path_j[loop_off[k]:loop_off[k + 1]]
        r0, r1, c0, c1 = si.min() - 1, si.max() + 1, sj.min() - 1, sj.max() + 1
        if periodic:
            if r1 - r0 > ny or c1 - c0 > nx:
                raise InputError(
                    f"cell {int(cell_ids[v])} spans the whole periodic box; "
                    "use a larger image or periodic=False"
                )
            rows, cols = np.arange(r0, r1) % ny, np.arange(c0, c1) % nx
        else:
            rows, cols = np.arange(max(r0, 0), min(r1, ny)), np.arange(max(c0, 0), min(c1, nx))
        crop = lab[np.ix_(rows, cols)]
        mask = crop == v
        if not mask.any():
            continue  # already swallowed by an enclosing cell filled before
        new = ndimage.binary_fill_holes(mask) & ~mask
        inside = crop[new]
        enclosed = np.unique(inside[inside > 0])
        report["holes_filled"].append({
            "cell_id": int(cell_ids[v]),
            "medium_pixels": int((inside == 0).sum()),
            "enclosed_cells": cell_ids[enclosed].tolist(),
            "enclosed_pixels": int((inside > 0).sum()),
        })
        crop[new] = v
        lab[np.ix_(rows, cols)] = crop
    return True


def _apply_merges(lab, merges):
    """Relabel ``lab`` by ``merges`` (value -> target value, 0 = drop), following chains.

    Cells that would merge into each other in a cycle all go to the smallest of them.
    """
    lut = np.arange(int(lab.max()) + 1)
    for v in merges:
        path = []
        t = v
        while t in merges and t not in path:
            path.append(t)
            t = merges[t]
        lut[v] = min(path[path.index(t):]) if t in path else t
    return lut[lab].astype(np.int32)


def _longest_neighbour(cell, nb):
    """The cell sharing the most pixel sides with ``cell`` (``nb``: values across its
    boundary cracks), smallest value on a tie; 0 if it touches no other cell."""
    nb = np.asarray(nb)
    nb = nb[(nb > 0) & (nb != cell)]
    if nb.size == 0:
        return 0
    return int(np.argmax(np.bincount(nb)))


# ------------------------------------------------------------------ tracing
@dataclass
class _Repairs:
    """Repairs decided by one pass and applied by the next (module docstring, step 11)."""

    merges: dict = field(default_factory=dict)  # label value -> value it merges into (0 drop)
    frozen: set = field(default_factory=set)  # values whose vertices are not merged
    refined: dict = field(default_factory=dict)  # value -> 1: vertices within 1 px, 2: exact
    forced: list = field(default_factory=list)  # extra vertex corners (row, col), wrapped


@dataclass
class _Built:
    """Polygons ready for the network, in pixel units."""

    vertices: np.ndarray  # (V, 2) (col, row) [px], wrapped into the box if periodic
    added: np.ndarray  # (V,) bool: added on a boundary stretch, not a junction
    offsets: np.ndarray  # (C + 1,)
    corners: np.ndarray  # (S,) vertex ids
    side_nb: np.ndarray  # (S,) value across the side leaving each corner
    values: np.ndarray  # (C,) label value of each polygon


def _build(lab, tr, cell_ids, periodic, merge_px, outline_px, report, repairs):
    """Polygons of the traced cells, or None after recording repairs in ``repairs``."""
    path_i, path_j, path_nb, loop_cell, loop_off, _, _ = tr
    ny, nx = lab.shape
    report["vertices_added"] = []  # describes the last pass, like the vertex counts
    pixels = _PixelCounts(lab)
    vmap, v_rows, v_cols = _vertex_map(lab, periodic)
    n_junctions = v_rows.size  # lattice vertices; the forced ones after them are added
    if repairs.forced:
        extra = np.array(repairs.forced, dtype=np.int64).reshape(-1, 2)
        extra = np.unique(extra[vmap[extra[:, 0], extra[:, 1]] < 0], axis=0)
        vmap[extra[:, 0], extra[:, 1]] = v_rows.size + np.arange(extra.shape[0])
        v_rows = np.concatenate([v_rows, extra[:, 0]])
        v_cols = np.concatenate([v_cols, extra[:, 1]])
    n_raw = v_rows.size
    lengths = np.diff(loop_off)
    n_loops = lengths.size
    if periodic:
        vid = vmap[path_i % ny, path_j % nx]
    else:
        vid = vmap[path_i, path_j]
    if np.unique(loop_cell).size != n_loops:
        raise AssertionError("a cell has more than one outer boundary loop")  # pragma: no cover
    ventry = np.flatnonzero(vid >= 0)
    entry_loop = np.repeat(np.arange(n_loops), lengths)
    nv = np.bincount(entry_loop[ventry], minlength=n_loops)
    voff = np.concatenate([[0], np.cumsum(nv)])
    voff_raw = voff
    poly_v = vid[ventry].astype(np.int64)
    poly_nb = path_nb[ventry]
    poly_at = ventry.copy()  # path entry of every polygon corner (unwrapped position)
    pos = np.column_stack([v_cols, v_rows]).astype(float)  # (col, row) = (x, y) / h
    sides = _border_sides(pos, ny, nx, periodic)

    # Degenerate cells: add vertices on outside stretches, or merge the cell away.
    extra_pos = []
    replaced = {}
    todo = nv < 3
    if outline_px is not None:
        outside_sides = np.bincount(np.repeat(np.arange(n_loops), nv), weights=poly_nb <= 0,
                                    minlength=n_loops)
        todo |= outside_sides > 0
    n_outline = 0
    for k in np.flatnonzero(todo).tolist():
        v = int(loop_cell[k])
        s0, s1 = loop_off[k], loop_off[k + 1]
        ks = (ventry[voff[k]:voff[k + 1]] - s0).tolist()
        found = _outside_vertices(path_i[s0:s1], path_j[s0:s1], path_nb[s0:s1], ks, outline_px)
        if found is None:
            target = _longest_neighbour(v, path_nb[s0:s1])
            repairs.merges[v] = target
            report["degenerate_merged"].append({
                "cell_id": int(cell_ids[v]),
                "into": int(cell_ids[target]) if target else None,
                "pixels": pixels[v],
            })
            continue
        outline, needed = found
        added = outline + needed
        n_outline += len(outline)
        if not added:
            continue
        new_ks = sorted(set(ks) | set(added))
        ids = []
        for q in new_ks:
            if q in ks:
                ids.append(int(vid[s0 + q]))
            else:
                ids.append(n_raw + len(extra_pos))
                pi, pj = path_i[s0 + q], path_j[s0 + q]
                extra_pos.append((pj % nx if periodic else pj, pi % ny if periodic else pi))
        replaced[k] = (ids, path_nb[s0 + np.array(new_ks)].tolist(), s0 + np.array(new_ks))
        if needed:
            report["vertices_added"].append({"cell_id": int(cell_ids[v]), "count": len(needed)})
    report["outline_vertices"] = n_outline
    if repairs.merges:
        return None

    if replaced:
        parts_v, parts_nb, parts_at = [], [], []
        for k in range(n_loops):
            if k in replaced:
                parts_v.append(np.array(replaced[k][0], dtype=np.int64))
                parts_nb.append(np.array(replaced[k][1], dtype=np.int64))
                parts_at.append(replaced[k][2])
            else:
                parts_v.append(poly_v[voff[k]:voff[k + 1]])
                parts_nb.append(poly_nb[voff[k]:voff[k + 1]])
                parts_at.append(poly_at[voff[k]:voff[k + 1]])
        nv = np.array([p.size for p in parts_v])
        voff = np.concatenate([[0], np.cumsum(nv)])
        poly_v = np.concatenate(parts_v)
        poly_nb = np.concatenate(parts_nb)
        poly_at = np.concatenate(parts_at)
        pos = np.vstack([pos, np.array(extra_pos, dtype=float).reshape(-1, 2)])
        sides = _border_sides(pos, ny, nx, periodic)
    report["raw_vertices"] = int(pos.shape[0])

    # Two different boundary stretches between the same two vertices (a two-sided face,
    # e.g. a thin 0-channel between two cells) would collapse into one edge: split each
    # such stretch at its corner farthest from the chord, and trace again.
    split_at = _parallel_stretches(poly_v, poly_nb, poly_at, voff, loop_cell, loop_off,
                                   path_i, path_j)
    if split_at.size:
        qi, qj = path_i[split_at], path_j[split_at]
        if periodic:
            qi, qj = qi % ny, qj % nx
        repairs.forced += list(zip(qi.tolist(), qj.tolist(), strict=True))
        report["parallel_edges_split"] += int(split_at.size)
        return None
    box_px = np.array([nx, ny], dtype=float) if periodic else None
    if periodic:
        # Edge vectors of a periodic network are minimum images: every side, as traced,
        # must be shorter than half the box (with room for the vertex merging).
        at = poly_at
        side = np.abs(np.column_stack([path_j[at[_next(voff)]] - path_j[at],
                                       path_i[at[_next(voff)]] - path_i[at]]))
        long = (side >= box_px / 2 - merge_px).any(axis=1)
        if long.any():
            bad = np.unique(loop_cell[np.repeat(np.arange(nv.size), nv)[long]])
            raise InputError(
                f"cells {cell_ids[bad][:5].tolist()} have an edge longer than half the periodic "
                f"box ({nx} x {ny} px), which minimum-image edge vectors cannot represent; "
                "use an image with more cells per period"
            )
    frozen = np.zeros(pos.shape[0], dtype=bool)
    if repairs.frozen:
        owner = np.repeat(np.arange(nv.size), nv)
        frozen[poly_v[np.isin(loop_cell[owner], list(repairs.frozen))]] = True
    roots = _contract(pos, poly_v, voff, merge_px, box_px, sides, frozen)
    on_border = sides > 0
    report["vertices_merged"] = int(np.unique(poly_v).size - np.unique(roots[poly_v]).size)

    # Cluster positions: mean of the members (of the border members, if any).
    rv = roots[poly_v]
    keep = rv != rv[_next(voff)]
    owner = np.repeat(np.arange(nv.size), nv)
    counts = np.bincount(owner, weights=keep, minlength=nv.size).astype(np.int64)
    used, inverse = np.unique(roots, return_inverse=True)
    new_pos = _cluster_positions(pos, inverse, used.size, on_border, box_px, nx, ny)
    junction = np.zeros(used.size, dtype=bool)
    np.logical_or.at(junction, inverse, np.arange(pos.shape[0]) < n_junctions)
    corners = inverse[poly_v[keep]]
    side_nb = poly_nb[keep]
    offsets = np.concatenate([[0], np.cumsum(counts)])

    # Validation: positive, simple polygons.
    bad = _invalid_cells(new_pos, offsets, corners, box_px)
    if bad.size:
        for k in bad.tolist():
            s0, s1 = loop_off[k], loop_off[k + 1]
            ks = ventry[voff_raw[k]:voff_raw[k + 1]] - s0
            _repair_invalid(int(loop_cell[k]), path_i[s0:s1], path_j[s0:s1], path_nb[s0:s1],
                            ks, lab.shape, periodic, cell_ids, pixels, repairs, report)
        return None
    # Drop vertices no polygon uses (merged-away inverse ids are all used by construction).
    used_v = np.unique(corners)
    remap = np.full(used.size, -1, dtype=np.int64)
    remap[used_v] = np.arange(used_v.size)
    return _Built(
        vertices=new_pos[used_v],
        added=~junction[used_v],
        offsets=offsets,
        corners=remap[corners],
        side_nb=side_nb.astype(np.int64),
        values=loop_cell.astype(np.int64),
    )


class _PixelCounts:
    """Pixels per label value, counted on first use."""

    def __init__(self, lab):
        self._lab, self._counts = lab, None

    def __getitem__(self, v):
        if self._counts is None:
            self._counts = np.bincount(self._lab.reshape(-1))
        return int(self._counts[v])


def _repair_invalid(v, pi, pj, nb, ks, shape, periodic, cell_ids, pixels, repairs, report):
    """Record the next repair of cell ``v`` whose polygon is invalid (module step 11).

    ``pi, pj, nb``: its boundary loop; ``ks``: positions of its vertices in the loop.
    """
    entry = {"cell_id": int(cell_ids[v])}
    if v not in repairs.frozen:
        # First try without merging this cell's vertices ...
        repairs.frozen.add(v)
        entry["action"] = "vertices not merged"
    elif repairs.refined.get(v, 0) < 2:
        # ... then with vertices along its whole boundary, shared with the neighbours: within
        # 1 px, then at every turn (the pixel outline itself, always a simple polygon).
        level = repairs.refined.get(v, 0) + 1
        repairs.refined[v] = level
        added = np.array(_boundary_vertices(pi, pj, ks.tolist(), 1.0 if level == 1 else 0.0),
                         dtype=np.int64)
        qi, qj = pi[added], pj[added]
        if periodic:
            qi, qj = qi % shape[0], qj % shape[1]
        repairs.forced += list(zip(qi.tolist(), qj.tolist(), strict=True))
        entry["action"] = ("vertices added along the boundary" if level == 1
                           else "vertices at every boundary turn")
        entry["count"] = int(added.size)
    else:
        target = _longest_neighbour(v, nb)
        repairs.merges[v] = target
        entry["action"] = "merged"
        entry["into"] = int(cell_ids[target]) if target else None
        entry["pixels"] = pixels[v]
    report["invalid_repaired"].append(entry)


def _border_sides(pos, ny, nx, periodic):
    """Bit mask of the image sides each vertex ``(col, row)`` lies on (1 left, 2 right,
    4 top, 8 bottom; two bits at an image corner, 0 inside or when periodic)."""
    if periodic:
        return np.zeros(pos.shape[0], dtype=np.int64)
    x, y = pos[:, 0], pos[:, 1]
    return ((x == 0) * 1 + (x == nx) * 2 + (y == 0) * 4 + (y == ny) * 8).astype(np.int64)


def _next(offsets):
    idx = np.arange(offsets[-1]) + 1
    sizes = np.diff(offsets)
    ends = offsets[1:][sizes > 0] - 1
    idx[ends] = offsets[:-1][sizes > 0]
    return idx


def _farthest(pi, pj, a, b, n):
    """Corner of the loop stretch ``a -> b`` (exclusive, cyclic) farthest from its chord.

    Returns ``(position, distance [px])``, or ``(None, 0)`` for a stretch without
    interior corners; a closed stretch (``a == b``) measures from corner ``a``.
    """
    span = (b - a) % n or n
    if span < 2:
        return None, 0.0
    q = (a + np.arange(1, span)) % n
    ax, ay, bx, by = pj[a], pi[a], pj[b], pi[b]
    if a == b:
        d = np.hypot(pj[q] - ax, pi[q] - ay)
    else:
        d = np.abs((bx - ax) * (pi[q] - ay) - (by - ay) * (pj[q] - ax)) / math.hypot(
            bx - ax, by - ay)
    m = int(np.argmax(d))
    return int(q[m]), float(d[m])


def _parallel_stretches(poly_v, poly_nb, poly_at, voff, loop_cell, loop_off, path_i, path_j):
    """Path entries at which to split polygon sides that do not pair up as one edge.

    A side ``p -> q`` of cell ``c`` across ``nb`` is consistent when it is the only side on
    ``{p, q}`` and faces the outside (``nb <= 0``), or when exactly one other side lies on
    ``{p, q}``: ``q -> p`` of cell ``nb`` across ``c``. For every other side, the corner of
    its stretch farthest from the chord is returned (entries into the path arrays).
    """
    nxt = _next(voff)
    owner = np.repeat(np.arange(voff.size - 1), np.diff(voff))
    cell = loop_cell[owner]
    a, b = poly_v, poly_v[nxt]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = lo * (int(poly_v.max(initial=0)) + 1) + hi
    order = np.argsort(key, kind="stable")
    _, start, count = np.unique(key[order], return_index=True, return_counts=True)
    bad = np.zeros(a.size, dtype=bool)
    one = order[start[count == 1]]
    bad[one[poly_nb[one] > 0]] = True
    s, t = order[start[count == 2]], order[start[count == 2] + 1]
    paired = (a[s] == b[t]) & (b[s] == a[t]) & (poly_nb[s] == cell[t]) & (poly_nb[t] == cell[s])
    bad[s[~paired]] = True
    bad[t[~paired]] = True
    for g in np.flatnonzero(count > 2):
        bad[order[start[g]:start[g] + count[g]]] = True
    out = []
    for k in np.flatnonzero(bad).tolist():
        s0, s1 = loop_off[owner[k]], loop_off[owner[k] + 1]
        q, _ = _farthest(path_i[s0:s1], path_j[s0:s1], poly_at[k] - s0, poly_at[nxt[k]] - s0,
                         s1 - s0)
        if q is not None:
            out.append(s0 + q)
    return np.array(out, dtype=np.int64)


def _boundary_vertices(pi, pj, ks, tolerance):
    """Douglas-Peucker corners (positions in the loop) along every stretch of one loop."""
    n = pi.size
    ks = sorted(ks) or [0]
    added = []
    stack = [(a, ks[(t + 1) % len(ks)]) for t, a in enumerate(ks)]
    while stack:
        a, b = stack.pop()
        q, d = _farthest(pi, pj, a, b, n)
        if q is not None and d > tolerance:
            added.append(q)
            stack += [(a, q), (q, b)]
    return added


def _outside_vertices(pi, pj, nb, ks, tolerance):
    """Loop positions to turn into vertices on the outside stretches of one cell boundary.

    ``pi, pj, nb``: corners of the loop and the value across the crack leaving
    each; ``ks``: positions of the loop's vertices. With a ``tolerance`` [px],
    every outside stretch (``nb <= 0``) is first simplified by Douglas-Peucker;
    then, while the loop has fewer than three vertices, the outside corner
    farthest from the chord of its stretch is added. Returns the positions
    added for the outline and for the three-vertex minimum, or None when the
    loop cannot reach three vertices (no outside stretch to put them on).
    """
    n = pi.size
    ks = sorted(ks)
    outline, needed = [], []
    if not ks:
        if nb[0] > 0:
            return None
        ks = [0]
        needed.append(0)
    if tolerance is not None:
        stack = [(a, ks[(t + 1) % len(ks)]) for t, a in enumerate(ks) if nb[a] <= 0]
        while stack:
            a, b = stack.pop()
            q, d = _farthest(pi, pj, a, b, n)
            if q is not None and d > tolerance:
                outline.append(q)
                stack += [(a, q), (q, b)]
        ks = sorted(set(ks) | set(outline))
    while len(ks) < 3:
        best, best_d = None, 0.0
        for t, a in enumerate(ks):
            if nb[a] > 0:
                continue
            q, d = _farthest(pi, pj, a, ks[(t + 1) % len(ks)], n)
            if q is not None and d > best_d:
                best, best_d = q, d
        if best is None:
            return None
        ks = sorted(ks + [best])
        needed.append(best)
    return outline, needed


def _contract(pos, poly_v, voff, merge_px, box_px, sides, frozen):
    """Union-find roots of the vertices after contracting short sides (module step 10).

    ``sides``: image-side bit mask of each vertex; the border vertices of a cluster must
    share a side, so that the merged vertex (their mean) stays on the border. ``frozen``
    vertices are never merged.
    """
    n_v = pos.shape[0]
    roots = np.arange(n_v)
    if merge_px <= 0 or poly_v.size == 0:
        return roots
    nxt = _next(voff)
    a, b = poly_v, poly_v[nxt]
    d = pos[b] - pos[a]
    if box_px is not None:
        d -= box_px * np.round(d / box_px)
    length = np.hypot(d[:, 0], d[:, 1])
    short = (length < merge_px) & ~frozen[a] & ~frozen[b]
    if not short.any():
        return roots
    lo, hi = np.minimum(a[short], b[short]), np.maximum(a[short], b[short])
    pairs, first = np.unique(np.stack([lo, hi], axis=1), axis=0, return_index=True)
    order = np.argsort(length[short][first], kind="stable")
    pairs = pairs[order]
    involved = np.zeros(n_v, dtype=bool)
    involved[pairs.ravel()] = True
    owner = np.repeat(np.arange(voff.size - 1), np.diff(voff))
    sel = involved[a] | involved[b]
    nbrs = {}
    for u, w in zip(a[sel].tolist(), b[sel].tolist(), strict=True):
        if involved[u]:
            nbrs.setdefault(u, set()).add(w)
        if involved[w]:
            nbrs.setdefault(w, set()).add(u)
    cells = {}
    sel = involved[poly_v]
    for u, c in zip(poly_v[sel].tolist(), owner[sel].tolist(), strict=True):
        cells.setdefault(u, set()).add(c)
    parent = {}
    members = {}
    common_side = {}  # cluster root -> AND of its border members' side masks (15 = none)

    def find(x):
        while x in parent:
            x = parent[x]
        return x

    def neighbours(c):
        out = set()
        for u in members.get(c, (c,)):
            for w in nbrs[u]:
                out.add(find(w))
        out.discard(c)
        return out

    def cell_set(c):
        out = set()
        for u in members.get(c, (c,)):
            out |= cells[u]
        return out

    def polygon(k):
        seq = [find(x) for x in poly_v[voff[k]:voff[k + 1]].tolist()]
        return [x for i, x in enumerate(seq) if x != seq[i - 1]] or seq[:1]

    for u, w in pairs.tolist():
        cu, cw = find(u), find(w)
        side_u = common_side.get(cu, int(sides[cu]) or 15)
        side_w = common_side.get(cw, int(sides[cw]) or 15)
        if cu == cw or not side_u & side_w or neighbours(cu) & neighbours(cw):
            continue
        ok = True
        for k in cell_set(cu) & cell_set(cw):
            seq = polygon(k)
            if len(seq) < 4 or seq.count(cu) != 1 or seq.count(cw) != 1:
                ok = False
                break
            i, j = seq.index(cu), seq.index(cw)
            if (i - j) % len(seq) not in (1, len(seq) - 1):
                ok = False
                break
        if not ok:
            continue
        if len(members.get(cu, (cu,))) < len(members.get(cw, (cw,))):
            cu, cw = cw, cu
        parent[cw] = cu
        members[cu] = list(members.get(cu, (cu,))) + list(members.pop(cw, (cw,)))
        common_side[cu] = side_u & side_w
    for u in parent:
        roots[u] = find(u)
    return roots


def _cluster_positions(pos, inverse, n, on_border, box_px, nx, ny):
    """Mean position of each cluster; border members only if it has any; wrapped if periodic."""
    weight = np.ones(pos.shape[0])
    has_border = np.zeros(n, dtype=bool)
    np.logical_or.at(has_border, inverse, on_border)
    weight[has_border[inverse] & ~on_border] = 0.0
    ref = np.zeros((n, 2))
    ref[inverse[::-1]] = pos[::-1]  # first member of each cluster
    rel = pos - ref[inverse]
    if box_px is not None:
        rel -= box_px * np.round(rel / box_px)
    total = np.bincount(inverse, weights=weight, minlength=n)
    mean = np.column_stack([
        np.bincount(inverse, weights=rel[:, 0] * weight, minlength=n),
        np.bincount(inverse, weights=rel[:, 1] * weight, minlength=n),
    ]) / total[:, None]
    out = ref + mean
    if box_px is not None:
        out = np.mod(out, box_px)
        out = np.where(out >= box_px, out - box_px, out)
    else:
        # Image corners among the members win: keep a cluster at the corner exactly.
        corner = (np.isin(pos[:, 0], (0, nx)) & np.isin(pos[:, 1], (0, ny)))
        out[inverse[corner]] = pos[corner]
    return out


def _invalid_cells(pos, offsets, corners, box_px):
    """Polygons (pixel units) that are not simple or not positively oriented."""
    nxt = _next(offsets)
    owner = np.repeat(np.arange(offsets.size - 1), np.diff(offsets))
    if box_px is None:
        poly = pos[corners]
    else:
        sides = pos[corners[nxt]] - pos[corners]
        sides -= box_px * np.round(sides / box_px)
        csum = np.cumsum(sides, axis=0) - sides
        starts = np.repeat(offsets[:-1], np.diff(offsets))
        poly = pos[corners[starts]] + csum - csum[starts]
    p, q = poly, poly[nxt]
    cross = p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0]
    area2 = np.bincount(owner, weights=cross, minlength=offsets.size - 1)
    bad = (area2 <= 0) | _not_simple(poly, offsets)
    return np.flatnonzero(bad)


# ------------------------------------------------------------------ the network
def _network(built, lab, cell_ids, h, periodic, border, length_unit, report):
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
    lut = np.zeros(int(lab.max()) + 1, dtype=np.int32)
    lut[values] = np.arange(1, values.size + 1, dtype=np.int32)
    cells = lut[lab]
    report["medium_holes"] = _medium_holes(lab, periodic)
    border_cells = np.zeros(values.size + 1, dtype=bool)
    if not periodic:
        border_cells[np.concatenate([cells[0], cells[-1], cells[:, 0], cells[:, -1]])] = True
    medium_cells = np.zeros(values.size + 1, dtype=bool)
    for a, b in _neighbour_pairs(cells, periodic):
        medium_cells[a[b == 0]] = True
        medium_cells[b[a == 0]] = True
    border_cells, medium_cells = border_cells[1:], medium_cells[1:]
    nb = side_nb
    side_outside = np.full(nb.shape, Outside.MEDIUM, dtype=np.int8)
    if border != "medium":
        side_outside[nb == _BORDER] = Outside.UNKNOWN
    net = CellNetwork.from_polygons(
        built.vertices * h, offsets, corners, box=box, cell_ids=cell_ids[values],
        side_outside=side_outside, length_unit=length_unit,
    )
    outside = np.full(net.n_edges, "", dtype="<U6")
    outside[net.cell_edges[nb == 0]] = "medium"
    outside[net.cell_edges[nb == _BORDER]] = "border"
    medium = outside == "medium"
    if border == "medium":
        medium |= outside == "border"
    net.metadata.update({
        "source": "extract_network",
        "edge_outside": outside,
        "medium_edges": medium,
        "border_cells": border_cells,
        "vertex_added": built.added,
        "pixel_areas": pixel_areas.astype(np.int64),
        "labels": cells,
        "extraction": report,
    })
    return net


def _medium_holes(lab, periodic):
    """0-regions (4-connected) that do not reach the image border (all of them if periodic)."""
    zero = lab == 0
    if not zero.any():
        return 0
    comp, n = ndimage.label(zero)
    if periodic:
        a = np.concatenate([comp[:, -1], comp[-1, :]])
        b = np.concatenate([comp[:, 0], comp[0, :]])
        join = (a > 0) & (b > 0) & (a != b)
        if join.any():
            import scipy.sparse as sp
            from scipy.sparse.csgraph import connected_components

            g = sp.coo_matrix((np.ones(join.sum()), (a[join], b[join])), shape=(n + 1, n + 1))
            n_comp, _ = connected_components(g, directed=False)
            return int(n_comp - 1)
        return int(n)
    edge = np.unique(np.concatenate([comp[0], comp[-1], comp[:, 0], comp[:, -1]]))
    return int(n - np.count_nonzero(edge))
