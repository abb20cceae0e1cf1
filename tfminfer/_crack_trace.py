"""Boundary loops of a label image, traced along pixel sides, and its junction corners.

Everything here is in pixel units on the *pixel-corner lattice*: pixel
``(row, col)`` is the square between corners ``(row, col)`` and
``(row + 1, col + 1)``. A *crack* is one pixel side, directed so that the cell
being traced lies on its left in ``(x, y) = (col, row)``; following cracks
gives every cell's boundary loops, outer loops with positive signed area and
holes with negative area. :func:`vertex_map` finds the corners where three or
more values meet, the candidate vertices of the network. Used by
:mod:`tfminfer.extract` (``docs/extract.md``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

#: Value of the pixels beyond the image border of an open image.
BORDER = -1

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


class Loops(NamedTuple):
    """Every boundary loop of every cell, in pixel units (see :func:`trace_loops`)."""

    path_i: np.ndarray  # (P,) row of each loop corner, unwrapped
    path_j: np.ndarray  # (P,) col of each loop corner, unwrapped
    path_nb: np.ndarray  # (P,) value across the crack leaving it: a cell, 0, or BORDER
    loop_cell: np.ndarray  # (L,) cell (label value) of each loop
    loop_off: np.ndarray  # (L + 1,) loop k is path[loop_off[k]:loop_off[k + 1]]
    loop_area2: np.ndarray  # (L,) twice the signed area in (col, row) [px^2]
    loop_closed: np.ndarray  # (L,) bool: closed without wrapping the periodic box


def trace_loops(lab, periodic) -> Loops:
    """Every boundary loop of every cell of ``lab`` (values > 0), see :func:`_trace_kernel`."""
    if periodic:
        pad = np.pad(lab, 1, mode="wrap")
    else:
        pad = np.pad(lab, 1, constant_values=BORDER)
    # The labels' own integer type (int32 from extract): an int64 copy took 8 bytes per pixel.
    return Loops(*_trace_kernel(pad, periodic, _DI, _DJ, _LEFT_R, _LEFT_C,
                                _RIGHT_R, _RIGHT_C))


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



def vertex_map(lab, periodic):
    """Vertex id of every pixel corner (``-1`` for none) and the vertices' corner (row, col).

    Corner ``(i, j)`` is shared by pixels ``(i - 1, j - 1), (i - 1, j), (i, j - 1), (i, j)``;
    it is a vertex when they hold three or more distinct values (beyond the border of an
    open image counts as one more value), or when it is an image corner of a cell.
    """
    if periodic:
        pad = np.pad(lab, ((1, 0), (1, 0)), mode="wrap")
    else:
        pad = np.pad(lab, 1, constant_values=BORDER)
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

