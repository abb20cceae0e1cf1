"""Errors in the variables: the attenuation of tensions by junction-position errors, undone.

The traction inference fits ``A(x) theta = t``, the force-balance operator
``A`` (:func:`tfminfer.inference.grid_system`) built from the junction
positions ``x``, by penalised least squares,

``theta_hat = (A'A + W)^-1 A' t``

(``W = w^2 L'L`` for the smoothness prior, the shape prior's penalty for
:mod:`tfminfer.shape_prior`). On a segmented image ``x`` is off by a fraction
of a pixel; then ``A = A_true + E`` with ``E`` random, and ``theta_hat`` is
biased towards zero (regression dilution): on average ``A'A`` grows by
``E[E'E]`` while ``A't`` does not. The damage is largest where ``A_true'A_true``
is small: the uniform-tension mode is nearly a null mode of ``A`` (a junction
whose tensions balance exerts no force), so the tissue's mean tension, and
with it its mean stress, comes out low by several percent at 0.1-0.2 px of
junction error (20 px per cell).

:func:`operator_noise` computes ``E[E'E] = sum_v s_v^2 sum_k J_vk' J_vk`` and
``E[E]`` to leading order, ``s_v`` the standard deviation of each coordinate
of vertex ``v``, ``J_vk = dA/dx_vk`` by central finite differences. Moving a
vertex changes only the columns of the cells around it, so the vertices are
coloured (no two of one colour share a cell) and all vertices of a colour are
moved at once: the cost is a few dozen operator builds whatever the size of
the tissue.

:func:`corrected_infer` removes the estimate's leading-order bias. Expanding
``theta_hat(E)`` to second order in ``E`` about the observed operator (``M =
A'A + W``, ``r = t - A theta_hat``),

``E[theta_hat] - theta ~ -M^-1 (C theta + T - E[E]'r + A'E[E] theta)``,

``C theta = E[E'E] theta`` (the classical attenuation) and ``T = E[(A'E + E'A)
M^-1 (E'r - A'E theta)]``, the part of the noise the fit absorbs into its other
unknowns (errors along the columns of ``A`` do not attenuate). ``T`` takes one
solve with ``M`` per vertex coordinate, which makes the cost grow faster than the
tissue (3, 25 and 103 s for 400, 1 600 and 3 200 cells on a loaded machine,
half of it or more in those solves). Subtracting only ``C`` (corrected normal
equations, ``(A'A - C + W)^-1 A't``) over-corrects wherever ``T`` matters: by a
factor of about 5 on the liquid tissue (docs/validation/attenuation.md).

GCV reads the residual the junction errors cause as traction noise and raises
the smoothness weight, and a larger weight lowers the fitted mean tension too;
a GCV weight is therefore chosen again with that share of the residual taken
out (``reweight``). The shape prior keeps its plain (evidence) weight.

Assumptions and limits: independent, isotropic Gaussian junction errors of
known size (:data:`JUNCTION_STD_PX` by default), small enough for the
expansion. With the shape prior only the operator's noise is corrected, not
that of the areas and perimeters of the shape law itself, so ``kp`` keeps part
of its attenuation.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from threadpoolctl import threadpool_limits

from tfminfer import inference
from tfminfer.errors import InputError
from tfminfer.forcebalance import (
    force_points,
    force_points_in_parts,
    grid_operator,
    spread_kernel,
)
from tfminfer.inference import ForceBalanceSystem, Inference
from tfminfer.network import CellNetwork, cell_areas, cell_perimeters
from tfminfer.traction import TractionField

__all__ = ["JUNCTION_STD_PX", "OperatorNoise", "corrected_infer", "operator_noise"]

#: Default standard deviation of each coordinate of a junction extracted with sub-pixel
#: refinement on membrane images at about 20 px per cell [px]: the RMS distance of the
#: extracted junctions to the true vertices on the synthetic experiments is 0.12-0.19 px
#: (docs/validation/pipeline.md), sqrt(2) times the per-coordinate value.
JUNCTION_STD_PX = 0.11
#: Smallest finite-difference step, relative to the point spread (or to the element size
#: without one). The step is otherwise the junction error itself: what matters is the
#: operator's change averaged over the errors, and the operator has kinks on smaller
#: scales (the point spread is cut at 3 standard deviations), where a step of 1e-3 psf
#: gave second differences 30 % off the Monte-Carlo mean at 0.003 cell diameters.
FD_STEP = 1e-3
#: Largest number of unknowns for which the shape prior's correction is computed (its
#: penalty is dense: the shape law ties every cell to the fitted parameters).
SHAPE_DENSE_LIMIT = 2500
# Vertices whose bias terms are computed together (work arrays of rows x this many).
_VERTEX_BATCH = 64


def _junction_stds(network, junction_std):
    s = np.asarray(junction_std, dtype=float)
    if s.ndim == 0:
        s = np.full(network.n_vertices, float(s))
    if s.shape != (network.n_vertices,) or not np.isfinite(s).all() or (s < 0).any():
        raise InputError(
            f"junction_std must be one standard deviation >= 0 [length] or one per vertex, "
            f"shape ({network.n_vertices},); got {np.asarray(junction_std).shape} values "
            f"{np.asarray(junction_std).ravel()[:3].tolist()}...; give the junction position "
            "error in the network's length unit (e.g. JUNCTION_STD_PX * pixel_size)")
    return s


def _operator_builder(network, grid, psf):
    """A function from vertex positions ``(V, 2)`` to the raw ``(2 n_el, C + E)`` operator."""
    if psf == 0:
        def build(vertices):
            moved = dataclasses.replace(network, vertices=vertices)
            return grid_operator(moved, grid)[0]
        return build
    # A moved network samples each edge as the base network does: a part more or less
    # where a length crosses a multiple of the spacing is a jump of the quadrature, which
    # a finite difference would read as a huge derivative.
    base = force_points(network, spacing=psf / 2)
    parts = np.bincount(base.edge[base.n_vertices:], minlength=network.n_edges)

    def build(vertices):
        moved = dataclasses.replace(network, vertices=vertices)
        points = force_points_in_parts(moved, parts)
        kernel = spread_kernel(points.positions, grid, psf)
        return grid_operator(moved, grid, psf=psf, points=points, kernel=kernel)[0]
    return build


def _system_rows(system):
    """A function from the raw operator to ``system.matrix``'s rows (moment rows included)."""
    cmap, _, _ = inference._column_map(system.network, system.tension_model)
    on_grid = system.row_index >= 0
    rows = 2 * system.row_index[on_grid] + system.row_component[on_grid]
    moment = system.diagnostics.get("moment_rows")
    if moment is not None:
        grid = system.grid
        keep = np.zeros(grid.n_elements)
        keep[system.row_index[on_grid]] = 1.0
        xs, ys = grid.centres()
        cx, cy = (c.ravel() for c in np.meshgrid(xs, ys))
        dx = sp.csr_matrix(keep * (cx - moment["origin"][0]))
        dy = sp.csr_matrix(keep * (cy - moment["origin"][1]))
        weight = moment["weight"]

    def rows_of(raw):
        operator = (raw @ cmap).tocsr()
        matrix = operator[rows]
        if moment is None:
            return matrix
        gx, gy = operator[0::2], operator[1::2]
        coef = sp.vstack([dx @ gx, dy @ gy, 0.5 * (dx @ gy + dy @ gx)])
        return sp.vstack([matrix, weight * coef]).tocsr()
    return rows_of


