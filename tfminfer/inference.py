"""Traction-based mechanical inference: cell pressures and tensions from tractions and shapes.

Force balance is linear in the cells' pressures ``Pi`` and the edge tensions
``T`` (:mod:`tfminfer.forcebalance`). Given the segmented network and measured
tractions, the unknowns follow by least squares (paper Eqs. 8-9, SI "Force
balance in the vertex model" and "... on the coarse-grained grid"):

- :func:`vertex_system`: two rows per vertex, ``F_a(Pi, T) = t_a``;
- :func:`grid_system`: two rows per grid element, the interaction force through
  the element boundary ``F_S(Pi, T) = ∫_S t dA`` (what TFM measures);
- :func:`solve`: sparse least squares (LSMR, default; large regularised systems by
  conjugate gradients with a two-level preconditioner), a sparse direct solve of
  the normal equations with refinement, or a dense pseudo-inverse, optionally
  Tikhonov-regularised with the weight chosen by generalised cross-validation
  or the L-curve;
- :func:`infer`: assembly plus solve plus stresses in one call; with no
  tractions it solves the classic equilibrium problem (tensions up to a scale,
  pressures up to an offset, normalised to mean tension 1).

Unknowns: one pressure per cell, and either one cortical tension per cell
(``tension_model="cell"``, the paper's: edge tension ``T_j + T_k``) or one
tension per edge (``"edge"``). The outside (``-1``) is either the medium
(pressure 0, no tension: a free colony edge) or unknown (beyond the field of
view): then every vertex and grid element touching an outside edge is left out,
the border cells stay unknowns and are flagged ``uncertain``.

Gauge: a uniform pressure exerts no force, so without a medium boundary the
pressures are known up to a constant and are reported with zero mean (the
Moore-Penrose choice); a medium boundary fixes it. Rank, condition number and
residuals are reported, never hidden: a regular honeycomb, for instance, also
hides a uniform tension.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pandas as pd
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy import ndimage
from threadpoolctl import threadpool_limits

from tfminfer import _checks
from tfminfer import stress as st
from tfminfer.errors import InputError
from tfminfer.forcebalance import (
    edge_pieces,
    force_points,
    grid_operator,
    spread_kernel,
    vertex_element,
    vertex_operator,
)
from tfminfer.grid import Grid
from tfminfer.network import CellNetwork, Outside, cell_areas, cell_centroids, cells_beside
from tfminfer.raster import cells_on_grid
from tfminfer.traction import TractionField
from tfminfer.units import Units

__all__ = [
    "ForceBalanceSystem",
    "Inference",
    "InferenceWarning",
    "grid_system",
    "infer",
    "solve",
    "vertex_system",
]

TENSION_MODELS = ("cell", "edge")
METHODS = ("lsmr", "direct", "pinv")
PRIORS = ("smooth", "ridge")
#: Rules that choose the regularisation weight (see :func:`solve`).
WEIGHT_RULES = ("gcv", "lcurve", "auto")
#: Largest number of unknowns for which exact standard errors, rank and
#: condition number come from a dense eigen-decomposition by default.
DENSE_LIMIT = 1200
#: Weights GCV chooses from (five per decade). Below 0.01 the prior is negligible
#: against the data, and there the score can have a second, spurious minimum: on
#: exact synthetic tractions, whose residual is geometric error rather than white
#: noise, it picked 0.001 and two cells cut by the field of view reached pressures
#: of -15 and -48 (sigma_n R2 -0.2 instead of 0.94 at the other minimum, 0.16).
GCV_WEIGHTS = np.logspace(-2, 1, 16)
#: Largest number of unknowns for which GCV uses the whole system; larger
#: systems choose the weight on a central window of about this size.
GCV_WINDOW = 800
#: A traction this many times the field's median magnitude is refused as corrupt (real
#: fields span a few decades at most; one such value would dominate every cell).
SPIKE_RATIO = 1e6
#: Point spreads narrower than this many traction elements are modelled as none.
MIN_PSF = 0.05
#: Smallest share of a force acting beyond the field of view (an unknown outside),
#: relative to its largest share in one element, that leaves the element receiving
#: it out of a point-spread system.
UNKNOWN_SHARE = 0.1
#: Cells per block, and rings of neighbour cells around it, for the posterior
#: standard errors of large regularised systems (see ``_posterior``).
POSTERIOR_BLOCK = 100
POSTERIOR_RINGS = 2
#: Regularised systems with at least this many unknowns are solved by conjugate gradients
#: on the normal equations with a two-level preconditioner (``_two_level_cg``) instead of
#: LSMR, whose iterations grow as the square root of the cells (soft long-wavelength
#: pressure and tension modes); below it LSMR costs as little (0.06 s at 1 000 cells).
TWO_LEVEL_MIN = 8000
#: Cells per tile of the fine level (exact inverse of the tile's block of the normal
#: matrix) and per aggregate of the coarse level (constant and linear pressure and
#: tension): 16 and 100 took 48-50 iterations at 5 000-20 000 cells; aggregates of 50
#: saved 8 iterations for a coarse factor twice as dear.
TILE_CELLS = 16
AGGREGATE_CELLS = 100
#: Relative residual of the scaled normal equations at which the conjugate gradients
#: stop, and their most iterations: unknowns within ~5e-9 relative of LSMR's.
CG_RTOL = 1e-11
CG_MAXITER = 2000


class InferenceWarning(UserWarning):
    """The system is rank deficient beyond its known gauge, or badly conditioned."""


@dataclass(frozen=True, eq=False)
class ForceBalanceSystem:
    """A linear force-balance system ``matrix @ [Pi; T] = rhs`` and what every row and column means.

    Attributes
    ----------
    matrix : (m, n) scipy.sparse.csr_matrix
    rhs : (m,) ndarray
        Forces the rows must balance [force]: vertex tractions, or traction x
        covered element area.
    row_kind : {"vertex", "element"}
    row_index : (m,) ndarray of int
        Vertex id, or flat element index ``iy * nx + ix``, of each row.
    row_component : (m,) ndarray of int
        0 for the x component, 1 for y.
    column_kind : (n,) ndarray of str
        ``"pressure"`` or ``"tension"``.
    column_index : (n,) ndarray of int
        Cell id (pressures; cell tensions) or edge id (edge tensions).
    tension_model : {"cell", "edge"}
    network : CellNetwork
    grid : Grid or None
    medium : (E,) ndarray of bool
        Edges on the medium (outside pressure 0).
    uncertain : (C,) ndarray of bool
        Cells next to an unknown outside (beyond the field of view).
    diagnostics : dict
        Counts of rows dropped and why, medium reach, and so on.
    """

    matrix: sp.csr_matrix
    rhs: np.ndarray
    row_kind: str
    row_index: np.ndarray
    row_component: np.ndarray
    column_kind: np.ndarray
    column_index: np.ndarray
    tension_model: str
    network: CellNetwork
    grid: Grid | None
    medium: np.ndarray
    uncertain: np.ndarray
    diagnostics: dict = field(default_factory=dict)

    @property
    def shape(self):
        return self.matrix.shape

    def describe(self):
        """Rows and columns as pandas DataFrames (what each equation and unknown is)."""
        rows = pd.DataFrame({"kind": self.row_kind, "index": self.row_index,
                             "component": np.where(self.row_component == 0, "x", "y"),
                             "rhs": self.rhs})
        cols = pd.DataFrame({"kind": self.column_kind, "index": self.column_index})
        return rows, cols


def _check_network(network):
    if not isinstance(network, CellNetwork):
        raise InputError(f"network must be a CellNetwork; got {type(network).__name__}")
    if network.n_cells == 0:
        raise InputError("the network has no cells")


def _outside_codes(network, outside):
    """What lies beyond each edge, ``(E,)`` :class:`Outside` codes: the network's own
    ``edge_outside`` unless ``outside`` overrides it."""
    if outside is None:
        return network.edge_outside
    outer = network.edge_outside != Outside.INTERIOR
    if isinstance(outside, str):
        if outside not in ("medium", "unknown"):
            raise InputError(f"outside must be None (the network's edge_outside), 'medium', "
                             f"'unknown' or a boolean array per edge; got {outside!r}")
        medium = np.full(network.n_edges, outside == "medium")
    else:
        medium = np.asarray(outside)
        if medium.shape != (network.n_edges,) or medium.dtype != bool:
            raise InputError(f"outside as an array must be booleans of shape "
                             f"({network.n_edges},), True where an edge borders the medium; "
                             f"got {medium.dtype} of shape {medium.shape}")
    codes = np.where(medium, Outside.MEDIUM, Outside.UNKNOWN).astype(np.int8)
    return np.where(outer, codes, Outside.INTERIOR).astype(np.int8)


def _medium_and_unknown(network, outside):
    """Medium edges, unknown-outside edges and the cells beside the latter (uncertain)."""
    codes = _outside_codes(network, outside)
    unknown = codes == Outside.UNKNOWN
    return codes == Outside.MEDIUM, unknown, cells_beside(network, unknown)


def _column_map(network, tension_model):
    """Map from the unknowns to ``[Pi (C); T_edge (E)]``, and the columns' meaning."""
    if tension_model not in TENSION_MODELS:
        raise InputError(f"tension_model must be one of {TENSION_MODELS}; got {tension_model!r}")
    c, e = network.n_cells, network.n_edges
    if tension_model == "edge":
        cmap = sp.identity(c + e, format="csr")
        kind = np.array(["pressure"] * c + ["tension"] * e)
        index = np.concatenate([np.arange(c), np.arange(e)])
    else:
        ec = network.edge_cells
        rows = np.concatenate([np.arange(e), np.arange(e)])
        cols = np.concatenate([ec[:, 0], ec[:, 1]])
        ok = cols >= 0
        incidence = sp.csr_matrix((np.ones(ok.sum()), (rows[ok], cols[ok])), shape=(e, c))
        cmap = sp.block_diag([sp.identity(c), incidence], format="csr")
        kind = np.array(["pressure"] * c + ["tension"] * c)
        index = np.concatenate([np.arange(c), np.arange(c)])
    return cmap, kind, index


