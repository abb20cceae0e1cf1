"""Colony outlines: by default the polygon builder follows the outline at the medium.

A round colony cut into sectors (straight cell-cell edges meeting at one junction, each
cell bounded by an arc of the colony's rim) drawn with numpy. Drawn as one chord between
its two rim junctions, the arc of each cell loses the circular segment
``R^2 / 2 (theta - sin theta)``: 58 % of a third of a disk. With the default outline
tolerance ``t`` (1 px) every outside stretch is within ``t`` of its chords, so the region
between the traced rim and the polygon has at most ``t`` px^2 per rim crack (a crack is
one pixel side, and a chord is no longer than the cracks it replaces); the straight
cell-cell edges add at most 0.5 px^2 per crack (the staircase bound of
``tests/test_extract.py``). That sum is the stated tolerance of the areas.
"""

import math

import numpy as np
import pytest

from tests.test_extract import check_invariants, vertex_degrees
from tfminfer._cell_polygons import DEFAULT_OUTLINE_TOLERANCE
from tfminfer.extract import extract_network
from tfminfer.network import Outside, cell_areas

RADIUS = 40.0
CENTRE = (50.3, 49.6)  # (x, y) [px], off the pixel lattice
# A tolerance larger than any stretch's distance from its chord: the straight chords.
CHORDS = 1e9


def sector_colony(n_sectors, *, shape=(100, 100), radius=RADIUS, centre=CENTRE):
    """Labels 1..n_sectors: a disk cut into equal sectors; 0 = medium."""
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]] + 0.5  # pixel centres
    dx, dy = xx - centre[0], yy - centre[1]
    angle = (np.arctan2(dy, dx) + 0.3) % (2 * math.pi)
    sector = np.minimum((angle / (2 * math.pi / n_sectors)).astype(int), n_sectors - 1)
    return np.where(np.hypot(dx, dy) < radius, 1 + sector, 0)


def cracks(labels, value, other):
    """Pixel sides between label ``value`` and label ``other`` (4-neighbour pairs)."""
    pad = np.pad(labels, 1)
    a = np.concatenate([pad[:, :-1].ravel(), pad[:-1, :].ravel()])
    b = np.concatenate([pad[:, 1:].ravel(), pad[1:, :].ravel()])
    return int((((a == value) & (b == other)) | ((a == other) & (b == value))).sum())


def area_bound(labels, value, tolerance):
    """Largest |polygon area - pixel count| [px^2] of cell ``value`` (module docstring)."""
    rim = cracks(labels, value, 0)
    inner = sum(cracks(labels, value, w) for w in np.unique(labels) if w not in (0, value))
    return tolerance * rim + 0.5 * inner


def cell_pairs(net, edges):
    """The edges as sets of the cell ids on their two sides (-1 outside)."""
    ids = np.append(net.cell_ids, -1)[net.edge_cells[edges]]
    return sorted(sorted(pair) for pair in ids.tolist())


@pytest.mark.parametrize("n_sectors", [3, 5])
def test_outline_cells_keep_their_pixel_areas(n_sectors):
    labels = sector_colony(n_sectors)
    pixels = np.bincount(labels.ravel())[1:]
    net, rep = extract_network(labels, pixel_size=1.0)
    check_invariants(net, rep, labels, pixel_size=1.0)
    assert rep.repairs["outline_tolerance_px"] == DEFAULT_OUTLINE_TOLERANCE
    bounds = np.array([area_bound(labels, v, DEFAULT_OUTLINE_TOLERANCE)
                       for v in range(1, n_sectors + 1)])
    err = np.abs(cell_areas(net) - pixels)
    assert (err <= bounds).all(), (err, bounds)
    # The chords lose the circular segments, far beyond the bound.
    old, _ = extract_network(labels, pixel_size=1.0, outline_tolerance=CHORDS)
    theta = 2 * math.pi / n_sectors
    segment = RADIUS**2 / 2 * (theta - math.sin(theta))
    lost = pixels - cell_areas(old)
    # The rim junctions lie within about 1 px of their true places along the rim, and
    # each such pixel changes the segment by R^2 / 2 (1 - cos theta) / R: 5.7 % of it at
    # 72 degrees, 3 % at 120; two junctions per chord, so 12 %.
    assert np.allclose(lost, segment, rtol=0.12), (lost, segment)
    assert (lost > 2 * bounds).all()


