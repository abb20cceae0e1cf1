"""Compiled kernels of the SPV engine (numba, single thread).

The periodic Delaunay triangulation of the cell centres is held as index
arrays over its ``T = 2N`` triangles:

- ``tri (T, 3)``: particle ids of the corners, counter-clockwise;
- ``shift (T, 3, 2)``: integer periodic image of each corner, so corner ``c``
  sits at ``pos[tri[t, c]] + shift[t, c] * box``. Images make the structure
  exact in tiny boxes, where a cell may neighbour its own image;
- ``nbr (T, 3)``: the triangle across the edge opposite corner ``c``;
- ``nbr_corner (T, 3)``: the corner of that neighbour opposite the shared edge.

Around particle ``i`` at corner ``c`` of triangle ``t`` the next triangle
counter-clockwise is ``nbr[t, (c + 1) % 3]``, where ``i`` is corner
``(nbr_corner[t, (c + 1) % 3] + 1) % 3``; the previous one is
``nbr[t, (c + 2) % 3]`` with ``i`` at corner ``(nbr_corner[t, (c + 2) % 3] + 2) % 3``.
The Voronoi vertex of a triangle is its circumcentre; ``offsets[t, c]`` is the
vector from corner ``c`` to it, so every cell sees its polygon in its own frame
and positions far from the box never enter a geometric difference.

Each kernel is small and has a plain-numpy reference in the tests.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Status codes returned by ``advance`` and ``repair``.
OK = 0
NEEDS_REBUILD = 1

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


@njit(cache=True, inline="always")
def _mix(z):
    """splitmix64 finaliser: a bijective 64-bit hash with full avalanche."""
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


@njit(cache=True)
def normal_noise(seed, step, n):
    """Standard normal numbers for one step, a pure function of (seed, step).

    Counter-based: the draw for particle ``i`` at step ``k`` is a hash of
    ``(seed, k, i)`` turned into a Gaussian by Box-Muller, so a resumed run
    sees exactly the noise of an uninterrupted one and no generator state
    needs saving.
    """
    out = np.empty(n)
    key = _mix(_mix(np.uint64(seed) ^ _GOLDEN) + np.uint64(step))
    scale = 1.0 / 9007199254740992.0  # 2**-53
    for i in range(n):
        h1 = _mix(key + (np.uint64(2 * i) + np.uint64(1)) * _GOLDEN)
        h2 = _mix(h1)
        u1 = (float(h1 >> np.uint64(11)) + 0.5) * scale
        u2 = float(h2 >> np.uint64(11)) * scale
        out[i] = np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)
    return out


@njit(cache=True)
def circumcentre_offsets(pos, box, tri, shift):
    """Vectors from each triangle corner to the triangle's circumcentre, ``(T, 3, 2)``."""
    n_tri = tri.shape[0]
    off = np.empty((n_tri, 3, 2))
    for t in range(n_tri):
        i, j, k = tri[t, 0], tri[t, 1], tri[t, 2]
        ux = pos[j, 0] + shift[t, 1, 0] * box[0] - pos[i, 0] - shift[t, 0, 0] * box[0]
        uy = pos[j, 1] + shift[t, 1, 1] * box[1] - pos[i, 1] - shift[t, 0, 1] * box[1]
        wx = pos[k, 0] + shift[t, 2, 0] * box[0] - pos[i, 0] - shift[t, 0, 0] * box[0]
        wy = pos[k, 1] + shift[t, 2, 1] * box[1] - pos[i, 1] - shift[t, 0, 1] * box[1]
        den = 2.0 * (ux * wy - uy * wx)
        uu = ux * ux + uy * uy
        ww = wx * wx + wy * wy
        hx = (wy * uu - uy * ww) / den
        hy = (ux * ww - wx * uu) / den
        off[t, 0, 0] = hx
        off[t, 0, 1] = hy
        off[t, 1, 0] = hx - ux
        off[t, 1, 1] = hy - uy
        off[t, 2, 0] = hx - wx
        off[t, 2, 1] = hy - wy
    return off


@njit(cache=True)
def areas_perimeters(tri, nbr, nbr_corner, off, n):
    """Voronoi cell areas and perimeters ``(N,), (N,)`` from circumcentre offsets."""
    area = np.zeros(n)
    perim = np.zeros(n)
    for t in range(tri.shape[0]):
        for c in range(3):
            i = tri[t, c]
            e = (c + 1) % 3
            u = nbr[t, e]
            cu = (nbr_corner[t, e] + 1) % 3
            ax, ay = off[t, c, 0], off[t, c, 1]
            bx, by = off[u, cu, 0], off[u, cu, 1]
            area[i] += 0.5 * (ax * by - ay * bx)
            perim[i] += np.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
    return area, perim