def vertex_system(network: CellNetwork, vertex_tractions=None, *, tension_model="cell",
                  outside=None) -> ForceBalanceSystem:
    """Two force-balance rows per vertex, ``F_a(Pi, T) = t_a``.

    Parameters
    ----------
    network : CellNetwork
    vertex_tractions : (V, 2) array_like, optional
        Traction force at every vertex [force]; None for equilibrium (all zero).
    tension_model : {"cell", "edge"}
    outside : {None, "medium", "unknown"} or (E,) bool array
        What the outside (``-1``) is. None (default): the network's
        ``edge_outside`` (the medium unless its producer said otherwise). To
        override it: the medium everywhere, beyond the field of view
        everywhere, or per edge (True = medium). Vertices on an unknown
        outside are left out.

    Returns
    -------
    ForceBalanceSystem
    """
    _check_network(network)
    medium, unknown, uncertain = _medium_and_unknown(network, outside)
    cmap, kind, index = _column_map(network, tension_model)
    if vertex_tractions is None:
        t = np.zeros((network.n_vertices, 2))
    else:
        t = np.asarray(vertex_tractions, dtype=float)
        if t.shape != (network.n_vertices, 2):
            raise InputError(f"vertex_tractions must have shape ({network.n_vertices}, 2); "
                             f"got {t.shape}")
        if not np.isfinite(t).all():
            raise InputError("vertex_tractions contain NaN or inf")
    keep_vertex = np.ones(network.n_vertices, dtype=bool)
    keep_vertex[network.edges[unknown].ravel()] = False
    rows = np.repeat(np.flatnonzero(keep_vertex), 2) * 2 + np.tile([0, 1], keep_vertex.sum())
    matrix = (vertex_operator(network) @ cmap).tocsr()[rows]
    return ForceBalanceSystem(
        matrix=matrix, rhs=t.ravel()[rows], row_kind="vertex", row_index=rows // 2,
        row_component=rows % 2, column_kind=kind, column_index=index,
        tension_model=tension_model, network=network, grid=None, medium=medium,
        uncertain=uncertain,
        diagnostics={"vertices_dropped_unknown_outside": int((~keep_vertex).sum()),
                     "equilibrium": vertex_tractions is None},
    )


def _grid_of(network, field):
    period = None if network.box is None else tuple(float(b) for b in network.box)
    return Grid.from_centres(field.x, field.y, field.element_size, period=period)


def grid_system(network: CellNetwork, field: TractionField, *, tension_model="cell",
                outside=None, psf=0.0, medium_reach=None, moment_weight=10.0,
                moment_area=None) -> ForceBalanceSystem:
    """Two force-balance rows per grid element, ``F_S(Pi, T) = ∫_S t dA``.

    Parameters
    ----------
    network : CellNetwork
        In the same length unit as ``field``.
    field : TractionField
        Measured tractions; masked elements are left out.
    tension_model : {"cell", "edge"}
    outside : {"medium", "unknown"} or (E,) bool array
        As in :func:`vertex_system`. Elements containing part of an edge or a
        vertex on an unknown outside (with ``psf > 0``: receiving more than a
        tail of their spread force, :data:`UNKNOWN_SHARE`) are left out.
    psf : float
        Standard deviation of the Gaussian point spread of the measured
        tractions [length] (:mod:`tfminfer.forcebalance`): 0 models exact
        tractions; TFM blurs them over a few µm (PIV windows, FTTC
        regularisation), and a model that knows the blur recovers per-cell
        values the exact-element model loses (:func:`estimate_psf` chooses it
        from the data); below :data:`MIN_PSF` elements it counts as 0. Elements
        the spread of the tissue reaches get rows, medium ones included.
    medium_reach : float, optional
        For a tissue bordering the medium: traction measured in medium elements
        (no cell inside) within this distance [length] of the tissue is added
        to the nearest tissue element, because TFM (FTTC regularisation, PIV
        windows) blurs the tissue's tractions into the medium and dropping them
        biases the stress low. Default ``5 * element_size``; 0 drops them.
    moment_weight : float
        For a free colony (all of the outside is medium): weight, relative to
        an average row, of three extra rows (``row_index`` -1, ``row_component``
        2, 3, 4 for xx, yy, xy) asking the first moment of the model's element
        forces to equal that of the whole measured field within reach. For a
        free colony ``sum_i A_i sigma_i = -∫ x (x) t dA``, and smoothing the
        tractions leaves that moment unchanged, so these rows undo most of the
        low bias that blurred tractions cause; with exact data they hold
        exactly. 0 leaves them out.
    moment_area : (ny, nx) array_like of bool, optional
        Elements whose measured force counts in the first moment (e.g. the
        traction integration area drawn around a colony); default: the
        elements used plus the medium ones within ``medium_reach``.

    Returns
    -------
    ForceBalanceSystem
    """
    _check_network(network)
    _check_field(network, field)
    medium, unknown, uncertain = _medium_and_unknown(network, outside)
    cmap, kind, index = _column_map(network, tension_model)
    grid = _grid_of(network, field)
    psf = _checks.nonnegative_float(psf, "psf", unit="length")
    if psf < MIN_PSF * grid.spacing:
        # The exact assignment in all but cost: the line loads would be sampled at psf / 2.
        psf = 0.0
    operator, footprint = _operator_and_footprint(network, grid, psf)
    operator = (operator @ cmap).tocsr()
    forces = field.forces().reshape(grid.n_elements, 2)
    valid = field.mask.ravel().copy()
    has_tissue = _tissue_elements(network, field, grid, footprint)
    blocked = _blocked_elements(network, grid, unknown, footprint)
    diagnostics = {
        "elements": grid.n_elements,
        "elements_masked": int((~valid).sum()),
        "elements_dropped_unknown_outside": int((blocked & valid).sum()),
    }
    reach = _checks.nonnegative_float(5.0 * grid.spacing if medium_reach is None
                                      else medium_reach, "medium_reach", unit="length")
    diagnostics["medium_reach"] = reach
    rhs = forces.copy()
    moved = np.zeros(grid.n_elements, dtype=bool)
    if medium.any() and network.box is None:
        moved = _reassign_medium(network, grid, forces, rhs, valid & ~has_tissue,
                                 has_tissue & valid & ~blocked, reach, diagnostics)
    keep = valid & has_tissue & ~blocked
    if tension_model == "cell":
        keep = _drop_unchecked_cells(operator, keep, uncertain, diagnostics)
    diagnostics["elements_without_tissue"] = int((valid & ~has_tissue).sum())
    diagnostics["elements_used"] = int(keep.sum())
    # The tissue itself (not only a spread's tail) must be in some used element.
    under = has_tissue if psf == 0 else _direct_elements(network, grid)
    if not (keep & under).any():
        under = under & ~blocked
        raise InputError(
            f"no traction element over the tissue can be used: {int((under & ~valid).sum())} of "
            f"the {int(under.sum())} elements under the cells are masked or NaN"
            + (f" and {int((has_tissue & blocked).sum())} lie next to the field of view's "
               "border" if blocked.any() else "")
            + "; check the traction file, its alignment with the image (pixel sizes, offset) "
              "or its mask")
    rows = np.repeat(np.flatnonzero(keep), 2) * 2 + np.tile([0, 1], keep.sum())
    matrix, b = operator[rows], rhs.ravel()[rows]
    row_index, row_component = rows // 2, rows % 2
    free_colony = medium.any() and network.box is None and not unknown.any()
    if free_colony and moment_weight > 0:
        used = valid & (has_tissue | moved)
        if moment_area is not None:
            used = valid & _moment_area(moment_area, grid)
        coef, data, origin = _moment_rows(grid, operator, forces, keep, used)
        scale = np.sqrt(matrix.multiply(matrix).sum() / max(matrix.shape[0], 1))
        scale /= np.sqrt(coef.multiply(coef).sum() / 3.0) or 1.0
        w = moment_weight * scale
        matrix = sp.vstack([matrix, w * coef]).tocsr()
        b = np.concatenate([b, w * data])
        row_index = np.concatenate([row_index, [-1, -1, -1]])
        row_component = np.concatenate([row_component, [2, 3, 4]])
        diagnostics["moment_rows"] = {"weight": float(w), "first_moment_xx_yy_xy": data.tolist(),
                                      "origin": origin.tolist()}
    return ForceBalanceSystem(
        matrix=matrix, rhs=b, row_kind="element", row_index=row_index,
        row_component=row_component, column_kind=kind, column_index=index,
        tension_model=tension_model, network=network, grid=grid, medium=medium,
        uncertain=uncertain, diagnostics=diagnostics,
    )


def _check_field(network, field):
    if not isinstance(field, TractionField):
        raise InputError(f"field must be a TractionField; got {type(field).__name__}")
    if field.length_unit != network.length_unit:
        raise InputError(
            f"the traction field is in {field.length_unit!r} but the network in "
            f"{network.length_unit!r}; read both with the same length unit (pixel sizes)"
        )
    if not field.mask.any():
        raise InputError("the traction field has no valid element (all masked or NaN)")
    magnitude = np.where(field.mask, np.hypot(field.tx, field.ty), 0.0)
    top = magnitude.max()
    typical = np.median(magnitude[magnitude > 0]) if top > 0 else 0.0
    if typical > 0 and top > SPIKE_RATIO * typical:
        iy, ix = np.unravel_index(np.argmax(magnitude), field.shape)
        raise InputError(
            f"the traction at element (x {field.x[ix]:.4g}, y {field.y[iy]:.4g}) is "
            f"{top:.3g} {field.traction_unit}, {top / typical:.2g} times the median "
            f"({typical:.3g}): a corrupt or mis-scaled value; mask it (NaN) or fix the file")


