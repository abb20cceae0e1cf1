"""Traction-based inference with a shape prior: vertex-model parameters plus per-cell deviations.

The vertex/SPV energy ``E = sum_i ka (A_i - a0)^2 + kp (P_i - p0)^2`` (paper
Eq. 1) makes every cell's pressure and cortical tension linear in its area
``A_i`` and perimeter ``P_i`` (:func:`tfminfer.stress.shape_stress`):

    Pi_i = a A_i + b,   T_i = c P_i + d,
    a = -2 ka,  b = 2 ka a0,  c = 2 kp,  d = -2 kp p0.

Real tissues only roughly follow one energy, so the unknowns ``x`` of a
:class:`~tfminfer.inference.ForceBalanceSystem` (``matrix @ x = rhs``) are
written as the shape model plus deviations,

    x = B theta + delta,    theta = (a, b, c, d),

where row ``i`` of ``B`` is ``(A_i, 1, 0, 0)`` for a pressure and
``(0, 0, P_i, 1)`` for a cell tension (``"cell"`` model). In the ``"edge"``
model an edge's tension is that of its two cells, ``c (P_j + P_k) + 2 d``; a
side on the outside (``-1``) adds nothing, as in
:func:`tfminfer.stress.edge_tensions_from_cells`.

Prior and fit. ``theta`` has a flat prior; the deviations a zero-mean Gaussian
one, ``delta_i ~ N(0, (sigma / (weight w_k))^2)``, where ``sigma`` is the
noise of a row and ``w_k`` the root-mean-square column norm of the unknowns
of kind ``k`` (pressure or tension). In the column-scaled unknowns
``y = w delta`` [force] the fit is the ridge problem

    min_{theta, y}  |A B theta + A w^-1 y - rhs|^2 + weight^2 |y|^2,

so ``weight`` is dimensionless: the row noise over the typical force a
deviation exerts. It is chosen by maximum evidence (the marginal likelihood
with ``theta`` integrated out under its flat prior and the noise variance at
its maximum) or by generalised cross-validation, or fixed by the caller. The
posterior covariance of ``(theta, y)`` is ``sigma^2 K^-1`` with ``K`` the
normal matrix of that problem and ``sigma^2`` the evidence's estimate
``Phi / (m - p)`` (``Phi`` the minimised objective, ``m`` rows, ``p`` shape
parameters determined). Physical parameters and their standard errors
follow from ``theta`` and its covariance (first-order propagation).

What tractions cannot tell. A direction of ``theta`` that exerts no force
(``A B theta = 0``) is left undetermined: the reported parameters that depend
on it are NaN, with the reason. The common case is a tissue without a
medium boundary (a periodic box, a cropped field of view): a uniform
pressure exerts no force, so ``b`` and hence ``a0`` are unknown, and the
pressures are reported with zero mean over the determined cells, as
:func:`tfminfer.inference.solve` does (the gauge). A medium boundary
(pressure 0 outside) fixes ``b``. Unknowns without any equation (a column of
the system that is zero) are NaN, as in :func:`~tfminfer.inference.solve`;
:attr:`ShapeModelFit.predicted` still gives the shape model's value there.

Algebra. Up to :data:`DENSE_LIMIT` deviation unknowns, one symmetric eigen-
decomposition of ``w^-1 A^T A w^-1`` serves every weight (exact standard
errors); above it each weight costs one sparse LU of that matrix plus
``weight^2 I`` (the normal equations stay sparse; the four shape parameters
enter through a 4 x 4 Schur complement), and standard errors of the
deviations are approximate (diagonal) unless asked for exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from tfminfer.errors import InputError
from tfminfer.inference import ForceBalanceSystem
from tfminfer.network import cell_areas, cell_perimeters

__all__ = ["DENSE_LIMIT", "ShapeModelFit", "fit_shape_model"]

#: Weight rules (see :func:`fit_shape_model`).
WEIGHT_RULES = ("evidence", "gcv")
UNCERTAINTIES = ("auto", "exact", "diagonal", "none")
TENSION_MODELS = ("cell", "edge")
#: Largest number of deviation unknowns handled with dense algebra (exact
#: standard errors); above it the normal equations are factorised sparsely.
DENSE_LIMIT = 1200
#: The weights searched: ``weight^2`` from 1e-6 (deviations barely
#: restrained) to 1e6 (deviations pinned to zero), one point per decade,
#: then refined between the best point's neighbours.
_LOG_WEIGHT2_RANGE = (-6.0, 6.0)
_THETA_NAMES = ("a", "b", "c", "d")
_GAUGE = "zero mean pressure (uniform pressure exerts no force)"


@dataclass(frozen=True, eq=False)
class ShapeModelFit:
    """Shape-model parameters, per-cell deviations and the full unknowns of a system.

    Attributes
    ----------
    x : (n,) ndarray
        Pressures [force / length] and tensions [force] in the system's column
        order, ``B theta + delta``; NaN for unknowns without equations.
        Zero mean pressure when a uniform pressure exerts no force
        (``info["gauge"]`` says which).
    stderr : (n,) ndarray
        Posterior standard errors of ``x`` (NaN when not computed).
    predicted : (n,) ndarray
        The shape model alone, ``B theta``, for every column (in the same
        pressure gauge as ``x``).
    deviations : (n,) ndarray
        ``delta = x - predicted``; NaN for unknowns without equations.
    deviation_stderr : (n,) ndarray
    theta : (4,) ndarray
        ``(a, b, c, d)`` [force/length^3, force/length, force/length, force];
        NaN for components the tractions do not determine.
    theta_covariance : (4, 4) ndarray
        Posterior covariance of ``theta`` (NaN rows and columns where undetermined).
    parameters : dict
        ``{"ka", "a0", "kp", "p0"}``: ``ka = -a/2``, ``a0 = -b/a``,
        ``kp = c/2``, ``p0 = -d/c``; NaN where undetermined.
    parameter_stderr : dict
        First-order standard errors of ``parameters``.
    undetermined : dict
        Parameter name -> why the tractions do not determine it.
    weight : float
        Ridge weight on the column-scaled deviations (dimensionless).
    explained : float
        ``1 - |A B theta - rhs|^2 / |rhs|^2`` over the traction rows (not the
        first-moment rows of a free colony): the share of the traction data
        the shape model alone explains (1: all of it; uncentred, since zero
        force is the null model).
    explained_full : float
        The same for the full fit ``A x``.
    noise : float
        Estimated noise standard deviation of a row [force].
    info : dict
        The keys :func:`tfminfer.inference.solve` returns (``residual``,
        ``rank``, ``condition``, ``stderr``, ``stderr_method``, ``gauge``,
        ``determined``, ``regularization``, ``method``), so that ``(fit.x,
        fit.info)`` can stand in for ``solve``'s result.
    """

    x: np.ndarray
    stderr: np.ndarray
    predicted: np.ndarray
    deviations: np.ndarray
    deviation_stderr: np.ndarray
    theta: np.ndarray
    theta_covariance: np.ndarray
    parameters: dict
    parameter_stderr: dict
    undetermined: dict
    weight: float
    explained: float
    explained_full: float
    noise: float
    info: dict


def _check_inputs(system, weight, uncertainty):
    if not isinstance(system, ForceBalanceSystem):
        raise InputError(f"system must be a tfminfer.inference.ForceBalanceSystem (from "
                         f"grid_system or vertex_system); got {type(system).__name__}")
    if system.tension_model not in TENSION_MODELS:
        raise InputError(f"system.tension_model must be one of {TENSION_MODELS} for a shape "
                         f"model; got {system.tension_model!r}; build the system with "
                         f"tension_model='cell' or 'edge'")
    if system.matrix.shape[0] == 0:
        raise InputError("the system has no equations: no grid element or vertex could be "
                         f"used; diagnostics: {system.diagnostics}")
    if not np.any(system.rhs):
        raise InputError("the system's right-hand side is all zero (no tractions): a shape "
                         "model's scale cannot be fitted to equilibrium data; give tractions, "
                         "or use tfminfer.shape_inference for relative tensions")
    if isinstance(weight, str):
        if weight not in WEIGHT_RULES:
            raise InputError(f"weight must be one of {WEIGHT_RULES} or a number > 0; "
                             f"got {weight!r}")
    elif isinstance(weight, bool) or not isinstance(weight, (int, float, np.floating,
                                                             np.integer)):
        raise InputError(f"weight must be one of {WEIGHT_RULES} or a number > 0; "
                         f"got {type(weight).__name__} {weight!r}")
    elif not (np.isfinite(weight) and weight > 0):
        raise InputError(f"weight must be finite and > 0 (0 leaves the shape parameters "
                         f"undetermined); got {weight!r}")
    if uncertainty not in UNCERTAINTIES:
        raise InputError(f"uncertainty must be one of {UNCERTAINTIES}; got {uncertainty!r}")


def _shape_basis(system):
    """``B``, ``(n, 4)``: each unknown's shape-model value per unit of ``(a, b, c, d)``."""
    net = system.network
    areas, perimeters = cell_areas(net), cell_perimeters(net)
    kind, index = system.column_kind, system.column_index
    basis = np.zeros((kind.size, 4))
    is_p = kind == "pressure"
    basis[is_p, 0] = areas[index[is_p]]
    basis[is_p, 1] = 1.0
    is_t = kind == "tension"
    if system.tension_model == "cell":
        basis[is_t, 2] = perimeters[index[is_t]]
        basis[is_t, 3] = 1.0
    else:
        sides = net.edge_cells[index[is_t]]
        real = sides >= 0  # the outside contributes no tension
        basis[is_t, 2] = np.where(real, perimeters[np.where(real, sides, 0)], 0.0).sum(axis=1)
        basis[is_t, 3] = real.sum(axis=1)
    return basis


