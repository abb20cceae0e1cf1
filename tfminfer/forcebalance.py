"""Force balance as linear operators: from pressures and edge tensions to forces.

Every interaction force in a tissue of cells with pressures ``Pi`` (C,) and
edge tensions ``T`` (E,) is linear in them. This module assembles the two
operators that both the synthetic experiment (forward) and inference
(inverse) use, as sparse matrices acting on ``[Pi; T]`` (C + E columns):

- :func:`vertex_operator`, two rows per vertex: the force at vertex ``a``,
  ``sum_edges T_e u_e(a) + (1/2) (Pi_left - Pi_right) n_LR |l_e|`` (SI Eq.
  "decomposed"), ``u_e(a)`` the unit vector from ``a`` along edge ``e``;
- :func:`grid_operator`, two rows per square grid element ``S``: the tension
  forces at the vertices inside ``S`` plus the pressure-jump line load
  ``(Pi_left - Pi_right) n_LR`` integrated over the length of each edge inside
  ``S`` (found by exact clipping of the edges at the grid lines). This equals
  the interaction force through the boundary of ``S`` (tension point forces
  where edges cross it, pressure on it), the traction ``∫_S t dA`` it exerts.

``n_LR`` is the unit normal from the left cell to the right one. The outside
(``-1``) is the medium (pressure 0, no tension): its pressure column does not
exist. Rows are ordered ``(x, y)`` per vertex, and per element ``k = iy * nx + ix``.

Curved edges (``network.edge_curvatures``): a tension pulls each end along
the arc's tangent there instead of the chord, and the arc's own curvature load
``-T kappa n_LR`` joins the pressure jump along the chord, so an edge loads
its ends and elements with ``(Pi_left - Pi_right - T kappa) n_LR`` per unit
length plus its end tangent forces. An arc in Young–Laplace balance thus
transmits only the tangent forces (the junction balance of
:mod:`tfminfer.shape_inference`), and a straight edge (``kappa = 0``) gives
exactly the paper's vertex model above. The loads stay on the chord: for the
elements an arc crosses that is accurate while its sagitta is small against an
element.

The TFM point spread (``psf``): a measured traction field is not the true
traction but its convolution with the method's point-spread function (PIV
windows, FTTC regularisation), integrated over each element. With ``psf = s >
0`` :func:`grid_operator` models that for a Gaussian of standard deviation
``s``: every force (each vertex's tension forces, and the line loads sampled
along each edge at most ``s / 2`` apart, :func:`force_points`) is shared among
the elements around it by the Gaussian's integral over each element,
``[Phi((x1 - x) / s) - Phi((x0 - x) / s)] * [...]_y`` (:func:`spread_kernel`).
The spread keeps the net force and the first moment of a point force exactly
(it is symmetric), and ``psf = 0`` is the exact element assignment above: a
vertex that moves by a pixel moves its force smoothly instead of jumping to
the next element.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.special import ndtr

from tfminfer import _checks
from tfminfer.errors import InputError
from tfminfer.grid import Grid
from tfminfer.network import CellNetwork, edge_tangents, edge_vectors

__all__ = ["ForcePoints", "edge_pieces", "force_points", "grid_for", "grid_operator",
           "spread_kernel", "vertex_element", "vertex_operator"]

#: Half-width of the Gaussian point spread kept, in standard deviations.
PSF_TRUNCATE = 3.0
# Entries of the spread kernel made at once (its work arrays: ~50 bytes each).
_KERNEL_ENTRIES = 1 << 22


def grid_for(network: CellNetwork, *, element_size, origin=None, shape=None) -> Grid:
    """The grid of side ``element_size`` for a network.

    A periodic network's grid starts at (0, 0) and covers its box; an open
    network's starts at ``origin`` (default: the lowest vertex coordinates)
    and has ``shape`` ``(ny, nx)`` (default: enough to cover every vertex).
    """
    h = _checks.positive_float(element_size, "element_size", unit="length")
    if network.box is not None:
        if origin is not None or shape is not None:
            raise InputError("a periodic network's grid covers its box from (0, 0); "
                             "leave origin and shape unset")
        box = np.asarray(network.box)
        nx, ny = np.ceil(box / h - 1e-9).astype(int)
        grid = Grid((0.0, 0.0), h, (int(ny), int(nx)), tuple(float(b) for b in box))
    else:
        v = network.vertices
        o = v.min(axis=0) if origin is None else np.asarray(origin, dtype=float).reshape(2)
        if shape is None:
            nx, ny = np.floor((v.max(axis=0) - o) / h).astype(int) + 1
        else:
            ny, nx = (int(s) for s in shape)
        grid = Grid((float(o[0]), float(o[1])), h, (int(ny), int(nx)))
    if grid.n_elements > 2**26 or min(grid.shape) < 1:
        raise InputError(f"element_size {h:g} gives a grid of {grid.shape[1]} x {grid.shape[0]} "
                         "elements; choose an element size between the cell size and the tissue "
                         "size")
    return grid


@njit(cache=True)
def _pieces(starts, vecs, h, origin, period, nx, ny):
    """Split every edge at grid lines (and box sides); return (edge, element, length) of each piece.

    Edge ``e`` runs from ``starts[e]`` along ``vecs[e]``. In a periodic domain
    (``period > 0``) break points also fall on the box sides, beyond which
    element indices wrap. Pieces whose midpoint falls outside an open grid get
    element ``-1``.
    """
    n_edges = starts.shape[0]
    cap = 4 * n_edges + 16
    out_e = np.empty(cap, dtype=np.int64)
    out_k = np.empty(cap, dtype=np.int64)
    out_w = np.empty(cap)
    n_out = 0
    ts = np.empty(64)
    for e in range(n_edges):
        length = np.sqrt(vecs[e, 0] ** 2 + vecs[e, 1] ** 2)
        if length == 0.0:
            continue
        need = int((abs(vecs[e, 0]) + abs(vecs[e, 1])) / h) + 16
        if need > ts.shape[0]:
            ts = np.empty(2 * need)
        m = 0
        ts[m] = 0.0
        m += 1
        for ax in range(2):
            a = starts[e, ax]
            d = vecs[e, ax]
            if d == 0.0:
                continue
            lo = min(a, a + d)
            hi = max(a, a + d)
            if period[ax] > 0.0:
                k_last = int(np.floor(period[ax] / h))
                m0 = int(np.floor((lo - origin[ax]) / period[ax]))
                m1 = int(np.floor((hi - origin[ax]) / period[ax]))
                for mm in range(m0, m1 + 1):
                    # Lines of this period: base + k h for 0 <= k h <= L, and the box side.
                    base = origin[ax] + mm * period[ax]
                    k0 = max(int(np.ceil((lo - base) / h)), 0)
                    k1 = min(int(np.floor((hi - base) / h)), k_last)
                    for k in range(k0, k1 + 1):
                        t = (base + k * h - a) / d
                        if 0.0 < t < 1.0:
                            ts[m] = t
                            m += 1
                    t = (base + period[ax] - a) / d
                    if 0.0 < t < 1.0:
                        ts[m] = t
                        m += 1
            else:
                for k in range(int(np.ceil((lo - origin[ax]) / h)),
                               int(np.floor((hi - origin[ax]) / h)) + 1):
                    t = (origin[ax] + k * h - a) / d
                    if 0.0 < t < 1.0:
                        ts[m] = t
                        m += 1
        ts[m] = 1.0
        m += 1
        piece_ts = np.sort(ts[:m])
        for p in range(m - 1):
            t0 = piece_ts[p]
            t1 = piece_ts[p + 1]
            if t1 <= t0:
                continue
            mx = starts[e, 0] + 0.5 * (t0 + t1) * vecs[e, 0]
            my = starts[e, 1] + 0.5 * (t0 + t1) * vecs[e, 1]
            if period[0] > 0.0:
                mx = origin[0] + (mx - origin[0]) % period[0]
            if period[1] > 0.0:
                my = origin[1] + (my - origin[1]) % period[1]
            ix = int(np.floor((mx - origin[0]) / h))
            iy = int(np.floor((my - origin[1]) / h))
            if n_out == cap:
                cap *= 2
                out_e = _grow_int(out_e, cap)
                out_k = _grow_int(out_k, cap)
                out_w = _grow_float(out_w, cap)
            out_e[n_out] = e
            out_k[n_out] = iy * nx + ix if (0 <= ix < nx and 0 <= iy < ny) else -1
            out_w[n_out] = (t1 - t0) * length
            n_out += 1
    return out_e[:n_out], out_k[:n_out], out_w[:n_out]


@njit(cache=True)
def _grow_int(a, cap):
    b = np.empty(cap, dtype=np.int64)
    b[: a.shape[0]] = a
    return b


@njit(cache=True)
def _grow_float(a, cap):
    b = np.empty(cap)
    b[: a.shape[0]] = a
    return b


def edge_pieces(network: CellNetwork, grid: Grid):
    """Pieces of every edge inside each grid element.

    Returns
    -------
    edge : (K,) int
        Edge id of each piece.
    element : (K,) int
        Flat element index ``iy * nx + ix``, ``-1`` outside an open grid.
    length : (K,) float
        Piece length [length]; the pieces of an edge sum to its length.
    """
    starts = np.ascontiguousarray(network.vertices[network.edges[:, 0]], dtype=float)
    period = np.zeros(2) if grid.period is None else np.asarray(grid.period, dtype=float)
    return _pieces(starts, np.ascontiguousarray(edge_vectors(network)), grid.spacing,
                   np.asarray(grid.origin, dtype=float), period, grid.shape[1], grid.shape[0])


def vertex_element(network: CellNetwork, grid: Grid) -> np.ndarray:
    """Flat element index holding each vertex, ``(V,)``; ``-1`` outside an open grid."""
    pos = network.vertices - np.asarray(grid.origin)
    if grid.period is not None:
        pos = np.mod(pos, np.asarray(grid.period))
    idx = np.floor(pos / grid.spacing).astype(np.int64)
    ny, nx = grid.shape
    inside = (idx[:, 0] >= 0) & (idx[:, 0] < nx) & (idx[:, 1] >= 0) & (idx[:, 1] < ny)
    return np.where(inside, idx[:, 1] * nx + idx[:, 0], -1)


def _unit_and_normal(network):
    vec = edge_vectors(network)
    length = np.hypot(vec[:, 0], vec[:, 1])
    safe = np.where(length > 0, length, 1.0)
    unit = np.where(length[:, None] > 0, vec / safe[:, None], 0.0)
    normal = np.column_stack([unit[:, 1], -unit[:, 0]])  # left -> right
    return unit, normal, length


def _tension_entries(network, vertex_row, n_cells):
    """COO entries of edge-tension columns: the edge's tangent at each end (``+u`` at srce,
    ``-u`` at trgt for a straight edge), in the rows of that end's vertex."""
    tangents = edge_tangents(network)
    rows, cols, vals = [], [], []
    e = np.arange(network.n_edges)
    for end in (0, 1):
        r0 = vertex_row[network.edges[:, end]]
        ok = r0 >= 0
        for comp in range(2):
            rows.append((2 * r0 + comp)[ok])
            cols.append((n_cells + e)[ok])
            vals.append(tangents[ok, end, comp])
    return rows, cols, vals


