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

3. **Joint fit** (``curvatures="joint"``, the default where edges are curved). A
   measured arc's curvature is its least certain part, and it turns the end tangents
   that step 1 balances. So the tensions, the pressures and every curvature are then
   fitted together, each curvature being ``(P_left - P_right) / T`` and held near the
   measured one in proportion to its edge's length squared (Gauss–Newton from the
   result of steps 1-2, which is its solution on exact shapes; the Surface Evolver
   foams, which balance to 0.03-2 %, move by at most 3 %). Through images of those
   foams this halved the median tension error (``docs/validation/shape_inference.md``).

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
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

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
    arc_tangents,
    cell_areas,
    cells_beside,
    edge_tangents,
    edge_vectors,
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
# The joint fit (_joint_fit): Gauss-Newton steps at most, the relative step or the relative
# fall of the cost that ends it, the ridge of its normal equations (relative to their
# largest diagonal), and the largest |kappa| chord / 2 an arc may take.
_JOINT_STEPS = 15
_JOINT_TOL = 1e-9
_JOINT_RTOL = 1e-3
_JOINT_RIDGE = 1e-12
_ARC_LIMIT = 0.99
# Below this participation ratio of the tensions (_participation) a ShapeWarning says that
# they concentrate on a few edges. The Evolver foams and images of them give 0.77-1, the
# EpiTools wing disc 0.56 (0.08 with the measured curvatures, its border cells setting
# the scale), the 64-cell SPV tissue of the tests from its labels 0.11; 10 000 Voronoi
# cells from labels, no equilibrium at all, 1.5e-4, with tensions up to 7e18.
_LOCALISED = 0.01
# Edges of a smaller relative tension keep their measured curvature in the joint fit.
_MIN_TENSION = 0.05
# The joint fit's weak prior: the relative spread of the tensions of the gauge's edges; and
# the shortest chord (x the mean chord) its junction weights allow (_joint_fit).
_TENSION_SPREAD = 0.5
_SHORTEST = 0.3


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
        Standard errors from the residuals (dense systems), NaN otherwise: of the
        joint fit where it ran on up to :data:`DENSE_LIMIT` unknowns and pressures
        (its prior included), else of the linear steps.
    cell_tension_stderr : (C,) ndarray or None
        The same for the cell tensions of the ``"cell"`` model.
    cell_stress : (C, 2, 2) ndarray
        Cell stress tensors from the pressures and tensions
        (:func:`tfminfer.stress.cell_stress`, arcs included), relative; NaN
        for cells with an undetermined pressure or tension.
    tissue_stress : TissueStress
        Area-weighted mean over the cells whose stress is known.
    junction_residual : (V,) ndarray
        ``|sum_e T_e t_e(a)|`` at each trusted junction [relative tension], along the
        arcs of the fitted curvatures after the joint fit; NaN at other vertices.
    laplace_residual : (E,) ndarray
        ``P_left - P_right - T kappa`` on every edge used [pressure], with the
        measured curvatures; NaN on others.
    trusted_junctions : (V,) ndarray of bool
    singular_values : (k,) ndarray
        The smallest singular values of the column-scaled junction matrix on the
        measured arcs, ascending (all of them for dense systems); the first is the
        imbalance of the linear solution, the second how far the next solution is.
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
    junctions = _trusted_junctions(network)
    return _junction_matrix(network, junctions, edge_tangents(network)), junctions


def _trusted_junctions(network):
    """Vertices of degree >= 2 none of whose edges lies on the unknown outside."""
    degree = np.bincount(network.edges.ravel(), minlength=network.n_vertices)
    cut = np.zeros(network.n_vertices, dtype=bool)
    cut[network.edges[network.edge_outside == Outside.UNKNOWN].ravel()] = True
    return np.flatnonzero((degree >= 2) & ~cut)


def _junction_matrix(network, junctions, tangents):
    """:func:`junction_system`'s matrix for edge end vectors ``tangents (E, 2, 2)``."""
    row_of = np.full(network.n_vertices, -1)
    row_of[junctions] = np.arange(junctions.size)
    rows, cols, vals = [], [], []
    for end in (0, 1):
        r = row_of[network.edges[:, end]]
        ok = r >= 0
        for c in (0, 1):
            rows.append(2 * r[ok] + c)
            cols.append(np.flatnonzero(ok))
            vals.append(tangents[ok, end, c])
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(2 * junctions.size, network.n_edges))