def _shape_directions(a, basis, col_norm):
    """Which directions of ``theta`` exert a force, and a basis of them.

    Returns
    -------
    coords : (4, r) ndarray
        ``theta = coords @ phi`` spans the determined directions.
    determined : (4,) bool
        Components of ``theta`` fixed by the data.
    dead : (4,) bool
        Components whose forces cancel outright (e.g. ``b`` without a medium).
    """
    forces = np.asarray(a @ basis)
    norms = np.linalg.norm(forces, axis=0)
    # A column cancels to round-off when its force vanishes although its
    # parts do not: compare with the norm it would have without cancellation.
    reference = np.sqrt((col_norm[:, None] ** 2 * basis**2).sum(axis=0))
    dead = norms <= 1e-10 * np.maximum(reference, 1e-300)
    live = np.flatnonzero(~dead)
    scaled = forces[:, live] / norms[live]
    _, sv, vt = scipy.linalg.svd(scaled, full_matrices=False)
    rank = int(np.sum(sv > 1e-9 * sv.max(initial=0.0)))
    coords = np.zeros((4, rank))
    coords[live] = vt[:rank].T / norms[live, None]
    determined = np.zeros(4, dtype=bool)
    null = vt[rank:]
    determined[live] = np.linalg.norm(null, axis=0) < 1e-6 if null.size else True
    return coords, determined, dead


