"""Junctions to a fraction of a pixel: the network fitted to its traced membranes.

Used by :func:`tfminfer.extract.extract_network` (``subpixel=True``,
``docs/extract.md``, "Sub-pixel junctions"). Everything here is in pixel units.

A junction found on the pixel-corner lattice sits at the corner of the pixel that
holds the true junction, up to 0.71 px away (more after vertex merging), while
the traced boundary of every edge (the crack midpoints between its two vertices)
lies within half a pixel of its membrane. Extraction draws each edge as the chord
(or arc) between its two vertices, so the vertices are moved to where those
chords fit the traced points best: all at once, minimising

    sum over edges, sum over their points  dist(point, chord(a, b))**2

over the positions of the junctions (Gauss-Newton on the exact distances, sparse
normal equations; each vertex is pulled by the lines of all its edges, and a
short edge, whose own points say little, is held by its long neighbours). The
points within ``RAMP`` px of either end count in proportion to their distance
from it: there the digital corner (and, in segmented images, the blob of the
junction) bends the boundary. Where
the membranes are curved (arcs fitted through the pixel corners that pass
``tfminfer._arc_fit``'s criterion), the points are first moved onto their chord by
the arc's offset, so that curved membranes do not pull their junctions sideways.
With points on the membranes' intensity ridges (``arcs_from_points``, used when arcs are
fitted from a membrane image) every edge is instead the arc through its two ends that fits
its points best, and arcs and junctions are fitted together: one more unknown per edge,
eliminated edge by edge before the junctions' system is solved (on exact arc points of an
Evolver foam, 0.05 px RMS against 0.38 px for chords).

Only junctions move: degree-2 vertices added on outline stretches stay. A vertex
on the border of an open image moves along its image side only; an image corner
stays. A vertex keeps its corner where its edges' lines leave it ill-determined
(their information matrix's eigenvalues further apart than ``1 / MIN_CONDITION``,
normals within about 25 degrees of parallel, or less than ``MIN_INFORMATION``
points' worth of pull), where it would move more than ``MAX_SHIFT``, or where a
cell with it would not be a simple, positively oriented polygon; the fit is then
redone without it.

The normal equations of a large network are solved by conjugate gradients preconditioned
with exact factors of tiles of junctions (``_solve_normal``): their cost grows with the
number of junctions, where a sparse factor of the whole network grows as its 1.5th power.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.sparse.linalg import LinearOperator, cg, splu, spsolve
from threadpoolctl import threadpool_limits

from tfminfer._arc_fit import accept_arcs
from tfminfer._cell_polygons import _invalid_cells
from tfminfer.arcs import fit_arcs
from tfminfer.network import minimum_image

#: Points nearer than this to an end of their edge count less, in proportion to their
#: distance to it [px]: there the digital corner (and a segmentation's blob at the
#: junction) bends the boundary.
RAMP = 3.0
#: Smallest ratio of the eigenvalues of a junction's 2 x 2 information matrix (two lines
#: at angle phi give (1 - cos phi) / (1 + cos phi): 0.05 at 25 degrees).
MIN_CONDITION = 0.05
#: Least information (points at full leverage) a junction's lines must give it.
MIN_INFORMATION = 2.0
#: A junction moves at most this far from its pixel corner [px]; farther, it stays there.
MAX_SHIFT = 2.5
# Gauss-Newton steps per fit (the chords' directions are the nonlinearity: from the
# pixel corners three steps converge to rounding on label images).
_STEPS = 3
# Refits after dropping vertices (too far, invalid cells) before every vertex is kept.
_MAX_REFITS = 10
# Points whose work arrays are held at once (~200 bytes each).
_CHUNK = 1 << 16
# Systems up to this many unknowns are factorised whole; larger ones go to conjugate
# gradients preconditioned by tiles of _TILE_SPAN x _TILE_LENGTH vertex spacings
# (``_solve_normal``): 4 x 60 gave the least fill for 32-35 iterations on 2048^2-8192^2
# frames (6-12 x 40-150 took as many).
_DIRECT = 2000
_TILE_SPAN = 4.0
_TILE_LENGTH = 60.0
# Relative residual the conjugate gradients stop at, and their most iterations.
_RTOL = 1e-12
_MAX_CG = 1000
# Gauss-Newton steps of the joint fit of junctions and arcs: from chords through the pixel
# corners, and continuing a fit after junctions were dropped.
_ARC_STEPS = 4
_ARC_REFIT_STEPS = 2
# Relative residual of the conjugate gradients in the joint fit's steps before its last.
_EARLY_RTOL = 1e-6
#: The joint fit's prior on the arcs: pencil parameters (~ curvatures) of standard deviation
#: one over the mean cell diameter ``d`` against ridge points of this RMS error [px] (measured
#: 0.05-0.06 px on the Evolver foams' images), i.e. a weight ``(RIDGE_NOISE d)^2`` [px^4] on
#: ``w^2``. It steadies the arcs of short edges, whose few points pin their curvature poorly:
#: through images at 20 px per cell median tension r 0.856 -> 0.876 on the foams, at 40 and
#: 80 px per cell unchanged.
RIDGE_NOISE = 0.05


def refine_junctions(pos, ends, points, owner, movable, polygons, *, shape, periodic, gap=0.0,
                     arcs_from_points=False):
    """Sub-pixel positions of the junctions, the shifts applied and which moved.

    Parameters
    ----------
    pos : (V, 2) ndarray
        The vertices on their pixel corners ``(x, y)`` [px], wrapped into the
        box if ``periodic``.
    ends : (E, 2, 3) ndarray
        Per edge, its first and last end along its traced points: (vertex id,
        x, y) [px] in the frame of the points (unwrapped, continuous with them).
    points : (P, 2) ndarray
        The traced points of every edge [px]; ``owner (P,)`` their edge.
    owner : (P,) ndarray of int
    movable : (V,) ndarray of bool
        The junctions (vertices that may move).
    polygons : tuple of ndarray
        The cells' CSR ``(offsets, corners)``, for the validation.
    shape : (int, int)
        ``(ny, nx)`` of the image.
    periodic : bool
    gap : float
        Points nearer than this to an end of their edge are left out, and the
        ``RAMP`` of the down-weighting starts there [px]: where the points lie on
        image ridges, the ridges of the other edges bend them near a junction.
    arcs_from_points : bool
        Fit every edge as the circular arc through its ends that fits its points
        best, jointly with the junctions (``_fit``), for points that locate their
        membrane well (ridge points, ``tfminfer._ridge``); otherwise the arcs through
        the pixel corners that pass ``tfminfer._arc_fit.accept_arcs`` are fixed first
        and the junctions fitted to the points moved onto their chords.

    Returns
    -------
    new : (V, 2) ndarray
        The vertices [px], wrapped into the box if ``periodic``.
    shifts : (V, 2) ndarray
        ``new - pos`` before wrapping [px]; zero where a vertex kept its corner.
    moved : (V,) ndarray of bool
    """
    ny, nx = shape
    box_px = np.array([nx, ny], dtype=float) if periodic else None
    vid = ends[:, :, 0].astype(np.int64)
    at = ends[:, :, 1:].copy()
    pts, own = points, owner
    directions = _directions(pos, movable, None if periodic else (nx, ny))
    free = directions.any(axis=2).any(axis=1)
    free &= _well_determined(at, vid, pts, own, free, directions, pos.shape[0])
    offsets, corners = polygons
    cell_of = np.repeat(np.arange(offsets.size - 1), np.diff(offsets))
    # The arcs through the pixel corners (the criterion of tfminfer._arc_fit is made for
    # them); chords fitted to curved membranes would pull their ends towards the bulge.
    if not arcs_from_points:
        kappa, _ = accept_arcs(fit_arcs(at[:, 0], at[:, 1], pts, own))
        if kappa.any():
            pts = _onto_chords(pts, own, at, kappa)
    start = None
    prior = 0.0
    if arcs_from_points:
        prior = (RIDGE_NOISE * _mean_diameter(pos, offsets, corners, cell_of, box_px)) ** 2
    for _ in range(_MAX_REFITS):
        if arcs_from_points:
            shifts, pencil = _fit(at, vid, pts, own, free, directions, gap, pos, arcs=True,
                                  start=start, prior=prior)
            # A refit after dropping junctions continues from this fit (the dropped ones
            # back at their corners).
            start = (shifts, pencil)
        else:
            shifts = _fit(at, vid, pts, own, free, directions, gap, pos)
        far = np.hypot(shifts[:, 0], shifts[:, 1]) > MAX_SHIFT
        new = pos + shifts
        if box_px is not None:
            new = np.mod(new, box_px)
        bad = _invalid_cells(new, offsets, corners, box_px)
        drop = far.copy()
        drop[corners[np.isin(cell_of, bad)]] = True
        drop &= free
        if not drop.any():
            return new, shifts, free & (shifts != 0).any(axis=1)
        free &= ~drop
        if start is not None:
            start = (np.where(free[:, None], start[0], 0.0), start[1])
    zero = np.zeros(pos.shape)
    return pos.copy(), zero, np.zeros(pos.shape[0], dtype=bool)


def _mean_diameter(pos, offsets, corners, cell_of, box_px):
    """``sqrt(4 A / pi)`` of the cells' mean polygon area ``A`` [px] (1 without cells);
    corners relative to their cell's first, by minimum image in a periodic box."""
    if corners.size == 0:
        return 1.0
    rel = minimum_image(pos[corners] - pos[corners[offsets[:-1]][cell_of]], box_px)
    xs, ys = rel[:, 0], rel[:, 1]
    after = np.arange(1, corners.size + 1)
    after[offsets[1:] - 1] = offsets[:-1]
    areas = 0.5 * np.abs(np.bincount(cell_of, weights=xs * ys[after] - xs[after] * ys))
    return float(np.sqrt(4 * np.mean(areas) / np.pi))