def _drop_unchecked_cells(operator, keep, uncertain, diagnostics):
    """Leave out the elements of border cells that have no more equations than unknowns.

    A cell beside an unknown outside (cut by the field of view) that enters
    only as many rows as it has unknowns (its pressure and cortical tension:
    the cell model; in the edge model a cell's one pressure always has at
    least an element's two rows) fits those rows exactly whatever its
    neighbours do: without a prior the rows tell nothing about the
    neighbours, and the cell's own values only echo the noise and the
    geometric errors of those few rows, typically a sliver at the border with
    values tens of times too large that spill into its neighbours' stresses.
    Such cells are left undetermined with their elements, repeatedly, since
    leaving elements out can expose another. (Interior cells keep theirs: on
    a coarse grid the smoothness prior makes such rows useful.)

    Returns the elements kept, ``(n_elements,)`` bool; ``diagnostics`` gets
    ``cells_without_redundancy``.
    """
    n_cells = uncertain.size
    n_el = keep.size
    # Which cells each element's rows touch, through their pressure or cortical tension.
    cols = abs(operator[:, :n_cells]) + abs(operator[:, n_cells:2 * n_cells])
    touch = (abs(cols[0::2]) + abs(cols[1::2])).tocsr()
    touch.data[:] = 1.0
    dropped = np.zeros(n_cells, dtype=bool)
    for _ in range(n_cells):
        rows_per_cell = 2 * np.asarray(touch.T @ keep.astype(float)).ravel()
        weak = (rows_per_cell > 0) & (rows_per_cell <= 2) & uncertain & ~dropped
        if not weak.any():
            break
        dropped |= weak
        keep = keep & ~(np.asarray(touch @ weak.astype(float)).ravel()[:n_el] > 0)
    diagnostics["cells_without_redundancy"] = int(dropped.sum())
    return keep


class _Footprint(NamedTuple):
    """Which elements the forces reach: ``reached (n_elements,)`` bool, and
    ``blocked(unknown)``, the elements reached by an edge or a vertex on an unknown outside
    (:func:`_blocked_elements`)."""

    reached: np.ndarray
    blocked: Callable[[np.ndarray], np.ndarray]


def _operator_and_footprint(network, grid, psf):
    """The grid operator, and which elements each force reaches (:class:`_Footprint`).

    Returns the ``(2 n_elements, C + E)`` operator and the footprint. An element is
    blocked by a force on an unknown outside when its share of that force, relative to
    the largest share of the force in any element, or to a tenth if that is smaller (1
    without point spread), is at least :data:`UNKNOWN_SHARE`.
    """
    n_el, n_v = grid.n_elements, network.n_vertices
    if psf == 0:
        pieces = edge_pieces(network, grid)
        velem = vertex_element(network, grid)
        operator, _ = grid_operator(network, grid, pieces=pieces, vertex_elements=velem)
        edge, element, _ = pieces
        edge = np.concatenate([edge, np.full(n_v, -1)])
        vertex = np.concatenate([np.full(pieces[0].size, -1), np.arange(n_v)])
        element = np.concatenate([element, velem])
        reached = np.zeros(n_el, dtype=bool)
        reached[element[element >= 0]] = True

        def blocked(unknown):
            bad = _on_unknown(network, unknown, edge, vertex) & (element >= 0)
            out = np.zeros(n_el, dtype=bool)
            out[element[bad]] = True
            return out

        return operator, _Footprint(reached, blocked)
    points = force_points(network, spacing=psf / 2)
    kernel = spread_kernel(points.positions, grid, psf).tocsr()
    operator, _ = grid_operator(network, grid, psf=psf, points=points, kernel=kernel)
    # Read from the kernel itself, not from a list of its (force, element) entries: a wide
    # spread on an 8192^2 frame has ~1e8 of them, and four arrays of that size took ~3 GB.
    reached = np.diff(kernel.indptr) > 0

    def blocked(unknown):
        n_p = points.edge.size
        vertex = np.where(np.arange(n_p) < points.n_vertices, np.arange(n_p), -1)
        cols = np.flatnonzero(_on_unknown(network, unknown, points.edge, vertex))
        out = np.zeros(n_el, dtype=bool)
        if cols.size == 0:
            return out
        sub = kernel[:, cols].tocsc()
        # Relative to the point's own largest share, so the rule reads the same at any
        # psf / h (an absolute share falls below any threshold once the spread covers many
        # elements), but never to more than a tenth: a narrow spread puts nearly all of a
        # force in one element, and a tenth of it in the next would be a tenth of an
        # unknown force.
        peak = sub.max(axis=0).toarray().ravel()
        share = sub.data / np.repeat(np.minimum(peak, 0.1), np.diff(sub.indptr))
        out[sub.indices[share >= UNKNOWN_SHARE]] = True
        return out

    return operator, _Footprint(reached, blocked)


def _on_unknown(network, unknown, edge, vertex):
    """Which forces (an ``edge``'s line load, -1 for none; a ``vertex``'s force, -1 for
    none) act on an edge, or at a vertex of an edge, on an unknown outside."""
    bad_vertex = np.zeros(network.n_vertices + 1, dtype=bool)
    bad_vertex[network.edges[unknown].ravel()] = True
    return ((edge >= 0) & unknown[np.maximum(edge, 0)]) | bad_vertex[vertex]


def _moment_area(area, grid):
    a = np.asarray(area)
    if a.shape != grid.shape or a.dtype != bool:
        raise InputError(f"moment_area must be a boolean array of the traction grid's shape "
                         f"{grid.shape}, True inside the traction integration area; got "
                         f"{a.dtype} of shape {a.shape}")
    return a.ravel()


def _direct_elements(network, grid):
    """Elements an edge piece or a vertex lies in, ``(n_elements,)`` bool."""
    _, element, _ = edge_pieces(network, grid)
    velem = vertex_element(network, grid)
    inside = np.zeros(grid.n_elements, dtype=bool)
    inside[element[element >= 0]] = True
    inside[velem[velem >= 0]] = True
    return inside


def _tissue_elements(network, field, grid, footprint):
    """Elements that tissue forces reach (an edge piece or a vertex), ``(n_elements,)``."""
    has_tissue = footprint.reached
    if not has_tissue.any():
        raise InputError(
            f"the traction field (extent {field.extent}) does not overlap the network "
            f"(vertices within {network.vertices.min(axis=0).tolist()} .. "
            f"{network.vertices.max(axis=0).tolist()}); check the pixel sizes and origin"
        )
    return has_tissue


def _blocked_elements(network, grid, unknown, footprint):
    """Elements reached by an edge or a vertex on an unknown outside, ``(n_elements,)``.

    With a point spread, reached means receiving at least :data:`UNKNOWN_SHARE`
    of what the element nearest such a force receives (about 2.1 widths away
    for a spread wider than an element), and at least 1 % of the force for a
    narrower one: the far tail is below the noise of
    any TFM field, and leaving it in keeps more rows for the cells next to the
    border (at psf 0.5 cell diameters and SNR 10, sigma_n R2 0.978 against
    0.962 when every element within the 3-width cut is left out).
    """
    if unknown.any():
        return footprint.blocked(unknown)
    return np.zeros(grid.n_elements, dtype=bool)


def _reassign_medium(network, grid, forces, rhs, candidates, target, reach, diagnostics):
    """Add medium elements' forces within ``reach`` to the nearest tissue element, in ``rhs``.

    Returns the medium elements moved, ``(n_elements,)`` bool.
    """
    h = grid.spacing
    inside = (cells_on_grid(network, spacing=h, shape=grid.shape, origin=grid.origin)
              >= 0).ravel()
    in_medium = candidates & ~inside
    dist, (iy, ix) = ndimage.distance_transform_edt(
        ~target.reshape(grid.shape), return_indices=True)
    nearest = (iy * grid.shape[1] + ix).ravel()
    moved = in_medium & (dist.ravel() * h <= reach)
    np.add.at(rhs, nearest[moved], forces[moved])
    dropped = in_medium & ~moved
    diagnostics.update({
        "medium_elements_reassigned": int(moved.sum()),
        "medium_force_reassigned": forces[moved].sum(axis=0).tolist(),
        "medium_elements_beyond_reach": int(dropped.sum()),
        "medium_force_beyond_reach": forces[dropped].sum(axis=0).tolist(),
    })
    return moved


def _moment_rows(grid, operator, forces, keep, used):
    """Rows asking the model's first moment (xx, yy, xy) to equal the measured field's.

    Every element counts at its own position (before reassignment): smoothing
    leaves the first moment unchanged, and with exact data the rows hold
    exactly, so they remove the blur's bias without adding any of their own.
    """
    xs, ys = grid.centres()
    cx, cy = (c.ravel() for c in np.meshgrid(xs, ys))
    origin = np.array([cx[used].mean(), cy[used].mean()])
    dx, dy = cx - origin[0], cy - origin[1]
    data = np.array([np.sum((dx * forces[:, 0])[used]), np.sum((dy * forces[:, 1])[used]),
                     0.5 * np.sum((dx * forces[:, 1] + dy * forces[:, 0])[used])])
    gx, gy = operator[0::2], operator[1::2]
    k = keep.astype(float)
    coef = sp.vstack([
        sp.csr_matrix(k * dx) @ gx,
        sp.csr_matrix(k * dy) @ gy,
        0.5 * (sp.csr_matrix(k * dx) @ gy + sp.csr_matrix(k * dy) @ gx),
    ]).tocsr()
    return coef, data, origin