class _DenseAlgebra:
    """``(F^T F + lam2 I)^-1`` for every ``lam2`` from one eigen-decomposition of ``F^T F``."""

    method = "shape-prior dense"

    def __init__(self, normal):
        mu, self.vectors = scipy.linalg.eigh(normal.toarray())
        self.mu = np.clip(mu, 0.0, None)

    def factor(self, lam2):
        inv_diag = 1.0 / (self.mu + lam2)
        v = self.vectors

        def solve(rhs):
            return v @ (inv_diag[:, None] * (v.T @ rhs))

        return solve, float(np.log(self.mu + lam2).sum()), {
            "trace": float(inv_diag.sum()), "diagonal": (v**2) @ inv_diag}


class _SparseAlgebra:
    """``(F^T F + lam2 I)^-1`` by a sparse LU per ``lam2`` (symmetric ordering, no pivoting)."""

    method = "shape-prior sparse"

    def __init__(self, normal):
        self.normal = normal.tocsc()

    def factor(self, lam2):
        n = self.normal.shape[0]
        matrix = (self.normal + lam2 * sp.identity(n, format="csc")).tocsc()
        # SPD: symmetric ordering without pivoting keeps L unit-diagonal and U's diagonal > 0.
        lu = spla.splu(matrix, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                       options={"SymmetricMode": True})
        return lu.solve, float(np.log(np.abs(lu.U.diagonal())).sum()), {
            "matrix_diagonal": matrix.diagonal()}