def _column_owners(system):
    """Vertex-to-column incidence: which unknowns each vertex's position enters, ``(V, n)``.

    A vertex moves its edges (their tension and line load), which touch only the cells
    beside those edges: their pressures and tensions (and, in the edge model, the
    edges' own tensions).
    """
    net = system.network
    v, c, e = net.n_vertices, net.n_cells, net.n_edges
    ends = np.repeat(net.edges, 2, axis=1).ravel()
    cells = np.tile(net.edge_cells, (1, 2)).ravel()
    ok = cells >= 0
    vertex_cell = sp.csr_matrix((np.ones(ok.sum()), (ends[ok], cells[ok])), shape=(v, c))
    vertex_edge = sp.csr_matrix((np.ones(2 * e), (net.edges.ravel(), np.repeat(np.arange(e),
                                                                                2))),
                                shape=(v, e))
    is_edge = (system.column_kind == "tension") & (system.tension_model == "edge")
    n = system.column_kind.size
    pick_cell = sp.csr_matrix((np.ones((~is_edge).sum()),
                               (system.column_index[~is_edge], np.flatnonzero(~is_edge))),
                              shape=(c, n))
    pick_edge = sp.csr_matrix((np.ones(is_edge.sum()),
                               (system.column_index[is_edge], np.flatnonzero(is_edge))),
                              shape=(e, n))
    owners = vertex_cell @ pick_cell + vertex_edge @ pick_edge
    owners.data[:] = 1.0
    return owners.tocsr(), vertex_cell.tocsr()


