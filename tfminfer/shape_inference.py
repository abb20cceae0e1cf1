"""Tensions and pressures from cell shape alone: junction balance and Young–Laplace.

Without tractions the shape of a tissue in mechanical equilibrium still fixes
its relative line tensions and pressures (CellFIT, ForSys, DLITE):

1. **Junction balance.** At every trusted junction ``a`` the tensions of its
   edges, each pulling along the edge's tangent at ``a``
   (:func:`tfminfer.network.edge_tangents`, arcs included), add up to zero:
   ``sum_e T_e t_e(a) = 0``, two equations per junction and one unknown per
   edge (``tension_model="edge"``) or per cell (``"cell"``: ``T_e = T_j + T_k``
   from the two cells beside the edge, the medium contributing nothing). The
   system is homogeneous: tensions are found up to one scale, as the smallest
   right singular vector of the column-scaled matrix, and reported with mean 1
   over the determined interior edges.
2. **Young–Laplace.** Across every trusted edge ``P_left - P_right = T kappa``
   (``kappa`` the signed curvature of ``network.edge_curvatures``, positive
   when the edge bulges into its right cell), solved by least squares for the
   pressures, in the same relative units: absolute (the medium at pressure 0)
   when the tissue borders the medium, otherwise up to an offset, reported with
   zero mean. Each equation is weighted by the edge's arc length (it is the
   edge's net normal force), so short edges, whose curvature is least certain,
   count least (``docs/shape_inference.md``).

A junction is trusted when none of its edges lies on the unknown outside
(``Outside.UNKNOWN``: the field of view cuts the tissue there); edges on the
medium are real membranes (a colony's outline) and count. An edge that touches
no trusted junction, or a component of the network whose scale the junctions
do not tie to the rest, is reported as undetermined (NaN), never as a number.

This is the model of a foam or of membranes that are circular arcs in
equilibrium. A tissue drawn with straight edges whose cells nevertheless have
different pressures (the vertex model) balances the pressure differences at its
vertices instead; for it use :func:`tfminfer.inference.infer` without
tractions, which solves the vertex model's equilibrium (``docs/inference.md``).
On straight edges with equal pressures the two agree.

>>> from tfminfer import spv
>>> positions, box = spv.hexagonal_lattice(6, 6)
>>> honeycomb = spv.to_network(spv.from_positions(positions, box))
>>> r = infer_from_shape(honeycomb)
>>> bool(np.allclose(r.edge_tension, 1.0)), bool(np.allclose(r.pressure, 0.0))
(True, True)
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components

from tfminfer import _checks
from tfminfer import stress as st
from tfminfer.errors import InputError
from tfminfer.network import (
    CellNetwork,
    Outside,
    arc_lengths,
    cell_areas,
    cells_beside,
    edge_tangents,
)
from tfminfer.units import Units

__all__ = ["DENSE_LIMIT", "ShapeInference", "ShapeWarning", "infer_from_shape",
           "junction_system"]

#: Largest number of unknowns solved by a dense SVD, which gives the rank, the
#: condition number and standard errors; larger systems use a sparse eigensolver.
DENSE_LIMIT = 3000
# Singular values below this fraction of the largest count as zero.
_NULL_TOL = 1e-9
# Ridge of the sparse Young-Laplace normal equations, relative to their largest diagonal.
_YL_RIDGE = 1e-12


class ShapeWarning(UserWarning):
    """The shape determines the tensions only partly (several independent scales)."""


@dataclass(frozen=True, eq=False)
class ShapeInference:
    """Relative tensions and pressures of a network from its shape.

    Attributes
    ----------
    edge_tension : (E,) ndarray
        Line tension of every edge [relative: mean 1 over the determined
        interior edges that do not border a cell on the field of view's edge
        (else over the interior edges, else over all)]; NaN where undetermined.
    cell_tension : (C,) ndarray or None
        Cortical tension per cell in the ``"cell"`` model, same scale.
    pressure : (C,) ndarray
        Cell pressures [tension / length, in the same relative scale]; NaN
        where no edge ties the cell.
    edge_tension_stderr, pressure_stderr : ndarray
        Standard errors from the residuals (dense systems), NaN otherwise.
    cell_tension_stderr : (C,) ndarray or None
        The same for the cell tensions of the ``"cell"`` model.
    cell_stress : (C, 2, 2) ndarray
        Cell stress tensors from the pressures and tensions
        (:func:`tfminfer.stress.cell_stress`, arcs included), relative; NaN
        for cells with an undetermined pressure or tension.
    tissue_stress : TissueStress
        Area-weighted mean over the cells whose stress is known.
    junction_residual : (V,) ndarray
        ``|sum_e T_e t_e(a)|`` at each trusted junction [relative tension]; NaN
        at other vertices.
    laplace_residual : (E,) ndarray
        ``P_left - P_right - T kappa`` on every edge used [pressure]; NaN on others.
    trusted_junctions : (V,) ndarray of bool
    singular_values : (k,) ndarray
        The smallest singular values of the column-scaled junction matrix,
        ascending (all of them for dense systems); the first is the
        imbalance of the solution, the second how far the next solution is.
    rank_deficiency : int
        Independent tension scales beyond the one expected (0 when the
        tensions are determined up to one scale).
    gauge : str
        How the scale and the pressure offset were fixed.
    tension_model : {"edge", "cell"}
    network : CellNetwork
    """

    edge_tension: np.ndarray
    cell_tension: np.ndarray | None
    pressure: np.ndarray
    edge_tension_stderr: np.ndarray
    pressure_stderr: np.ndarray
    cell_tension_stderr: np.ndarray | None
    cell_stress: np.ndarray
    tissue_stress: st.TissueStress
    junction_residual: np.ndarray
    laplace_residual: np.ndarray
    trusted_junctions: np.ndarray
    singular_values: np.ndarray
    rank_deficiency: int
    gauge: str
    tension_model: str
    network: CellNetwork

    @property
    def units(self) -> Units:
        """Units of the results: the network's lengths, forces in a relative scale."""
        return self.network.units.relative()

    @property
    def medium(self) -> np.ndarray:
        """Edges on the medium, ``(E,)`` bool."""
        return self.network.medium_edges

    @property
    def uncertain(self) -> np.ndarray:
        """Cells next to the unknown outside, ``(C,)`` bool."""
        return self.network.uncertain

    @property
    def rank(self) -> None:
        """Not computed for the homogeneous system (see ``singular_values``)."""
        return None

    @property
    def condition(self) -> float:
        """Largest over second-smallest singular value: how sharply the scale-free
        solution stands out (inf when the shape fixes more than one scale)."""
        sv = self.singular_values
        return float(sv[-1] / sv[1]) if sv.size > 1 and sv[1] > 0 else np.inf

    @property
    def residual(self) -> np.ndarray:
        """Junction imbalance at every trusted junction [relative tension]."""
        return self.junction_residual[self.trusted_junctions]