@dataclass(frozen=True)
class _Problem:
    """The column-scaled ridge problem in ``(phi, y)``."""

    cr: np.ndarray        # (m, r) forces of the determined shape directions
    f: sp.csr_matrix      # (m, nl) column-scaled matrix of the live unknowns
    rhs: np.ndarray       # (m,)
    p: np.ndarray         # (r, r) cr^T cr
    q: np.ndarray         # (nl, r) f^T cr
    h: np.ndarray         # (r,) cr^T rhs
    fb: np.ndarray        # (nl,) f^T rhs


def _fit_at(problem, algebra, lam2):
    """Posterior mean at one weight, the evidence terms and what the covariance needs."""
    solve, logdet_ny, extra = algebra.factor(lam2)
    r = problem.p.shape[0]
    both = solve(np.column_stack([problem.q, problem.fb]))
    wq, wb = both[:, :r], both[:, r]
    schur = problem.p - problem.q.T @ wq
    schur = 0.5 * (schur + schur.T)
    phi = np.linalg.solve(schur, problem.h - problem.q.T @ wb) if r else np.zeros(0)
    y = wb - wq @ phi
    residual = problem.cr @ phi + problem.f @ y - problem.rhs
    objective = float(residual @ residual + lam2 * (y @ y))
    logdet_s = np.linalg.slogdet(schur)[1] if r else 0.0
    return {"phi": phi, "y": y, "residual": residual, "objective": objective,
            "logdet": logdet_ny + float(logdet_s), "wq": wq, "schur": schur,
            "solve": solve, "extra": extra}


def _score(problem, algebra, lam2, rule):
    """Minus the log evidence, or the GCV function, at ``weight^2 = lam2``."""
    fit = _fit_at(problem, algebra, lam2)
    m, r = problem.cr.shape
    nl = problem.f.shape[1]
    floor = 1e-30 * float(problem.rhs @ problem.rhs)
    if rule == "evidence":
        return (-0.5 * nl * np.log(lam2) + 0.5 * (m - r) * np.log(fit["objective"] + floor)
                + 0.5 * fit["logdet"])
    wq = fit["wq"]
    # tr(hat) = nl + r - lam2 tr(K^-1_yy), K^-1_yy = Ny^-1 + Ny^-1 Q S^-1 Q^T Ny^-1 (Woodbury).
    inner = np.trace(np.linalg.solve(fit["schur"], wq.T @ wq)) if r else 0.0
    dof = nl + r - lam2 * (fit["extra"]["trace"] + inner)
    rss = float(fit["residual"] @ fit["residual"])
    return m * (rss + floor) / max(m - dof, 1e-12) ** 2