@dataclass(frozen=True, eq=False)
class Inference:
    """Inferred mechanics of a network and how well they are determined.

    Attributes
    ----------
    pressure : (C,) ndarray
        Cell pressures [force / length]; NaN where undetermined.
    cell_tension : (C,) ndarray or None
        Cortical tension per cell [force] (``"cell"`` model); None in the
        ``"edge"`` model.
    edge_tension : (E,) ndarray
        Tension of every edge [force], in either model (``T_j + T_k`` from the
        cells beside it in the ``"cell"`` model).
    cell_stress : (C, 2, 2) ndarray
        Cell interaction stress tensors from ``pressure`` and ``edge_tension``.
    tissue_stress : TissueStress
        Area-weighted mean over the determined cells.
    residual : (m,) ndarray
        ``matrix @ x - rhs`` per row of the system.
    pressure_stderr : (C,) ndarray
    cell_tension_stderr, edge_tension_stderr : ndarray or None
        Standard errors from the least-squares covariance (see
        ``stderr_method``) of the unknowns of the tension model: per cell in
        the ``"cell"`` model, per edge in the ``"edge"`` model; the other is None.
    stderr_method : str
        ``"exact"`` (dense covariance), ``"diagonal"`` (a lower bound from the
        diagonal of the normal matrix, for large systems) or ``"none"``.
    rank : int or None
        Numerical rank (dense systems), None when not computed.
    condition : float
        Condition number of the column-scaled system (exact, or an iterative
        solver's lower-bound estimate).
    gauge : str
        How the pressure constant was fixed.
    determined : (n,) ndarray of bool
        Unknowns with at least one equation.
    uncertain : (C,) ndarray of bool
        Cells next to an unknown outside.
    regularization : dict
        Weight, rule, prior; empty when unregularised.
    resolution : (n,) ndarray
        Share of each unknown's value that comes from the data rather than
        the prior, in [0, 1] (``diag(N^-1 A'A)``; 1 when unregularised, 0
        where undetermined, NaN when ``uncertainty`` skipped the posterior);
        see :attr:`prior_dominated`.
    system : ForceBalanceSystem
    parameters : dict
    """

    pressure: np.ndarray
    cell_tension: np.ndarray | None
    edge_tension: np.ndarray
    cell_stress: np.ndarray
    tissue_stress: st.TissueStress
    residual: np.ndarray
    pressure_stderr: np.ndarray
    cell_tension_stderr: np.ndarray | None
    edge_tension_stderr: np.ndarray | None
    stderr_method: str
    rank: int | None
    condition: float
    gauge: str
    determined: np.ndarray
    uncertain: np.ndarray
    regularization: dict
    resolution: np.ndarray
    system: ForceBalanceSystem
    parameters: dict

    @property
    def prior_dominated(self) -> np.ndarray:
        """Cells whose pressure or cortical tension comes mostly from the prior, ``(C,)``.

        Resolution below 1/2: the data say less about the value than the
        regularisation does (in the edge model, the pressure's resolution). None
        without regularisation: a value the data do not determine is undetermined
        (NaN), not decided by a prior.
        """
        c = self.network.n_cells
        if not self.regularization:
            return np.zeros(c, dtype=bool)
        low = self.resolution[:c] < 0.5
        if self.cell_tension is not None:
            low = low | (self.resolution[c:2 * c] < 0.5)
        return low

    @property
    def network(self) -> CellNetwork:
        """The network inferred."""
        return self.system.network

    @property
    def units(self) -> Units:
        """Units of the results: those of the network and the tractions."""
        return self.system.network.units

    @property
    def medium(self) -> np.ndarray:
        """Edges on the medium, ``(E,)`` bool."""
        return self.system.medium

    def residual_map(self):
        """Residual force per grid element ``(ny, nx, 2)`` (NaN where unused), or per vertex."""
        s = self.system
        n = s.grid.n_elements if s.grid is not None else s.network.n_vertices
        out = np.full((n, 2), np.nan)
        element_rows = s.row_index >= 0  # moment rows (index -1) are not on the grid
        out[s.row_index[element_rows], s.row_component[element_rows]] = self.residual[
            element_rows]
        return out.reshape(*s.grid.shape, 2) if s.grid is not None else out


def _prior_matrix(system, prior):
    """Rows of the regularisation term ``L x`` for the chosen prior."""
    n = system.matrix.shape[1]
    if prior == "ridge":
        return sp.identity(n, format="csr")
    if prior != "smooth":
        raise InputError(f"prior must be one of {PRIORS}; got {prior!r}")
    net = system.network
    c = net.n_cells
    ec = net.edge_cells
    inner = (ec >= 0).all(axis=1)
    a, b = ec[inner, 0], ec[inner, 1]
    k = a.size
    diff = sp.csr_matrix((np.r_[np.ones(k), -np.ones(k)], (np.r_[np.arange(k), np.arange(k)],
                                                             np.r_[a, b])), shape=(k, c))
    if system.tension_model == "cell":
        return sp.block_diag([diff, diff], format="csr")
    # Edge tensions: differences between consecutive edges around each cell.
    ce, off = net.cell_edges, net.cell_offsets
    nxt = np.arange(ce.size) + 1
    nxt[off[1:] - 1] = off[:-1]
    m = ce.size
    tdiff = sp.csr_matrix((np.r_[np.ones(m), -np.ones(m)],
                           (np.r_[np.arange(m), np.arange(m)], np.r_[ce, ce[nxt]])),
                          shape=(m, net.n_edges))
    return sp.block_diag([diff, tdiff], format="csr")


def _column_scale(a):
    """Column norms of ``a`` and the scaling ``1 / norm``; columns below round-off get 0.

    A column can cancel to round-off, e.g. the pressure of a cell lying wholly
    inside one grid element (its pressure pushes on that element from all sides
    and exerts no net force on it); such an unknown is undetermined.
    """
    norms = np.sqrt(np.asarray(a.multiply(a).sum(axis=0)).ravel())
    live = norms > 1e-12 * norms.max(initial=0.0)
    scale = np.where(live, 1.0 / np.where(live, norms, 1.0), 0.0)
    return norms, live, scale


def _cell_block_preconditioner(a, n_cells):
    """Right preconditioner orthonormalising each cell's (pressure, tension) column pair.

    In the cell-tension model a cell's pressure and tension act on the same
    elements and nearly trade for each other (Laplace's law), so their columns
    are strongly correlated; a 2 x 2 Gram-Schmidt per cell removes that
    (about 15 % fewer LSMR iterations than column scaling alone).
    """
    ac = a.tocsc()
    p, t = ac[:, :n_cells], ac[:, n_cells:2 * n_cells]
    gpp = np.asarray(p.multiply(p).sum(axis=0)).ravel()
    gtt = np.asarray(t.multiply(t).sum(axis=0)).ravel()
    gpt = np.asarray(p.multiply(t).sum(axis=0)).ravel()
    live_p = gpp > 1e-24 * max(gpp.max(initial=0.0), 1e-300)
    live_t = gtt > 1e-24 * max(gtt.max(initial=0.0), 1e-300)
    s1 = np.where(live_p, 1.0 / np.sqrt(np.where(live_p, gpp, 1.0)), 0.0)
    ratio = np.where(live_p, gpt / np.where(live_p, gpp, 1.0), 0.0)
    rest = gtt - ratio * gpt
    live_r = live_t & (rest > 1e-12 * np.where(live_t, gtt, 1.0))
    s2 = np.where(live_r, 1.0 / np.sqrt(np.where(live_r, rest, 1.0)), 0.0)
    idx = np.arange(n_cells)
    rows = np.concatenate([idx, idx, n_cells + idx])
    cols = np.concatenate([idx, n_cells + idx, n_cells + idx])
    vals = np.concatenate([s1, -ratio * s2, s2])
    return sp.csr_matrix((vals, (rows, cols)), shape=(a.shape[1], a.shape[1]))


def _lsmr(a, b, *, damp_rows=None, weight=0.0, cell_pairs=None):
    """Preconditioned LSMR solve of ``min |a x - b|^2 + weight^2 |damp_rows x|^2``.

    The right preconditioner is column scaling, or a per-cell 2 x 2
    orthonormalisation when ``cell_pairs`` (the number of cells of the
    cell-tension model) is given. Stops at a relative residual change of 1e-12,
    which gives unknowns to ~1e-9 relative on exact data.
    """
    op = a if damp_rows is None or weight == 0 else sp.vstack([a, weight * damp_rows]).tocsr()
    rhs = b if op is a else np.concatenate([b, np.zeros(damp_rows.shape[0])])
    if cell_pairs is not None:
        d = _cell_block_preconditioner(op, cell_pairs)
    else:
        d = sp.diags(_column_scale(op)[2])
    scaled = (op @ d).tocsr()
    n = a.shape[1]
    # LSMR's work is sparse products and short vector operations; a multithreaded
    # BLAS only adds synchronisation to those (6x slower on a loaded 2-core machine).
    # The dense decompositions (GCV, SVD, posterior) run single-threaded too: on a
    # busy 2-core machine two BLAS threads made them 5-10x slower than one.
    with threadpool_limits(limits=1, user_api="blas"):
        y, istop, itn, normr, normar, norma, conda, normx = spla.lsmr(
            scaled, rhs, atol=1e-12, btol=1e-12, conlim=1e12, maxiter=max(20 * n, 1000))
    return d @ y, {"iterations": int(itn), "stop": int(istop), "condition_estimate":
                   float(conda)}


def _scaled_normal(a, prior_rows, weight):
    """Column scaling of ``[a; L]`` and the scaled data and regularised normal matrices.

    Returns
    -------
    scale : (n,) ndarray
        ``1 / column norm`` of ``[a; L]``, 0 for columns below round-off.
    data : (n, n) scipy.sparse.csr_matrix
        ``D a' a D`` with ``D = diag(scale)``.
    normal : (n, n) scipy.sparse.csr_matrix
        ``D (a' a + weight^2 L' L) D``.
    """
    _, _, scale = _column_scale(sp.vstack([a, prior_rows]))
    d = sp.diags(scale)
    op, reg = (a @ d).tocsc(), (prior_rows @ d).tocsc()
    data = (op.T @ op).tocsr()
    normal = (data + weight**2 * (reg.T @ reg)).tocsr()
    return scale, data, normal


def _cell_groups(network, size):
    """Spatial groups of about ``size`` cells (squares of their centroids), ``(C,)`` ids 0.."""
    centres = cell_centroids(network)
    side = np.sqrt(size * cell_areas(network).mean())
    key = np.floor((centres - centres.min(axis=0)) / side).astype(np.int64)
    return np.unique(key[:, 0] * (key[:, 1].max() + 1) + key[:, 1], return_inverse=True)[1]