def _line_load_entries(network, normal, edge, row, weight):
    """COO entries of the load ``(Pi_left - Pi_right - T kappa) n`` that edge pieces put
    on their rows: ``weight`` is each piece's share of its edge's chord [length].

    Pressure columns get ``+w n`` for the left cell and ``-w n`` for the right;
    an arc's tension column ``-kappa w n``: an arc pulls its ends along its
    tangents, ``T sin(theta)`` further towards its bulge than a chord would,
    and this takes it back, so that an arc in Young–Laplace balance
    (``P_left - P_right = T kappa``) leaves exactly its tangent forces.
    """
    kappa = network.edge_curvatures[edge]
    rows, cols, vals = [], [], []
    placed = row >= 0
    for comp in range(2):
        load = weight * normal[edge, comp]
        for side, sign in ((0, 1.0), (1, -1.0)):
            cell = network.edge_cells[edge, side]
            ok = (cell >= 0) & placed
            rows.append((2 * row + comp)[ok])
            cols.append(cell[ok])
            vals.append((sign * load)[ok])
        ok = (kappa != 0) & placed
        rows.append((2 * row + comp)[ok])
        cols.append((network.n_cells + edge)[ok])
        vals.append((-kappa * load)[ok])
    return rows, cols, vals


def vertex_operator(network: CellNetwork) -> sp.csr_matrix:
    """Force at every vertex as a linear map of ``[Pi (C); T (E)]``, ``(2V, C + E)`` sparse."""
    _, normal, length = _unit_and_normal(network)
    e = np.arange(network.n_edges)
    rows, cols, vals = _tension_entries(network, np.arange(network.n_vertices), network.n_cells)
    for end in (0, 1):
        more = _line_load_entries(network, normal, e, network.edges[:, end], 0.5 * length)
        rows += more[0]
        cols += more[1]
        vals += more[2]
    shape = (2 * network.n_vertices, network.n_cells + network.n_edges)
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=shape)