def _directions(pos, movable, size):
    """The directions each vertex may move in, ``(V, 2 slots, 2)``; zero rows: none.

    Off the border both axes; on an image side (``size = (nx, ny)``) along it; an
    image corner and the vertices not ``movable`` none.
    """
    out = np.zeros((pos.shape[0], 2, 2))
    out[:, 0, 0] = out[:, 1, 1] = 1.0
    if size is not None:
        nx, ny = size
        on_x = np.isin(pos[:, 0], (0.0, float(nx)))  # left or right side: along y
        on_y = np.isin(pos[:, 1], (0.0, float(ny)))
        out[on_x, 0] = (0.0, 1.0)
        out[on_x | on_y, 1] = 0.0
        out[on_x & on_y] = 0.0
    out[~movable] = 0.0
    return out


def _gradients(at, vid, pts, own, shifts):
    """Signed distances of the points to their chords and their gradients in both ends.

    Returns ``r (P,)``, ``ga (P, 2)`` and ``gb (P, 2)`` (d r / d first end, last end).
    """
    a = at[own, 0] + shifts[vid[own, 0]]
    b = at[own, 1] + shifts[vid[own, 1]]
    d = b - a
    q = pts - a
    length = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)
    r = (d[:, 0] * q[:, 1] - d[:, 1] * q[:, 0]) / length
    normal = np.column_stack([-d[:, 1], d[:, 0]]) / length[:, None]
    gb = np.column_stack([q[:, 1], -q[:, 0]]) / length[:, None] - (r / length**2)[:, None] * d
    ga = -gb - normal
    return r, ga, gb