def junction_system(network: CellNetwork):
    """The junction-balance matrix: two rows per trusted junction, one column per edge.

    Parameters
    ----------
    network : CellNetwork

    Returns
    -------
    matrix : (2 J, E) scipy.sparse.csr_matrix
        Row ``2 k + c`` is component ``c`` (x, y) of the force at the ``k``-th
        trusted junction; column ``e`` holds edge ``e``'s tangents at its ends.
    junctions : (J,) ndarray of int
        Vertex id of each trusted junction.
    """
    degree = np.bincount(network.edges.ravel(), minlength=network.n_vertices)
    cut = np.zeros(network.n_vertices, dtype=bool)
    cut[network.edges[network.edge_outside == Outside.UNKNOWN].ravel()] = True
    trusted = (degree >= 2) & ~cut
    junctions = np.flatnonzero(trusted)
    row_of = np.full(network.n_vertices, -1)
    row_of[junctions] = np.arange(junctions.size)
    tangents = edge_tangents(network)
    rows, cols, vals = [], [], []
    for end in (0, 1):
        r = row_of[network.edges[:, end]]
        ok = r >= 0
        for c in (0, 1):
            rows.append(2 * r[ok] + c)
            cols.append(np.flatnonzero(ok))
            vals.append(tangents[ok, end, c])
    matrix = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                           shape=(2 * junctions.size, network.n_edges))
    return matrix, junctions


