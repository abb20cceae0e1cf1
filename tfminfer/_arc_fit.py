"""Circular arcs through the end vertices of each edge, fitted to its traced boundary.

Used by :func:`tfminfer.extract.extract_network` with ``fit_arcs=True``
(``docs/extract.md``, "Curved membranes"). Everything here is in pixel units.
An edge ``a -> b`` of chord ``c = 2 h`` is measured in its own frame: ``u``
along the chord from its midpoint, ``v`` along the left normal. The circles
through both ends form a one-parameter pencil,

    w (u² + v² - h²) - 2 v = 0,

with centre ``(u, v) = (0, 1 / w)``: ``w = 0`` is the chord itself, ``w > 0``
puts the centre on the left, so the (minor) arc bulges to the right. The signed
distance of a point to the circle is exactly

    r = (w (u² + v² - h²) - 2 v) / g,   g = sqrt(w² u² + (w v - 1)²) + sqrt(w² h² + 1),

(``-v``, the distance to the chord, at ``w = 0``), so the geometric least-squares
fit is a 1-D problem per edge: the algebraic fit (``g = 2``) in closed form,
then Gauss-Newton steps on ``r``, all edges at once through ``np.bincount``.
The arc's curvature is ``kappa = w / sqrt(1 + w² h²)`` (``|kappa| < 1 / h``:
at most a semicircle) and its sagitta ``s = (sqrt(1 + w² h²) - 1) / w``.

The traced points are the midpoints of the cracks (pixel sides) between the two
vertices: each lies halfway between the centres of the two pixels it separates,
which the membrane passes between, so within half a pixel of the membrane (RMS
0.24 px along a digital straight line at a random angle); the corners of the
staircase are up to 1/sqrt(2) px away, and a 45-degree line puts all the
midpoints on one line.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

#: An arc replaces the chord only when its sagitta (its largest distance from the chord)
#: is at least this [px]: end vertices lie up to ~0.7 px (1-1.5 px after merging) from the
#: true junctions, and the arcs best fitted to straight digital lines between such ends
#: have sagittas up to 0.65 px (in SPV label images below 0.7 px for 99 % of the edges,
#: 1.0 px at most) ...
MIN_SAGITTA = 1.0
#: ... when it lowers the RMS distance of the traced points by at least this factor, both
#: against the chord and against their best straight line (which absorbs end vertices
#: offset from a straight membrane) ...
MIN_RMS_GAIN = 1.3
#: ... and when the edge has at least this many traced points (fewer cannot tell an arc
#: from a line with two free parameters).
MIN_POINTS = 8
# Gauss-Newton steps after the closed-form algebraic fit: on the arcs of label images the
# algebraic sagitta is within 0.1 % of the geometric one, and two steps converge to rounding.
_STEPS = 2


class ArcFit(NamedTuple):
    """Per-edge result of :func:`fit_arcs`, pixel units."""

    curvatures: np.ndarray  # (E,) signed [1/px]: > 0 centre on the left of a -> b; 0 chord
    residuals: np.ndarray  # (E,) RMS distance of the points to the arc or chord kept [px]
    points: np.ndarray  # (E,) int64: traced points fitted
    sagittas: np.ndarray  # (E,) signed sagitta of the best arc [px] (> 0 bulges right)
    arc_residuals: np.ndarray  # (E,) RMS distance of the points to the best arc [px]
    chord_residuals: np.ndarray  # (E,) RMS distance of the points to the chord [px]
    line_residuals: np.ndarray  # (E,) RMS distance to their best straight line [px]


def stretch_points(path_i, path_j, loop_off, side_loop, side_start, side_steps):
    """Midpoints of the cracks each side follows, relative to its first corner.

    ``path_i, path_j`` (P,): the loop corners (unwrapped rows and columns of one
    continuous closed loop each); ``loop_off``: the loops' CSR offsets; per side its
    loop, first entry and number of cracks. Returns the midpoints ``x, y`` (col, row)
    relative to the side's first corner, the side of each and the position of each
    side's last corner relative to its first, ``(S, 2)``.
    """
    s0 = loop_off[side_loop]
    n = loop_off[side_loop + 1] - s0
    owner = np.repeat(np.arange(side_start.size), side_steps)
    first = np.cumsum(side_steps) - side_steps
    rel = (side_start - s0)[owner] + np.arange(owner.size) - first[owner]
    e0 = s0[owner] + rel % n[owner]
    e1 = s0[owner] + (rel + 1) % n[owner]
    # A closed loop ends where it starts, so wrapping past its last entry stays continuous.
    j0, i0 = path_j[side_start], path_i[side_start]
    x = 0.5 * (path_j[e0] + path_j[e1]) - j0[owner]
    y = 0.5 * (path_i[e0] + path_i[e1]) - i0[owner]
    stop = s0 + (side_start - s0 + side_steps) % n
    end = np.column_stack([path_j[stop] - j0, path_i[stop] - i0]).astype(float)
    return x, y, owner, end


def fit_arcs(x, y, owner, a, b) -> ArcFit:
    """Fit the circle through ``a[e]`` and ``b[e]`` to the points of each edge ``e``.

    Parameters
    ----------
    x, y : (P,) ndarray
        Traced points [px], in the frame of their edge's ``a`` and ``b``.
    owner : (P,) ndarray of int
        Edge of each point, ``0..E-1``.
    a, b : (E, 2) ndarray
        End vertices of each edge [px].

    Returns
    -------
    ArcFit
        The arc where it passes the criterion (``MIN_SAGITTA``, ``MIN_RMS_GAIN``,
        ``MIN_POINTS``, the points on its minor arc), else the chord (curvature 0), with
        the RMS distance of the points to what is kept.
    """
    n_e = a.shape[0]
    d = b - a
    c = np.hypot(d[:, 0], d[:, 1])
    t = d / np.where(c > 0, c, 1.0)[:, None]
    mid = 0.5 * (a + b)
    px, py = x - mid[owner, 0], y - mid[owner, 1]
    tx, ty = t[owner, 0], t[owner, 1]
    u = px * tx + py * ty
    v = py * tx - px * ty  # along the left normal (-ty, tx)
    h = 0.5 * c
    hh = (h * h)[owner]
    points = np.bincount(owner, minlength=n_e)
    w = _fit_pencil(u, v, hh, owner, h)

    def rms(values):
        return np.sqrt(np.bincount(owner, weights=values * values, minlength=n_e)
                       / np.maximum(points, 1))

    rms_arc = rms(_distances(w[owner], u, v, hh))
    rms_chord = rms(v)
    rms_line = _line_residuals(u, v, owner, points)
    wh = np.sqrt(1.0 + (w * h) ** 2)
    curved = w != 0
    sagitta = np.zeros(n_e)
    sagitta[curved] = (wh[curved] - 1.0) / w[curved]
    # The arc model holds minor arcs only (|kappa| <= 2 / chord): points on the centre's
    # side of the chord lie on a major arc, which no edge curvature represents.
    minor = np.bincount(owner, weights=v, minlength=n_e) * w < 0
    keep = (minor & (points >= MIN_POINTS) & (np.abs(sagitta) >= MIN_SAGITTA)
            & (MIN_RMS_GAIN * rms_arc <= np.minimum(rms_chord, rms_line)))
    return ArcFit(
        curvatures=np.where(keep, w / wh, 0.0),
        residuals=np.where(keep, rms_arc, rms_chord),
        points=points.astype(np.int64),
        sagittas=sagitta,
        arc_residuals=rms_arc,
        chord_residuals=rms_chord,
        line_residuals=rms_line,
    )


def _distances(w, u, v, hh):
    """Signed distance of points ``(u, v)`` to the circle ``w`` of their edge (``-v``: chord)."""
    q = u * u + v * v - hh
    return (w * q - 2.0 * v) / (np.sqrt(w * w * u * u + (w * v - 1.0) ** 2)
                                + np.sqrt(w * w * hh + 1.0))


def _fit_pencil(u, v, hh, owner, h):
    """Least-squares pencil parameter ``w`` of each edge's points: algebraic, then Gauss-Newton.

    ``h``: half chords ``(E,)``. ``|w| h`` is kept below 1e6 (a semicircle to rounding:
    ``w = +-inf`` is the circle on the chord as diameter).
    """
    n_e = h.size

    def total(values):
        return np.bincount(owner, weights=values, minlength=n_e)

    limit = 1e6 / h
    q = u * u + v * v - hh
    den = total(q * q)
    w = np.zeros(n_e)
    np.divide(2.0 * total(q * v), den, out=w, where=den > 0)
    w = np.clip(w, -limit, limit)
    for _ in range(_STEPS):
        wp = w[owner]
        root = np.maximum(np.sqrt(wp * wp * u * u + (wp * v - 1.0) ** 2), 1e-12)
        rh = np.sqrt(wp * wp * hh + 1.0)
        g = root + rh
        r = (wp * q - 2.0 * v) / g
        dg = (wp * u * u + (wp * v - 1.0) * v) / root + wp * hh / rh
        jac = (q - r * dg) / g
        jj = total(jac * jac)
        step = np.zeros(n_e)
        np.divide(total(jac * r), jj, out=step, where=jj > 0)
        w = np.clip(w - step, -limit, limit)
    return w


def _line_residuals(u, v, owner, points):
    """RMS distance of each edge's points ``(u, v)`` to their least-squares line ``v(u)``."""
    n = points.astype(float)

    def total(values):
        return np.bincount(owner, weights=values, minlength=n.size)

    su, sv, suu, suv, svv = total(u), total(v), total(u * u), total(u * v), total(v * v)
    safe = np.maximum(n, 1.0)
    cuu = suu - su * su / safe
    cuv = suv - su * sv / safe
    cvv = svv - sv * sv / safe
    sse = cvv - np.divide(cuv * cuv, cuu, out=np.zeros_like(cuu), where=cuu > 1e-12 * safe)
    return np.sqrt(np.maximum(sse, 0.0) / safe)