@dataclass(frozen=True, eq=False)
class ForcePoints:
    """Where a network's forces act, for spreading them by a point-spread function.

    Points ``0 .. V-1`` are the vertices (their tension forces); the rest
    sample the edges' line loads (midpoints of equal parts of each chord).

    Attributes
    ----------
    positions : (N, 2) ndarray
        Point positions [length] (periodic networks: wrapped into the box).
    edge : (N,) ndarray of int
        Edge sampled by each point, ``-1`` for the vertex points.
    length : (N,) ndarray
        Length of chord each sample point stands for [length]; 0 for vertices.
    n_vertices : int
    """

    positions: np.ndarray
    edge: np.ndarray
    length: np.ndarray
    n_vertices: int


def force_points(network: CellNetwork, *, spacing) -> ForcePoints:
    """The vertices, and points at most ``spacing`` apart along every edge's chord.

    Parameters
    ----------
    network : CellNetwork
    spacing : float
        Largest distance between sample points [length]; the line loads are
        integrated by the midpoint rule on this spacing.
    """
    h = _checks.positive_float(spacing, "spacing", unit="length")
    vec = edge_vectors(network)
    length = np.hypot(vec[:, 0], vec[:, 1])
    return force_points_in_parts(network, np.maximum(np.ceil(length / h).astype(np.int64), 1))