def _tile_inverse(normal, tiles, gauge):
    """Block-diagonal ``(n, n)`` CSR matrix of the (pseudo-)inverses of ``normal``'s diagonal
    blocks over ``tiles (n,)``, with ``gauge`` (a rank-one ``g g'``, or None) added.

    Pseudo-inverses (eigenvalues below round-off dropped) keep a block of unknowns
    without data or prior (zero rows) from breaking the preconditioner.
    """
    n = tiles.size
    order = np.argsort(tiles, kind="stable")
    counts = np.bincount(tiles)
    start = np.concatenate([[0], np.cumsum(counts)])
    pos = np.empty(n, dtype=np.int64)
    pos[order] = np.arange(n) - start[tiles[order]]
    coo = normal.tocoo()
    same = tiles[coo.row] == tiles[coo.col]
    row, col, val = coo.row[same], coo.col[same], coo.data[same]
    # Entries grouped by the size of their tile, once (not one pass over them per size).
    by_size = np.argsort(counts[tiles[row]], kind="stable")
    row, col, val = row[by_size], col[by_size], val[by_size]
    sizes, first = np.unique(counts[tiles[row]], return_index=True)
    out_rows, out_cols, out_vals = [], [], []
    slot = np.zeros(counts.size, dtype=np.int64)
    # Tiles of one size are inverted together (batched LAPACK), without padding.
    for size, part in zip(sizes, np.split(np.arange(row.size), first[1:]), strict=True):
        members = np.flatnonzero(counts == size)
        slot[members] = np.arange(members.size)
        blocks = np.zeros((members.size, size, size))
        r = row[part]
        blocks[slot[tiles[r]], pos[r], pos[col[part]]] = val[part]
        cols = order[start[members][:, None] + np.arange(size)]  # (tiles, size) unknowns
        if gauge is not None:
            g = gauge[cols]
            blocks += g[:, :, None] * g[:, None, :]
        lam, vec = np.linalg.eigh(blocks)
        good = lam > lam.max(axis=1, keepdims=True) * size * np.finfo(float).eps
        inv = (vec * np.where(good, 1.0 / np.where(good, lam, 1.0), 0.0)[:, None, :]
               ) @ vec.transpose(0, 2, 1)
        out_rows.append(np.repeat(cols, size, axis=1).ravel())
        out_cols.append(np.tile(cols, (1, size)).ravel())
        out_vals.append(inv.ravel())
    return sp.csr_matrix((np.concatenate(out_vals), (np.concatenate(out_rows),
                                                     np.concatenate(out_cols))), shape=(n, n))


def _coarse_basis(system, live, scale, aggregates):
    """Coarse space ``(n, k)`` CSR: per aggregate of cells, constant and linear pressure and
    (separately) tension, in the scaled unknowns, orthonormal per aggregate and kind.

    Constant and linear fields over ~100 cells are the long-wavelength modes that neither
    the tractions nor the smoothness prior pin down well, and that the tile inverses
    cannot see beyond a tile.
    """
    centres = cell_centroids(system.network)[_column_cells(system)[:, 0]]
    group = np.where(live, 2 * aggregates + (system.column_kind == "tension"), -1)
    unknowns = np.flatnonzero(live)
    group, centres, s = group[unknowns], centres[unknowns], scale[unknowns]
    n_groups = int(group.max(initial=-1)) + 1
    size = np.bincount(group, minlength=n_groups)
    mean = np.stack([np.bincount(group, centres[:, k], n_groups) for k in (0, 1)], axis=1)
    mean /= np.maximum(size, 1)[:, None]
    rel = centres - mean[group]
    # x = D y: a field f(x) on the unknowns is f / scale in the scaled ones.
    columns = [1.0 / s, rel[:, 0] / s, rel[:, 1] / s]
    basis = []
    for f in columns:
        start = np.sqrt(np.bincount(group, f * f, n_groups))
        for q in basis:
            f = f - np.bincount(group, f * q, n_groups)[group] * q
        norm = np.sqrt(np.bincount(group, f * f, n_groups))
        # A column that is (nearly) a combination of the others: an aggregate of one cell,
        # or of cells in a line, has no (independent) linear mode.
        keep = norm > 1e-8 * np.maximum(start, 1e-300)
        basis.append(np.where(keep[group], f / np.where(keep, norm, 1.0)[group], 0.0))
    kept = np.stack([np.bincount(group, q * q, n_groups) > 0.5 for q in basis], axis=1)
    number = np.cumsum(kept.ravel()).reshape(kept.shape) - 1
    rows, cols, vals = [], [], []
    for k, q in enumerate(basis):
        on = kept[group, k]
        rows.append(unknowns[on])
        cols.append(number[group[on], k])
        vals.append(q[on])
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(scale.size, int(kept.sum())))


def _two_level_cg(system, a, b, scaled):
    """Conjugate gradients on the regularised normal equations with a two-level
    preconditioner; the minimiser LSMR finds, at a cost linear in the cells.

    ``N = D (A'A + w^2 L'L) D`` (``scaled``, :func:`_scaled_normal`) and the
    preconditioner ``M^-1 = B + Z (Z'NZ)^-1 Z'``: ``B`` the exact inverses of ``N``'s
    diagonal blocks over tiles of :data:`TILE_CELLS` cells (a cell's pressure and
    tension, and its neighbours', are strongly coupled), ``Z`` constant and linear
    pressure and tension over aggregates of :data:`AGGREGATE_CELLS` cells
    (:func:`_coarse_basis`), the long-wavelength modes whose slow convergence made
    LSMR's iterations grow as ``sqrt(C)``. A uniform pressure that neither the data
    nor the prior see (null in ``N``) is given an eigenvalue of ``N``'s
    largest diagonal entry, so the solution has none of it, as after the gauge projection.

    Returns
    -------
    x : (n,) ndarray or None
        None when the coarse system is singular beyond the gauge (a mode neither the
        data nor the prior fix, e.g. a uniform tension on a regular honeycomb with a
        smooth prior): the caller's LSMR returns the minimum-norm solution then.
    info : dict
        ``iterations``, ``stop`` (0 converged), ``condition_estimate``, ``solver``.
    """
    scale, _, normal = scaled
    live = scale > 0
    rhs = scale * (a.T @ b)
    net = system.network
    cells = _column_cells(system)[:, 0]
    diag_max = normal.diagonal().max(initial=0.0)
    gauge = None
    # A uniform pressure over every unknown the data or the prior reach (the gauge of
    # ``solve`` counts only those the data reach), if it is null in the regularised system
    # (a ridge prior or a medium fixes it).
    u = (system.column_kind == "pressure") & live
    if u.any():
        g = np.where(u, 1.0 / np.where(live, scale, 1.0), 0.0)
        g /= np.linalg.norm(g)
        if np.linalg.norm(normal @ g) <= 1e-10 * diag_max:
            gauge = g * np.sqrt(diag_max)
    with threadpool_limits(limits=1, user_api="blas"):
        fine = _tile_inverse(normal, _cell_groups(net, TILE_CELLS)[cells], gauge)
        z = _coarse_basis(system, live, scale, _cell_groups(net, AGGREGATE_CELLS)[cells])
        coarse = (z.T @ (normal @ z)).tocsc()
        k = coarse.shape[0]
        pin = None
        if gauge is not None:
            # The gauge's coarse image c = Z'g covers every aggregate's pressure, and E + c c'
            # would fill the factor densely there (3.4 s of 5 000 coarse unknowns at 80 000
            # cells): factor E with one pressure pinned instead and restore E + c c' by the
            # rank-two Woodbury identity.
            c = z.T @ gauge
            j = int(np.argmax(np.abs(c)))
            beta = coarse.diagonal().max()
            pin = np.zeros((k, 2))
            pin[:, 0], pin[j, 1] = c, 1.0
            coarse = (coarse + sp.csc_matrix(([beta], ([j], [j])), shape=(k, k))).tocsc()
        try:
            lu = spla.splu(coarse, permc_spec="MMD_AT_PLUS_A")
        except RuntimeError:
            return None, {}
        coarse_solve = lu.solve
        if pin is not None:
            k_pin = lu.solve(pin)
            capacitance = np.linalg.inv(np.diag([1.0, -1.0 / beta]) + pin.T @ k_pin)

            def coarse_solve(r):
                kr = lu.solve(r)
                return kr - k_pin @ (capacitance @ (pin.T @ kr))

        def matvec(y):
            out = normal @ y
            return out if gauge is None else out + gauge * (gauge @ y)

        n = rhs.size
        op = spla.LinearOperator((n, n), matvec=matvec, dtype=float)
        inv_coarse = spla.LinearOperator((k, k), matvec=coarse_solve, dtype=float)
        # The smallest eigenvalue of the coarse system bounds that of N from above, and
        # is where N's softest modes live: sqrt(largest / it) is a lower bound on the
        # condition of the scaled system, as LSMR's estimate is.
        # (Fixed starting vectors: ARPACK's default one is random.)
        low = 1.0 / abs(spla.eigsh(inv_coarse, k=1, which="LM", tol=1e-3, v0=np.ones(k),
                                   return_eigenvectors=False)[0])
        if low <= 1e-12 * diag_max:
            return None, {}
        high = abs(spla.eigsh(op, k=1, which="LA", tol=1e-2, v0=np.where(live, 1.0, 0.0),
                              return_eigenvectors=False)[0])
        precond = spla.LinearOperator((n, n), dtype=float,
                                      matvec=lambda r: fine @ r + z @ coarse_solve(z.T @ r))
        count = [0]

        def step(_):
            count[0] += 1

        y, stop = spla.cg(op, rhs, rtol=CG_RTOL, atol=0.0, maxiter=CG_MAXITER, M=precond,
                          callback=step)
    if stop:
        warnings.warn(f"the two-level conjugate gradients stopped after {count[0]} iterations "
                      f"short of their tolerance {CG_RTOL:g}; the solution is approximate",
                      InferenceWarning, stacklevel=3)
    return scale * y, {"iterations": count[0], "stop": int(stop),
                       "condition_estimate": float(np.sqrt(high / low)),
                       "solver": "two-level CG", "coarse_unknowns": k}