def infer_from_shape(network: CellNetwork, *, tension_model="edge") -> ShapeInference:
    """Relative tensions (junction balance) and pressures (Young–Laplace) from shape.

    Parameters
    ----------
    network : CellNetwork
        With curvatures where the membranes are curved (``fit_arcs=True`` in
        :func:`tfminfer.extract.extract_network`, the Surface Evolver reader).
    tension_model : {"edge", "cell"}
        One tension per edge, or one cortical tension per cell.

    Returns
    -------
    ShapeInference

    Raises
    ------
    InputError
        A network without cells or without a trusted junction.
    """
    if not isinstance(network, CellNetwork):
        raise InputError(f"network must be a CellNetwork; got {type(network).__name__}")
    _checks.choice(tension_model, "tension_model", ("edge", "cell"))
    matrix, junctions = junction_system(network)
    if junctions.size == 0:
        raise InputError("the network has no trusted junction (every vertex touches an edge "
                         "beyond the field of view); there is nothing to balance: give an image "
                         "with cells away from its border, or tractions (--traction)")
    cmap = _tension_map(network, tension_model)
    a = (matrix @ cmap).tocsc()
    col = np.sqrt(np.asarray(a.multiply(a).sum(axis=0)).ravel())
    scale = np.where(col > 0, 1.0 / np.where(col > 0, col, 1.0), 0.0)
    solved = _main_component(a, col > 0)
    y, root, sv, extra = _null_vector((a @ sp.diags(scale)).tocsc()[:, solved])
    if extra:
        warnings.warn(
            f"the junction balance has {extra} more null direction(s) than the one scale: "
            "some combination of tensions balances every junction on its own (e.g. a "
            "perfect honeycomb, collinear edges); the tensions reported are one of many",
            ShapeWarning, stacklevel=2)
    unknowns = np.full(cmap.shape[1], np.nan)
    unknowns[solved] = scale[solved] * y
    edge_tension = _edge_tensions(network, cmap, unknowns)
    determined = np.isfinite(edge_tension)
    # One scale for both models: the mean tension of the determined interior edges is 1,
    # leaving out the colony's outline (often several times tenser) and the cells on the
    # field of view's edge (their junctions are the least certain), where any are left.
    interior = determined & (network.edge_outside == Outside.INTERIOR)
    ec = network.edge_cells
    away = interior & ~(network.uncertain[ec[:, 0]] | network.uncertain[ec[:, 1]])
    gauge = next(g for g in (away, interior, determined) if g.any())
    weights = np.asarray(cmap[gauge].sum(axis=0)).ravel() / gauge.sum()
    mean = float(weights @ np.nan_to_num(unknowns))
    unknowns = unknowns / mean
    edge_tension = edge_tension / mean
    stderr = np.full(cmap.shape[1], np.nan)
    if root is not None:
        stderr[solved] = _normalised_stderr(root, scale[solved], unknowns[solved],
                                            weights[solved], mean)
    # Cell model: T_e = T_j + T_k, errors added in quadrature (NaN where one is unknown).
    edge_err = stderr if tension_model == "edge" else np.sqrt(abs(cmap) @ stderr**2)
    residual = np.full(network.n_vertices, np.nan)
    forces = (matrix @ np.nan_to_num(edge_tension)).reshape(-1, 2)
    residual[junctions] = np.hypot(*forces.T)
    pressure, p_err, laplace, gauge = _young_laplace(network, edge_tension)
    stress, tissue = _stresses(network, pressure, edge_tension)
    cell_model = tension_model == "cell"
    return ShapeInference(
        edge_tension=edge_tension, cell_tension=unknowns if cell_model else None,
        pressure=pressure, edge_tension_stderr=edge_err, pressure_stderr=p_err,
        cell_tension_stderr=stderr if cell_model else None, cell_stress=stress,
        tissue_stress=tissue,
        junction_residual=residual, laplace_residual=laplace,
        trusted_junctions=np.isin(np.arange(network.n_vertices), junctions),
        singular_values=sv, rank_deficiency=extra,
        gauge=f"tensions: mean 1 over the determined interior edges; pressures: {gauge}",
        tension_model=tension_model, network=network)