def _colours(vertex_cell):
    """Greedy colouring of the vertices such that no two of a colour share a cell."""
    conflict = (vertex_cell @ vertex_cell.T).tocsr()
    n = conflict.shape[0]
    colour = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        taken = colour[conflict.indices[conflict.indptr[i]:conflict.indptr[i + 1]]]
        used = np.zeros(taken.size + 2, dtype=bool)
        used[taken[(taken >= 0) & (taken < used.size)]] = True
        colour[i] = int(np.argmin(used))
    return colour


class OperatorNoise(NamedTuple):
    """What junction-position errors do to the force-balance operator, to second order.

    Attributes
    ----------
    gram : (n, n) scipy.sparse.csr_matrix
        ``E[E'E]`` to leading order, ``sum_v s_v^2 sum_k J_vk' J_vk``: symmetric positive
        semi-definite, in the units of ``system.matrix``'s square; nonzero only between
        unknowns of cells that share a vertex.
    mean : (m, n) scipy.sparse.csr_matrix
        ``E[E]`` to leading order, ``(1/2) sum_v s_v^2 sum_k d^2 A / dx_vk^2``: the bias of
        the operator itself (e.g. a noisy short edge's direction is on average shortened).
    """

    gram: sp.csr_matrix
    mean: sp.csr_matrix


def _check_system(system):
    if not isinstance(system, ForceBalanceSystem) or system.row_kind != "element":
        raise InputError("system must be a grid ForceBalanceSystem (tfminfer.inference."
                         f"grid_system); got {type(system).__name__}"
                         + (f" of {system.row_kind} rows" if isinstance(
                             system, ForceBalanceSystem) else ""))


def _moves(system, stds, psf, step):
    """The operator around each colour group's vertices moved along each axis.

    Yields ``(owner, s_col, base, up, down, h)``: the group's vertex owning each unknown
    (``(n,)``, -1 for none; each unknown has at most one, by the colouring, so the moves
    separate by columns and their cross second derivatives vanish), the owner's junction
    error per unknown ``(n,)``, and the system matrix at the vertices, with the group moved
    by ``+h`` and ``-h`` along the axis.
    """
    net, grid = system.network, system.grid
    if psf < inference.MIN_PSF * grid.spacing:
        psf = 0.0  # as grid_system models it
    floor = FD_STEP * (psf if psf > 0 else grid.spacing)
    build, rows_of = _operator_builder(net, grid, psf), _system_rows(system)
    base = rows_of(build(net.vertices))
    mismatch = abs(base - system.matrix).max() if base.shape == system.shape else np.inf
    if mismatch > 1e-9 * abs(system.matrix).max():
        raise InputError(f"system does not match its network's operator at psf {psf} "
                         f"(largest difference {mismatch:.3g}): give the psf the system was "
                         "built with")
    n = system.shape[1]
    owners, vertex_cell = _column_owners(system)
    colour = _colours(vertex_cell)
    for k in range(colour.max(initial=-1) + 1):
        group = np.flatnonzero((colour == k) & (stds > 0))
        if group.size == 0:
            continue
        incidence = owners[group].tocoo()
        owner = np.full(n, -1, dtype=np.int64)
        owner[incidence.col] = incidence.row
        s_col = np.where(owner >= 0, stds[group][np.maximum(owner, 0)], 0.0)
        h = max(floor, float(np.median(stds[group]))) if step is None else float(step)
        for axis in (0, 1):
            plus, minus = net.vertices.copy(), net.vertices.copy()
            plus[group, axis] += h
            minus[group, axis] -= h
            yield owner, s_col, base, rows_of(build(plus)), rows_of(build(minus)), h


