"""Errors in the variables: the attenuation of tensions by junction-position errors, undone.

The traction inference fits ``A(x) theta = t``, the force-balance operator
``A`` (:func:`tfminfer.inference.grid_system`) built from the junction
positions ``x``. On a segmented image ``x`` is off by a fraction of a pixel;
then ``A = A_true + E`` with ``E`` random, and the least-squares estimate

``theta_hat = (A'A + w^2 L'L)^-1 A' t``

is biased towards zero (regression dilution): on average ``A'A`` is
``A_true'A_true + E[E'E]`` while ``A't`` stays ``A_true'A_true theta``. The
damage is largest where ``A_true'A_true`` is small: the uniform-tension mode is
nearly a null mode of ``A`` (a junction whose tensions balance exerts no
force), so the tissue's mean tension, and with it its mean stress, comes out
low by several percent at 0.1-0.2 px of junction error (20 px per cell).

:func:`noise_gram` computes the expected noise Gram matrix to first order,

``C = sum_v s_v^2 sum_k (dA/dx_vk)' (dA/dx_vk)``,

``s_v`` the standard deviation of each coordinate of vertex ``v``, with the
derivatives by central finite differences of the operator. Moving a vertex
changes only the columns of the cells around it, so the vertices are coloured
(no two of one colour share a cell) and all vertices of a colour are moved at
once: the cost is a few dozen operator builds whatever the size of the tissue.
:func:`corrected_infer` solves the corrected normal equations
``(A'A - C + w^2 L'L) theta = A' t`` with the plain fit's prior and weight,
shrinking ``C`` if needed so that the corrected matrix stays positive definite
(no mode amplified more than :data:`MAX_AMPLIFICATION` times).

The correction is first order in the junction error and assumes independent,
isotropic errors of known size; the second-order bias of ``A`` itself
(``E[E] != 0``) is not corrected. See ``docs/validation/attenuation.md`` for
the measurements and the default junction error.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from threadpoolctl import threadpool_limits

from tfminfer import inference
from tfminfer import stress as st
from tfminfer.errors import InputError
from tfminfer.forcebalance import ForcePoints, force_points, grid_operator, spread_kernel
from tfminfer.inference import ForceBalanceSystem, Inference
from tfminfer.network import CellNetwork, cell_areas, edge_vectors
from tfminfer.traction import TractionField

__all__ = ["JUNCTION_STD_PX", "MAX_AMPLIFICATION", "corrected_infer", "noise_gram"]

#: Default standard deviation of each coordinate of a junction extracted with sub-pixel
#: refinement on membrane images at about 20 px per cell [px]: the RMS distance of the
#: extracted junctions to the true vertices on the synthetic experiments is 0.12-0.19 px
#: (docs/validation/pipeline.md), sqrt(2) times the per-coordinate value.
JUNCTION_STD_PX = 0.11
#: Largest factor by which the correction may enlarge any mode of the fit: the noise
#: Gram is shrunk uniformly when ``A'A + w^2 L'L - C`` would have an eigenvalue below
#: ``1 / MAX_AMPLIFICATION`` of the plain matrix's (a mode the noise could wholly
#: explain is not determined by the data, and subtracting it would invert noise).
MAX_AMPLIFICATION = 4.0
#: Finite-difference step of the derivatives, relative to the point spread (or to the
#: element size without one): small against every length the operator varies on.
FD_STEP = 1e-4
#: Largest number of determined unknowns for which the positive-definiteness check
#: uses a dense generalised eigen-decomposition (above: the largest eigenvalue by ARPACK).
DENSE_CHECK = 2500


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


def _points_with_parts(network, parts):
    """:func:`tfminfer.forcebalance.force_points` with a fixed number of parts per edge.

    The operator of a moved network must sample each edge as the base network's does:
    a part more or less where a length crosses a multiple of the spacing is a jump of
    the quadrature, which a finite difference would read as a huge derivative.
    """
    vec = edge_vectors(network)
    length = np.hypot(vec[:, 0], vec[:, 1])
    edge = np.repeat(np.arange(network.n_edges), parts)
    first = np.concatenate([[0], np.cumsum(parts)[:-1]])
    t = (np.arange(edge.size) - np.repeat(first, parts) + 0.5) / parts[edge]
    samples = network.vertices[network.edges[edge, 0]] + t[:, None] * vec[edge]
    positions = np.vstack([network.vertices, samples])
    if network.box is not None:
        positions = np.mod(positions, np.asarray(network.box, dtype=float))
    return ForcePoints(positions=positions,
                       edge=np.concatenate([np.full(network.n_vertices, -1), edge]),
                       length=np.concatenate([np.zeros(network.n_vertices),
                                              (length / parts)[edge]]),
                       n_vertices=network.n_vertices)


def _operator_builder(network, grid, psf):
    """A function from vertex positions ``(V, 2)`` to the raw ``(2 n_el, C + E)`` operator."""
    if psf == 0:
        def build(vertices):
            moved = dataclasses.replace(network, vertices=vertices)
            return grid_operator(moved, grid)[0]
        return build
    base = force_points(network, spacing=psf / 2)
    parts = np.bincount(base.edge[base.n_vertices:], minlength=network.n_edges)

    def build(vertices):
        moved = dataclasses.replace(network, vertices=vertices)
        points = _points_with_parts(moved, parts)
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


def noise_gram(system: ForceBalanceSystem, *, junction_std, psf=0.0, step=None) -> sp.csr_matrix:
    """Expected Gram matrix ``E[E'E]`` of the operator's error from junction-position errors.

    ``E = A(x + dx) - A(x)`` for independent Gaussian errors ``dx`` of standard deviation
    ``junction_std`` in each coordinate of each vertex, to first order:
    ``C = sum_v s_v^2 sum_k J_vk' J_vk``, ``J_vk = dA/dx_vk`` by central differences.

    Parameters
    ----------
    system : ForceBalanceSystem
        A grid system (:func:`tfminfer.inference.grid_system`), ``(m, n)``.
    junction_std : float or (V,) array_like
        Standard deviation of each coordinate of each vertex [length].
    psf : float
        The point spread the system was built with [length] (as given to ``grid_system``).
    step : float, optional
        Finite-difference step [length]; default :data:`FD_STEP` times the point spread
        (times the element size without one).

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix
        Symmetric positive semi-definite, in the units of ``system.matrix``'s square;
        nonzero only between unknowns of cells that share a vertex.
    """
    if not isinstance(system, ForceBalanceSystem) or system.row_kind != "element":
        raise InputError("system must be a grid ForceBalanceSystem (tfminfer.inference."
                         f"grid_system); got {type(system).__name__}"
                         + (f" of {system.row_kind} rows" if isinstance(
                             system, ForceBalanceSystem) else ""))
    net, grid = system.network, system.grid
    stds = _junction_stds(net, junction_std)
    psf = float(psf)
    if psf < inference.MIN_PSF * grid.spacing:
        psf = 0.0  # as grid_system models it
    h = FD_STEP * (psf if psf > 0 else grid.spacing) if step is None else float(step)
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
    gram = sp.csr_matrix((n, n))
    for k in range(colour.max(initial=-1) + 1):
        group = np.flatnonzero((colour == k) & (stds > 0))
        if group.size == 0:
            continue
        # Each unknown is owned by at most one vertex of the group (the colouring).
        incidence = owners[group].tocoo()
        owner = np.full(n, -1, dtype=np.int64)
        owner[incidence.col] = incidence.row
        scale = sp.diags(np.where(owner >= 0, stds[group][np.maximum(owner, 0)], 0.0))
        for axis in (0, 1):
            plus, minus = net.vertices.copy(), net.vertices.copy()
            plus[group, axis] += h
            minus[group, axis] -= h
            deriv = (rows_of(build(plus)) - rows_of(build(minus))) / (2 * h)
            g = (deriv @ scale).T @ (deriv @ scale)
            g = g.tocoo()
            same = (owner[g.row] == owner[g.col]) & (owner[g.row] >= 0)
            gram = gram + sp.csr_matrix((g.data[same], (g.row[same], g.col[same])),
                                        shape=(n, n))
    return ((gram + gram.T) * 0.5).tocsr()


def _largest_ratio(gram, normal):
    """Largest generalised eigenvalue ``mu`` of ``gram v = mu normal v`` (``normal`` > 0)."""
    n = normal.shape[0]
    with threadpool_limits(limits=1, user_api="blas"):
        if n <= DENSE_CHECK:
            return float(scipy.linalg.eigh(gram.toarray(), normal.toarray(),
                                           eigvals_only=True, subset_by_index=[n - 1, n - 1])[0])
        lu = spla.splu(normal.tocsc())
        minv = spla.LinearOperator((n, n), matvec=lu.solve, dtype=float)
        return float(spla.eigsh(gram, k=1, M=normal, Minv=minv, which="LA",
                                return_eigenvectors=False)[0])


def _corrected_solution(plain, gram, prior):
    """``(A'A - C + w^2 L'L)^-1 A'b`` over the determined unknowns, gauge as ``solve``'s."""
    system = plain.system
    a, b = system.matrix, system.rhs
    live = np.asarray(plain.determined, dtype=bool)
    idx = np.flatnonzero(live)
    weight = float(plain.regularization.get("weight", 0.0)) if plain.regularization else 0.0
    prior_rows = inference._prior_matrix(system, prior) if weight > 0 else None
    stacked = a if prior_rows is None else sp.vstack([a, prior_rows])
    norms = np.sqrt(np.asarray(stacked.multiply(stacked).sum(axis=0)).ravel())[idx]
    d = sp.diags(1.0 / norms)
    op = (a[:, idx] @ d).tocsc()
    normal = (op.T @ op).tocsc()
    if prior_rows is not None:
        reg = (prior_rows[:, idx] @ d).tocsc()
        normal = normal + weight**2 * (reg.T @ reg)
    noise = (d @ gram[idx][:, idx] @ d).tocsc()
    # A uniform pressure exerts no force at any junction positions: A and C share that null
    # mode; a tiny ridge keeps the factor regular and the gauge projection removes it.
    ridge = 1e-12 * normal.diagonal().max() * sp.identity(idx.size, format="csc")
    mu = _largest_ratio(noise, normal + ridge) if noise.nnz else 0.0
    limit = 1.0 - 1.0 / MAX_AMPLIFICATION
    shrink = min(1.0, limit / mu) if mu > 0 else 1.0
    corrected = (normal - shrink * noise).tocsc()
    lu = spla.splu((corrected + ridge).tocsc())
    rhs = op.T @ b
    y = lu.solve(rhs)
    for _ in range(2):
        y = y + lu.solve(rhs - corrected @ y)
    x = np.full(a.shape[1], np.nan)
    x[idx] = d @ y
    gauge = (system.column_kind == "pressure") & live
    if plain.gauge.startswith("zero mean pressure"):
        x[gauge] -= x[gauge].mean()
    return x, {"largest_noise_ratio": float(mu), "gram_shrink": float(shrink),
               "weight": weight}


def corrected_infer(network: CellNetwork, field: TractionField, *, junction_std, psf=0.0,
                    tension_model="cell", outside=None, medium_reach=None, moment_weight=10.0,
                    moment_area=None, regularization="auto", prior="smooth",
                    uncertainty="auto") -> Inference:
    """Traction inference with the attenuation by junction-position errors corrected.

    Runs :func:`tfminfer.inference.infer` (its system, prior and regularisation
    weight), then solves the corrected normal equations
    ``(A'A - C + w^2 L'L) theta = A' t`` with ``C`` the expected noise Gram matrix
    (:func:`noise_gram`).

    Parameters
    ----------
    network : CellNetwork
        The extracted network (vertices ``(V, 2)`` [length]).
    field : TractionField
        Measured tractions, in the network's length unit.
    junction_std : float or (V,) array_like
        Standard deviation of each coordinate of each junction position [length], e.g.
        ``JUNCTION_STD_PX * pixel_size`` for sub-pixel junctions at about 20 px per cell.
        0 gives the plain estimate (up to the solver's tolerance).
    psf, tension_model, outside, medium_reach, moment_weight, moment_area
        As in :func:`tfminfer.inference.grid_system`.
    regularization, prior, uncertainty
        As in :func:`tfminfer.inference.solve`; the correction keeps the plain fit's
        weight.

    Returns
    -------
    Inference
        The plain fit's result with corrected ``pressure``, ``cell_tension``,
        ``edge_tension``, ``cell_stress``, ``tissue_stress`` and ``residual``; the
        standard errors, resolution and rank are the plain fit's.
        ``parameters["attenuation"]`` holds ``junction_std``, the largest ratio of a
        mode's noise to its data (``largest_noise_ratio``) and the factor the noise Gram
        was shrunk by to keep the matrix positive definite (``gram_shrink``, 1 when not).
    """
    if not isinstance(field, TractionField):
        raise InputError(f"field must be a TractionField (the correction needs tractions); got "
                         f"{type(field).__name__}")
    stds = _junction_stds(network, junction_std) if isinstance(network, CellNetwork) else None
    plain = inference.infer(network, field, tension_model=tension_model, outside=outside,
                            psf=psf, medium_reach=medium_reach, moment_weight=moment_weight,
                            moment_area=moment_area, regularization=regularization,
                            prior=prior, uncertainty=uncertainty)
    if not stds.any():
        # No junction error: nothing to correct, and the plain values exactly.
        return dataclasses.replace(plain, parameters=plain.parameters | {"attenuation": {
            "junction_std": 0.0, "largest_noise_ratio": 0.0, "gram_shrink": 1.0}})
    gram = noise_gram(plain.system, junction_std=stds, psf=psf)
    x, info = _corrected_solution(plain, gram, prior)
    c = network.n_cells
    pressure, tension = x[:c], x[c:]
    if tension_model == "cell":
        edge_tension = st.edge_tensions_from_cells(network, np.nan_to_num(tension))
    else:
        edge_tension = tension.copy()
    cell_stress = st.cell_stress(network, np.nan_to_num(pressure), np.nan_to_num(edge_tension))
    known = np.isfinite(pressure)
    cell_stress[~known] = np.nan
    areas = cell_areas(network)
    tissue = st.tissue_stress(network, np.where(known[:, None, None], cell_stress, 0.0),
                              total_area=float(areas[known].sum()))
    info["junction_std"] = float(stds.max()) if np.ptp(stds) == 0 else "per vertex"
    return dataclasses.replace(
        plain, pressure=pressure, cell_tension=tension if tension_model == "cell" else None,
        edge_tension=edge_tension, cell_stress=cell_stress, tissue_stress=tissue,
        residual=plain.system.matrix @ np.nan_to_num(x) - plain.system.rhs,
        parameters=plain.parameters | {"attenuation": info})