def _choose_weight(problem, algebra, rule):
    """Weight minimising the rule's score over a decade grid, refined between neighbours."""
    lo, hi = _LOG_WEIGHT2_RANGE
    grid = np.linspace(lo, hi, int(hi - lo) + 1)
    scores = np.array([_score(problem, algebra, 10.0**g, rule) for g in grid])
    best = int(np.argmin(scores))
    left, right = grid[max(best - 1, 0)], grid[min(best + 1, grid.size - 1)]
    refined = scipy.optimize.minimize_scalar(
        lambda g: _score(problem, algebra, 10.0**g, rule), bounds=(left, right),
        method="bounded", options={"xatol": 0.01})
    log_w2 = float(refined.x) if refined.fun <= scores[best] else float(grid[best])
    # At a bound the data favour an even more extreme weight: deviations
    # pinned to zero (upper) or left wholly to the tractions (lower).
    at_bound = bool(min(log_w2 - lo, hi - log_w2) < 0.05)
    info = {"rule": rule, "weights": np.sqrt(10.0**grid).tolist(), "scores": scores.tolist(),
            "at_bound": at_bound}
    return float(np.sqrt(10.0**log_w2)), info


def _inverse_diagonal(fit, n, exact):
    """Diagonal of ``(F^T F + lam2 I)^-1``: exact, or ``1 / diag`` (a lower bound)."""
    extra = fit["extra"]
    if "diagonal" in extra:
        return extra["diagonal"]
    if not exact:
        return 1.0 / extra["matrix_diagonal"]
    out = np.empty(n)
    chunk = 256
    for start in range(0, n, chunk):
        cols = np.arange(start, min(start + chunk, n))
        unit = np.zeros((n, cols.size))
        unit[cols, np.arange(cols.size)] = 1.0
        out[cols] = fit["solve"](unit)[cols, np.arange(cols.size)]
    return out


#: Each physical parameter: the components of theta it needs (a divisor
#: first for the ratios), its value and gradient with respect to theta = (a, b, c, d).
_LAWS = {
    "ka": ((0,), lambda a, b, c, d: (-0.5 * a, [-0.5, 0, 0, 0])),
    "a0": ((0, 1), lambda a, b, c, d: (-b / a, [b / a**2, -1 / a, 0, 0])),
    "kp": ((2,), lambda a, b, c, d: (0.5 * c, [0, 0, 0.5, 0])),
    "p0": ((2, 3), lambda a, b, c, d: (-d / c, [0, 0, d / c**2, -1 / c])),
}
_RATIOS = ("a0", "p0")


def _delta_method(theta, cov, determined):
    """Physical parameters from ``theta`` and their first-order standard errors."""
    values, errors = {}, {}
    for name, (needs, law) in _LAWS.items():
        if not determined[list(needs)].all() or (name in _RATIOS and theta[needs[0]] == 0):
            values[name] = errors[name] = np.nan
            continue
        value, grad = law(*np.nan_to_num(theta))
        g = np.asarray(grad, dtype=float)
        values[name] = float(value)
        errors[name] = float(np.sqrt(max(g @ cov @ g, 0.0)))
    return values, errors


def _reasons(determined, dead, theta):
    """Why each undetermined physical parameter is undetermined."""
    reasons = {}
    if dead[1]:
        reasons["a0"] = ("a uniform pressure exerts no force on the substrate and no medium "
                         "boundary fixes the pressure constant, so b = 2 ka a0 and hence a0 are "
                         "not determined by tractions (pressures are reported with zero mean)")
    for name, (used, _) in _LAWS.items():
        missing = [_THETA_NAMES[k] for k in used if not determined[k]]
        if name in reasons:
            continue
        if missing:
            reasons[name] = (f"it depends on {', '.join(missing)}, whose forces on the substrate "
                             "vanish or are confounded with the other shape parameters (e.g. "
                             "cells all of one area or one perimeter)")
        elif name in _RATIOS and theta[used[0]] == 0:
            reasons[name] = f"{_THETA_NAMES[used[0]]} = 0 makes it undefined"
    return reasons