@njit(cache=True)
def forces_kernel(tri, nbr, nbr_corner, off, area, perim, ka, kp, a0, p0):
    """Exact forces ``-dE/dr_i`` ``(N, 2)`` by the chain rule through the circumcentres.

    ``dE/dh`` of a Voronoi vertex collects, from each of its three cells,
    ``2 ka (A - a0) dA/dh + 2 kp (P - p0) dP/dh`` with
    ``dA/dh = R(h+ - h-) / 2`` (``R(x, y) = (y, -x)``) and
    ``dP/dh = unit(h - h-) + unit(h - h+)``. The circumcentre moves with
    corner ``i`` of triangle (i, j, k) as the rank-one Jacobian
    ``R(r_k - r_j) (x) R(|u|^2 w - |w|^2 u) / (2 (u x w)^2)``,
    ``u = r_j - r_i``, ``w = r_k - r_i``.
    """
    n = area.shape[0]
    force = np.zeros((n, 2))
    for t in range(tri.shape[0]):
        gx = 0.0
        gy = 0.0
        for c in range(3):
            i = tri[t, c]
            e = (c + 1) % 3
            nxt = nbr[t, e]
            cn = (nbr_corner[t, e] + 1) % 3
            e = (c + 2) % 3
            prv = nbr[t, e]
            cp = (nbr_corner[t, e] + 2) % 3
            hx, hy = off[t, c, 0], off[t, c, 1]
            px, py = off[nxt, cn, 0], off[nxt, cn, 1]
            mx, my = off[prv, cp, 0], off[prv, cp, 1]
            da = 2.0 * ka * (area[i] - a0)
            dp = 2.0 * kp * (perim[i] - p0)
            gx += da * 0.5 * (py - my)
            gy += da * 0.5 * (mx - px)
            lm = np.sqrt((hx - mx) ** 2 + (hy - my) ** 2)
            lp = np.sqrt((hx - px) ** 2 + (hy - py) ** 2)
            if lm > 0.0:
                gx += dp * (hx - mx) / lm
                gy += dp * (hy - my) / lm
            if lp > 0.0:
                gx += dp * (hx - px) / lp
                gy += dp * (hy - py) / lp
        for c in range(3):
            i = tri[t, c]
            j = (c + 1) % 3
            k = (c + 2) % 3
            # Corner positions relative to the circumcentre: r = h - off.
            ux = off[t, c, 0] - off[t, j, 0]
            uy = off[t, c, 1] - off[t, j, 1]
            wx = off[t, c, 0] - off[t, k, 0]
            wy = off[t, c, 1] - off[t, k, 1]
            cross = ux * wy - uy * wx
            uu = ux * ux + uy * uy
            ww = wx * wx + wy * wy
            # a = R(r_k - r_j), b = R(|u|^2 w - |w|^2 u) / (2 cross^2)
            kx = wx - ux
            ky = wy - uy
            ax, ay = ky, -kx
            qx = uu * wx - ww * ux
            qy = uu * wy - ww * uy
            s = (ax * gx + ay * gy) / (2.0 * cross * cross)
            force[i, 0] -= s * qy
            force[i, 1] -= s * (-qx)
    return force


@njit(cache=True)
def energy_kernel(area, perim, ka, kp, a0, p0):
    """Total energy ``sum ka (A - a0)^2 + kp (P - p0)^2``."""
    e = 0.0
    for i in range(area.shape[0]):
        e += ka * (area[i] - a0) ** 2 + kp * (perim[i] - p0) ** 2
    return e


@njit(cache=True)
def _corner_xy(pos, box, tri, shift, t, c):
    i = tri[t, c]
    return (
        pos[i, 0] + shift[t, c, 0] * box[0],
        pos[i, 1] + shift[t, c, 1] * box[1],
    )


