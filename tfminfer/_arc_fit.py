"""Circular arcs through the end vertices of each edge, fitted to its traced boundary.

Used by :func:`tfminfer.extract.extract_network` with ``fit_arcs=True``
(``docs/extract.md``, "Curved membranes"). Everything here is in pixel units:
the traced points of every edge, and which of the arcs fitted by
:func:`tfminfer.arcs.fit_arcs` replace their chords.

The traced points are the midpoints of the cracks (pixel sides) between the two
vertices: each lies halfway between the centres of the two pixels it separates,
which the membrane passes between, so within half a pixel of the membrane (RMS
0.24 px along a digital straight line at a random angle); the corners of the
staircase are up to 1/sqrt(2) px away, and a 45-degree line puts all the
midpoints on one line.
"""

from __future__ import annotations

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
#: Points on membrane ridges (``tfminfer._ridge``, within ~0.05 px of the membrane) fit an
#: arc through their edge's two ends wherever there are at least this many of them on a
#: minor arc: one parameter, and three points left to show the residual.
MIN_RIDGE_POINTS = 4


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


def accept_arcs(fit):
    """Curvatures and residuals of the edges where the arc clearly beats a straight line.

    ``fit``: :class:`tfminfer.arcs.ArcFit` in pixels. An arc is kept where its
    points lie on a minor arc, there are at least ``MIN_POINTS`` of them, its
    sagitta is at least ``MIN_SAGITTA`` and it lowers the RMS distance by
    ``MIN_RMS_GAIN`` against both the chord and the points' best line; other
    edges keep the chord (curvature 0) and its residual.
    """
    keep = (fit.minor & (fit.points >= MIN_POINTS) & (np.abs(fit.sagittas) >= MIN_SAGITTA)
            & (MIN_RMS_GAIN * fit.residuals <= np.minimum(fit.chord_residuals,
                                                          fit.line_residuals)))
    return (np.where(keep, fit.curvatures, 0.0),
            np.where(keep, fit.residuals, fit.chord_residuals))


def accept_ridge_arcs(fit):
    """Curvatures and residuals of the arcs fitted to ridge points: every minor arc of at
    least ``MIN_RIDGE_POINTS`` points, however small its sagitta.

    On the pixel-corner criterion (``accept_arcs``) most interfaces of a foam at 20 px per
    cell, with sagittas of 0.1-0.5 px, stay chords, whose end tangents are then off by
    ``4 s / L`` (5 degrees for 0.2 px on a 10 px edge): junction balance turned that into
    tension errors of 10-20 %. Ridge points locate the sagitta to a few hundredths of a
    pixel, and a fitted curvature is unbiased where a chord is not.
    """
    keep = fit.minor & (fit.points >= MIN_RIDGE_POINTS)
    return (np.where(keep, fit.curvatures, 0.0),
            np.where(keep, fit.residuals, fit.chord_residuals))