def _point_chunks(own):
    """Slices of the points, ``_CHUNK`` or more each, that end where an edge's points end.

    ``own`` is non-decreasing: each edge's sums then run in one chunk, in the same order
    as over all points at once, so the results are the same to the bit.
    """
    n_p = own.size
    cuts = [0]
    while cuts[-1] < n_p:
        lo = cuts[-1] + _CHUNK
        cuts.append(n_p if lo >= n_p else int(np.searchsorted(own, own[lo - 1], side="right")))
    return [slice(a, b) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]


def _well_determined(at, vid, pts, own, free, directions, n_v):
    """Free vertices whose edges' lines pin them (``MIN_CONDITION``, ``MIN_INFORMATION``)."""
    info = np.zeros((n_v, 2, 2))
    zero = np.zeros((n_v, 2))
    for part in _point_chunks(own):
        _, ga, gb = _gradients(at, vid, pts[part], own[part], zero)
        for end, g in ((0, ga), (1, gb)):
            np.add.at(info, vid[own[part], end], g[:, :, None] * g[:, None, :])
    # Information along each vertex's own directions (one for a border vertex).
    proj = np.einsum("vki,vij,vlj->vkl", directions, info, directions)
    trace = np.trace(info, axis1=1, axis2=2)
    ptrace = np.trace(proj, axis1=1, axis2=2)
    det = proj[:, 0, 0] * proj[:, 1, 1] - proj[:, 0, 1] ** 2
    root = np.sqrt(np.maximum(ptrace**2 - 4 * det, 0.0))
    lam_min, lam_max = 0.5 * (ptrace - root), 0.5 * (ptrace + root)
    two = directions[:, 1].any(axis=1)
    ok = np.where(two, lam_min >= MIN_CONDITION * lam_max,
                  ptrace >= MIN_CONDITION * trace)
    return free & ok & (ptrace >= MIN_INFORMATION)