@njit(cache=True)
def _opposite_in_frame(pos, box, tri, shift, t, c, u, oc):
    """Position of corner ``oc`` of ``u`` in the frame of triangle ``t``.

    ``u`` is the neighbour of ``t`` across the edge opposite corner ``c``; the
    shared vertex at corner ``(c + 1) % 3`` of ``t`` is corner ``(oc + 2) % 3``
    of ``u``, which fixes the image offset between the two frames.
    """
    c1 = (c + 1) % 3
    o2 = (oc + 2) % 3
    i = tri[u, oc]
    sx = shift[u, oc, 0] + shift[t, c1, 0] - shift[u, o2, 0]
    sy = shift[u, oc, 1] + shift[t, c1, 1] - shift[u, o2, 1]
    return pos[i, 0] + sx * box[0], pos[i, 1] + sy * box[1], sx, sy


@njit(cache=True)
def incircle(pos, box, tri, shift, nbr, nbr_corner, t, c):
    """In-circle determinant of the point across edge ``c`` of ``t``; > 0 means not Delaunay."""
    u = nbr[t, c]
    oc = nbr_corner[t, c]
    ax, ay = _corner_xy(pos, box, tri, shift, t, c)
    bx, by = _corner_xy(pos, box, tri, shift, t, (c + 1) % 3)
    cx, cy = _corner_xy(pos, box, tri, shift, t, (c + 2) % 3)
    dx, dy, _, _ = _opposite_in_frame(pos, box, tri, shift, t, c, u, oc)
    bx -= ax
    by -= ay
    cx -= ax
    cy -= ay
    dx -= ax
    dy -= ay
    b2 = bx * bx + by * by
    c2 = cx * cx + cy * cy
    d2 = dx * dx + dy * dy
    # The 4x4 in-circle determinant with ``a`` at the origin is minus the 3x3 one of (b, c, d).
    return -(bx * (cy * d2 - c2 * dy) - by * (cx * d2 - c2 * dx) + b2 * (cx * dy - cy * dx))


@njit(cache=True)
def min_orientation(pos, box, tri, shift):
    """Smallest doubled signed area over all triangles (<= 0 means an inverted triangle)."""
    worst = np.inf
    for t in range(tri.shape[0]):
        ax, ay = _corner_xy(pos, box, tri, shift, t, 0)
        bx, by = _corner_xy(pos, box, tri, shift, t, 1)
        cx, cy = _corner_xy(pos, box, tri, shift, t, 2)
        cr = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        if cr < worst:
            worst = cr
    return worst


@njit(cache=True)
def count_violations(pos, box, tri, shift, nbr, nbr_corner, eps):
    """Number of directed edges whose in-circle determinant exceeds ``eps``."""
    bad = 0
    for t in range(tri.shape[0]):
        for c in range(3):
            if incircle(pos, box, tri, shift, nbr, nbr_corner, t, c) > eps:
                bad += 1
    return bad


@njit(cache=True)
def _flip(pos, box, tri, shift, nbr, nbr_corner, t, c):
    """Flip the edge opposite corner ``c`` of ``t``.

    Triangles (a, b, cc) and (cc, b, d) become (a, b, d) and (a, d, cc), kept in
    the image frame of ``t``.
    """
    u = nbr[t, c]
    oc = nbr_corner[t, c]
    c1 = (c + 1) % 3
    c2 = (c + 2) % 3
    o1 = (oc + 1) % 3
    o2 = (oc + 2) % 3
    a, b, cc, d = tri[t, c], tri[t, c1], tri[t, c2], tri[u, oc]
    _, _, dsx, dsy = _opposite_in_frame(pos, box, tri, shift, t, c, u, oc)
    sa0, sa1 = shift[t, c, 0], shift[t, c, 1]
    sb0, sb1 = shift[t, c1, 0], shift[t, c1, 1]
    sc0, sc1 = shift[t, c2, 0], shift[t, c2, 1]
    n_ab, q_ab = nbr[t, c2], nbr_corner[t, c2]
    n_ca, q_ca = nbr[t, c1], nbr_corner[t, c1]
    n_bd, q_bd = nbr[u, o1], nbr_corner[u, o1]
    n_dc, q_dc = nbr[u, o2], nbr_corner[u, o2]

    tri[t, 0], tri[t, 1], tri[t, 2] = a, b, d
    shift[t, 0, 0], shift[t, 0, 1] = sa0, sa1
    shift[t, 1, 0], shift[t, 1, 1] = sb0, sb1
    shift[t, 2, 0], shift[t, 2, 1] = dsx, dsy
    tri[u, 0], tri[u, 1], tri[u, 2] = a, d, cc
    shift[u, 0, 0], shift[u, 0, 1] = sa0, sa1
    shift[u, 1, 0], shift[u, 1, 1] = dsx, dsy
    shift[u, 2, 0], shift[u, 2, 1] = sc0, sc1

    nbr[t, 0], nbr_corner[t, 0] = n_bd, q_bd
    nbr[t, 1], nbr_corner[t, 1] = u, 2
    nbr[t, 2], nbr_corner[t, 2] = n_ab, q_ab
    nbr[u, 0], nbr_corner[u, 0] = n_dc, q_dc
    nbr[u, 1], nbr_corner[u, 1] = n_ca, q_ca
    nbr[u, 2], nbr_corner[u, 2] = t, 1
    nbr[n_bd, q_bd], nbr_corner[n_bd, q_bd] = t, 0
    nbr[n_ab, q_ab], nbr_corner[n_ab, q_ab] = t, 2
    nbr[n_dc, q_dc], nbr_corner[n_dc, q_dc] = u, 0
    nbr[n_ca, q_ca], nbr_corner[n_ca, q_ca] = u, 1
    return u