def _tension_map(network, tension_model):
    """``(E, n)``: edge tensions from the unknowns (identity, or cell incidence)."""
    e = network.n_edges
    if tension_model == "edge":
        return sp.identity(e, format="csr")
    ec = network.edge_cells
    rows = np.concatenate([np.arange(e), np.arange(e)])
    cols = np.concatenate([ec[:, 0], ec[:, 1]])
    ok = cols >= 0
    return sp.csr_matrix((np.ones(ok.sum()), (rows[ok], cols[ok])), shape=(e, network.n_cells))


def _main_component(a, used):
    """The unknowns of the largest part of the network that junctions tie together.

    Parts joined by no trusted junction have scales of their own; they are left
    undetermined (with a warning) rather than given an arbitrary relative scale.
    """
    cols = np.flatnonzero(used)
    if cols.size == 0:
        raise InputError("no edge touches a trusted junction; there is nothing to balance")
    link = abs(a[:, cols])
    n_parts, part = connected_components((link.T @ link) > 0, directed=False)
    main = np.bincount(part).argmax()
    if n_parts > 1:
        warnings.warn(
            f"the trusted junctions tie the network into {n_parts} parts whose tension scales "
            f"are independent; the tensions of all but the largest ({int((part != main).sum())} "
            "unknowns) are reported as undetermined (NaN)", ShapeWarning, stacklevel=3)
    solved = np.zeros(used.size, dtype=bool)
    solved[cols[part == main]] = True
    return solved


def _edge_tensions(network, cmap, unknowns):
    """Edge tensions from the unknowns; NaN where any unknown they need is, and beyond
    the field of view."""
    known = np.isfinite(unknowns)
    edge_tension = cmap @ np.where(known, unknowns, 0.0)
    edge_tension[np.asarray(abs(cmap) @ (~known).astype(float)).ravel() > 0] = np.nan
    edge_tension[network.edge_outside == Outside.UNKNOWN] = np.nan
    return edge_tension


def _null_vector(a):
    """The unit vector ``y`` minimising ``|a y|``, a root ``R`` of its covariance from
    the residual (``cov(y) = R' R``, ``(k, n)``, or None), the smallest singular values,
    and how many more singular values vanish.

    Dense SVD up to :data:`DENSE_LIMIT` unknowns; above, the smallest eigenpairs
    of ``a' a`` by shift-invert Lanczos (no covariance then).
    """
    m, n = a.shape
    if n == 1:
        return np.ones(1), None, np.array([0.0]), 0
    if n <= DENSE_LIMIT:
        _, sv, vt = np.linalg.svd(a.toarray(), full_matrices=True)
        sv = np.concatenate([sv, np.zeros(max(0, n - sv.size))])
        order = np.argsort(sv)
        sv, vt = sv[order], vt[order]
        extra = int((sv[1:] <= _NULL_TOL * sv[-1]).sum())
        y = vt[0] * np.sign(vt[0].sum() or 1.0)
        dof = m - (n - 1)
        s2 = (sv[0] ** 2) / dof if dof > 0 else np.nan
        # Perturbation of the smallest singular vector: cov(y) = s2 R' R.
        root = np.sqrt(s2) * vt[1 + extra:] / sv[1 + extra:, None]
        return y, root, sv, extra
    gram = (a.T @ a).tocsc()
    shift = -1e-10 * gram.diagonal().max()
    vals, vecs = spla.eigsh(gram, k=min(4, n - 1), sigma=shift, which="LM")
    order = np.argsort(vals)
    sv, vecs = np.sqrt(np.clip(vals[order], 0, None)), vecs[:, order]
    # The largest singular value only scales the threshold of "vanishing": Gershgorin's
    # bound on it (the largest absolute row sum of a' a) is within a small factor of it
    # and free, where Lanczos took 1.1 s for 10 000 cells.
    top = np.sqrt(float(abs(gram).sum(axis=1).max()))
    extra = int((sv[1:] <= _NULL_TOL * top).sum())
    y = vecs[:, 0] * np.sign(vecs[:, 0].sum() or 1.0)
    return y, None, sv, extra