def infer_from_shape(network: CellNetwork, *, tension_model="edge",
                     curvatures="joint") -> ShapeInference:
    """Relative tensions (junction balance) and pressures (Young–Laplace) from shape.

    Parameters
    ----------
    network : CellNetwork
        With curvatures where the membranes are curved (``fit_arcs=True`` in
        :func:`tfminfer.extract.extract_network`, the Surface Evolver reader).
    tension_model : {"edge", "cell"}
        One tension per edge, or one cortical tension per cell.
    curvatures : {"joint", "measured"}
        ``"joint"`` (default): where the network has curved edges, the tensions, the
        pressures and every edge's curvature are fitted together, each curvature
        being ``(P_left - P_right) / T`` and the junctions balancing along the arcs
        it gives, while it stays near the measured one in proportion to how well
        the edge's length pins it down (``docs/shape_inference.md``). ``"measured"``:
        the tangents of the measured arcs, then Young–Laplace for the pressures.
        The two agree on exact shapes; on measured ones the joint fit is the more
        accurate, since an edge's curvature is its least certain part.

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
    _checks.choice(curvatures, "curvatures", ("joint", "measured"))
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
    pressure, p_err, laplace, gauge = _young_laplace(network, edge_tension)
    if curvatures == "joint" and network.edge_curvatures.any() and np.isfinite(pressure).any():
        unknowns, joint_pressure, fitted, u_err, joint_err = _joint_fit(
            network, junctions, cmap, solved, unknowns, weights, pressure)
        # Errors of the joint fit where it made them (dense systems); the cells it left
        # keep Young-Laplace's pressure and error, as do all of them above that size.
        if u_err is not None:
            stderr = u_err
            p_err = np.where(np.isfinite(joint_err), joint_err, p_err)
        pressure = joint_pressure
        edge_tension = _edge_tensions(network, cmap, unknowns)
        matrix = _junction_matrix(network, junctions, arc_tangents(network, fitted))
        laplace = _laplace_residual(network, edge_tension, pressure)
    # Cell model: T_e = T_j + T_k, errors added in quadrature (NaN where one is unknown).
    edge_err = stderr if tension_model == "edge" else np.sqrt(abs(cmap) @ stderr**2)
    residual = np.full(network.n_vertices, np.nan)
    forces = (matrix @ np.nan_to_num(edge_tension)).reshape(-1, 2)
    residual[junctions] = np.hypot(*forces.T)
    _warn_if_localised(edge_tension)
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


def _warn_if_localised(edge_tension):
    """A :class:`ShapeWarning` when the tensions concentrate on a few edges."""
    spread = _participation(edge_tension)
    if spread < _LOCALISED:
        warnings.warn(
            f"the tensions concentrate on a few edges (participation ratio {spread:.2g} of "
            f"the {int(np.isfinite(edge_tension).sum())} determined edges; tissues under "
            "tension give 0.1-1): the junctions do not balance as such a tissue's do, e.g. "
            "a network out of mechanical equilibrium or a segmentation error; look at "
            "junction_residual before using them", ShapeWarning, stacklevel=3)


def _participation(values):
    """``(sum v^2)^2 / (n sum v^4)`` over the finite values: 1 when all are equal, ~1/n when
    one dominates."""
    v = values[np.isfinite(values)]
    fourth = float(np.sum(v**4))
    return float(np.sum(v**2) ** 2 / (v.size * fourth)) if fourth > 0 else 1.0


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
    laplace = _laplace_residual(network, edge_tension, pressure)
    gauge = ("absolute: the medium at pressure 0" if medium
             else "up to an offset (no medium): zero mean")
    return pressure, stderr, laplace, gauge


def _laplace_residual(network, edge_tension, pressure):
    """``P_left - P_right - T kappa`` (the medium at 0) on the edges with a tension."""
    p = np.append(pressure, 0.0)  # index -1: the medium
    ec = network.edge_cells
    out = p[ec[:, 0]] - p[ec[:, 1]] - edge_tension * network.edge_curvatures
    out[network.edge_outside == Outside.UNKNOWN] = np.nan
    return out


def _joint_fit(network, junctions, cmap, solved, unknowns, gauge, pressure):
    """Tensions, pressures and curvatures fitted together (``curvatures="joint"``).

    A measured edge's end tangents are its least certain part: at 20 px per cell a
    curvature off by a sagitta of 0.05 px turns the tangents of a 12 px edge by a
    degree, more than its junctions' errors do. In a foam the curvature is not free
    either: ``kappa = (P_left - P_right) / T`` on every edge (Young–Laplace), one pressure
    per cell for three edges. So the curvatures are taken from the pressures and
    tensions, and these fitted by Gauss–Newton to

    - the junction balance along the tangents of those arcs, each junction's two rows
      divided by ``sqrt(sum_e 2 / L_e^2)``, the spread of its force when each end of
      an edge of chord ``L_e`` is off by one length unit across it (``L_e`` taken
      at least :data:`_SHORTEST` of the mean chord, so that a junction with a
      very short edge is not nearly free);
    - the measured curvatures, each residual times ``L_e^2 / 8``, its sagitta: a
      sagitta counts as uncertain as a junction's position;
    - a weak prior: each unknown of the gauge's edges near its share of the mean
      tension, with a spread of :data:`_TENSION_SPREAD` of it, against a junction
      row's (robust) scatter at the start, so that exact shapes get no prior and the
      fit is exact on them. Without it the fit can put the whole scale on a few edges
      whose junctions balance cheaply and take every other tension to zero (the
      EpiTools wing disc: median tension 0.02, eleven edges at 65);
    - subject to the scale, ``gauge' unknowns = 1``, and zero mean pressure over each
      part of the cells that the Young–Laplace edges join and no medium edge reaches
      (linear constraints that border the normal equations).

    An edge whose curvature reaches the arc limit (``|kappa| chord / 2`` =
    :data:`_ARC_LIMIT`) is held there and pulls on its pressures no more.

    Lengths are made dimensionless by the mean chord. The start is the linear estimate
    (``unknowns`` with that gauge, ``pressure`` from Young–Laplace); on exact shapes it
    is the solution already. Returns the unknowns, the pressures, the fitted curvatures
    ``(E,)`` (the measured ones on edges without a tension or with one below
    :data:`_MIN_TENSION`, where ``dP / T`` is ill-posed) and the standard errors of the
    unknowns and of the pressures it fitted from the linearised fit (NaN elsewhere), or
    None for both above :data:`DENSE_LIMIT` unknowns and pressures.
    """
    problem = _joint_problem(network, junctions, cmap, solved, unknowns, gauge, pressure)
    x, residual, jacobian = problem.start, problem.residual, problem.jacobian
    (c, b), n_u = problem.constraints, problem.n_unknowns
    tied, laplace, scale = problem.tied, problem.laplace, problem.scale

    def factor(jac):
        normal = (jac.T @ jac).tocsc()
        ridge = _JOINT_RIDGE * float(normal.diagonal().max())
        # Symmetric positive definite: pivots on the diagonal, an ordering of A + A'
        # (at 10 000 cells 0.13 s a factor, against 0.26 s with SuperLU's defaults).
        lu = spla.splu(normal + ridge * sp.identity(normal.shape[0], format="csc"),
                       permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                       options={"SymmetricMode": True})
        z = lu.solve(np.ascontiguousarray(c.T))
        return lu, z, np.linalg.inv(c @ z)

    r = residual(x)
    cost = r @ r
    for _ in range(_JOINT_STEPS):
        jac = jacobian(x)
        lu, z, border = factor(jac)
        free_step = lu.solve(-np.asarray(jac.T @ r).ravel())
        step = free_step - z @ (border @ (c @ (x + free_step) - b))
        for _ in range(6):  # halve a step that does not lower the cost
            r_new = residual(x + step)
            if r_new @ r_new <= cost:
                break
            step = step / 2
        else:
            break
        x, r, cost, before = x + step, r_new, r_new @ r_new, cost
        if (np.abs(step).max() <= _JOINT_TOL * (1 + np.abs(x).max())
                or before - cost <= _JOINT_RTOL * before):
            break
    out_u = np.full(unknowns.size, np.nan)
    out_u[solved] = x[:n_u]
    out_p = pressure.copy()  # cells beside no edge under tension keep Young-Laplace's
    out_p[tied] = x[n_u:] / scale
    u_err = p_err = None
    if x.size <= DENSE_LIMIT:
        # The covariance of the constrained least squares, cov = s2 (N^-1 - Z (C Z)^-1 Z'),
        # from the residual's variance over the rows that carry data.
        jac = jacobian(x)
        lu, z, border = factor(jac)
        rows = int((np.diff(jac.tocsr().indptr) > 0).sum())
        dof = rows - (x.size - c.shape[0])
        s2 = float(cost) / dof if dof > 0 else np.nan
        inverse = lu.solve(np.eye(x.size))
        var = np.clip(s2 * (np.diag(inverse) - np.einsum("ij,jk,ik->i", z, border, z)), 0,
                      None)
        u_err = np.full(unknowns.size, np.nan)
        u_err[solved] = np.sqrt(var[:n_u])
        p_err = np.full(network.n_cells, np.nan)
        p_err[tied] = np.sqrt(var[n_u:]) / scale
    fitted = np.where(laplace, problem.curvature(x)[1] / scale, network.edge_curvatures)
    return out_u, out_p, fitted, u_err, p_err


class _JointProblem(NamedTuple):
    """The least-squares problem of :func:`_joint_fit` in its dimensionless unknowns
    ``x = [unknowns, pressures x scale]``: ``residual(x)``, its sparse ``jacobian(x)``,
    ``curvature(x) -> (tensions, curvatures x scale)`` and the linear ``constraints``
    ``(c, b)``, ``c x = b``."""

    start: np.ndarray
    residual: Callable
    jacobian: Callable
    curvature: Callable
    constraints: tuple
    n_unknowns: int
    tied: np.ndarray
    laplace: np.ndarray
    scale: float


def _pressure_parts(network, laplace):
    """The cells the Young–Laplace edges ``laplace`` touch ``(C,)``, each cell's part
    (connected over those edges; -1 for others) and the largest part that no medium edge
    reaches (-1 if none)."""
    ec = network.edge_cells
    touched = np.zeros(network.n_cells + 1, dtype=bool)
    touched[ec[laplace].ravel()] = True
    inner = laplace & (ec >= 0).all(axis=1)
    links = sp.csr_matrix((np.ones(inner.sum()), (ec[inner, 0], ec[inner, 1])),
                          shape=(network.n_cells,) * 2)
    _, part = connected_components(links, directed=False)
    part = np.where(touched[:-1], part, -1)
    free = _free(network, laplace, part)
    sizes = np.bincount(part[free], minlength=1)
    return touched[:-1], part, int(sizes.argmax()) if free.any() else -1


def _free(network, laplace, part):
    """``(C,)``: the cells of parts (``part``, -1 none) that no medium edge of
    ``laplace`` reaches."""
    ec = network.edge_cells
    outer = laplace & (ec < 0).any(axis=1)
    anchored = np.zeros(network.n_cells + 1, dtype=bool)
    anchored[part[ec[outer].max(axis=1)]] = True
    return (part >= 0) & ~anchored[part]


def _joint_problem(network, junctions, cmap, solved, unknowns, gauge, pressure):
    """:func:`_joint_fit`'s problem (:class:`_JointProblem`), started at the linear
    estimate."""
    ec = network.edge_cells
    a = cmap[:, solved].tocsc()
    # The edges whose whole tension is known (in the cell model both cells solved), off
    # the unknown outside.
    used = ((np.asarray(abs(a).sum(axis=1)).ravel() > 0)
            & (np.asarray(abs(cmap[:, ~solved]).sum(axis=1)).ravel() == 0)
            & (network.edge_outside != Outside.UNKNOWN))
    # Young-Laplace sets the curvature of the edges under tension between two cells with
    # a pressure (or a cell and the medium); an edge of (nearly) no tension, which a
    # measured network can give, keeps its measured one.
    known = np.append(np.isfinite(pressure), True)  # index -1: the medium, at 0
    laplace = (used & (a @ unknowns[solved] > _MIN_TENSION)
               & known[ec[:, 0]] & known[ec[:, 1]])
    tied, part, free_part = _pressure_parts(network, laplace)
    # Cells of a part that no medium edge reaches have a free pressure offset; all but the
    # largest such part (the whole tissue, without a medium) are cells that only edges of
    # (nearly) no tension join to the rest: they keep their Young-Laplace pressures, and
    # their edges their measured curvatures, rather than cost one constraint each.
    others = tied & (part >= 0) & ~np.isin(part, [free_part]) & _free(network, laplace, part)
    if others.any():
        beside = np.append(others, False)
        laplace &= ~(beside[ec[:, 0]] | beside[ec[:, 1]])
        tied, part, free_part = _pressure_parts(network, laplace)
    chord = np.hypot(*edge_vectors(network).T)
    scale = float(chord[used].mean())
    measured = network.edge_curvatures * scale
    lim = 2 * _ARC_LIMIT * scale / chord
    # (P_left - P_right) over the used edges from the tied cells' pressures (medium 0).
    index = np.full(network.n_cells + 1, -1)
    index[np.flatnonzero(tied)] = np.arange(tied.sum())
    rows, cols, vals = [], [], []
    for side, sign in ((0, 1.0), (1, -1.0)):
        k = index[ec[:, side]]
        ok = laplace & (k >= 0)
        rows.append(np.flatnonzero(ok))
        cols.append(k[ok])
        vals.append(np.full(ok.sum(), sign))
    diff = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(network.n_edges, int(tied.sum())))
    structure = abs(_junction_matrix(network, junctions, np.ones((network.n_edges, 2, 2))))
    spread = structure @ np.where(used, 2.0 / np.maximum(chord / scale, _SHORTEST) ** 2, 0.0)
    row_weight = sp.diags(np.where(spread > 0, 1.0 / np.sqrt(np.where(spread > 0, spread, 1)),
                                   0.0))
    sagitta = np.where(laplace, (chord / scale) ** 2 / 8, 0.0)
    g = gauge[solved]
    n_u, n_p = a.shape[1], diff.shape[1]
    prior = np.zeros(n_u)  # set below, from the start's residual
    typical = 1.0 / g.sum()  # each unknown's share of the mean tension 1 (cell model: 1/2)

    def curvature(x):
        tension = a @ x[:n_u]
        k = diff @ x[n_u:] / np.where(laplace, tension, 1.0)
        return tension, np.where(laplace, np.clip(k, -lim, lim), measured)

    def residual(x):
        tension, k = curvature(x)
        tangents = arc_tangents(network, k / scale)
        return np.concatenate([row_weight @ (_junction_matrix(network, junctions, tangents)
                                             @ np.where(used, tension, 0.0)),
                               sagitta * (k - measured), prior * (x[:n_u] - typical)])

    def jacobian(x):
        tension, k = curvature(x)
        free = laplace & (np.abs(k) < lim)  # a clipped curvature does not move
        t = np.where(laplace, tension, 1.0)
        tangents, rates = arc_tangents(network, k / scale, rates=True)
        m = _junction_matrix(network, junctions, tangents)
        d = _junction_matrix(network, junctions, rates / scale)
        dk_dt = sp.diags(np.where(free, -k / t, 0.0))
        dk_dp = sp.diags(np.where(free, 1.0 / t, 0.0)) @ diff
        tension_used = sp.diags(np.where(used, tension, 0.0))
        return sp.bmat([[row_weight @ (m @ sp.diags(used.astype(float))
                                       + d @ tension_used @ dk_dt) @ a,
                         row_weight @ d @ tension_used @ dk_dp],
                        [sp.diags(sagitta) @ dk_dt @ a, sp.diags(sagitta) @ dk_dp],
                        [sp.diags(prior), sp.csr_matrix((n_u, n_p))]],
                       format="csc")

    # Linear constraints c x = b, kept exactly by every step (dense rows: they would
    # fill the normal equations, so they border them instead).
    c = np.zeros((1 + (free_part >= 0), n_u + n_p))
    c[0, :n_u] = g
    x = np.concatenate([unknowns[solved], pressure[tied] * scale])
    if free_part >= 0:
        members = part[tied] == free_part
        c[1, n_u:][members] = 1.0 / members.sum()
        x[n_u:][members] -= x[n_u:][members].mean()
    b = np.zeros(c.shape[0])
    b[0] = 1.0
    # The prior's weight: the start's scatter per junction row (robust: from the median of
    # the squares, that of a chi-square of one degree being 0.455, so that a few junctions
    # far off do not tighten it) over the prior's spread.
    rows = residual(x)[:2 * junctions.size]
    scatter = np.sqrt(np.median(rows**2) / 0.455) if rows.size else 0.0
    prior[:] = np.where(g > 0, scatter / (_TENSION_SPREAD * typical), 0.0)
    return _JointProblem(x, residual, jacobian, curvature, (c, b), n_u, tied, laplace, scale)