def _fit(at, vid, pts, own, free, directions, gap, pos, *, arcs=False, start=None, prior=0.0):
    """Gauss-Newton shifts ``(V, 2)`` of the ``free`` vertices along their directions
    (``pos (V, 2)`` [px] orders the unknowns into tiles for the solver).

    With ``arcs`` every edge is the circular arc through its two ends that fits its
    points best, fitted together with the junctions: its pencil parameter (``w`` of
    :func:`tfminfer.arcs.fit_arcs`) is one more unknown per edge, eliminated edge by
    edge (Schur complement) before the junctions' system is solved. Fitting the arcs
    through fixed ends and the ends to fixed arcs in turn stalls: an arc through a
    misplaced end absorbs the error as curvature (0.39 -> 0.27 px RMS on exact arc
    points, against 0.05 px jointly). ``prior`` [px^4]: the weight of ``w^2`` added to the
    squared distances (``RIDGE_NOISE``). Returns the shifts and, with ``arcs``, the pencils
    ``(E,)``; ``start``: the shifts and pencils of an earlier fit to continue from."""
    n_v = free.size
    rho = np.minimum(np.hypot(*(pts - at[own, 0]).T), np.hypot(*(pts - at[own, 1]).T))
    root_w = np.sqrt(np.clip((rho - gap) / RAMP, 0.0, 1.0))
    dirs = directions * free[:, None, None]
    col = np.full((n_v, 2), -1, dtype=np.int64)
    has = dirs.any(axis=2)
    col[has] = np.arange(int(has.sum()))
    n_u = int(has.sum())
    n_e = at.shape[0]
    shifts = np.zeros((n_v, 2)) if start is None else start[0].copy()
    pencil = (np.zeros(n_e) if start is None else start[1].copy()) if arcs else None
    if n_u == 0:
        return (shifts, pencil) if arcs else shifts
    cols = np.stack([col[vid[:, end], k] for end in (0, 1) for k in (0, 1)], axis=1)
    order, tiles = _tile_order(pos, col)
    chunks = None if arcs else _point_chunks(own)
    size = 5 if arcs else 4
    steps = _STEPS if not arcs else _ARC_STEPS if start is None else _ARC_REFIT_STEPS
    for step_no in range(steps):
        block = np.zeros((n_e, size, size))
        grad = np.zeros((n_e, size))
        if arcs:
            _accumulate_arcs(block, grad, at, vid, pts, own, shifts, root_w, dirs, pencil)
        else:
            # In chunks of points: the per-point work arrays of a 8192^2 frame (~4e6
            # points) whole took ~1.4 GB.
            for part in chunks:
                _accumulate(block, grad, at, vid, pts[part], own[part], shifts, root_w[part],
                            dirs)
        if arcs:
            # The arc's row eliminated: what is left is the junctions' system of the arcs
            # that fit best for every position of the ends.
            block[:, 4, 4] += prior
            grad[:, 4] += prior * pencil  # the prior's pull towards the chord, w = 0
            pp = block[:, 4, 4]
            has_arc = pp > 1e-12 * np.maximum(block[:, :4, :4].trace(axis1=1, axis2=2), 1.0)
            inv = np.divide(1.0, pp, out=np.zeros(n_e), where=has_arc)
            coupling = block[:, :4, 4]
            red_block = block[:, :4, :4] - inv[:, None, None] * coupling[:, :, None] \
                * coupling[:, None, :]
            red_grad = grad[:, :4] - (inv * grad[:, 4])[:, None] * coupling
        else:
            red_block, red_grad = block, grad
        ii = np.repeat(cols, 4, axis=1).ravel()
        jj = np.tile(cols, (1, 4)).ravel()
        use = (ii >= 0) & (jj >= 0)
        normal = sp.csc_matrix((red_block.ravel()[use], (ii[use], jj[use])), shape=(n_u, n_u))
        rhs = np.zeros(n_u)
        ok = cols >= 0
        np.add.at(rhs, cols[ok], -red_grad[ok])
        scale = max(float(normal.diagonal().max()), 1.0)
        # The joint fit's steps before its last need no more than a few digits.
        rtol = _EARLY_RTOL if arcs and step_no < steps - 1 else _RTOL
        step = _solve_normal(normal + sp.identity(n_u, format="csc") * (1e-9 * scale), rhs,
                             order, tiles, rtol=rtol)
        for k in (0, 1):
            sel = col[:, k] >= 0
            shifts[sel] += step[col[sel, k], None] * dirs[sel, k]
        if arcs:
            ends_step = np.where(cols >= 0, step[np.maximum(cols, 0)], 0.0)
            pencil -= inv * (grad[:, 4] + np.einsum("ei,ei->e", coupling, ends_step))
            # A junction still beyond MAX_SHIFT after the first step (which may overshoot
            # from the corners) keeps its corner from here on, so that the fit need not be
            # redone for it: the refits cascaded, 5 of them for 2 500 cells.
            far = (np.hypot(shifts[:, 0], shifts[:, 1]) > MAX_SHIFT) & (step_no > 0)
            shifts[far] = 0.0
            dirs[far] = 0.0
    return (shifts, pencil) if arcs else shifts