@njit(cache=True)
def repair(pos, box, tri, shift, nbr, nbr_corner, eps, max_flips):
    """Restore the Delaunay property by Lawson edge flips, in place.

    Starts from every edge, flips an edge whose in-circle determinant exceeds
    ``eps`` and re-examines the four edges of the new pair. With all
    triangles positively oriented this ends in the Delaunay triangulation; an
    inverted triangle, a self-adjacent pair (tiny boxes) or more than
    ``max_flips`` flips returns ``NEEDS_REBUILD`` so the caller can rebuild
    from scratch.

    Returns
    -------
    status : int
        ``OK`` or ``NEEDS_REBUILD``.
    flips : int
        Number of flips done.
    """
    if min_orientation(pos, box, tri, shift) <= 0.0:
        return NEEDS_REBUILD, 0
    n_tri = tri.shape[0]
    stack = np.empty(2 * 3 * n_tri + 8 * max_flips + 8, dtype=np.int64)
    top = 0
    for t in range(n_tri):
        for c in range(3):
            if t < nbr[t, c]:
                stack[top] = 3 * t + c
                top += 1
    flips = 0
    while top > 0:
        top -= 1
        t = stack[top] // 3
        c = stack[top] % 3
        u = nbr[t, c]
        if u == t:
            return NEEDS_REBUILD, flips
        if incircle(pos, box, tri, shift, nbr, nbr_corner, t, c) <= eps:
            continue
        if flips >= max_flips:
            return NEEDS_REBUILD, flips
        u = _flip(pos, box, tri, shift, nbr, nbr_corner, t, c)
        flips += 1
        stack[top] = 3 * t + 0
        stack[top + 1] = 3 * t + 2
        stack[top + 2] = 3 * u + 0
        stack[top + 3] = 3 * u + 1
        top += 4
    if min_orientation(pos, box, tri, shift) <= 0.0:
        return NEEDS_REBUILD, flips
    return OK, flips


@njit(cache=True)
def advance(
    pos, disp, theta, box, tri, shift, nbr, nbr_corner,
    ka, kp, a0, p0, v0, dr, mu, dt, seed, step0, n_steps, eps, max_flips,
):
    """Integrate ``n_steps`` Euler-Maruyama steps in place.

    ``pos`` stays wrapped in the box (image shifts of the triangulation follow
    each wrap), ``disp`` accumulates the unwrapped displacement and ``theta``
    the polarity angle. The noise of step ``k`` is ``normal_noise(seed, k)``.
    With ``ka = kp = 0`` there are no forces and the triangulation is neither
    used nor repaired: the caller rebuilds it when it needs one.

    Returns
    -------
    done : int
        Steps completed. Fewer than ``n_steps`` when the triangulation could
        not be repaired after step ``done``; then rebuild and continue.
    status : int
        ``OK`` or ``NEEDS_REBUILD``.
    flips : int
        Edge flips done in total.
    """
    n = pos.shape[0]
    noise_scale = np.sqrt(2.0 * dr * dt)
    total_flips = 0
    wrap = np.zeros((n, 2), dtype=np.int64)
    interacting = ka != 0.0 or kp != 0.0
    force = np.zeros((n, 2))
    for s in range(n_steps):
        if interacting:
            off = circumcentre_offsets(pos, box, tri, shift)
            area, perim = areas_perimeters(tri, nbr, nbr_corner, off, n)
            force = forces_kernel(tri, nbr, nbr_corner, off, area, perim, ka, kp, a0, p0)
        xi = normal_noise(seed, step0 + s, n)
        any_wrap = False
        for i in range(n):
            for ax in range(2):
                polar = np.cos(theta[i]) if ax == 0 else np.sin(theta[i])
                dx = dt * (mu * force[i, ax] + v0 * polar)
                disp[i, ax] += dx
                x = pos[i, ax] + dx
                k = 0
                if x < 0.0 or x >= box[ax]:
                    k = int(np.floor(x / box[ax]))
                    x -= k * box[ax]
                    if x >= box[ax]:
                        x -= box[ax]
                        k += 1
                    elif x < 0.0:
                        x += box[ax]
                        k -= 1
                    any_wrap = True
                wrap[i, ax] = k
                pos[i, ax] = x
            theta[i] += noise_scale * xi[i]
        if not interacting:
            continue
        if any_wrap:
            for t in range(tri.shape[0]):
                for c in range(3):
                    i = tri[t, c]
                    shift[t, c, 0] += wrap[i, 0]
                    shift[t, c, 1] += wrap[i, 1]
        status, flips = repair(pos, box, tri, shift, nbr, nbr_corner, eps, max_flips)
        total_flips += flips
        if status != OK:
            return s + 1, status, total_flips
    return n_steps, OK, total_flips


