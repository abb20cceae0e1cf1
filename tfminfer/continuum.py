"""Continuum stress maps from tractions: Bayesian inversion stress microscopy (BISM).

A tissue in force balance on its substrate carries a 2-D stress field ``σ``
whose divergence is the traction it exerts on the substrate,

    ∂_j σ_ij = t_i    (tfminfer's signs: ``t`` the force per area ON the substrate,
                       ``σ`` positive when tensile),

because the substrate pushes back on the tissue with ``-t``. For a free colony
this gives the project's first-moment identity ``∫ σ dA = -∫ x ⊗ t dA``
(:meth:`tfminfer.traction.TractionField.first_moment`). Two equations per
point for three unknowns (``σxx, σyy, σxy``): the stress is determined only up
to a divergence-free field, and BISM (Nier et al., Biophys. J. 110, 1625,
2016) chooses among the stresses that explain the data by a Gaussian prior.

Discretisation (finite volumes, exact on the grid). The stress lives on the
corners ("nodes") of the traction elements, ``(ny + 1, nx + 1)`` of them; the
force on element ``e`` is the flux of ``σ·n`` through its four faces, each face
integrated by the trapezoid rule between its two nodes::

    h² t_x = (h/2) (σxx_NE + σxx_SE - σxx_NW - σxx_SW + σxy_SW + σxy_SE - σxy_NW - σxy_NE)
    h² t_y = (h/2) (σxy_NE + σxy_SE - σxy_NW - σxy_SW + σyy_SW + σyy_SE - σyy_NW - σyy_NE)

(N = smaller y, the top of the image). The maps are reported at the element
centres, each the mean of its four nodes, so they sit on the traction grid.
With the free boundary condition (``σ·n = 0`` on the edge of the field of
view: ``σxx = σxy = 0`` on the left and right edges, ``σyy = σxy = 0`` on the
top and bottom) the mean of the reported map over the field of view equals
``-M / A`` exactly, ``M`` the first moment of the modelled tractions and ``A``
the area of the field of view. With ``boundary="unknown"`` the edge nodes are
unknowns like the others.

Priors and hyperparameters. Two Gaussian priors on the nodal stresses, both
trapezoid-weighted (so that sums over nodes are the trapezoid rule for integrals over
the field of view) and both on the quadratic form
``|σ|²_F = (tr σ)² / 2 + deviatoric |dev σ|²`` (:func:`component_weights`; the
Frobenius norm ``σxx² + σyy² + 2 σxy²`` at ``deviatoric = 1``, independent of the
orientation of the axes):

- ``prior="ridge"`` (BISM's): independent nodes, ``Σ a_k |σ_k|²_F``;
- ``prior="smooth"`` (default): the squared gradient of each component,
  ``Σ_edges |σ_i - σ_j|²_F`` with a weak amplitude term ``ε Σ a_k |σ_k|²_F``,
  ``ε = 1 / max(ny, nx)²``, that keeps it proper for the evidence
  (:func:`smooth_precision`).

With data ``d = h t`` (grid units) and Gaussian noise of variance ``v`` the posterior
mean minimises ``|h D σ - d|² + w σᵀ P σ``. ``w`` (dimensionless) is given, or chosen
by the L-curve corner or by maximum evidence, ``v`` then taking its maximum-likelihood
value. In an infinite periodic grid both priors give the same minimum-norm stress as
``w -> 0`` (the gradient penalty is the ridge one times ``|k|²`` at every wave vector);
they differ at the edge of the field of view and in what the evidence makes of the
data: with the ridge prior it picks weights that shrink tissue maps 3- to 300-fold,
with the smooth prior ``w ≈ 0.003-0.016`` on noisy tractions, which leave the maps
within 1 % of ``w -> 0`` (``docs/validation/continuum.md``). The default is the
smooth prior at a fixed ``w = 1e-6`` (the evidence over-regularises noise-free
tractions). A ridge weight shrinks the largest scales most: the mean stress comes out
multiplied by about ``1 / (1 + w n² / π²)`` on ``n`` elements.

``deviatoric`` weighs the deviatoric part against the trace. The tractions fix the
stress only up to a divergence-free (Airy) field, and half of an isotropic pressure
field ``p I`` is such a field (at wave vector ``k``, ``p I = p k̂k̂ + p (I - k̂k̂)``, the
second term divergence-free): the Frobenius prior keeps about half of it. Larger
values expect a more nearly isotropic stress and return pressure-like fields whole;
they are an assumption about the tissue, not read from the data (the evidence does not
pick them reliably), so the default stays 1.

Linear algebra is sparse throughout. Ridge: the dual system ``M = A Aᵀ + w I`` over
the measured elements (``A`` the divergence times ``P^-1/2``, 2 x 2 blocks per node) is
factorised by SuperLU without pivoting in a nested-dissection order of the elements;
``σ = P^-1/2 Aᵀ M⁻¹ d``. Smooth (``P⁻¹`` is dense): the primal system
``K = DᵀD + w P`` over the free nodal unknowns (three per node) is factorised by a
multifrontal Cholesky over the nested-dissection tree of the nodes
(:mod:`tfminfer._multifrontal`: dense fronts in LAPACK, 2.5 times faster than SuperLU
on 256², and many right-hand sides at once); ``det M = wⁿ det K / det(w P)``. The
evidence's log-determinants are read off the factors' diagonals. No dense matrix of
the grid's size is formed.

Posterior standard deviations are the diagonal of the posterior covariance pushed to
the element centres, computed by probing: the elements are coloured so that two
elements of one colour are ``probe_spacing`` apart in x or y, and one solve per colour
and component gives every element's variance up to the covariances between elements
of the same colour. The part of the covariance known in closed form is added exactly:
the prior's diagonal (ridge), the 27 smoothest modes (smooth: cosines of the field of
view, whose long-range correlation probing cannot resolve). ``tests/test_continuum.py``
compares both with the dense answer.

Per-cell averages of a map over a segmentation (:func:`cell_averages`) put
the continuum stress beside the cell-resolved inference.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spl
from scipy import optimize
from threadpoolctl import threadpool_limits

from tfminfer import _checks
from tfminfer._multifrontal import Cholesky
from tfminfer.errors import InputError
from tfminfer.grid import Grid
from tfminfer.traction import TractionField
from tfminfer.units import units_of

__all__ = ["PRIORS", "CellStress", "StressMap", "bism", "cell_averages", "gradient_operator",
           "log_evidence", "smooth_precision"]

_NN_PER_PA_UM2 = 1e-3  # 1 Pa = 1e-3 nN/um^2: tractions to stress per length
#: Bounds of the weight search (dimensionless; the data operator has norm ~1).
WEIGHT_RANGE = (1e-7, 1e2)
_XX, _YY, _XY = 0, 1, 2


@dataclass(frozen=True, eq=False)
class StressMap:
    """A continuum stress map on the element centres of a traction grid.

    Attributes
    ----------
    sxx, syy, sxy : (ny, nx) ndarray
        Posterior mean of the stress components [stress unit: nN/µm for
        physical data], positive tensile, in the (x, y) image frame (y down);
        NaN outside ``tissue``.
    sn : (ny, nx) ndarray
        Normal stress ``(sxx + syy) / 2``.
    ss : (ny, nx) ndarray
        Maximum shear stress ``sqrt(((sxx - syy) / 2)² + sxy²)`` (>= 0). The
        project's ``sigma_s`` columns are the shear component ``sxy``.
    sxx_std, syy_std, sxy_std, sn_std, ss_std : (ny, nx) ndarray or None
        Posterior standard deviations (``ss_std`` linearised, unreliable
        where ``ss`` is near 0); None when not computed.
    fitted_tx, fitted_ty : (ny, nx) ndarray
        Divergence of the posterior-mean stress: the tractions the map
        explains [traction unit]; ``field - fitted`` is the residual.
    grid : Grid
        The traction element grid (lengths in ``length_unit``).
    length_unit : str
        ``"um"`` or ``"sim"``; stresses are in ``units_of(length_unit)``'s
        ``"stress"`` unit.
    tissue : (ny, nx) ndarray of bool
        Elements inside the tissue (all True without a tissue mask).
    metadata : dict
        ``method``, ``boundary``, ``prior`` (``"ridge"`` or ``"smooth"``),
        ``prior_description``, ``deviatoric``, ``weight``, ``weight_rule``,
        ``log_evidence``, ``noise_std`` (traction unit), ``std_method``,
        ``n_data``, ``n_unknowns``, ``mean_residual`` (traction unit).
    """

    sxx: np.ndarray
    syy: np.ndarray
    sxy: np.ndarray
    sn: np.ndarray
    ss: np.ndarray
    sxx_std: np.ndarray | None
    syy_std: np.ndarray | None
    sxy_std: np.ndarray | None
    sn_std: np.ndarray | None
    ss_std: np.ndarray | None
    fitted_tx: np.ndarray
    fitted_ty: np.ndarray
    grid: Grid
    length_unit: str
    tissue: np.ndarray
    metadata: dict

    @property
    def unit(self) -> str:
        """Unit of the stresses, e.g. ``"nN/µm"``."""
        return units_of(self.length_unit).label("stress")

    def tensor(self) -> np.ndarray:
        """The stress tensors ``(ny, nx, 2, 2)``."""
        return np.stack([np.stack([self.sxx, self.sxy], -1),
                         np.stack([self.sxy, self.syy], -1)], -2)

    def mean(self) -> np.ndarray:
        """Area mean of the tensor over the tissue elements, ``(2, 2)``.

        Over the whole field of view with the free boundary this is ``-M / A``
        of the modelled tractions exactly (module docstring).
        """
        return np.nanmean(self.tensor()[self.tissue], axis=0)


@dataclass(frozen=True, eq=False)
class CellStress:
    """Per-cell area averages of a :class:`StressMap` over a label image.

    Attributes
    ----------
    labels : (K,) ndarray of int
        The cell labels (label image values > 0), increasing.
    sxx, syy, sxy, sn : (K,) ndarray
        Area mean of each component over the cell's pixels [stress unit].
        ``ss`` is the maximum shear of the mean tensor (not the mean of the
        map's ``ss``). NaN for a cell with no pixel on the map.
    ss : (K,) ndarray
    sxx_std, syy_std, sxy_std, sn_std : (K,) ndarray or None
        Mean of the map's standard deviation over the cell: an upper bound on
        the standard deviation of the average (reached if the posterior
        errors are fully correlated across the cell).
    n_pixels : (K,) ndarray of int
        Pixels of the cell on the map (inside the field of view and tissue).
    coverage : (K,) ndarray
        Share of the cell's pixels on the map.
    """

    labels: np.ndarray
    sxx: np.ndarray
    syy: np.ndarray
    sxy: np.ndarray
    sn: np.ndarray
    ss: np.ndarray
    sxx_std: np.ndarray | None
    syy_std: np.ndarray | None
    sxy_std: np.ndarray | None
    sn_std: np.ndarray | None
    n_pixels: np.ndarray
    coverage: np.ndarray


# --------------------------------------------------------------------------------------
# The discrete divergence
# --------------------------------------------------------------------------------------


def divergence_operator(shape) -> sp.csr_matrix:
    """``h`` times the finite-volume divergence, nodes -> elements, ``(2 E, 3 N)``.

    Parameters
    ----------
    shape : (int, int)
        ``(ny, nx)`` elements; the nodes are ``(ny + 1, nx + 1)``.

    Returns
    -------
    scipy.sparse.csr_matrix
        Rows: ``t_x`` of the elements in C order, then ``t_y``; columns: the
        nodal ``sxx``, then ``syy``, then ``sxy``, each in C order over
        ``(ny + 1, nx + 1)``. Multiplying by the stress [stress unit] gives
        ``h t`` [stress unit] (module docstring).
    """
    ny, nx = shape
    n_el, n_nodes = ny * nx, (ny + 1) * (nx + 1)
    iy, ix = np.divmod(np.arange(n_el), nx)
    nw = iy * (nx + 1) + ix
    ne, sw, se = nw + 1, nw + nx + 1, nw + nx + 2

    def difference(plus, minus):
        rows = np.tile(np.arange(n_el), 4)
        cols = np.concatenate(plus + minus)
        vals = np.repeat([0.5, 0.5, -0.5, -0.5], n_el)
        return sp.csr_matrix((vals, (rows, cols)), shape=(n_el, n_nodes))

    gx = difference([ne, se], [nw, sw])
    gy = difference([sw, se], [nw, ne])
    return sp.bmat([[gx, None, gy], [None, gy, gx]], format="csr")


def centre_operator(shape) -> sp.csr_matrix:
    """Mean of the four nodes of each element, ``(E, N)`` (one component)."""
    ny, nx = shape
    n_el = ny * nx
    iy, ix = np.divmod(np.arange(n_el), nx)
    nw = iy * (nx + 1) + ix
    cols = np.concatenate([nw, nw + 1, nw + nx + 1, nw + nx + 2])
    return sp.csr_matrix((np.full(4 * n_el, 0.25), (np.tile(np.arange(n_el), 4), cols)),
                         shape=(n_el, (ny + 1) * (nx + 1)))


def _node_areas(shape):
    """Trapezoid weights of the nodes ``(ny + 1, nx + 1)`` [element areas].

    1 inside, ½ on the edges, ¼ at the corners: the prior ``Σ a_k |σ_k|²`` is then the
    trapezoid rule for ``∫ |σ|² dA / h²``, whose minimiser is consistent at the edge
    (equal weights put 20 % errors in the edge elements of the analytic test).
    """
    ny, nx = shape
    wy = np.ones(ny + 1)
    wx = np.ones(nx + 1)
    wy[[0, -1]] = wx[[0, -1]] = 0.5
    return wy[:, None] * wx[None, :]


def _free_unknowns(shape, boundary, tissue):
    """Which nodal unknowns ``(3 N,)`` are free (not fixed to zero)."""
    ny, nx = shape
    free = np.ones((3, ny + 1, nx + 1), dtype=bool)
    if boundary == "free":
        # sigma . n = 0: n = x on the left/right edges, n = y on the top/bottom.
        for c in (_XX, _XY):
            free[c][:, [0, -1]] = False
        for c in (_YY, _XY):
            free[c][[0, -1], :] = False
    if tissue is not None:
        # A node is in the tissue if any of its (up to four) elements is.
        padded = np.pad(tissue, 1)
        touched = padded[:-1, :-1] | padded[:-1, 1:] | padded[1:, :-1] | padded[1:, 1:]
        free &= touched[None]
    return free.ravel()


# --------------------------------------------------------------------------------------
# The priors
# --------------------------------------------------------------------------------------


def gradient_operator(shape) -> sp.csr_matrix:
    """First differences between neighbouring nodes, trapezoid-weighted, ``(edges, N)``.

    Parameters
    ----------
    shape : (int, int)
        ``(ny, nx)`` elements; the nodes are ``(ny + 1, nx + 1)``.

    Returns
    -------
    scipy.sparse.csr_matrix
        One row per pair of neighbouring nodes (the x pairs, then the y pairs), scaled by
        the square root of its trapezoid weight (½ for pairs along the edge of the field
        of view, 1 inside), so that ``|G σ|²`` of one nodal component is the trapezoid
        rule for ``∫ |∇σ|² dA`` (grid units, dimensionless).
    """
    ny, nx = shape
    node = np.arange((ny + 1) * (nx + 1)).reshape(ny + 1, nx + 1)
    wx = np.ones((ny + 1, nx))
    wx[[0, -1]] = 0.5
    wy = np.ones((ny, nx + 1))
    wy[:, [0, -1]] = 0.5
    lo = np.concatenate([node[:, :-1].ravel(), node[:-1, :].ravel()])
    hi = np.concatenate([node[:, 1:].ravel(), node[1:, :].ravel()])
    root = np.sqrt(np.concatenate([wx.ravel(), wy.ravel()]))
    rows = np.tile(np.arange(lo.size), 2)
    return sp.csr_matrix((np.concatenate([root, -root]), (rows, np.concatenate([hi, lo]))),
                         shape=(lo.size, node.size))


def component_weights(deviatoric=1.0) -> np.ndarray:
    """The prior's quadratic form on one node's ``(σxx, σyy, σxy)``, ``(3, 3)``.

    ``σᵀ F σ = (tr σ)² / 2 + deviatoric |dev σ|²`` with ``|dev σ|² = (σxx - σyy)² / 2 +
    2 σxy²``: 1 gives the Frobenius norm ``σxx² + σyy² + 2 σxy²`` (BISM's); larger
    values expect the stress to be closer to isotropic. Independent of the orientation of
    the axes either way.
    """
    p, q = 0.5 * (1.0 + deviatoric), 0.5 * (1.0 - deviatoric)
    return np.array([[p, q, 0.0], [q, p, 0.0], [0.0, 0.0, 2.0 * deviatoric]])


def _inverse_sqrt_prior(shape, free, deviatoric):
    """``P^-1/2`` of the ridge prior over the free unknowns (sparse, 2 x 2 blocks per node).

    ``P = F ⊗ diag(a)`` restricted to the free unknowns (the fixed ones are zero), ``F``
    :func:`component_weights`, ``a`` the trapezoid areas. Where both normal components
    of a node are free its ``(σxx, σyy)`` block has eigenvalues ``a`` (trace direction)
    and ``deviatoric a``; where only one is, its diagonal ``p a``.
    """
    n = (shape[0] + 1) * (shape[1] + 1)
    a = _node_areas(shape).ravel()
    fx, fy, _ = free.reshape(3, n)
    p = 0.5 * (1.0 + deviatoric)
    both = fx & fy
    iso, dev = 1.0 / np.sqrt(a), 1.0 / np.sqrt(deviatoric * a)
    diag_n = np.where(both, 0.5 * (iso + dev), 1.0 / np.sqrt(p * a))
    cross = np.where(both, 0.5 * (iso - dev), 0.0)
    k = np.arange(n)
    rows = np.concatenate([k, n + k, 2 * n + k, k, n + k])
    cols = np.concatenate([k, n + k, 2 * n + k, n + k, k])
    vals = np.concatenate([diag_n, diag_n, 1.0 / np.sqrt(2.0 * deviatoric * a), cross, cross])
    full = sp.csr_matrix((vals, (rows, cols)), shape=(3 * n, 3 * n))
    return full[free][:, free].tocsc()


def smooth_precision(shape, free, deviatoric=1.0) -> sp.csc_matrix:
    """Precision (up to the weight) of the smoothness prior over the free unknowns.

    ``|G σ|²_F + ε Σ_k a_k |σ_k|²_F`` with ``|·|_F`` the form of
    :func:`component_weights` (the Frobenius norm at ``deviatoric = 1``), ``G``
    :func:`gradient_operator` on each component, ``a_k`` the trapezoid areas and
    ``ε = 1 / max(ny, nx)²``: the amplitude term, as weak as a gradient across the whole
    field of view, keeps the prior proper (a uniform stress is otherwise free) for the
    evidence.

    Parameters
    ----------
    shape : (int, int)
        ``(ny, nx)`` elements.
    free : (3 N,) ndarray of bool
        The free nodal unknowns (:func:`_free_unknowns`).
    deviatoric : float
        Weight of the deviatoric part (:func:`component_weights`).

    Returns
    -------
    scipy.sparse.csc_matrix
        ``(p, p)``, ``p = free.sum()``, symmetric positive definite.
    """
    g = gradient_operator(shape)
    epsilon = 1.0 / max(shape) ** 2
    one = (g.T @ g + epsilon * sp.diags(_node_areas(shape).ravel())).tocsr()
    full = sp.kron(sp.csr_matrix(component_weights(deviatoric)), one, format="csr")
    return full[free][:, free].tocsc()


# --------------------------------------------------------------------------------------
# The inversion
# --------------------------------------------------------------------------------------

#: Priors of :func:`bism`.
PRIORS = ("ridge", "smooth")


@lru_cache(maxsize=8)  # the frames of a series share their grid
def _dissection_tree(shape, leaf=4):
    """A nested dissection of an ``(ny, nx)`` grid: its blocks and their tree.

    The dual matrix couples elements that share a node and the primal one nodes that
    share an element, so one column (or row) of the grid separates the two halves of a
    rectangle; the halves are cut again until a block has at most ``leaf²`` cells.
    SuperLU's minimum-degree orderings fill about twice as much on these grids (48e6
    against 21e6 nonzeros for the dual on 256 x 256 elements, 8.5 s against 1.3 s).

    Returns
    -------
    blocks : tuple of (k,) int ndarray
        C-order cell indices of each block (a separator or a leaf rectangle), in
        elimination order: both halves of a rectangle, then its separator.
    parents : (B,) int ndarray
        The block of the separator that cut each block's rectangle, -1 for the last.
    """
    ny, nx = shape
    blocks, parents = [], []

    def dissect(r0, r1, c0, c1):
        """Append the blocks of rows [r0, r1) x cols [c0, c1); the id of its root."""
        h, w = r1 - r0, c1 - c0
        if h <= 0 or w <= 0:
            return []
        if h * w <= leaf * leaf:
            halves = []
            blocks.append(np.add.outer(np.arange(r0, r1) * nx, np.arange(c0, c1)).ravel())
        elif w >= h:
            m = c0 + w // 2
            halves = dissect(r0, r1, c0, m) + dissect(r0, r1, m + 1, c1)
            blocks.append(np.arange(r0, r1) * nx + m)
        else:
            m = r0 + h // 2
            halves = dissect(r0, m, c0, c1) + dissect(m + 1, r1, c0, c1)
            blocks.append(m * nx + np.arange(c0, c1))
        parents.append(-1)
        for half in halves:
            parents[half] = len(blocks) - 1
        return [len(blocks) - 1]

    dissect(0, ny, 0, nx)
    for block in blocks:
        block.setflags(write=False)
    parents = np.array(parents, dtype=np.int64)
    parents.setflags(write=False)
    return tuple(blocks), parents


def _nested_dissection(shape, leaf=4):
    """Cells of an ``(ny, nx)`` grid in nested-dissection order (C-order indices)."""
    return np.concatenate(_dissection_tree(tuple(shape), leaf)[0])


def _interleaved_order(order, blocks, size, keep):
    """Positions in the kept unknowns of ``blocks`` unknowns per cell, cells in ``order``.

    Unknown ``b`` of cell ``i`` is ``b * size + i``; ``keep`` marks the kept unknowns.
    """
    both = np.stack([order + b * size for b in range(blocks)], axis=1).ravel()
    position = np.cumsum(keep) - 1
    return position[both[keep[both]]]


def _interleaved_supernodes(tree, blocks, size, keep):
    """A dissection tree's blocks of cells as supernodes of the kept unknowns.

    Each block's kept unknowns in :func:`_interleaved_order`, with ``blocks`` unknowns
    per cell; returns ``(supernodes, parents)`` for :class:`tfminfer._multifrontal.Cholesky`.
    """
    cells, parents = tree
    order = np.concatenate(cells)
    kept = keep.reshape(blocks, size)[:, order].sum(axis=0)
    lengths = np.add.reduceat(kept, np.cumsum([0] + [c.size for c in cells[:-1]]))
    positions = _interleaved_order(order, blocks, size, keep)
    return np.split(positions, np.cumsum(lengths)[:-1]), parents


class _Spd:
    """A factorisation of a sparse SPD matrix in a given order (SuperLU, no pivoting)."""

    def __init__(self, m, perm):
        self.perm = perm
        # No pivoting (M is SPD): the factors are those of a Cholesky decomposition.
        self.lu = spl.splu(sp.csr_matrix(m)[perm][:, perm].tocsc(), permc_spec="NATURAL",
                           diag_pivot_thresh=0.0, options={"SymmetricMode": True})

    def solve(self, b):
        out = np.empty_like(b)
        out[self.perm] = self.lu.solve(b[self.perm])
        return out

    def logdet(self):
        return float(np.sum(np.log(np.abs(self.lu.U.diagonal()))))


def _factor(a, weight, perm=None):
    """Factor of the dual matrix ``a aᵀ + weight I``."""
    a = sp.csr_matrix(a)
    m = a @ a.T + weight * sp.identity(a.shape[0], format="csr")
    return _Spd(m, np.arange(a.shape[0]) if perm is None else perm)


def _profile_log_evidence(quad, logdet, n):
    return -0.5 * (n * np.log(2 * np.pi * quad / n) + logdet + n)


def log_evidence(a, d, weight) -> float:
    """Log marginal likelihood of data ``d`` under ``d = a s + noise``, noise variance profiled.

    The prior is ``s ~ N(0, (v / weight) I)`` and the noise ``N(0, v I)``;
    ``v`` takes its maximum-likelihood value ``weight dᵀ M⁻¹ d / n`` with
    ``M = a aᵀ + weight I``, leaving
    ``-½ [n log(2π dᵀM⁻¹d / n) + log det M + n]``.

    Parameters
    ----------
    a : (n, p) sparse matrix
    d : (n,) ndarray
    weight : float
        > 0.
    """
    lu = _factor(a, weight)
    return _profile_log_evidence(float(d @ lu.solve(d)), lu.logdet(), d.size)


@dataclass
class _Fit:
    """The posterior mean at one weight and what the weight rules read off it."""

    weight: float
    nodal: np.ndarray     # (p,) free nodal unknowns [data unit]
    residual: np.ndarray  # (n,) d - D σ
    quad: float           # dᵀ M⁻¹ d, M = w I + D P⁻¹ Dᵀ (P the prior precision)
    prior_norm: float     # sqrt(σᵀ P σ)
    lu: object            # the factor of M (ridge) or K (smooth): solve(b), logdet()
    deflation: tuple | None = None  # smooth prior's low-rank part of the covariance


class _Ridge:
    """BISM's prior, independent nodal stresses: the dual system ``M = a aᵀ + w I``.

    ``a`` is the divergence with its columns scaled by ``P^-1/2`` (diagonal), so the
    posterior mean is ``P^-1/2 aᵀ M⁻¹ d`` and ``log det M`` is the evidence's.
    """

    def __init__(self, div, free, shape, rows, data, deviatoric):
        self.scale = _inverse_sqrt_prior(shape, free, deviatoric)
        self.a = (div @ self.scale).tocsc()
        self.perm = _interleaved_order(_nested_dissection(tuple(shape)), 2,
                                       shape[0] * shape[1], rows)
        self.data = data

    def fit(self, weight):
        lu = _factor(self.a, weight, self.perm)
        dual = lu.solve(self.data)
        scaled = self.a.T @ dual
        # The residual is w M^-1 d (normal equations of the dual form).
        return _Fit(weight, self.scale @ scaled, weight * dual, float(self.data @ dual),
                    float(np.linalg.norm(scaled)), lu)

    def logdet(self, fit):
        """``log det M`` from the dual factor."""
        return fit.lu.logdet()

    def exact_variance(self, q, fit):
        """The prior part of ``Q Cov Qᵀ / v``, diagonal and exact: ``|Q P^-1/2|² / w`` per row."""
        out = []
        for qc in q:
            qs = qc @ self.scale
            out.append(np.asarray(qs.multiply(qs).sum(axis=1)).ravel() / fit.weight)
        return out

    def covariance_columns(self, fit, columns):
        """The probed part of ``Cov / v`` times ``columns``: ``-P^-1/2 aᵀ M⁻¹ a P^-1/2 / w``."""
        scaled = self.scale @ columns
        return -(self.scale @ (self.a.T @ fit.lu.solve(self.a @ scaled))) / fit.weight


# Symbolic analyses of the smooth prior's factor (a quarter of a 256² map): they depend on
# the grid, the data rows and the free unknowns, so the weights of one rule and the frames
# of a movie share one per process; Cholesky checks each against the matrix's pattern.
# About 45 MB each on 256².
_ANALYSES: dict = {}
_ANALYSES_KEPT = 2


def _keep(cache, key, value, kept):
    """Store ``value`` under ``key``, dropping the oldest entries beyond ``kept``."""
    cache.pop(key, None)
    cache[key] = value
    while len(cache) > kept:
        cache.pop(next(iter(cache)))


#: Leaf size of the smooth prior's dissection of the nodes: at most 6 x 6 nodes (108
#: unknowns) per leaf. Smaller leaves mean more supernodes (Python overhead), larger
#: ones more flops and memory: 4, 6 and 8 took 1.37, 1.09 and 1.04 s (CPU) to factorise
#: 256², with factors of 237, 298 and 431 MB.
_SMOOTH_LEAF = 6


class _Smooth:
    """The smoothness prior (:func:`smooth_precision`): the primal system ``K = DᵀD + w P``.

    ``P⁻¹`` is dense, so the dual form is out; ``K`` couples the nodes of one element
    (three unknowns each) and is factorised by the multifrontal Cholesky of
    :mod:`tfminfer._multifrontal` over a nested dissection of the nodes (one supernode
    per separator and per leaf of at most ``_SMOOTH_LEAF²`` nodes).
    ``det M = wⁿ det K / det(w P)`` and ``dᵀ M⁻¹ d = dᵀ (d - D σ) / w`` (Woodbury) give
    the evidence.
    """

    def __init__(self, div, free, shape, rows, data, deviatoric):
        self.d = div.tocsr()
        self.precision = smooth_precision(shape, free, deviatoric)
        self.gram = (self.d.T @ self.d).tocsc()
        self.rhs = self.d.T @ data
        n_nodes = (shape[0] + 1) * (shape[1] + 1)
        self.supernodes, self.parents = _interleaved_supernodes(
            _dissection_tree((shape[0] + 1, shape[1] + 1), _SMOOTH_LEAF), 3, n_nodes, free)
        self.data = data
        self.shape, self.free = shape, free
        self.key = (tuple(shape), hashlib.sha256(np.packbits(rows).tobytes()
                                                 + np.packbits(free).tobytes()).digest())
        self._logdet_prior = None

    def fit(self, weight):
        lu = Cholesky(self.gram + weight * self.precision, self.supernodes, self.parents,
                      analysis=_ANALYSES.get(self.key))
        _keep(_ANALYSES, self.key, lu.analysis, _ANALYSES_KEPT)
        nodal = lu.solve(self.rhs)
        residual = self.data - self.d @ nodal
        return _Fit(weight, nodal, residual, float(self.data @ residual) / weight,
                    float(np.sqrt(nodal @ (self.precision @ nodal))), lu)

    def logdet(self, fit):
        """``log det M = (n - p) log w + log det K - log det P`` (``P`` factorised once)."""
        if self._logdet_prior is None:
            self._logdet_prior = Cholesky(self.precision, self.supernodes,
                                          self.parents).logdet()
        n, p = self.data.size, fit.nodal.size
        return (n - p) * np.log(fit.weight) + fit.lu.logdet() - self._logdet_prior

    def deflation(self, fit):
        """``K⁻¹ U`` and ``(Uᵀ K⁻¹ U)⁻¹`` for the smoothest modes ``U`` (1, x, y per component)."""
        if fit.deflation is None:
            u = _smooth_modes(self.shape, self.free)
            ku = fit.lu.solve(u)
            fit.deflation = (ku, np.linalg.inv(u.T @ ku))
        return fit.deflation

    def exact_variance(self, q, fit):
        """The smoothest modes' part of ``Q K⁻¹ Qᵀ``, ``Q K⁻¹ U (Uᵀ K⁻¹ U)⁻¹ Uᵀ K⁻¹ Qᵀ``.

        The prior correlates the stress over the whole field of view (a Laplacian's
        Green function), which probing alone gets wrong by up to 100 % (a uniform stress
        is almost free with the unknown boundary); this low-rank part is exact and the
        rest, much shorter-ranged, is probed.
        """
        ku, inner = self.deflation(fit)
        out = []
        for qc in q:
            b = qc @ ku
            out.append(np.einsum("ei,ij,ej->e", b, inner, b))
        return out

    def covariance_columns(self, fit, columns):
        """The probed part: ``(K⁻¹ - K⁻¹ U (Uᵀ K⁻¹ U)⁻¹ Uᵀ K⁻¹) columns``."""
        ku, inner = self.deflation(fit)
        return fit.lu.solve(columns) - ku @ (inner @ (ku.T @ columns))


def _smooth_modes(shape, free):
    """``cos(k π x / Lx) cos(l π y / Ly)``, ``k, l < 3``, for each component, over the
    free unknowns: ``(p, m)``, ``m = 27`` but on tiny grids (the independent ones)."""
    n_nodes = (shape[0] + 1) * (shape[1] + 1)
    y, x = np.meshgrid(np.linspace(0, np.pi, shape[0] + 1), np.linspace(0, np.pi, shape[1] + 1),
                       indexing="ij")
    waves = np.stack([np.cos(k * x) * np.cos(m * y) for k in range(3) for m in range(3)],
                     axis=-1).reshape(n_nodes, 9)
    modes = np.zeros((3, n_nodes, 27))
    for c in range(3):
        modes[c, :, 9 * c:9 * c + 9] = waves
    modes = modes.reshape(3 * n_nodes, 27)[free]
    # On a grid of a few nodes (or few free ones) some modes coincide there: keep a
    # linearly independent subset (pivoted QR), or (Uᵀ K⁻¹ U) is singular.
    _, r, order = scipy.linalg.qr(modes, mode="economic", pivoting=True)
    diag = np.abs(np.diag(r))
    rank = int(np.sum(diag > 1e-10 * diag[0])) if diag.size and diag[0] > 0 else 0
    return modes[:, np.sort(order[:rank])]


def _choose_weight(problem):
    """Maximum evidence over ``log10 weight``: a coarse scan, then a bounded refinement."""
    n = problem.data.size
    cache = {}

    def negative(logw):
        if logw not in cache:
            fit = problem.fit(10.0**logw)
            cache[logw] = (-_profile_log_evidence(fit.quad, problem.logdet(fit), n), fit)
        return cache[logw][0]

    lo, hi = np.log10(WEIGHT_RANGE)
    scan = np.linspace(lo, hi, 7)
    values = [negative(x) for x in scan]
    k = int(np.argmin(values))
    left, right = scan[max(k - 1, 0)], scan[min(k + 1, scan.size - 1)]
    best = optimize.minimize_scalar(negative, bounds=(left, right), method="bounded",
                                    options={"xatol": 0.05})
    logw = float(best.x) if best.fun <= values[k] else float(scan[k])
    negative(logw)
    return cache[logw][1], -cache[logw][0]


def _corner(logw, rho, eta):
    """Index of the point of largest curvature of ``(log rho, log eta)`` over ``log w``."""
    x1, y1 = np.gradient(rho, logw), np.gradient(eta, logw)
    x2, y2 = np.gradient(x1, logw), np.gradient(y1, logw)
    # Walked with growing w the curve goes right (residual up), then down (norm down): the
    # corner is its sharpest clockwise turn, the most negative signed curvature.
    kappa = (x2 * y1 - x1 * y2) / np.maximum((x1**2 + y1**2) ** 1.5, 1e-300)
    return 1 + int(np.argmax(kappa[1:-1]))


def _lcurve_weight(problem):
    """The L-curve corner: a scan by decades over ``WEIGHT_RANGE``, then half decades around it."""
    lo, hi = np.log10(WEIGHT_RANGE)
    points = {}

    def point(logw):
        if logw not in points:
            fit = problem.fit(10.0**logw)
            points[logw] = (np.log(np.linalg.norm(fit.residual)), np.log(fit.prior_norm), fit)
        return points[logw]

    def corner():
        logw = np.array(sorted(points))
        k = _corner(logw, np.array([points[x][0] for x in logw]),
                    np.array([points[x][1] for x in logw]))
        return logw, k

    for x in np.arange(lo, hi + 0.5):
        point(float(x))
    for _ in range(2):
        logw, k = corner()
        step = np.min(np.diff(logw)) / 2
        for x in (logw[k] - step, logw[k] + step):
            point(float(x))
    logw, k = corner()
    return points[float(logw[k])][2]


# Probing colours solved together with the smooth prior: the multifrontal solve costs
# mostly per supernode (256²: 0.29 s for 3 right-hand sides, 0.45 s for 27), while
# SuperLU's (the ridge prior's) is the same per column either way (0.15 s and 0.88 s), so
# the ridge prior solves one colour at a time: 48 columns of its 500² grid (an 8192²
# frame) and their temporaries took the frame's peak from 2.6 to 3.9 GB.
_COLOURS_AT_ONCE = 16


def _posterior_variances(problem, fit, variance, shape, free, spacing):
    """Probed covariances ``(3, 3, E)`` of the centre values of sxx, syy, sxy per element.

    ``Q Cov Qᵀ`` with ``Q`` the centre operator on the free unknowns: the prior's exactly
    known part (ridge) plus the part probed with one solve per colour and component
    (module docstring).
    """
    ny, nx = shape
    centre = centre_operator(shape)
    n_nodes = centre.shape[1]
    free = free.reshape(3, n_nodes)
    offsets = np.concatenate([[0], np.cumsum(free.sum(axis=1))])
    # Q_c: element-centre value of component c from the free unknowns.
    q = [sp.hstack([sp.csr_matrix((ny * nx, offsets[c])), centre[:, free[c]],
                    sp.csr_matrix((ny * nx, offsets[-1] - offsets[c + 1]))], format="csr")
         for c in range(3)]
    iy, ix = np.divmod(np.arange(ny * nx), nx)
    colour = (iy % spacing) * spacing + ix % spacing
    cov = np.zeros((3, 3, ny * nx))
    colours = [colour == k for k in range(spacing * spacing) if np.any(colour == k)]
    at_once = _COLOURS_AT_ONCE if isinstance(problem, _Smooth) else 1
    for start in range(0, len(colours), at_once):
        group = colours[start:start + at_once]
        y = problem.covariance_columns(fit, np.column_stack(
            [qc.T @ on.astype(float) for on in group for qc in q]))
        for g, on in enumerate(group):
            for c2 in range(3):
                probed = q[c2] @ y[:, 3 * g:3 * g + 3]
                cov[c2, :, on] = probed[on]
    for c, exact in enumerate(problem.exact_variance(q, fit)):
        cov[c, c] += exact
    return cov * variance


# Unit-noise posterior covariances of recent problems: they depend on the grid, the valid
# elements, the free nodes, the prior and the weight, not on the tractions, so the frames
# of a movie (one grid, one weight) share them and pay for the probing once per process.
_COVARIANCES: dict = {}
_COVARIANCES_KEPT = 4


def _unit_covariances(problem, fit, shape, rows, free, spacing, prior, deviatoric):
    key = (shape, spacing, prior, float(deviatoric), float(fit.weight),
           hashlib.sha256(np.packbits(rows).tobytes() + np.packbits(free).tobytes()).digest())
    if key not in _COVARIANCES:
        if len(_COVARIANCES) >= _COVARIANCES_KEPT:
            _COVARIANCES.pop(next(iter(_COVARIANCES)))
        # One BLAS thread: the probing rounds differently with more (~1e-15 of the std),
        # and the cache keeps the first result, so a map's std would depend on the
        # threads of the call that filled it.
        with threadpool_limits(limits=1, user_api="blas"):
            _COVARIANCES[key] = _posterior_variances(problem, fit, 1.0, shape, free, spacing)
    return _COVARIANCES[key]


def bism(field: TractionField, *, boundary="free", weight=1e-6, tissue=None,
         posterior_std=True, probe_spacing=8, prior="smooth", deviatoric=1.0) -> StressMap:
    """Continuum stress map of a traction field by Bayesian inversion stress microscopy.

    Parameters
    ----------
    field : TractionField
        Tractions the tissue exerts on the substrate. Elements with
        ``field.mask`` False carry no data (their stress comes from the
        neighbours and the prior).
    boundary : {"free", "unknown"}
        ``"free"``: ``σ·n = 0`` on the edge of the field of view (a colony
        inside the field of view, medium at the edge); ``"unknown"``: no
        condition (a tissue cut by the field of view).
    weight : float, "lcurve" or "evidence"
        The prior weight ``w`` of the module docstring (dimensionless, > 0), or
        the rule that chooses it over ``WEIGHT_RANGE``: the L-curve corner
        (10-12 factorisations) or maximum evidence (about 10). With the ridge
        prior both rules over-regularise tissue maps (module docstring).
    tissue : (ny, nx) array_like of bool, optional
        Elements inside the tissue. Nodes whose elements are all outside
        carry no stress; the maps are NaN outside. Default: all inside.
    posterior_std : bool
        Compute the posterior standard deviations (``(3 probe_spacing²)``
        extra solves).
    probe_spacing : int
        Spacing in elements of the probing colours (>= 2; larger is more
        accurate and slower).
    prior : {"ridge", "smooth"}
        ``"ridge"``: BISM's independent nodal stresses; ``"smooth"``: a
        first-difference (gradient) penalty on each component with a weak
        amplitude term (:func:`smooth_precision`). Module docstring.
    deviatoric : float
        Prior weight of the deviatoric part of the stress against its trace
        (:func:`component_weights`, > 0): 1 is BISM's Frobenius norm; larger
        values expect a more nearly isotropic stress.

    Returns
    -------
    StressMap
        Stresses in ``units_of(field.length_unit)``'s stress unit (nN/µm for
        tractions in Pa and lengths in µm).

    Examples
    --------
    >>> import numpy as np
    >>> from tfminfer.traction import TractionField
    >>> t = TractionField.from_grid(np.zeros((8, 8)), np.zeros((8, 8)), element_size=1.0,
    ...                             length_unit="um", traction_unit="Pa")
    >>> float(np.abs(bism(t, weight=1.0, posterior_std=False).sn).max())
    0.0
    """
    if not isinstance(field, TractionField):
        raise InputError(f"bism field: expected a tfminfer.traction.TractionField, got "
                         f"{type(field).__name__}; read one with tfminfer.io.read_traction.")
    boundary = _checks.choice(boundary, "bism boundary", ("free", "unknown"))
    prior = _checks.choice(prior, "bism prior", PRIORS)
    deviatoric = _checks.positive_float(deviatoric, "bism deviatoric",
                                        fix="1 is BISM's Frobenius prior")
    if isinstance(weight, str):
        if weight not in ("evidence", "lcurve"):
            raise InputError(f"bism weight: expected 'lcurve', 'evidence' or a number > 0, got "
                             f"{weight!r}.")
    else:
        weight = _checks.positive_float(weight, "bism weight",
                                        fix="pass weight='evidence' to choose it")
    posterior_std = _checks.flag(posterior_std, "bism posterior_std")
    spacing = _checks.positive_int(probe_spacing, "bism probe_spacing", minimum=2)
    shape = field.shape
    if tissue is not None:
        tissue_mask = np.asarray(tissue)
        if tissue_mask.dtype != bool or tissue_mask.shape != shape:
            raise InputError(f"bism tissue: expected a boolean array of the traction grid's "
                             f"shape {shape} (ny, nx), got dtype {tissue_mask.dtype} and shape "
                             f"{tissue_mask.shape}; pass np.asarray(m, dtype=bool).")
    else:
        tissue_mask = None
    rows = np.concatenate([field.mask.ravel(), field.mask.ravel()])
    if not rows.any():
        raise InputError("bism field: no element has valid traction (field.mask is all "
                         "False); check the traction file.")
    free = _free_unknowns(shape, boundary, tissue_mask)
    if not free.any():
        raise InputError(f"bism: a {shape} grid with the free boundary has no interior node; "
                         "use a grid of at least 2 x 2 elements or boundary='unknown'.")
    factor = _NN_PER_PA_UM2 if field.traction_unit == "Pa" else 1.0
    h = field.element_size
    data = h * factor * np.concatenate([field.tx.ravel(), field.ty.ravel()])[rows]
    n_nodes = (shape[0] + 1) * (shape[1] + 1)
    div = divergence_operator(shape)
    problem = (_Ridge if prior == "ridge" else _Smooth)(div[rows][:, free], free, shape, rows,
                                                        data, deviatoric)
    evidence = None
    if weight == "evidence":
        fit, evidence = _choose_weight(problem)
    elif weight == "lcurve":
        fit = _lcurve_weight(problem)
    else:
        fit = problem.fit(weight)
    rule = weight if isinstance(weight, str) else "given"
    variance = float(data @ fit.residual) / data.size
    nodal = np.zeros(3 * n_nodes)
    nodal[free] = fit.nodal
    centre = centre_operator(shape)
    sxx, syy, sxy = (centre @ nodal.reshape(3, n_nodes)[c] for c in range(3))
    residual = fit.residual / (h * factor)
    fitted = (div @ nodal).reshape(2, *shape) / (h * factor)

    std = None
    if posterior_std:
        cov = _unit_covariances(problem, fit, shape, rows, free, spacing, prior,
                                deviatoric) * variance
        std = _std_maps(cov, sxx, syy, sxy)
    inside = np.ones(shape, dtype=bool) if tissue_mask is None else tissue_mask

    def grid_map(values):
        return np.where(inside, values.reshape(shape), np.nan)

    sn = 0.5 * (sxx + syy)
    ss = np.hypot(0.5 * (sxx - syy), sxy)
    std_maps = [None] * 5 if std is None else [grid_map(s) for s in std]
    return StressMap(
        grid_map(sxx), grid_map(syy), grid_map(sxy), grid_map(sn), grid_map(ss), *std_maps,
        fitted_tx=fitted[0], fitted_ty=fitted[1],
        grid=field.grid, length_unit=field.length_unit, tissue=inside,
        metadata={
            "method": "BISM (Nier et al. 2016), finite volumes on the element corners",
            "boundary": boundary, "prior": prior, "prior_description": _PRIOR_TEXT[prior],
            "deviatoric": deviatoric,
            "weight": float(fit.weight), "weight_rule": rule,
            "log_evidence": None if evidence is None else float(evidence),
            "noise_std": float(np.sqrt(variance) / (h * factor)),
            "std_method": (f"probing, colours {spacing} elements apart" if posterior_std
                           else "none"),
            "n_data": int(data.size), "n_unknowns": int(free.sum()),
            "mean_residual": float(np.sqrt(np.mean(residual**2))),
        })


_PRIOR_TEXT = {
    "ridge": "independent nodal stresses (ridge on the Frobenius norm, trapezoid areas)",
    "smooth": "gradient penalty on each component (Frobenius, trapezoid) plus amplitude "
              "1/max(ny, nx)^2",
}


def _std_maps(cov, sxx, syy, sxy):
    """Standard deviations of sxx, syy, sxy, sn and (linearised) ss from the 3x3 covariances."""
    var = np.clip(np.stack([cov[c, c] for c in range(3)]), 0.0, None)
    sym = 0.5 * (cov + cov.transpose(1, 0, 2))
    var_sn = 0.25 * (sym[0, 0] + sym[1, 1] + 2 * sym[0, 1])
    diff = 0.5 * (sxx - syy)
    ss = np.hypot(diff, sxy)
    safe = np.where(ss > 0, ss, 1.0)
    g = np.stack([0.5 * diff / safe, -0.5 * diff / safe, sxy / safe])
    var_ss = np.einsum("ie,ije,je->e", g, sym, g)
    return (*np.sqrt(var), np.sqrt(np.clip(var_sn, 0.0, None)),
            np.sqrt(np.clip(var_ss, 0.0, None)))


# --------------------------------------------------------------------------------------
# Per-cell averages
# --------------------------------------------------------------------------------------


def _bilinear(f, n):
    """Lower neighbour and weight of the upper one for fractional indices ``f`` on ``n``
    points, as linear interpolation with the ends held (``mode="nearest"``)."""
    f = np.clip(f, 0, n - 1)
    i = np.minimum(np.floor(f).astype(np.int64), max(n - 2, 0))
    return i, f - i


# Label-image rows handled at once by cell_averages.
_ROWS_AT_ONCE = 256


def cell_averages(stress_map: StressMap, labels, *, pixel_size,
                  origin=(0.0, 0.0)) -> CellStress:
    """Area averages of a stress map over the cells of a label image.

    Each pixel takes the map's value at its centre by bilinear interpolation
    between element centres (nearest element within half an element of the
    edge of the map); pixels off the map or outside its tissue are left out.

    Parameters
    ----------
    stress_map : StressMap
    labels : (H, W) array_like of int
        Cell labels, 0 for no cell (a label image as ``read_segmentation``
        returns it).
    pixel_size : float
        Pixel side in the map's length unit (µm for physical data).
    origin : (float, float), optional
        Corner of pixel ``[0, 0]`` in the map's coordinates (0, 0 when the
        labels and the tractions share one frame, as in the pipeline).

    Returns
    -------
    CellStress
    """
    if not isinstance(stress_map, StressMap):
        raise InputError(f"cell_averages stress_map: expected a StressMap from bism, got "
                         f"{type(stress_map).__name__}.")
    labels = np.asarray(labels)
    if labels.ndim != 2 or not np.issubdtype(labels.dtype, np.integer):
        raise InputError(f"cell_averages labels: expected a 2-D integer label image (H, W), "
                         f"got dtype {labels.dtype} and shape {labels.shape}; pass one frame.")
    p = _checks.positive_float(pixel_size, "cell_averages pixel_size", unit="length")
    origin = _checks.finite_pair(origin, "cell_averages origin", unit="length")
    pixels = Grid(origin, p, labels.shape)
    ny, nx = stress_map.grid.shape
    # Bilinear interpolation between element centres is separable: each pixel row has one
    # pair of map rows and weights, each pixel column one pair of map columns.
    xs, ys = pixels.centres()
    fr = stress_map.grid.to_index(np.full_like(ys, stress_map.grid.centres()[0][0]), ys)[0]
    fc = stress_map.grid.to_index(xs, np.full_like(xs, stress_map.grid.centres()[1][0]))[1]
    row_on = (fr >= -0.5) & (fr < ny - 0.5)
    col_on = (fc >= -0.5) & (fc < nx - 0.5)
    r0, ar = _bilinear(fr, ny)
    c0, ac = _bilinear(fc, nx)
    if labels.size and labels.min() < 0:
        raise InputError("cell_averages labels: expected labels >= 0 (0 = no cell), got "
                         f"{int(labels.min())}.")
    sizes = np.bincount(labels.ravel())
    ids = np.flatnonzero(sizes[1:]) + 1
    all_counts = sizes[ids]
    index_of = np.zeros(sizes.size, dtype=np.int64)
    index_of[ids] = np.arange(ids.size)
    tissue = stress_map.tissue.ravel().astype(float)
    # Sparse (cells, elements) sums of the interpolation weights over each cell's pixels on
    # the map and in its tissue, a band of rows at a time (a 4096^2 label image at once:
    # 13 s and GBs of pixel coordinates).
    weights = sp.csr_matrix((ids.size, ny * nx))
    counts = np.zeros(ids.size, dtype=np.int64)
    for lo in range(0, labels.shape[0], _ROWS_AT_ONCE):
        lab = labels[lo:lo + _ROWS_AT_ONCE]
        r, c = np.nonzero((lab > 0) & row_on[lo:lo + lab.shape[0], None] & col_on[None, :])
        cell = index_of[lab[r, c]]
        r = r + lo
        corners = [(np.minimum(r0[r] + dr, ny - 1) * nx + np.minimum(c0[c] + dc, nx - 1),
                    (ar[r] if dr else 1.0 - ar[r]) * (ac[c] if dc else 1.0 - ac[c]))
                   for dr in (0, 1) for dc in (0, 1)]
        inside = sum(w * tissue[e] for e, w in corners) > 0.5
        cell = cell[inside]
        counts += np.bincount(cell, minlength=ids.size)
        weights = weights + sp.csr_matrix(
            (np.concatenate([w[inside] for _, w in corners]),
             (np.tile(cell, 4), np.concatenate([e[inside] for e, _ in corners]))),
            shape=(ids.size, ny * nx))

    def mean(values):
        if values is None:
            return None
        filled = np.where(np.isnan(values), 0.0, values).ravel()
        total = weights @ filled
        return np.where(counts > 0, total / np.maximum(counts, 1), np.nan)

    sxx, syy, sxy = mean(stress_map.sxx), mean(stress_map.syy), mean(stress_map.sxy)
    return CellStress(
        labels=ids, sxx=sxx, syy=syy, sxy=sxy, sn=0.5 * (sxx + syy),
        ss=np.hypot(0.5 * (sxx - syy), sxy), sxx_std=mean(stress_map.sxx_std),
        syy_std=mean(stress_map.syy_std), sxy_std=mean(stress_map.sxy_std),
        sn_std=mean(stress_map.sn_std), n_pixels=counts,
        coverage=counts / np.maximum(all_counts, 1))