def operator_noise(system: ForceBalanceSystem, *, junction_std, psf=0.0,
                   step=None) -> OperatorNoise:
    """Expected error ``E = A(x + dx) - A(x)`` of a grid operator from junction-position errors.

    For independent Gaussian errors ``dx`` of standard deviation ``junction_std`` in each
    coordinate of each vertex: the Gram matrix ``E[E'E]`` and the mean ``E[E]``, each to
    leading order (``s^2``), with the derivatives ``J_vk = dA/dx_vk`` and the second
    derivatives by central differences.

    Parameters
    ----------
    system : ForceBalanceSystem
        A grid system (:func:`tfminfer.inference.grid_system`), ``(m, n)``.
    junction_std : float or (V,) array_like
        Standard deviation of each coordinate of each vertex [length].
    psf : float
        The point spread the system was built with [length] (as given to ``grid_system``).
    step : float, optional
        Finite-difference step [length]; default the median junction error of the vertices
        moved together, at least :data:`FD_STEP` times the point spread (times the element
        size without one).

    Returns
    -------
    OperatorNoise
    """
    _check_system(system)
    stds = _junction_stds(system.network, junction_std)
    n = system.shape[1]
    gram = sp.csr_matrix((n, n))
    mean = sp.csr_matrix(system.shape)
    for owner, s_col, base, up, down, h in _moves(system, stds, float(psf), step):
        deriv = (up - down) / (2 * h) @ sp.diags(s_col)
        mean = mean + 0.5 * ((up - 2 * base + down) / h**2) @ sp.diags(s_col**2)
        g = (deriv.T @ deriv).tocoo()
        same = (owner[g.row] == owner[g.col]) & (owner[g.row] >= 0)
        gram = gram + sp.csr_matrix((g.data[same], (g.row[same], g.col[same])), shape=(n, n))
    return OperatorNoise(gram=((gram + gram.T) * 0.5).tocsr(), mean=mean.tocsr())


def _bias_gradient(system, stds, psf, x, solve, step=None):
    """``g = C x + T - E[E]'r + A'E[E] x`` (module docstring), so that the leading-order bias
    of the penalised estimate ``x`` is ``-M^-1 g``; ``solve(R)`` applies ``M^-1`` to the
    columns of ``R (n, k)``."""
    a = system.matrix.tocsr()
    at = a.T.tocsr()
    r = system.rhs - a @ x
    n = a.shape[1]
    g = np.zeros(n)
    mean_x = np.zeros(a.shape[0])
    for owner, s_col, base, up, down, h in _moves(system, stds, psf, step):
        deriv = ((up - down) / (2 * h)).tocsc()
        curv = ((up - 2 * base + down) / h**2) @ sp.diags(0.5 * s_col**2)
        g -= curv.T @ r
        mean_x += curv @ x
        s2 = s_col**2
        jtr = deriv.T @ r
        owned_all = np.flatnonzero(owner >= 0)
        verts = np.unique(owner[owned_all])
        # The group's vertices a few dozen at a time: the work arrays are (rows, vertices).
        for lo in range(0, verts.size, _VERTEX_BATCH):
            chunk = verts[lo:lo + _VERTEX_BATCH]
            owned = owned_all[np.isin(owner[owned_all], chunk)]
            slot = np.searchsorted(chunk, owner[owned])
            pick = sp.csr_matrix((np.ones(owned.size), (owned, slot)), shape=(n, chunk.size))
            # Column j of jx is J_v x for the j-th vertex v of the chunk.
            jx = (deriv @ sp.diags(x) @ pick).toarray()
            back = deriv.T @ jx
            g[owned] += s2[owned] * back[owned, slot]
            # z_v = M^-1 (J_v' r - A' J_v x), one column per vertex.
            rhs = -(at @ jx)
            rhs[owned, slot] += jtr[owned]
            z = solve(rhs)
            zw = np.zeros(n)
            zw[owned] = s2[owned] * z[owned, slot]
            g += at @ (deriv @ zw)
            back = deriv.T @ (a @ z)
            g[owned] += s2[owned] * back[owned, slot]
    return g + at @ mean_x