def _direct(a, b, *, damp_rows=None, weight=0.0):
    """Normal equations by sparse LU, with two steps of refinement (corrected semi-normal)."""
    damped = damp_rows is not None and weight > 0
    # Scaled by the regularised columns: an unknown only the prior reaches keeps its column
    # (by the data's alone it got scale 0 and the value 0 instead of its prior's).
    _, _, scale = _column_scale(sp.vstack([a, damp_rows]) if damped else a)
    d = sp.diags(scale)
    op = (a @ d).tocsc()
    normal = (op.T @ op).tocsc()
    if damped:
        reg = damp_rows @ d
        normal = normal + weight**2 * (reg.T @ reg)
    # A tiny ridge keeps the gauge null modes from making the factor singular;
    # it is removed by the refinement and the gauge projection.
    normal = normal + 1e-13 * sp.identity(normal.shape[0]) * normal.diagonal().max()
    lu = spla.splu(normal.tocsc())
    y = lu.solve(op.T @ b)
    for _ in range(2):
        r = b - op @ y
        g = op.T @ r
        if damped:
            g = g - weight**2 * ((damp_rows @ d).T @ ((damp_rows @ d) @ y))
        y = y + lu.solve(g)
    return scale * y, {}


def _dense_analysis(a, *, damp_rows=None, weight=0.0):
    """SVD of the column-scaled (and regularised) system.

    Returns
    -------
    scale : (n,) column scaling; the system solved is ``a @ diag(scale)``.
    op : (m', n) dense scaled matrix (with the regularisation rows appended).
    u, s, vt : its thin SVD.
    good : (n,) bool, singular values above ``s_max * max(m', n) * eps``.
    """
    damped = damp_rows is not None and weight > 0
    # Scale by the regularised columns: an unknown only the prior ties down keeps its column.
    _, _, scale = _column_scale(sp.vstack([a, weight * damp_rows]) if damped else a)
    op = (a @ sp.diags(scale)).toarray()
    if damped:
        op = np.vstack([op, weight * (damp_rows @ sp.diags(scale)).toarray()])
    with threadpool_limits(limits=1, user_api="blas"):
        u, sv, vt = scipy.linalg.svd(op, full_matrices=False, lapack_driver="gesdd")
    good = sv > sv.max(initial=0.0) * max(op.shape) * np.finfo(float).eps
    return scale, op, u, sv, vt, good


def _gauge_vector(system, determined):
    """The uniform-pressure vector if it is a null mode of the system, else None."""
    u = np.where((system.column_kind == "pressure") & determined, 1.0, 0.0)
    if not u.any():
        return None
    au = system.matrix @ u
    scale = np.sqrt(system.matrix.multiply(system.matrix).sum()) or 1.0
    return u if np.abs(au).max(initial=0.0) <= 1e-10 * scale else None


def _choose_weight(system, prior_rows, rule):
    """Regularisation weight by generalised cross-validation or the L-curve corner."""
    a, b = system.matrix, system.rhs
    n = a.shape[1]
    if rule == "auto":
        rule = "gcv"
    if rule == "gcv":
        info = {"rule": "gcv"}
        if n > GCV_WINDOW:
            rows, cols = _central_window(system, prior_rows, GCV_WINDOW)
            a, b = a[rows][:, cols], b[rows]
            # Only the prior rows wholly inside: a difference cut by the window's edge
            # would pull its inside unknown towards zero (a ridge row).
            outside = np.ones(prior_rows.shape[1], dtype=bool)
            outside[cols] = False
            inside = np.asarray(abs(prior_rows) @ outside.astype(float)).ravel() == 0
            prior_rows = prior_rows[inside][:, cols]
            prior_rows = prior_rows[np.diff(prior_rows.indptr) > 0]
            info.update({"window_unknowns": int(cols.size), "window_rows": int(rows.size)})
        weights = GCV_WEIGHTS
        scores = _gcv_scores(a, b, prior_rows, weights)
        best = int(np.argmin(scores))
        info.update({"scores": scores.tolist(), "weights": weights.tolist()})
        return float(weights[best]), info
    if rule == "lcurve":
        # Each point is one LSMR solve: a coarser grid of weights than for GCV.
        weights = np.logspace(-6, 1, 15)
        rho, eta = [], []
        for lam in weights:
            x, _ = _lsmr(a, b, damp_rows=prior_rows, weight=lam)
            rho.append(np.linalg.norm(a @ x - b))
            eta.append(np.linalg.norm(prior_rows @ x))
        lr, le = np.log(np.maximum(rho, 1e-300)), np.log(np.maximum(eta, 1e-300))
        d1r, d1e = np.gradient(lr), np.gradient(le)
        d2r, d2e = np.gradient(d1r), np.gradient(d1e)
        curvature = (d1r * d2e - d2r * d1e) / np.maximum((d1r**2 + d1e**2) ** 1.5, 1e-300)
        best = int(np.argmax(curvature[1:-1])) + 1
        return float(weights[best]), {"rule": "lcurve", "residual_norms": list(map(float, rho)),
                                      "prior_norms": list(map(float, eta)),
                                      "weights": weights.tolist()}
    raise InputError(f"regularization must be None, a weight >= 0, 'gcv', 'lcurve' or 'auto'; "
                     f"got {rule!r}")


def _gcv_scores(a, b, prior_rows, weights):
    """GCV score ``m |r|^2 / (m - trace H)^2`` of each weight, on the column-scaled system."""
    n = a.shape[1]
    # Scale by the columns of data and prior together: a column the data barely touch
    # would otherwise be scaled up by orders of magnitude, and its prior rows with it,
    # wrecking the decomposition (the weight's meaning does not depend on the scaling).
    _, _, scale = _column_scale(sp.vstack([a, prior_rows]))
    op = (a @ sp.diags(scale)).toarray()
    reg = (prior_rows @ sp.diags(scale)).toarray()
    m = op.shape[0]
    with threadpool_limits(limits=1, user_api="blas"):
        # Generalised eigenproblem A'A v = mu (L'L + eps I) v diagonalises every weight.
        ltl = reg.T @ reg
        ltl += 1e-10 * max(np.trace(ltl), 1e-300) / n * np.eye(n)
        mu, v = scipy.linalg.eigh(op.T @ op, ltl, driver="gvd")
        mu = np.clip(mu, 0, None)
        atb = v.T @ (op.T @ b)
        av = op @ v
        scores = []
        for lam in weights:
            filt = 1.0 / (mu + lam**2)
            r = av @ (filt * atb) - b
            scores.append(m * (r @ r) / max(m - np.sum(mu * filt), 1e-12) ** 2)
    return np.asarray(scores)