def force_points_in_parts(network: CellNetwork, parts) -> ForcePoints:
    """The vertices, and the midpoints of ``parts[e]`` equal parts of every edge ``e``'s
    chord (:func:`force_points` with the parts given, e.g. those of another network)."""
    vec = edge_vectors(network)
    length = np.hypot(vec[:, 0], vec[:, 1])
    edge = np.repeat(np.arange(network.n_edges), parts)
    first = np.concatenate([[0], np.cumsum(parts)[:-1]])
    t = (np.arange(edge.size) - np.repeat(first, parts) + 0.5) / parts[edge]
    samples = network.vertices[network.edges[edge, 0]] + t[:, None] * vec[edge]
    positions = np.vstack([network.vertices, samples])
    if network.box is not None:
        positions = np.mod(positions, np.asarray(network.box, dtype=float))
    return ForcePoints(
        positions=positions,
        edge=np.concatenate([np.full(network.n_vertices, -1), edge]),
        length=np.concatenate([np.zeros(network.n_vertices), (length / parts)[edge]]),
        n_vertices=network.n_vertices)


def _axis_weights(coord, origin, h, n, period, psf, reach):
    """Share of a unit Gaussian at each ``coord`` falling in elements ``i0 - reach .. i0 + reach``
    along one axis: ``(index (N, 2 reach + 1), weight (N, 2 reach + 1))``; index -1 is off
    an open grid.

    The Gaussian is cut at ``PSF_TRUNCATE`` standard deviations each side of the point and
    scaled to sum to 1, so that the cut-off loses no force and keeps the centroid.
    """
    i0 = np.floor((coord - origin) / h).astype(np.int64)
    k = i0[:, None] + np.arange(-reach, reach + 1)
    if period is None:
        lo = origin + h * k
        hi = lo + h
        index = np.where((k >= 0) & (k < n), k, -1)
    else:
        # One period's element boundaries: the last element is partial when h does not divide it.
        bounds = origin + h * np.arange(n + 1, dtype=float)
        bounds[-1] = origin + period
        wrap, index = np.divmod(k, n)
        lo = bounds[index] + wrap * period
        hi = bounds[index + 1] + wrap * period
    c = coord[:, None]
    # Cut symmetrically about the point, so that the spread keeps its centroid.
    upper = np.clip((hi - c) / psf, -PSF_TRUNCATE, PSF_TRUNCATE)
    lower = np.clip((lo - c) / psf, -PSF_TRUNCATE, PSF_TRUNCATE)
    weight = ndtr(upper) - ndtr(lower)
    weight /= weight.sum(axis=1, keepdims=True)
    return index, np.where(index >= 0, weight, 0.0)