def _tile_order(pos, col):
    """The unknowns ``col (V, 2)`` (-1: none) of the vertices at ``pos (V, 2)`` [px] in tile
    order, ``(U,)``, and the tile of each, ``(U,)`` (non-decreasing).

    Tiles are ``_TILE_SPAN`` vertex spacings across y and ``_TILE_LENGTH`` along x
    (about 2.5 by 37 cells, ~450 unknowns); within a tile, raster order.
    """
    u = np.concatenate([col[:, 0], col[:, 1]])
    xy = np.concatenate([pos, pos])[u >= 0]
    u = u[u >= 0]
    if u.size == 0:
        return u, u
    lo = xy.min(axis=0)
    spacing = np.sqrt(max(np.prod(xy.max(axis=0) - lo), 1.0) / u.size * 2.0)
    band = np.floor((xy[:, 1] - lo[1]) / (_TILE_SPAN * spacing)).astype(np.int64)
    run = np.floor((xy[:, 0] - lo[0]) / (_TILE_LENGTH * spacing)).astype(np.int64)
    tile = band * (run.max() + 1) + run
    rank = np.lexsort((xy[:, 0], xy[:, 1], tile))
    return u[rank], tile[rank]


def _solve_normal(normal, rhs, order, tiles, *, rtol=_RTOL):
    """The solution ``(U,)`` of the fit's normal equations ``normal (U, U)`` (CSC, SPD).

    Up to ``_DIRECT`` unknowns by a sparse LU; above, by conjugate gradients to a relative
    residual of ``rtol``, preconditioned by the exact factors of the diagonal blocks of
    tiles of junctions (``order`` and ``tiles`` from :func:`_tile_order`). A factor of the
    whole planar coupling fills as ``U log U`` and takes ``U^1.5`` work (CPU s per solve:
    0.10, 0.66 and 4.7 at 20 000, 79 000 and 316 000 unknowns, the 2048^2 to 8192^2
    frames); the tiles hold the soft modes, which reach a few cells, so the iterations
    stay at 30-35 at all three sizes and the cost grows with the unknowns (0.13, 0.50 and
    2.2 s). The shifts agree with the whole factor's to ~1e-8 px, as its own orderings
    do with each other. Should the iterations not converge, the whole factor gives the
    same solution.
    """
    n = rhs.size
    if n <= _DIRECT:
        return np.atleast_1d(spsolve(normal, rhs))
    tiled = normal.tocsr()[order][:, order].tocoo()
    inside = tiles[tiled.row] == tiles[tiled.col]
    blocks = sp.csc_matrix((tiled.data[inside], (tiled.row[inside], tiled.col[inside])),
                           shape=(n, n))
    tiled = tiled.tocsr()
    with threadpool_limits(limits=1, user_api="blas"):
        # One LU of the block-diagonal matrix: a factor per tile, no fill between them.
        lu = splu(blocks)
        y, info = cg(tiled, rhs[order], rtol=rtol, atol=0.0, maxiter=_MAX_CG,
                     M=LinearOperator(tiled.shape, lu.solve))
    if info != 0:
        return np.atleast_1d(spsolve(normal, rhs))
    x = np.empty(n)
    x[order] = y
    return x