def test_outline_vertices_have_degree_two_on_medium_edges():
    labels = sector_colony(3)
    net, rep = extract_network(labels, pixel_size=1.0)
    added = rep.vertex_added
    assert added.sum() == rep.repairs["outline_vertices"] >= 3 * 5
    assert (vertex_degrees(net)[added] == 2).all()
    at_added = added[net.edges].any(axis=1)
    assert (net.edge_outside[at_added] == Outside.MEDIUM).all()
    # Every outline vertex is a pixel corner on the colony's rim: of its four pixels,
    # some are medium and some are cells.
    corners = np.round(net.vertices[added]).astype(int)  # (col, row)
    assert np.array_equal(corners, net.vertices[added])
    pad = np.pad(labels, 1)
    four = np.stack([pad[corners[:, 1] + di, corners[:, 0] + dj]
                     for di in (0, 1) for dj in (0, 1)], axis=1)
    assert ((four == 0).any(axis=1) & (four > 0).any(axis=1)).all()


def test_cell_cell_edges_are_unchanged():
    """Cell-cell edges still join two junctions: the same edges as with chords. Their ends
    agree within 1 px, not exactly: the sub-pixel junction refinement reads the traced
    points of every edge at a junction, and a rim junction's medium edges are now short
    pieces of the rim rather than long chords (on pixel corners they are identical)."""
    labels = sector_colony(5)
    net, _ = extract_network(labels, pixel_size=1.0)
    old, old_rep = extract_network(labels, pixel_size=1.0, outline_tolerance=CHORDS)
    assert old_rep.repairs["outline_vertices"] == 0
    interior = net.edge_outside == Outside.INTERIOR
    old_interior = old.edge_outside == Outside.INTERIOR
    assert interior.sum() == old_interior.sum() == 5
    assert cell_pairs(net, interior) == cell_pairs(old, old_interior)
    degree = vertex_degrees(net)
    assert (degree[net.edges[interior]] >= 3).all()
    order = np.lexsort(np.sort(net.edge_cells[interior], axis=1).T)
    old_order = np.lexsort(np.sort(old.edge_cells[old_interior], axis=1).T)
    ends = np.sort(net.vertices[net.edges[interior]][order], axis=1)
    old_ends = np.sort(old.vertices[old.edges[old_interior]][old_order], axis=1)
    assert np.abs(ends - old_ends).max() < 1.0
    # The junctions are the old ones; the rim is one cycle of degree-2 vertices between.
    assert (degree >= 3).sum() == (vertex_degrees(old) >= 3).sum()
    assert net.medium_edges.sum() == net.n_vertices - 1  # the centre junction is not on it


def test_tolerance_given_overrides_the_default():
    labels = sector_colony(3)
    fine, fine_rep = extract_network(labels, pixel_size=1.0)
    coarse, coarse_rep = extract_network(labels, pixel_size=1.0, outline_tolerance=4.0)
    assert coarse_rep.repairs["outline_tolerance_px"] == 4.0
    assert 3 < coarse_rep.repairs["outline_vertices"] < fine_rep.repairs["outline_vertices"]
    pixels = np.bincount(labels.ravel())[1:]
    bounds = np.array([area_bound(labels, v, 4.0) for v in (1, 2, 3)])
    assert (np.abs(cell_areas(coarse) - pixels) <= bounds).all()


def test_arc_fits_keep_the_rim_as_arcs():
    """With fit_arcs and no tolerance the outside stretches are left to the arcs."""
    labels = sector_colony(3)
    net, rep = extract_network(labels, pixel_size=1.0, fit_arcs=True)
    assert rep.repairs["outline_tolerance_px"] is None
    assert rep.repairs["outline_vertices"] == 0 and not rep.vertex_added.any()
    assert net.medium_edges.sum() == 3 and (net.edge_curvatures[net.medium_edges] != 0).all()


@pytest.mark.parametrize("border", ["unknown", "medium"])
def test_image_border_stretches_stay_straight(border):
    """A colony cut by the image border: the border stretches are straight between their
    vertices (image corners and where the rim meets the border), so they get none."""
    labels = sector_colony(3, shape=(70, 100))  # the disk reaches below row 70: cut
    net, rep = extract_network(labels, pixel_size=1.0, border=border)
    check_invariants(net, rep, labels, pixel_size=1.0)
    old, old_rep = extract_network(labels, pixel_size=1.0, border=border,
                                   outline_tolerance=CHORDS)
    assert rep.border_edges.sum() == old_rep.border_edges.sum() > 0
    assert cell_pairs(net, rep.border_edges) == cell_pairs(old, old_rep.border_edges)
    # No vertex added on the border: every border edge ends at an image corner or where the
    # rim meets the border (degree 2 but a lattice vertex: medium, cell and border meet).
    border_vertices = np.unique(net.edges[rep.border_edges])
    assert not rep.vertex_added[border_vertices].any()
    added = net.vertices[rep.vertex_added]
    assert added.size and (added[:, 1] < 70).all() and (added[:, 1] > 0).all()
    beyond = Outside.MEDIUM if border == "medium" else Outside.UNKNOWN
    assert (net.edge_outside[rep.border_edges] == beyond).all()
    assert (net.edge_outside[net.medium_edges & ~rep.border_edges] == Outside.MEDIUM).all()