def spread_kernel(positions, grid: Grid, psf) -> sp.csr_matrix:
    """Share of a point force at each position that a Gaussian point spread puts in each element.

    Parameters
    ----------
    positions : (N, 2) array_like
        Where the forces act [length].
    grid : Grid
    psf : float
        Standard deviation of the Gaussian [length], > 0; cut at
        :data:`PSF_TRUNCATE` standard deviations.

    Returns
    -------
    (n_elements, N) scipy.sparse.csr_matrix
        Column ``j`` holds the fraction of a force at point ``j`` that each
        element receives; columns sum to 1 (up to the cut-off) except where
        the spread reaches beyond an open grid.
    """
    s = _checks.positive_float(psf, "psf", unit="length")
    pos = np.asarray(positions, dtype=float).reshape(-1, 2)
    h = grid.spacing
    reach = int(np.ceil(PSF_TRUNCATE * s / h))
    ny, nx = grid.shape
    px, py = (None, None) if grid.period is None else grid.period
    # Column by column in chunks of points, so that the work arrays stay small: a spread of
    # 3 elements puts each force in 19^2 elements, ~1e8 entries on an 8192^2 frame, whose
    # (force, element) triplets whole took ~10 GB.
    n_p = pos.shape[0]
    step = max(1, _KERNEL_ENTRIES // (2 * reach + 1) ** 2)
    chunks = [_kernel_columns(pos[lo:lo + step], grid, s, reach)
              for lo in range(0, n_p, step)]
    if not chunks:
        return sp.csr_matrix((grid.n_elements, 0))
    counts = np.concatenate([np.diff(c.indptr) for c in chunks])
    indptr = np.concatenate([[0], np.cumsum(counts)])
    kernel = sp.csc_matrix((np.concatenate([c.data for c in chunks]),
                            np.concatenate([c.indices for c in chunks]), indptr),
                           shape=(grid.n_elements, n_p))
    del chunks
    return kernel.tocsr()


def _kernel_columns(pos, grid, s, reach):
    """:func:`spread_kernel` of the points ``pos (N', 2)`` as a canonical csc_matrix."""
    h = grid.spacing
    ny, nx = grid.shape
    px, py = (None, None) if grid.period is None else grid.period
    ix, wx = _axis_weights(pos[:, 0], grid.origin[0], h, nx, px, s, reach)
    iy, wy = _axis_weights(pos[:, 1], grid.origin[1], h, ny, py, s, reach)
    weight = (wy[:, :, None] * wx[:, None, :]).reshape(pos.shape[0], -1)
    element = (iy[:, :, None] * nx + ix[:, None, :]).reshape(pos.shape[0], -1)
    ok = (iy[:, :, None] >= 0) & (ix[:, None, :] >= 0)
    ok = ok.reshape(pos.shape[0], -1) & (weight > 0)
    point = np.broadcast_to(np.arange(pos.shape[0])[:, None], weight.shape)
    # Sum duplicates: a wide spread on a small periodic grid wraps onto itself (within
    # one column, so in the same order as over all points at once).
    kernel = sp.csc_matrix((weight[ok], (element[ok], point[ok])),
                           shape=(grid.n_elements, pos.shape[0]))
    kernel.sum_duplicates()
    return kernel


def _point_forces(network, points):
    """Force at every point of ``points`` as a linear map of ``[Pi; T]``, ``(2N, C + E)``."""
    _, normal, _ = _unit_and_normal(network)
    rows, cols, vals = _tension_entries(network, np.arange(network.n_vertices),
                                        network.n_cells)
    sample = np.arange(points.n_vertices, points.edge.size)
    more = _line_load_entries(network, normal, points.edge[sample], sample,
                              points.length[sample])
    rows += more[0]
    cols += more[1]
    vals += more[2]
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(2 * points.edge.size, network.n_cells + network.n_edges))