def _smooth_solver(plain, prior):
    """``R -> M^-1 R`` for ``M = A'A + w^2 L'L`` over the determined unknowns (sparse LU)."""
    system = plain.system
    a = system.matrix
    live = np.asarray(plain.determined, dtype=bool)
    idx = np.flatnonzero(live)
    weight = float(plain.regularization.get("weight", 0.0)) if plain.regularization else 0.0
    prior_rows = inference._prior_matrix(system, prior) if weight > 0 else None
    stacked = a if prior_rows is None else sp.vstack([a, prior_rows])
    norms = np.sqrt(np.asarray(stacked.multiply(stacked).sum(axis=0)).ravel())[idx]
    d = 1.0 / norms
    op = (a[:, idx] @ sp.diags(d)).tocsc()
    normal = op.T @ op
    if prior_rows is not None:
        reg = (prior_rows[:, idx] @ sp.diags(d)).tocsc()
        normal = normal + weight**2 * (reg.T @ reg)
    # The uniform pressure exerts no force at any junction positions: the gradient has no
    # component along it, and a tiny ridge keeps the factor regular.
    normal = normal + 1e-12 * normal.diagonal().max() * sp.identity(idx.size)
    lu = spla.splu(normal.tocsc())

    def solve(rhs):
        out = np.zeros_like(rhs)
        out[idx] = d[:, None] * lu.solve(np.ascontiguousarray(d[:, None] * rhs[idx]))
        return out
    return solve


def _deflated_weight(system, gram, prior):
    """The GCV weight with the junction noise's expected share of the residual taken out.

    GCV reads the residual the junction errors cause (``E x``, about ``x'Cx`` for unknowns
    ``x``) as traction noise and raises the weight with it; a larger smoothness weight
    lowers the fitted mean tension too. The score of each weight ``w`` of
    :data:`tfminfer.inference.GCV_WEIGHTS` becomes ``m (|r_w|^2 - (1 - tr H_w / m) x_w'C
    x_w) / (m - tr H_w)^2``, ``tr H_w`` recovered from the plain score. On the same
    central window as the plain rule for large systems.
    """
    a, b = system.matrix.tocsr(), system.rhs
    prior_rows = inference._prior_matrix(system, prior)
    if a.shape[1] > inference.GCV_WINDOW:
        rows, cols = inference._central_window(system, prior_rows, inference.GCV_WINDOW)
        a, b, gram = a[rows][:, cols], b[rows], gram[cols][:, cols]
        outside = np.ones(prior_rows.shape[1], dtype=bool)
        outside[cols] = False
        inside = np.asarray(abs(prior_rows) @ outside.astype(float)).ravel() == 0
        prior_rows = prior_rows[inside][:, cols]
        prior_rows = prior_rows[np.diff(prior_rows.indptr) > 0]
    weights = inference.GCV_WEIGHTS
    scores = inference._gcv_scores(a, b, prior_rows, weights)
    m, n = a.shape
    stacked = sp.vstack([a, prior_rows])
    norms = np.sqrt(np.asarray(stacked.multiply(stacked).sum(axis=0)).ravel())
    d = sp.diags(np.where(norms > 0, 1.0 / np.where(norms > 0, norms, 1.0), 0.0))
    data = (d @ (a.T @ a) @ d).tocsc()
    smooth = (d @ (prior_rows.T @ prior_rows) @ d).tocsc()
    rhs = d @ (a.T @ b)
    ridge = 1e-12 * data.diagonal().max() * sp.identity(n)
    adjusted = []
    for w, score in zip(weights, scores, strict=True):
        x = d @ spla.splu((data + w**2 * smooth + ridge).tocsc()).solve(rhs)
        r2 = float(np.sum((a @ x - b) ** 2))
        trace = m - np.sqrt(m * r2 / score)
        adjusted.append(m * (r2 - (1.0 - trace / m) * float(x @ (gram @ x))) / (m - trace) ** 2)
    return float(weights[int(np.argmin(adjusted))])


def _shape_penalty(system, fit):
    """The shape prior's penalty on the unknowns, ``W = w^2 (S - S B (B'SB)^-1 B'S)`` (dense),
    ``S`` the squared kind scales, ``B`` the shape basis (cell tension model); ``P =
    (B'SB)^-1 B'S``, which maps unknowns to the shape-law coefficients they imply (both over
    the live columns ``idx``); and ``B (n, 4)``."""
    a = system.matrix
    col_norm = np.sqrt(np.asarray(a.multiply(a).sum(axis=0)).ravel())
    live = col_norm > 1e-12 * col_norm.max(initial=0.0)
    is_p = system.column_kind == "pressure"
    scale2 = np.ones(col_norm.size)
    for kind in (is_p, ~is_p):
        if (kind & live).any():
            scale2[kind] = np.mean(col_norm[kind & live] ** 2)
    net = system.network
    basis = np.zeros((col_norm.size, 4))
    index = system.column_index
    basis[is_p, 0] = cell_areas(net)[index[is_p]]
    basis[is_p, 1] = 1.0
    basis[~is_p, 2] = cell_perimeters(net)[index[~is_p]]
    basis[~is_p, 3] = 1.0
    idx = np.flatnonzero(live)
    b, s2 = basis[idx], scale2[idx]
    proj = np.linalg.pinv(b.T @ (s2[:, None] * b)) @ (b.T * s2)
    penalty = fit.weight**2 * (np.diag(s2) - (s2[:, None] * b) @ proj)
    return idx, penalty, proj, basis