def fit_shape_model(system: ForceBalanceSystem, *, weight="evidence",
                    uncertainty="auto") -> ShapeModelFit:
    """Fit the vertex-model shape law and per-cell deviations to a force-balance system.

    See the module docstring for the model ``x = B theta + delta``, the prior
    and the gauge.

    Parameters
    ----------
    system : ForceBalanceSystem
        From :func:`~tfminfer.inference.grid_system` or
        :func:`~tfminfer.inference.vertex_system` with tractions, in either
        tension model.
    weight : {"evidence", "gcv"} or float
        Ridge weight on the column-scaled deviations (dimensionless, > 0:
        row noise over a deviation's typical force), or the rule choosing it:
        maximum evidence (marginal likelihood; default) or generalised
        cross-validation (dense systems only, up to :data:`DENSE_LIMIT`
        unknowns). Large weights pin the deviations to zero (the shape model
        alone), small ones leave them to the tractions.
    uncertainty : {"auto", "exact", "diagonal", "none"}
        Standard errors of ``x`` and the deviations: exact from the posterior
        covariance (the default up to :data:`DENSE_LIMIT` unknowns; above it
        by one sparse solve per unknown, slow), approximate from the diagonal
        of the normal matrix (default above :data:`DENSE_LIMIT`), or none.
        The shape parameters' errors are always exact.

    Returns
    -------
    ShapeModelFit

    Examples
    --------
    For a network and a traction field::

        from tfminfer import inference, shape_prior

        fit = shape_prior.fit_shape_model(inference.grid_system(network, field))
        fit.parameters["kp"], fit.parameter_stderr["kp"], fit.explained
    """
    _check_inputs(system, weight, uncertainty)
    a, rhs = system.matrix.tocsr(), np.asarray(system.rhs, dtype=float)
    m, n = a.shape
    col_norm = np.sqrt(np.asarray(a.multiply(a).sum(axis=0)).ravel())
    live = col_norm > 1e-12 * col_norm.max(initial=0.0)
    is_p = system.column_kind == "pressure"
    scale = np.ones(n)
    for kind in (is_p, ~is_p):
        if (kind & live).any():
            scale[kind] = np.sqrt(np.mean(col_norm[kind & live] ** 2))
    cols = np.flatnonzero(live)
    nl = cols.size
    f = (a[:, cols] @ sp.diags(1.0 / scale[cols])).tocsr()
    basis = _shape_basis(system)
    coords, theta_ok, dead = _shape_directions(a, basis, col_norm)
    r = coords.shape[1]
    cr = np.asarray(a @ (basis @ coords))
    problem = _Problem(cr=cr, f=f, rhs=rhs, p=cr.T @ cr, q=np.asarray(f.T @ cr),
                       h=cr.T @ rhs, fb=np.asarray(f.T @ rhs))
    normal = (f.T @ f).tocsr()
    dense = nl <= DENSE_LIMIT
    algebra = _DenseAlgebra(normal) if dense else _SparseAlgebra(normal)
    if isinstance(weight, str):
        if weight == "gcv" and not dense:
            raise InputError(f"weight='gcv' needs a dense decomposition; {nl} unknowns is more "
                             f"than {DENSE_LIMIT}; use weight='evidence' or a number")
        lam, reg = _choose_weight(problem, algebra, weight)
    else:
        lam, reg = float(weight), {"rule": "fixed"}
    reg.update({"weight": lam, "prior": "shape"})
    fit = _fit_at(problem, algebra, lam**2)
    phi, y = fit["phi"], fit["y"]
    sigma2 = fit["objective"] / (m - r) if m > r else np.nan

    # Unknowns, shape model and deviations; the pressure gauge when b exerts no force.
    theta = coords @ phi
    predicted = basis @ theta
    delta = np.zeros(n)
    delta[cols] = y / scale[cols]
    live_p = live & is_p
    shape_dirs = basis @ coords  # (n, r): each unknown per unit of phi
    if dead[1]:
        gauge = _GAUGE
        predicted[is_p] -= predicted[live_p].mean()
        delta[is_p] -= delta[live_p].mean()
        shape_dirs[is_p] -= shape_dirs[live_p].mean(axis=0)
    elif system.medium.any():
        gauge = "medium pressure 0 at the tissue edge"
    else:
        gauge = "none needed"
    x = np.where(live, predicted + delta, np.nan)
    deviations = np.where(live, delta, np.nan)

    # Posterior covariance sigma^2 K^-1 by blocks: phi-phi is the Schur complement's
    # inverse; y-y adds Ny^-1 (its diagonal only) to a rank-r term.
    schur_inv = np.linalg.inv(fit["schur"]) if r else np.zeros((0, 0))
    theta_cov = np.full((4, 4), np.nan)
    cov = sigma2 * coords @ schur_inv @ coords.T
    theta_cov[np.ix_(theta_ok, theta_ok)] = cov[np.ix_(theta_ok, theta_ok)]
    stderr = np.full(n, np.nan)
    dev_stderr = np.full(n, np.nan)
    method_used = "none"
    if uncertainty != "none":
        exact = uncertainty == "exact" or (uncertainty == "auto" and dense)
        diag_ny = np.array(_inverse_diagonal(fit, nl, exact), dtype=float)
        if dead[1] and (exact or dense):
            # The uniform scaled pressure is an eigenvector of Ny (eigenvalue lam^2) that
            # the gauge removes.
            diag_ny[is_p[cols]] -= 1.0 / (live_p.sum() * lam**2)
        wq = fit["wq"]
        w = scale[cols]
        h = shape_dirs[cols] - wq / w[:, None]
        var_x = np.einsum("ij,jk,ik->i", h, schur_inv, h) + diag_ny / w**2
        var_d = (np.einsum("ij,jk,ik->i", wq, schur_inv, wq) + diag_ny) / w**2
        stderr[cols] = np.sqrt(np.clip(sigma2 * var_x, 0, None))
        dev_stderr[cols] = np.sqrt(np.clip(sigma2 * var_d, 0, None))
        method_used = "exact" if exact or dense else "diagonal"

    parameters, parameter_stderr = _delta_method(np.where(theta_ok, theta, np.nan),
                                                 np.nan_to_num(theta_cov), theta_ok)
    residual = a @ np.nan_to_num(x) - rhs
    traction_rows = system.row_index >= 0
    total = float(rhs[traction_rows] @ rhs[traction_rows])
    shape_residual = (cr @ phi - rhs)[traction_rows]
    explained = 1.0 - float(shape_residual @ shape_residual) / total
    explained_full = 1.0 - float(residual[traction_rows] @ residual[traction_rows]) / total

    rank, condition = None, np.nan
    if dense:
        mu = algebra.mu
        rank = int(np.sum(mu > mu.max(initial=0.0) * (max(m, nl) * np.finfo(float).eps) ** 2))
        k = np.block([[problem.p, problem.q.T], [problem.q, normal.toarray()
                                                  + lam**2 * np.eye(nl)]])
        ev = scipy.linalg.eigvalsh(k)
        condition = float(np.sqrt(ev.max() / ev.min())) if ev.min() > 0 else np.inf
    info = {"residual": residual, "rank": rank, "condition": condition, "stderr": stderr,
            "stderr_method": method_used, "gauge": gauge, "determined": live,
            # The fitted law carries every determined unknown from the data; how far the
            # prior shrinks the deviations is in deviation_stderr, not here.
            "resolution": live.astype(float),
            "regularization": reg, "method": algebra.method}
    return ShapeModelFit(
        x=x, stderr=stderr, predicted=predicted, deviations=deviations,
        deviation_stderr=dev_stderr, theta=np.where(theta_ok, theta, np.nan),
        theta_covariance=theta_cov, parameters=parameters, parameter_stderr=parameter_stderr,
        undetermined=_reasons(theta_ok, dead, theta), weight=lam, explained=explained,
        explained_full=explained_full, noise=float(np.sqrt(sigma2)), info=info)
