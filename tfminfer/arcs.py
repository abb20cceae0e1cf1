"""Circular arcs through two end points, fitted to the points of a traced membrane.

A curved membrane between two junctions ``a`` and ``b`` is modelled as the
circular arc through both (``CellNetwork.edge_curvatures``). In each edge's own
frame (``u`` along the chord from its midpoint, ``v`` along the left normal,
half chord ``h``) the circles through both ends form a one-parameter pencil,

    w (u² + v² - h²) - 2 v = 0,

with centre ``(u, v) = (0, 1 / w)``: ``w = 0`` is the chord itself, ``w > 0``
puts the centre on the left, so the (minor) arc bulges to the right. The signed
distance of a point to the circle is exactly

    r = (w (u² + v² - h²) - 2 v) / g,   g = sqrt(w² u² + (w v - 1)²) + sqrt(w² h² + 1),

so the geometric least-squares fit is a 1-D problem per edge: the algebraic fit
(``g = 2``) in closed form, then Gauss-Newton steps on ``r``, all edges at once
through ``np.bincount``. The arc's curvature is ``kappa = w / sqrt(1 + w² h²)``,
positive when it bulges to the right of ``a -> b`` (tfminfer's convention), at
most ``1 / h`` (a half circle), and its sagitta ``s = (sqrt(1 + w² h²) - 1) / w``.
Points that bulge further than a half circle (their centre on their own side)
lie on a major arc, which no edge curvature represents: ``minor`` is False
there and the curvature is that of the half circle on their side.

:func:`fit_arcs` fits every edge; which arcs replace chords is the caller's
choice (extraction keeps an arc only where it clearly beats a straight line,
``docs/extract.md``; the Surface Evolver reader keeps every fitted arc).

>>> theta = np.linspace(0.2, np.pi - 0.2, 9)          # a circle of radius 2 about (0, 0)
>>> points = 2 * np.column_stack([np.cos(theta), np.sin(theta)])
>>> fit = fit_arcs(points[:1], points[-1:], points[1:-1], np.zeros(7, int))
>>> float(abs(fit.curvatures[0])), float(fit.residuals[0]) < 1e-12, bool(fit.minor[0])
(0.5, True, True)
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from tfminfer.errors import InputError

__all__ = ["ArcFit", "fit_arcs"]

# Gauss-Newton steps after the closed-form algebraic fit: on the arcs of label images the
# algebraic sagitta is within 0.1 % of the geometric one, and two steps converge to rounding.
_STEPS = 2


class ArcFit(NamedTuple):
    """Per-edge result of :func:`fit_arcs`, in the unit of the points."""

    curvatures: np.ndarray  # (E,) signed [1/length] of the best arc: > 0 bulges right; 0 chord
    residuals: np.ndarray  # (E,) RMS distance of the points to that arc [length]
    minor: np.ndarray  # (E,) bool: the points lie on a minor arc (not beyond a half circle)
    points: np.ndarray  # (E,) int64: points fitted
    sagittas: np.ndarray  # (E,) signed sagitta of the best arc [length] (> 0 bulges right)
    chord_residuals: np.ndarray  # (E,) RMS distance of the points to the chord [length]
    line_residuals: np.ndarray  # (E,) RMS distance to their best straight line [length]


def fit_arcs(starts, ends, points, point_edge, *, box=None) -> ArcFit:
    """Fit the circle through ``starts[e]`` and ``ends[e]`` to the points of each edge ``e``.

    Parameters
    ----------
    starts, ends : (E, 2) array_like
        The two end points of every edge [length] (``srce``, ``trgt``).
    points : (P, 2) array_like
        Interior points of all edges [length], in any order.
    point_edge : (P,) array_like of int
        The edge each point belongs to.
    box : (2,) array_like, optional
        Periodic box: points and ends are taken at their minimum image from
        ``starts``.

    Returns
    -------
    ArcFit
        Curvature 0 (and residuals 0) for an edge without points; the chord
        for points on it.
    """
    a = np.asarray(starts, dtype=float)
    b = np.asarray(ends, dtype=float)
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    owner = np.asarray(point_edge, dtype=np.int64).ravel()
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 2 or owner.shape != (len(p),):
        raise InputError(f"fit_arcs: starts and ends must be (E, 2) and point_edge one edge "
                         f"per point; got {a.shape}, {b.shape}, {p.shape} and {owner.shape}")
    n_e = len(a)
    if owner.size and (owner.min() < 0 or owner.max() >= n_e):
        raise InputError(f"fit_arcs: point_edge must hold edge ids 0..{n_e - 1}")
    d = b - a
    rel = p - a[owner]
    if box is not None:
        period = np.asarray(box, dtype=float)
        d = d - period * np.round(d / period)
        rel = rel - period * np.round(rel / period)
    c = np.hypot(d[:, 0], d[:, 1])
    t = d / np.where(c > 0, c, 1.0)[:, None]
    px, py = rel[:, 0] - 0.5 * d[owner, 0], rel[:, 1] - 0.5 * d[owner, 1]
    tx, ty = t[owner, 0], t[owner, 1]
    u = px * tx + py * ty
    v = py * tx - px * ty  # along the left normal (-ty, tx)
    h = 0.5 * c
    hh = (h * h)[owner]
    count = np.bincount(owner, minlength=n_e)
    w = _fit_pencil(u, v, hh, owner, h)

    def rms(values):
        return np.sqrt(np.bincount(owner, weights=values * values, minlength=n_e)
                       / np.maximum(count, 1))

    wh = np.sqrt(1.0 + (w * h) ** 2)
    curved = w != 0
    sagitta = np.zeros(n_e)
    sagitta[curved] = (wh[curved] - 1.0) / w[curved]
    # Points on the centre's side of the chord lie on a major arc.
    side = np.bincount(owner, weights=v, minlength=n_e)
    minor = ~curved | (side * w < 0)
    half_circle = -np.sign(side) / np.where(h > 0, h, 1.0)
    return ArcFit(
        curvatures=np.where(minor, w / wh, half_circle),
        residuals=rms(_distances(w[owner], u, v, hh)),
        minor=minor,
        points=count.astype(np.int64),
        sagittas=sagitta,
        chord_residuals=rms(v),
        line_residuals=_line_residuals(u, v, owner, count),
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
