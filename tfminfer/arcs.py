"""Circular arcs through two end points, fitted to the points of a traced membrane.

A curved membrane between two junctions ``A`` and ``B`` is modelled as the
circular arc through both (``CellNetwork.edge_curvatures``). Among the circles
through ``A`` and ``B`` (one free parameter), :func:`fit_arcs` picks the one
closest to the membrane's interior points in the algebraic sense, which is
linear in that parameter and so solved for every edge at once: in coordinates
along the chord (``x``, origin at its midpoint, ``A = (-h, 0)``) and across it
(``y``, towards the left of ``A -> B``), every circle through ``A`` and ``B`` is
``x² + y² - h² + 2 g y = 0``, centre ``(0, -g)``, radius ``sqrt(h² + g²)``, and
``g = -sum((x² + y² - h²) y) / (2 sum(y²))`` minimises the algebraic residual.
The signed curvature follows tfminfer's convention: positive when the arc
bulges to the right of ``A -> B`` (its centre on the left). Arcs are at most
half circles, as in :class:`~tfminfer.network.CellNetwork`: points that bulge
further are given the half circle, and their residual says how far off it is.

>>> theta = np.linspace(0.2, np.pi - 0.2, 9)          # a circle of radius 2 about (0, 0)
>>> points = 2 * np.column_stack([np.cos(theta), np.sin(theta)])
>>> kappa, residual = fit_arcs(points[:1], points[-1:], points[1:-1], np.zeros(7, int))
>>> float(abs(kappa[0])), float(residual[0]) < 1e-12
(0.5, True)
"""

from __future__ import annotations

import numpy as np

from tfminfer.errors import InputError

__all__ = ["fit_arcs"]


def fit_arcs(starts, ends, points, point_edge, *, box=None):
    """Curvature of the arc through each edge's ends that best fits its interior points.

    Parameters
    ----------
    starts, ends : (E, 2) array_like
        The two end points of every edge [length] (``srce``, ``trgt``).
    points : (P, 2) array_like
        Interior points of all edges [length], in any order.
    point_edge : (P,) array_like of int
        The edge each point belongs to.
    box : (2,) array_like, optional
        Periodic box: points and ``ends`` are taken at their minimum image
        from ``starts``.

    Returns
    -------
    curvature : (E,) ndarray
        Signed curvature [1/length], positive when the arc bulges to the right
        of ``srce -> trgt``; 0 for an edge without interior points or whose
        points lie on its chord.
    residual : (E,) ndarray
        RMS distance of the edge's points to the fitted arc [length]; 0 without points.
    """
    a = np.asarray(starts, dtype=float)
    b = np.asarray(ends, dtype=float)
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    owner = np.asarray(point_edge, dtype=np.int64).ravel()
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 2 or owner.shape != (len(p),):
        raise InputError(f"fit_arcs: starts and ends must be (E, 2) and point_edge one edge "
                         f"per point; got {a.shape}, {b.shape}, {p.shape} and {owner.shape}")
    n = len(a)
    if owner.size and (owner.min() < 0 or owner.max() >= n):
        raise InputError(f"fit_arcs: point_edge must hold edge ids 0..{n - 1}")
    chord = b - a
    rel = p - a[owner]
    if box is not None:
        period = np.asarray(box, dtype=float)
        chord = chord - period * np.round(chord / period)
        rel = rel - period * np.round(rel / period)
    h = 0.5 * np.hypot(*chord.T)
    u = chord / np.where(h > 0, 2 * h, 1.0)[:, None]
    left = np.column_stack([-u[:, 1], u[:, 0]])
    rel = rel - 0.5 * chord[owner]
    x = np.einsum("ij,ij->i", rel, u[owner])
    y = np.einsum("ij,ij->i", rel, left[owner])
    f0 = x**2 + y**2 - h[owner] ** 2
    syy = np.bincount(owner, weights=y * y, minlength=n)
    sfy = np.bincount(owner, weights=f0 * y, minlength=n)
    curved = syy > 1e-24 * np.maximum(h, 1e-300) ** 2
    g = np.where(curved, -sfy / (2 * np.where(curved, syy, 1.0)), 0.0)
    side = np.sign(np.bincount(owner, weights=y, minlength=n))  # > 0: bulges to the left
    # A centre (0, -g) on the side the points bulge to means more than a half circle:
    # the closest arc a CellNetwork can hold is the half circle (g = 0).
    g = np.where(np.sign(-g) == side, 0.0, g)
    radius = np.hypot(h, g)
    curvature = np.where(curved & (side != 0), -side / radius, 0.0)
    dist_arc = np.abs(np.hypot(x, y + g[owner]) - radius[owner])
    dist = np.where(curvature[owner] != 0, dist_arc, np.abs(y))
    count = np.bincount(owner, minlength=n)
    residual = np.sqrt(np.bincount(owner, weights=dist**2, minlength=n) / np.maximum(count, 1))
    return curvature, residual