def _central_window(system, prior_rows, size):
    """Rows and columns of a sub-system: the unknowns of the cells nearest the tissue's middle.

    GCV needs a dense decomposition; the weight it picks depends on the noise
    and on how well the data determine each cell, both alike across a tissue,
    so it is chosen on a central window of about ``size`` unknowns and used for
    all. Columns: the unknowns whose cells (both cells, for an edge tension)
    are all in the window; rows: the equations that involve only those.
    """
    net = system.network
    centres = cell_centroids(net)
    middle = np.median(centres, axis=0)
    order = np.argsort(np.hypot(*(centres - middle).T))
    per_cell = 2 if system.tension_model == "cell" else 4  # edges per cell ~ 3, shared
    inside = np.zeros(net.n_cells + 1, dtype=bool)  # last: the outside (-1) counts as inside
    inside[-1] = True
    inside[order[: max(size // per_cell, 1)]] = True
    kind, index = system.column_kind, system.column_index
    is_edge = (kind == "tension") & (system.tension_model == "edge")
    keep = np.where(is_edge, inside[net.edge_cells[index.clip(0, net.n_edges - 1)]].all(axis=1),
                    inside[index.clip(0, net.n_cells - 1)])
    cols = np.flatnonzero(keep)
    a = system.matrix.tocsr()
    outside_nnz = np.diff((a @ sp.diags((~keep).astype(float))).tocsr().indptr)
    # A row with no entry outside the window but none inside either carries no information.
    rows = np.flatnonzero((outside_nnz == 0) & (np.diff(a.indptr) > 0))
    return rows, cols


def solve(system: ForceBalanceSystem, *, method="lsmr", regularization=None, prior="smooth",
          uncertainty="auto"):
    """Least-squares solution of a force-balance system.

    Parameters
    ----------
    system : ForceBalanceSystem
    method : {"lsmr", "direct", "pinv"}
        Sparse iterative LSMR (default; memory linear in the size), a sparse
        LU of the normal equations with refinement (faster for mid-size
        systems), or the dense Moore-Penrose pseudo-inverse (small systems).
        With a prior (weight > 0) and at least :data:`TWO_LEVEL_MIN` unknowns,
        "lsmr" finds the same minimiser by conjugate gradients on the normal
        equations with a two-level preconditioner, whose iterations do not grow
        with the tissue (``info["solver"]`` says which ran; a system singular
        beyond its gauge stays on LSMR).
    regularization : None, float, "gcv", "lcurve" or "auto"
        Tikhonov weight on ``|L x|`` relative to the column-scaled system, or
        the rule that picks it: generalised cross-validation ("gcv", or
        "auto"; dense, on the whole system up to :data:`GCV_WINDOW` unknowns
        and on a central window of that size above, reported as
        ``window_unknowns``), or the corner of the L-curve (15 solves).
    prior : {"smooth", "ridge"}
        ``L``: differences of pressure and tension between neighbouring cells
        (edge model: between consecutive edges of a cell), or the unknowns
        themselves (pulls them towards 0; fixes modes the data cannot see,
        such as a uniform tension on a regular honeycomb).
    uncertainty : {"auto", "exact", "diagonal", "none"}
        Standard errors: exact from the dense covariance (default up to
        :data:`DENSE_LIMIT` unknowns; with regularisation the posterior, which
        includes the prior), above it the posterior of blocks of cells
        ("local posterior", with regularisation) or the diagonal lower bound;
        "diagonal" forces the bound (of the regularised normal matrix), "none"
        skips them. The resolution (``info["resolution"]``) comes with the
        posterior; it is NaN where not computed.

    Returns
    -------
    x : (n,) ndarray
    info : dict
        ``residual``, ``rank``, ``condition``, ``stderr``, ``stderr_method``,
        ``gauge``, ``determined``, ``regularization``, solver details
        (``solver``, ``iterations``).
    """
    if method not in METHODS:
        raise InputError(f"method must be one of {METHODS}; got {method!r}")
    a, b = system.matrix, system.rhs
    m, n = a.shape
    if m == 0:
        raise InputError("the system has no equations: no grid element or vertex could be used; "
                         f"diagnostics: {system.diagnostics}")
    col_norm, determined, _ = _column_scale(a)
    gauge_u = _gauge_vector(system, determined)
    prior_rows = None
    weight = 0.0
    reg_info = {}
    if regularization is not None:
        prior_rows = _prior_matrix(system, prior)
        if isinstance(regularization, str):
            weight, reg_info = _choose_weight(system, prior_rows, regularization)
        else:
            weight = float(regularization)
            if not np.isfinite(weight) or weight < 0:
                raise InputError(f"regularization weight must be >= 0; got {regularization!r}")
            reg_info = {"rule": "fixed"}
        reg_info.update({"weight": weight, "prior": prior})
        if weight > 0:
            # The prior ties unknowns without equations of their own to their neighbours,
            # and their pressures join the gauge: a uniform pressure over the data's cells
            # alone is not a null mode then, and the zero-mean projection would leave the
            # prior's cells at an offset that depends on the solver's scaling.
            _, determined, _ = _column_scale(sp.vstack([a, prior_rows]))
            gauge_u = _gauge_vector(system, determined)
    info = {"method": method}
    dense = None
    want_exact = uncertainty == "exact" or (uncertainty == "auto" and n <= DENSE_LIMIT)
    if uncertainty not in ("auto", "exact", "diagonal", "none"):
        raise InputError(f"uncertainty must be 'auto', 'exact', 'diagonal' or 'none'; "
                         f"got {uncertainty!r}")
    if method == "pinv" or want_exact:
        dense = _dense_analysis(a, damp_rows=prior_rows, weight=weight)
    scaled = None
    if method == "lsmr":
        x = None
        if weight > 0 and n >= TWO_LEVEL_MIN:
            scaled = _scaled_normal(a, prior_rows, weight)
            x, extra = _two_level_cg(system, a, b, scaled)
            info.update(extra)
        if x is None:
            pairs = system.network.n_cells if system.tension_model == "cell" else None
            x, extra = _lsmr(a, b, damp_rows=prior_rows, weight=weight, cell_pairs=pairs)
            info.update(extra, solver="LSMR")
    elif method == "direct":
        x, _ = _direct(a, b, damp_rows=prior_rows, weight=weight)
    else:
        scale, op, u, sv, vt, good = dense
        b_aug = np.concatenate([b, np.zeros(op.shape[0] - m)])
        x = scale * (vt[good].T @ ((u[:, good].T @ b_aug) / sv[good]))
    if gauge_u is not None:
        x = x - gauge_u * (x @ gauge_u) / (gauge_u @ gauge_u)
        gauge = "zero mean pressure (uniform pressure exerts no force)"
    elif system.medium.any():
        gauge = "medium pressure 0 at the tissue edge"
    else:
        gauge = "none needed"
    x = np.where(determined, x, np.nan)
    residual = a @ np.nan_to_num(x) - b
    info.update({"residual": residual, "gauge": gauge, "determined": determined,
                 "regularization": reg_info})
    expected_null = (gauge_u is not None) + int((~determined).sum())
    resolution = determined.astype(float)
    posterior = None
    if weight > 0 and uncertainty in ("auto", "exact"):
        # The dense decomposition already holds the posterior; large systems take blocks.
        posterior = (_dense_posterior(dense, m) if dense is not None
                     else _local_posterior(system, a, prior_rows, weight, scaled=scaled))
        resolution = np.where(determined, posterior[1], 0.0)
    elif weight > 0:
        # Not computed: the share from the data is unknown, not 1.
        resolution = np.where(determined, np.nan, 0.0)
    # Degrees of freedom left for the noise: rows minus the effective number of
    # unknowns (the trace of the resolution; the rank when unregularised).
    dof = m - (resolution.sum() if posterior is not None else n)
    sigma2 = (residual @ residual) / dof if dof > 0 else np.nan
    info["resolution"] = resolution
    if dense is not None:
        scale, _, _, sv, vt, good = dense
        rank = int(good.sum())
        info["rank"] = rank
        info["condition"] = float(sv[good].max() / sv[good].min()) if good.any() else np.inf
        var = np.sum((vt[good] / sv[good, None]) ** 2, axis=0)
        info["stderr"] = np.sqrt(np.clip(sigma2 * var, 0, None)) * scale
        info["stderr_method"] = "exact"
        if rank < n - expected_null and regularization is None:
            warnings.warn(
                f"the force-balance system has rank {rank} for {n} unknowns, "
                f"{n - expected_null - rank} below what its gauge explains: some combination "
                "of pressures and tensions exerts no force (e.g. a uniform tension on a regular "
                "honeycomb). Those components are set to zero (minimum norm); use "
                "regularization with prior='ridge' to fix them explicitly, or a finer grid.",
                InferenceWarning, stacklevel=2)
    else:
        info["rank"] = None
        info["condition"] = float(info.get("condition_estimate", np.nan))
        # Without a decomposition, count: a periodic tissue's rows obey two net-force identities.
        usable = m - (2 if system.network.box is not None else 0)
        if usable < n - expected_null and regularization is None:
            warnings.warn(
                f"the force-balance system has {m} equations ({usable} independent at most) for "
                f"{n} unknowns, {n - expected_null - usable} too few beyond its gauge: the "
                "solution is one of many (minimum norm). Use the cell tension model, a finer "
                "grid, or regularization.",
                InferenceWarning, stacklevel=2)
        if uncertainty == "none":
            info["stderr"] = np.full(n, np.nan)
            info["stderr_method"] = "none"
        elif posterior is not None:
            info["stderr"] = np.where(determined, np.sqrt(np.clip(sigma2 * posterior[0], 0, None)),
                                      np.nan)
            info["stderr_method"] = "local posterior"
        else:
            # A lower bound: the diagonal of the (regularised) normal matrix.
            diag = col_norm**2
            if weight > 0:
                diag = diag + weight**2 * np.asarray(
                    prior_rows.multiply(prior_rows).sum(axis=0)).ravel()
            diag = np.where(determined, diag, np.inf)
            info["stderr"] = np.where(determined, np.sqrt(np.clip(sigma2 / diag, 0, None)),
                                      np.nan)
            info["stderr_method"] = "diagonal"
    return x, info


def _dense_posterior(dense, m):
    """Posterior variances (per unit noise variance) and resolution from the SVD of the
    regularised system ``[A; w L]`` (:func:`_dense_analysis`; ``m`` rows of ``A``).

    With ``N = A'A + w^2 L'L`` the posterior covariance is ``sigma^2 N^-1``, which
    includes the prior, so an unknown the prior alone pins has a finite error of the
    prior's size, never 0; its resolution, ``diag(N^-1 A'A)`` in [0, 1], is the share of
    its value that comes from the data (1: the data alone, 0: the prior alone).
    """
    scale, op, _, sv, vt, good = dense
    with threadpool_limits(limits=1, user_api="blas"):
        inv = (vt[good].T / sv[good] ** 2) @ vt[good]
        data = op[:m].T @ op[:m]
        resolution = np.einsum("ij,ji->i", inv, data)
    return np.diag(inv) * scale**2, np.clip(resolution, 0.0, 1.0)


def _local_posterior(system, a, prior_rows, weight, *, scaled=None):
    """:func:`_dense_posterior` for systems too large to decompose whole.

    The tissue is cut into blocks of about :data:`POSTERIOR_BLOCK` cells, each
    inverted with a margin of :data:`POSTERIOR_RINGS` rings of neighbour cells
    around it: the posterior of a block hardly depends on unknowns farther away
    (conditioning on them makes the variances slightly low).

    ``scaled``: :func:`_scaled_normal`'s matrices when the solve has built them.

    Returns
    -------
    variance : (n,) ndarray
        ``diag(N^-1)`` in the unknowns' units (multiply by the noise variance).
    resolution : (n,) ndarray
    """
    scale, data, normal = scaled or _scaled_normal(a, prior_rows, weight)
    n = normal.shape[0]
    variance, resolution = np.zeros(n), np.zeros(n)
    local = np.full(n, -1, dtype=np.int64)  # a block's local column numbers, -1 elsewhere
    # One BLAS limit for all blocks: entering the context costs ~8 ms, per block 0.5 s of a
    # 2048^2 frame's 64 blocks.
    with threadpool_limits(limits=1, user_api="blas"):
        for core, block in _posterior_blocks(system, scale > 0):
            local[block] = np.arange(block.size)
            nb = _dense_block(normal, block, local)
            val, vec = scipy.linalg.eigh(nb)
            keep = val > val.max(initial=0.0) * nb.shape[0] * np.finfo(float).eps
            inv = (vec[:, keep] / val[keep]) @ vec[:, keep].T
            db = _dense_block(data, block, local)
            local[block] = -1
            variance[block[core]] = np.diag(inv)[core]
            resolution[block[core]] = np.einsum("ij,ji->i", inv[core], db[:, core])
    return variance * scale**2, np.clip(resolution, 0.0, 1.0)


def _dense_block(matrix, block, local):
    """``matrix[block][:, block]`` dense, for a CSR ``matrix``; ``local (n,)`` numbers the
    columns of ``block`` 0.. and is -1 elsewhere. Reads only the block's rows: scipy's
    column selection allocates an array over all columns, per block (quadratic in blocks).
    """
    rows = matrix[block]
    row = np.repeat(np.arange(block.size), np.diff(rows.indptr))
    col = local[rows.indices]
    inside = col >= 0
    out = np.zeros((block.size, block.size))
    np.add.at(out, (row[inside], col[inside]), rows.data[inside])
    return out


def _posterior_blocks(system, live):
    """Unknown blocks for :func:`_local_posterior`: ``(core mask within block, columns)``.

    Each block's cells, their rings of neighbours and their unknowns are gathered from
    index lists (cells by block, neighbours by cell, unknowns by cell), so a block costs
    its own size, not the network's.
    """
    net = system.network
    owner = _column_cells(system)  # (n, 2) cells of each unknown, -1 padded
    centres = cell_centroids(net)
    side = np.sqrt(POSTERIOR_BLOCK * cell_areas(net).mean())
    key = np.floor((centres - centres.min(axis=0)) / side).astype(np.int64)
    block_of_cell = key[:, 0] * (key[:, 1].max() + 1) + key[:, 1]
    inner = (net.edge_cells >= 0).all(axis=1)
    ec = net.edge_cells[inner]
    adjacency = sp.csr_matrix((np.ones(2 * len(ec)), (np.r_[ec[:, 0], ec[:, 1]],
                                                       np.r_[ec[:, 1], ec[:, 0]])),
                              shape=(net.n_cells, net.n_cells))
    # Unknowns by cell (an edge tension under both its cells), live ones only.
    unknown, slot = np.nonzero((owner >= 0) & live[:, None])
    cell_unknowns = sp.csr_matrix((np.ones(unknown.size), (owner[unknown, slot], unknown)),
                                  shape=(net.n_cells, owner.shape[0]))
    first = owner[:, 0]
    by_block = np.argsort(block_of_cell, kind="stable")
    blocks, starts = np.unique(block_of_cell[by_block], return_index=True)
    for b, cells in zip(blocks, np.split(by_block, starts[1:]), strict=True):
        near = cells
        for _ in range(POSTERIOR_RINGS):
            near = np.union1d(near, adjacency[near].indices)
        block = np.unique(cell_unknowns[near].indices)
        core = block_of_cell[first[block]] == b
        if core.any():
            yield core, block


def _column_cells(system):
    """The cells each unknown belongs to, ``(n, 2)``, ``-1`` padded (an edge tension has two)."""
    net = system.network
    n = system.column_kind.size
    owner = np.full((n, 2), -1, dtype=np.int64)
    is_edge = (system.column_kind == "tension") & (system.tension_model == "edge")
    owner[~is_edge, 0] = system.column_index[~is_edge]
    cells = net.edge_cells[system.column_index[is_edge]]
    # The first cell of an edge is a real one: the outside (-1) sorts last.
    owner[is_edge] = np.sort(np.where(cells >= 0, cells, np.iinfo(np.int64).max),
                             axis=1)
    owner[owner == np.iinfo(np.int64).max] = -1
    return owner


def _normalise_equilibrium(system):
    """Equilibrium inference: min |A x| with mean tension 1 (and zero-mean pressure), by KKT."""
    a = system.matrix.tocsc()
    n = a.shape[1]
    _, determined, _ = _column_scale(a)
    is_t = (system.column_kind == "tension") & determined
    is_p = (system.column_kind == "pressure") & determined
    constraints = [np.where(is_t, 1.0 / max(is_t.sum(), 1), 0.0)]
    targets = [1.0]
    gauge_u = _gauge_vector(system, determined)
    if gauge_u is not None:
        constraints.append(np.where(is_p, 1.0 / max(is_p.sum(), 1), 0.0))
        targets.append(0.0)
    c = sp.csr_matrix(np.array(constraints))
    expected_null = 1 + (gauge_u is not None) + int((~determined).sum())
    rank = None
    if n <= DENSE_LIMIT:
        good = _dense_analysis(system.matrix)[-1]
        rank = int(good.sum())
        short = n - expected_null - rank
    else:
        short = n - expected_null - system.matrix.shape[0]
    if short > 0:
        warnings.warn(
            f"the equilibrium system is {short} short of determining the relative tensions "
            "beyond their scale and the pressure offset (e.g. a regular honeycomb, where each "
            "hexagon can trade pressure for tension by Laplace's law); the answer is one of many",
            InferenceWarning, stacklevel=3)
    ata = (a.T @ a).tocsc()
    # Undetermined unknowns get an identity block so the KKT matrix is regular; they stay 0.
    pad = sp.diags(np.where(determined, 0.0, 1.0))
    kkt = sp.bmat([[ata + pad, c.T], [c, None]], format="csc")
    rhs = np.concatenate([np.zeros(n), targets])
    with warnings.catch_warnings():
        # A singular KKT matrix was reported above as an InferenceWarning.
        warnings.simplefilter("ignore", spla.MatrixRankWarning)
        sol = spla.spsolve(kkt, rhs)
    x = np.where(determined, sol[:n], np.nan)
    gauge = ("mean tension 1 (tensions known up to a scale)"
             + ("; zero mean pressure" if gauge_u is not None else ""))
    return x, {"residual": a @ np.nan_to_num(x), "gauge": gauge, "determined": determined,
               "rank": rank, "condition": np.nan, "stderr": np.full(n, np.nan),
               "stderr_method": "none", "regularization": {}, "method": "kkt"}


def _stresses(network, x, tension_model):
    """The stresses of a solution ``x`` (pressures, then cell or edge tensions): pressures,
    cell tensions (None in the edge model), edge tensions, cell stresses (NaN where the
    pressure is undetermined) and the tissue stress over the determined cells."""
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
                              total_area=float(areas[known].sum()) if known.any() else np.nan)
    return (pressure, tension if tension_model == "cell" else None, edge_tension, cell_stress,
            tissue)


def infer(network: CellNetwork, field: TractionField | None = None, *, vertex_tractions=None,
          tension_model="cell", outside=None, psf=0.0, medium_reach=None, moment_weight=10.0,
          moment_area=None, method="lsmr", regularization=None, prior="smooth",
          shape_prior=False, uncertainty="auto") -> Inference:
    """Infer pressures, tensions and stresses of a network from tractions.

    Parameters
    ----------
    network : CellNetwork
    field : TractionField, optional
        Gridded tractions (TFM). With neither ``field`` nor
        ``vertex_tractions`` the equilibrium problem is solved: tensions up to
        a scale (normalised to mean tension 1) and pressures up to an offset.
    vertex_tractions : (V, 2) array_like, optional
        Tractions at the vertices (simulations); exclusive with ``field``.
    tension_model, outside, psf, medium_reach, moment_weight, moment_area
        See :func:`grid_system` and :func:`vertex_system`.
    method, regularization, prior, uncertainty
        See :func:`solve`.
    shape_prior : bool, "evidence", "gcv" or float
        Fit the paper's shape model (``Pi_i = -2 K_A (A_i - A_0)``,
        ``T_i = 2 K_P (P_i - P_0)``) to the tractions with per-cell
        deviations under a ridge prior (:func:`tfminfer.shape_prior.fit_shape_model`;
        True: its weight by maximum evidence, a rule or a weight otherwise)
        instead of :func:`solve`; the fit is in ``parameters["shape_model"]``.
        Needs tractions and excludes ``regularization``.

    Returns
    -------
    Inference
    """
    if field is not None and vertex_tractions is not None:
        raise InputError("give either a traction field or vertex tractions, not both")
    if field is None and (psf != 0 or moment_area is not None):
        raise InputError("psf and moment_area describe a traction field (field=); vertex "
                         "tractions and the equilibrium problem have neither")
    if shape_prior is None:
        raise InputError("shape_prior must be False, True, 'evidence', 'gcv' or a weight > 0; "
                         "got None")
    if field is not None:
        system = grid_system(network, field, tension_model=tension_model, outside=outside,
                             psf=psf, medium_reach=medium_reach, moment_weight=moment_weight,
                             moment_area=moment_area)
    else:
        system = vertex_system(network, vertex_tractions, tension_model=tension_model,
                               outside=outside)
    equilibrium = field is None and vertex_tractions is None
    shape_fit = None
    if shape_prior is not False:
        if equilibrium or regularization is not None:
            raise InputError("shape_prior needs tractions (a field or vertex tractions) and "
                             "replaces regularization; leave regularization=None")
        # shape_prior builds on this module's systems, so it is imported here.
        from tfminfer.shape_prior import fit_shape_model

        shape_fit = fit_shape_model(system, weight="evidence" if shape_prior is True
                                    else shape_prior, uncertainty=uncertainty)
        x, info = shape_fit.x, shape_fit.info
    elif equilibrium:
        x, info = _normalise_equilibrium(system)
    else:
        x, info = solve(system, method=method, regularization=regularization, prior=prior,
                        uncertainty=uncertainty)
    c = network.n_cells
    stderr = info["stderr"]
    if not np.isfinite(x[:c]).any() and not equilibrium:
        raise InputError(
            f"the tractions determine no cell: every pressure is undetermined "
            f"({system.diagnostics.get('elements_used', system.shape[0] // 2)} elements used, "
            "none of them over a whole cell edge); check the traction file's coverage of the "
            "tissue and its alignment, or use a finer traction grid")
    pressure, tension, edge_tension, cell_stress, tissue = _stresses(network, x, tension_model)
    cell_model = tension_model == "cell"
    return Inference(
        pressure=pressure, cell_tension=tension,
        edge_tension=edge_tension, cell_stress=cell_stress, tissue_stress=tissue,
        residual=info["residual"], pressure_stderr=stderr[:c],
        cell_tension_stderr=stderr[c:] if cell_model else None,
        edge_tension_stderr=None if cell_model else stderr[c:],
        stderr_method=info["stderr_method"], rank=info["rank"],
        condition=info["condition"], gauge=info["gauge"], determined=info["determined"],
        uncertain=system.uncertain, regularization=info["regularization"],
        resolution=info.get("resolution", info["determined"].astype(float)), system=system,
        parameters={"tension_model": tension_model, "outside": (
            "network edge_outside" if outside is None else outside if isinstance(outside, str)
            else "per edge"), "psf": float(psf) if field is not None else None,
            "medium_reach": system.diagnostics.get(
            "medium_reach"), "method": info["method"], "equilibrium": equilibrium,
            "uncertainty": uncertainty, "prior": prior if regularization is not None else None,
            "shape_model": shape_fit},
    )