@njit(cache=True)
def select_canonical(ids, offs):
    """Pick one image of every periodic triangle from a triangulation of ghost copies.

    ``ids (M, 3)`` are particle ids and ``offs (M, 3, 2)`` image offsets of
    counter-clockwise triangles. The rotation with the lexicographically
    smallest (ids, relative offsets) is the same for every image of a
    periodic triangle; the image whose leading corner is in the central box
    is kept, rotated to lead.

    Returns
    -------
    keep : (M,) bool
    lead : (M,) int
        The leading corner of each triangle.
    """
    m = ids.shape[0]
    keep = np.zeros(m, dtype=np.bool_)
    lead = np.zeros(m, dtype=np.int64)
    key = np.empty((3, 7), dtype=np.int64)
    for t in range(m):
        for r in range(3):
            r1 = (r + 1) % 3
            r2 = (r + 2) % 3
            key[r, 0] = ids[t, r]
            key[r, 1] = ids[t, r1]
            key[r, 2] = ids[t, r2]
            key[r, 3] = offs[t, r1, 0] - offs[t, r, 0]
            key[r, 4] = offs[t, r1, 1] - offs[t, r, 1]
            key[r, 5] = offs[t, r2, 0] - offs[t, r, 0]
            key[r, 6] = offs[t, r2, 1] - offs[t, r, 1]
        best = 0
        for r in range(1, 3):
            for q in range(7):
                if key[r, q] != key[best, q]:
                    if key[r, q] < key[best, q]:
                        best = r
                    break
        lead[t] = best
        keep[t] = offs[t, best, 0] == 0 and offs[t, best, 1] == 0
    return keep, lead


@njit(cache=True)
def cell_cycles(tri, nbr, nbr_corner, n):
    """Triangles around every particle in counter-clockwise order, as CSR.

    Returns
    -------
    offsets : (N + 1,) int
    triangles : (3T,) int
        Triangle ids; the Voronoi polygon of particle ``i`` is the list of
        their circumcentres ``triangles[offsets[i]:offsets[i + 1]]``.
    corners : (3T,) int
        The corner of particle ``i`` in each of those triangles.
    """
    n_tri = tri.shape[0]
    degree = np.zeros(n, dtype=np.int64)
    start_t = np.full(n, -1, dtype=np.int64)
    start_c = np.zeros(n, dtype=np.int64)
    for t in range(n_tri):
        for c in range(3):
            i = tri[t, c]
            degree[i] += 1
            if start_t[i] < 0:
                start_t[i] = t
                start_c[i] = c
    offsets = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        offsets[i + 1] = offsets[i] + degree[i]
    triangles = np.empty(offsets[n], dtype=np.int64)
    corners = np.empty(offsets[n], dtype=np.int64)
    for i in range(n):
        t = start_t[i]
        c = start_c[i]
        for k in range(degree[i]):
            triangles[offsets[i] + k] = t
            corners[offsets[i] + k] = c
            e = (c + 1) % 3
            t, c = nbr[t, e], (nbr_corner[t, e] + 1) % 3
    return offsets, triangles, corners