def _normalised_stderr(root, scale, values, weights, mean):
    """Standard errors of ``values = scale * y / mean``, ``mean = weights' scale y``,
    given ``cov(y) = root' root``."""
    # d values = (I - values weights') diag(scale) dy / mean, on the columns of root'.
    scaled = scale[:, None] * root.T
    moved = (scaled - np.outer(values, weights @ scaled)) / mean
    return np.sqrt(np.sum(moved**2, axis=1))


def _stresses(network, pressure, edge_tension):
    """Cell stresses (NaN where a pressure or tension is unknown) and their tissue mean."""
    known_edges = np.isfinite(edge_tension)
    stress = st.cell_stress(network, np.nan_to_num(pressure),
                            np.where(known_edges, edge_tension, 0.0))
    unknown = ~np.isfinite(pressure) | cells_beside(network, ~known_edges
                                                   & (network.edge_outside != Outside.UNKNOWN))
    unknown |= network.uncertain
    stress[unknown] = np.nan
    areas = cell_areas(network)
    known = ~unknown
    tissue = st.tissue_stress(network, np.where(known[:, None, None], stress, 0.0),
                              total_area=float(areas[known].sum()) if known.any() else 1.0)
    return stress, tissue


def _young_laplace(network, edge_tension):
    """Pressures from ``P_left - P_right = T kappa``; their errors, residuals and gauge."""
    ec = network.edge_cells
    use = np.isfinite(edge_tension) & (network.edge_outside != Outside.UNKNOWN)
    edges = np.flatnonzero(use)
    # Each equation is the edge's net normal force, (P_left - P_right) L = T kappa L: short
    # edges, whose curvature the shape pins down poorly, count for little.
    length = arc_lengths(network)[edges]
    rhs = length * edge_tension[edges] * network.edge_curvatures[edges]
    rows, cols, vals = [], [], []
    for side, sign in ((0, 1.0), (1, -1.0)):
        cells = ec[edges, side]
        ok = cells >= 0
        rows.append(np.flatnonzero(ok))
        cols.append(cells[ok])
        vals.append(sign * length[ok])
    a = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(edges.size, network.n_cells))
    tied = np.asarray(abs(a).sum(axis=0)).ravel() > 0
    medium = bool((network.edge_outside[edges] == Outside.MEDIUM).any())
    pressure = np.full(network.n_cells, np.nan)
    stderr = np.full(network.n_cells, np.nan)
    laplace = np.full(network.n_edges, np.nan)
    if not tied.any():
        return pressure, stderr, laplace, "no edge ties any cell"
    sub = a[:, tied]
    if sub.shape[1] <= DENSE_LIMIT:
        dense = sub.toarray()
        pinv = np.linalg.pinv(dense, rcond=1e-10)
        p = pinv @ rhs
        res = dense @ p - rhs
        dof = dense.shape[0] - np.linalg.matrix_rank(dense)
        s2 = res @ res / dof if dof > 0 else np.nan
        stderr[tied] = np.sqrt(np.clip(s2 * np.sum(pinv**2, axis=1), 0, None))
    else:
        # The normal equations are a weighted graph Laplacian of the cells (factorised in
        # ~0.1 s for 10 000 cells, where LSMR took 4.6 s); a ridge of 1e-12 of its largest
        # diagonal picks the zero-mean pressures of parts no medium edge ties (their offset
        # is free), as the minimum-norm solution would, to ~1e-9.
        normal = (sub.T @ sub).tocsc()
        ridge = _YL_RIDGE * float(normal.diagonal().max())
        p = spla.splu(normal + ridge * sp.identity(normal.shape[0], format="csc")).solve(
            np.asarray(sub.T @ rhs).ravel())
    if not medium:
        p = p - p.mean()
    pressure[tied] = p
    laplace[edges] = (a @ np.nan_to_num(pressure) - rhs) / length
    gauge = ("absolute: the medium at pressure 0" if medium
             else "up to an offset (no medium): zero mean")
    return pressure, stderr, laplace, gauge