def _accumulate(block, grad, at, vid, pts, own, shifts, root_w, dirs):
    """Add the points' terms to the normal blocks ``(E, 4, 4)`` and gradients ``(E, 4)``
    of their edges (``own`` the edges of ``pts``, a run of whole edges)."""
    r, ga, gb = _gradients(at, vid, pts, own, shifts)
    r, ga, gb = r * root_w, ga * root_w[:, None], gb * root_w[:, None]
    # Per point the Jacobian entries of the four unknown slots (two per end).
    jac = np.stack([np.einsum("pi,pi->p", g, dirs[vid[own, end], k])
                    for end, g in ((0, ga), (1, gb)) for k in (0, 1)], axis=1)
    # Over the chunk's own edges only: all edges per chunk made the assembly quadratic.
    lo, hi = int(own.min()), int(own.max()) + 1
    local = own - lo
    for i in range(4):
        for j in range(i, 4):
            sums = np.bincount(local, weights=jac[:, i] * jac[:, j], minlength=hi - lo)
            block[lo:hi, i, j] += sums
            if j != i:
                block[lo:hi, j, i] += sums
    for i in range(4):
        grad[lo:hi, i] += np.bincount(local, weights=jac[:, i] * r, minlength=hi - lo)


@njit(cache=True, nogil=True)
def _accumulate_arcs(block, grad, at, vid, pts, own, shifts, root_w, dirs,
                     pencil):  # pragma: no cover
    """Add every point's terms to the normal blocks ``(E, 5, 5)`` and gradients ``(E, 5)``
    of its edge's arc: unknowns the two slots of each end (``dirs``), then the pencil.

    Per point, the signed distance ``r`` to the arc ``w`` through the ends ``a, b`` (that of
    ``tfminfer.arcs._distances`` in the chord frame ``u, v, hh``) and its derivatives by the
    chain rule: moving ``b`` moves the midpoint by half, turns the chord's unit vector ``t``
    by ``n n^T / L`` and its left normal ``n`` by ``-t n^T / L`` and lengthens the half
    chord by ``t / 2``; for ``a`` the turns change sign. Compiled: the same in numpy (the
    tests' reference) took 1.3 of the 4.8 s of extracting 10 000 cells from their image.
    """
    jac = np.empty(5)
    for p in range(pts.shape[0]):
        e = own[p]
        ia, ib = vid[e, 0], vid[e, 1]
        ax, ay = at[e, 0, 0] + shifts[ia, 0], at[e, 0, 1] + shifts[ia, 1]
        bx, by = at[e, 1, 0] + shifts[ib, 0], at[e, 1, 1] + shifts[ib, 1]
        dx, dy = bx - ax, by - ay
        length = max(np.sqrt(dx * dx + dy * dy), 1e-12)
        tx, ty = dx / length, dy / length
        nx, ny = -ty, tx
        qx, qy = pts[p, 0] - 0.5 * (ax + bx), pts[p, 1] - 0.5 * (ay + by)
        u = qx * tx + qy * ty
        v = qx * nx + qy * ny
        hh = 0.25 * length * length
        w = pencil[e]
        r1 = max(np.sqrt(w * w * u * u + (w * v - 1.0) ** 2), 1e-300)
        r2 = np.sqrt(w * w * hh + 1.0)
        g = r1 + r2
        r = (w * (u * u + v * v - hh) - 2.0 * v) / g
        du = (2.0 * w * u - r * w * w * u / r1) / g
        dv = (2.0 * w * v - 2.0 - r * w * (w * v - 1.0) / r1) / g
        dhh = (-w - r * w * w / (2.0 * r2)) / g
        dw = (u * u + v * v - hh - r * ((w * u * u + (w * v - 1.0) * v) / r1
                                        + w * hh / r2)) / g
        turn = (du * v - dv * u) / length
        along_b = -0.5 * du + 0.5 * length * dhh
        along_a = -0.5 * du - 0.5 * length * dhh
        gbx = along_b * tx - 0.5 * dv * nx + turn * nx
        gby = along_b * ty - 0.5 * dv * ny + turn * ny
        gax = along_a * tx - 0.5 * dv * nx - turn * nx
        gay = along_a * ty - 0.5 * dv * ny - turn * ny
        sw = root_w[p]
        jac[0] = sw * (gax * dirs[ia, 0, 0] + gay * dirs[ia, 0, 1])
        jac[1] = sw * (gax * dirs[ia, 1, 0] + gay * dirs[ia, 1, 1])
        jac[2] = sw * (gbx * dirs[ib, 0, 0] + gby * dirs[ib, 0, 1])
        jac[3] = sw * (gbx * dirs[ib, 1, 0] + gby * dirs[ib, 1, 1])
        jac[4] = sw * dw
        rw = sw * r
        for i in range(5):
            grad[e, i] += jac[i] * rw
            for j in range(5):
                block[e, i, j] += jac[i] * jac[j]


def _onto_chords(pts, own, at, kappa):
    """The points moved by their edge's arc offset onto its chord.

    The arc of curvature ``kappa`` (> 0 bulges to the right of first -> last end) lies
    ``sqrt(R**2 - u**2) - sqrt(R**2 - h**2)`` to the right of the chord (``R = 1 / |kappa|``,
    ``u`` along the chord from its midpoint, ``h`` half the chord); straight edges stay.
    """
    a, b = at[own, 0], at[own, 1]
    d = b - a
    length = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)
    t = d / length[:, None]
    u = np.einsum("pi,pi->p", pts - 0.5 * (a + b), t)
    k = np.abs(kappa[own])
    radius = 1.0 / np.where(k > 0, k, 1.0)
    rim = np.sqrt(np.maximum(radius**2 - 0.25 * length**2, 0.0))
    offset = np.where(k > 0, np.sign(kappa[own])
                      * (np.sqrt(np.maximum(radius**2 - u * u, 0.0)) - rim), 0.0)
    right = np.column_stack([t[:, 1], -t[:, 0]])
    return pts - offset[:, None] * right