def _shape_solver(system, idx, penalty):
    """``R -> M^-1 R`` for ``M = A'A + W`` (dense, pseudo-inverse over the live columns)."""
    a = system.matrix[:, idx]
    normal = (a.T @ a).toarray() + penalty
    d = 1.0 / np.sqrt(np.diag(normal))
    with threadpool_limits(limits=1, user_api="blas"):
        val, vec = scipy.linalg.eigh(d[:, None] * normal * d[None, :])
    keep = val > val.max() * idx.size * np.finfo(float).eps
    inv = (vec[:, keep] / val[keep]) @ vec[:, keep].T

    def solve(rhs):
        out = np.zeros_like(rhs)
        out[idx] = d[:, None] * (inv @ (d[:, None] * rhs[idx]))
        return out
    return solve


def _shape_parameters(theta):
    a, b, c, d = theta
    return {"ka": -a / 2.0, "a0": -b / a, "kp": c / 2.0, "p0": -d / c}


def _corrected_shape_fit(plain, x):
    """The plain shape fit with the estimates the corrected unknowns ``x`` imply; its
    standard errors, noise and explained shares stay the plain fit's."""
    fit = plain.parameters["shape_model"]
    system = plain.system
    idx, _, proj, basis = _shape_penalty(system, fit)
    theta = np.where(np.isfinite(fit.theta), proj @ x[idx], np.nan)
    predicted = basis @ np.nan_to_num(theta)
    is_p = system.column_kind == "pressure"
    if np.isnan(theta[1]):
        # The pressure gauge, as the fit reports it.
        predicted[is_p] -= predicted[np.intersect1d(idx, np.flatnonzero(is_p))].mean()
    return dataclasses.replace(fit, x=x, theta=theta, parameters=_shape_parameters(theta),
                               predicted=predicted, deviations=x - predicted)