def grid_operator(network: CellNetwork, grid: Grid, *, psf=0.0, pieces=None,
                  vertex_elements=None, points=None, kernel=None):
    """Force in every grid element as a linear map of ``[Pi (C); T (E)]``.

    Parameters
    ----------
    network : CellNetwork
    grid : Grid
    psf : float
        Standard deviation of the Gaussian point spread of the tractions
        [length]; 0 (default) assigns every force to the element it acts in.
    pieces, vertex_elements : optional
        For ``psf = 0``: the results of :func:`edge_pieces` and
        :func:`vertex_element`, when the caller already has them.
    points, kernel : optional
        For ``psf > 0``: the results of :func:`force_points` (spacing
        ``psf / 2``) and :func:`spread_kernel` of their positions.

    Returns
    -------
    operator : (2 n_elements, C + E) scipy.sparse.csr_matrix
    outside : (2, C + E) scipy.sparse.csr_matrix
        The same map for everything that falls outside an open grid (its
        product with the unknowns is the force the grid misses).
    """
    psf = _checks.nonnegative_float(psf, "psf", unit="length")
    if psf > 0:
        if points is None:
            points = force_points(network, spacing=psf / 2)
        if kernel is None:
            kernel = spread_kernel(points.positions, grid, psf)
        forces = _point_forces(network, points)
        kernel = kernel.tocsr()
        # x and y rows of each element interleaved: kron(kernel, I_2) @ forces, without the
        # kron's copy of the kernel (two entries per entry, in COO).
        parts = [(kernel @ forces[c::2]).tocsr() for c in (0, 1)]
        missed = [np.asarray(forces[c::2].sum(axis=0) - parts[c].sum(axis=0)).ravel()
                  for c in (0, 1)]
        n_el = kernel.shape[0]
        order = np.column_stack([np.arange(n_el), n_el + np.arange(n_el)]).ravel()
        operator = sp.vstack(parts, format="csr")[order]
        return operator, sp.csr_matrix(np.vstack(missed))
    n_el = grid.n_elements
    vrow = vertex_element(network, grid) if vertex_elements is None else vertex_elements
    # Rows beyond the grid are collected in one extra element, index n_el.
    vrow = np.where(vrow >= 0, vrow, n_el)
    rows, cols, vals = _tension_entries(network, vrow, network.n_cells)
    edge, element, length = edge_pieces(network, grid) if pieces is None else pieces
    element = np.where(element >= 0, element, n_el)
    _, normal, _ = _unit_and_normal(network)
    more = _line_load_entries(network, normal, edge, element, length)
    rows += more[0]
    cols += more[1]
    vals += more[2]
    full = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(2 * (n_el + 1), network.n_cells + network.n_edges),
    )
    return full[: 2 * n_el], full[2 * n_el:]