def corrected_infer(network: CellNetwork, field: TractionField, *, junction_std, psf=0.0,
                    tension_model="cell", outside=None, medium_reach=None, moment_weight=10.0,
                    moment_area=None, method="lsmr", regularization="auto", prior="smooth",
                    shape_prior=False, reweight=True, uncertainty="auto") -> Inference:
    """Traction inference with the attenuation by junction-position errors removed.

    Runs :func:`tfminfer.inference.infer`, then subtracts the estimate's leading-order
    bias from junction errors of the given size (module docstring), with the plain fit's
    prior and (unless ``reweight``) weight.

    Parameters
    ----------
    network : CellNetwork
        The extracted network (vertices ``(V, 2)`` [length]).
    field : TractionField
        Measured tractions, in the network's length unit.
    junction_std : float or (V,) array_like
        Standard deviation of each coordinate of each junction position [length], e.g.
        ``JUNCTION_STD_PX * pixel_size`` for sub-pixel junctions at about 20 px per cell.
        0 gives the plain estimate exactly.
    psf, tension_model, outside, medium_reach, moment_weight, moment_area
        As in :func:`tfminfer.inference.grid_system`.
    method, regularization, prior, uncertainty
        As in :func:`tfminfer.inference.solve` (``method`` for the plain fits; the
        correction itself is a sparse direct solve).
    reweight : bool
        With a GCV-chosen weight (``regularization`` "gcv" or "auto"): choose it again
        with the junction noise's expected share of the residual taken out (module
        docstring), and refit at it before correcting. Otherwise the weight is the plain
        fit's.
    shape_prior : bool, "evidence", "gcv" or float
        As in :func:`tfminfer.inference.infer` (then ``regularization`` must be None);
        ``parameters["shape_model"]`` then holds the corrected estimates (``theta``,
        ``parameters`` such as ``"kp"``) with the plain fit's standard errors. Up to
        :data:`SHAPE_DENSE_LIMIT` unknowns.

    Returns
    -------
    Inference
        The plain fit's result with corrected ``pressure``, ``cell_tension``,
        ``edge_tension``, ``cell_stress``, ``tissue_stress`` and ``residual``; the
        standard errors, resolution and rank are the plain fit's (at the re-chosen
        weight when reweighted).
        ``parameters["attenuation"]`` holds ``junction_std``, ``relative_change`` (the
        norm of the correction over that of the estimate) and, when reweighted, the plain
        GCV weight (``gcv_weight``) and the one used (``weight``).

    Examples
    --------
    A network extracted with sub-pixel junctions at about 20 px per cell, in µm::

        from tfminfer.attenuation import JUNCTION_STD_PX, corrected_infer

        result = corrected_infer(network, field, psf=psf,
                                 junction_std=JUNCTION_STD_PX * pixel_size)
        result.tissue_stress.normal, result.parameters["attenuation"]
    """
    if not isinstance(field, TractionField):
        raise InputError(f"field must be a TractionField (the correction needs tractions); got "
                         f"{type(field).__name__}")
    stds = _junction_stds(network, junction_std) if isinstance(network, CellNetwork) else None
    plain = inference.infer(network, field, tension_model=tension_model, outside=outside,
                            psf=psf, medium_reach=medium_reach, moment_weight=moment_weight,
                            moment_area=moment_area, method=method,
                            regularization=regularization, prior=prior,
                            shape_prior=shape_prior, uncertainty=uncertainty)
    info = {"junction_std": float(stds.max()) if np.ptp(stds) == 0 else "per vertex"}
    if not stds.any():
        # No junction error: nothing to correct, and the plain values exactly.
        return dataclasses.replace(plain, parameters=plain.parameters | {
            "attenuation": info | {"relative_change": 0.0}})
    if reweight and shape_prior is False and plain.regularization.get("rule") == "gcv":
        gram = operator_noise(plain.system, junction_std=stds, psf=psf).gram
        weight = _deflated_weight(plain.system, gram, prior)
        info |= {"gcv_weight": plain.regularization["weight"], "weight": weight}
        if weight != plain.regularization["weight"]:
            plain = inference.infer(network, field, tension_model=tension_model,
                                    outside=outside, psf=psf, medium_reach=medium_reach,
                                    moment_weight=moment_weight, moment_area=moment_area,
                                    method=method, regularization=weight, prior=prior,
                                    uncertainty=uncertainty)
    system = plain.system
    x_hat = np.concatenate([plain.pressure, plain.cell_tension if tension_model == "cell"
                            else plain.edge_tension])
    live = np.isfinite(x_hat)
    parameters = dict(plain.parameters)
    if shape_prior is not False:
        if tension_model != "cell":
            raise InputError("corrected_infer with shape_prior needs tension_model='cell' (the "
                             f"shape law per cell); got {tension_model!r}")
        if system.shape[1] > SHAPE_DENSE_LIMIT:
            raise InputError(f"corrected_infer with shape_prior handles up to "
                             f"{SHAPE_DENSE_LIMIT} unknowns; this system has "
                             f"{system.shape[1]}: use the smoothness prior (shape_prior=False) "
                             "for large tissues")
        idx, penalty, _, _ = _shape_penalty(system, plain.parameters["shape_model"])
        solve = _shape_solver(system, idx, penalty)
    else:
        solve = _smooth_solver(plain, prior)
    x0 = np.where(live, x_hat, 0.0)
    gradient = _bias_gradient(system, stds, float(psf), x0, solve)
    x = x0 + solve(gradient[:, None])[:, 0]
    if plain.gauge.startswith("zero mean pressure"):
        gauge = (system.column_kind == "pressure") & live
        x[gauge] -= x[gauge].mean()
    x = np.where(live, x, np.nan)
    info["relative_change"] = float(np.linalg.norm(x[live] - x_hat[live])
                                    / np.linalg.norm(x_hat[live]))
    if shape_prior is not False:
        parameters["shape_model"] = _corrected_shape_fit(plain, x)
    pressure, tension, edge_tension, cell_stress, tissue = inference._stresses(
        network, x, tension_model)
    return dataclasses.replace(
        plain, pressure=pressure, cell_tension=tension,
        edge_tension=edge_tension, cell_stress=cell_stress, tissue_stress=tissue,
        residual=system.matrix @ np.nan_to_num(x) - system.rhs,
        parameters=parameters | {"attenuation": info})
