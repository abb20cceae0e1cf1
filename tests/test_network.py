"""CellNetwork: construction, invariants, geometry against hand-computed shapes."""

import numpy as np
import pytest

from tfminfer import CellNetwork, InputError
from tfminfer import network as nw


def two_squares():
    #  3---4---5
    #  | 0 | 1 |
    #  0---1---2
    v = np.array([[0, 0], [1, 0], [2, 0], [0, 1], [1, 1], [2, 1]], float)
    return CellNetwork.from_polygons(v, [0, 4, 8], [0, 1, 4, 3, 1, 2, 5, 4])


def test_two_squares_geometry():
    net = two_squares()
    assert net.n_cells == 2 and net.n_edges == 7 and net.n_vertices == 6
    np.testing.assert_allclose(nw.cell_areas(net), [1, 1])
    np.testing.assert_allclose(nw.cell_perimeters(net), [4, 4])
    np.testing.assert_allclose(nw.cell_centroids(net), [[0.5, 0.5], [1.5, 0.5]])
    np.testing.assert_allclose(nw.shape_indices(net), [4, 4])
    shared = np.flatnonzero((net.edge_cells >= 0).all(axis=1))
    assert shared.size == 1
    # The shared edge 1-4: cell 0 goes 1 -> 4, so it is on the left of srce=1 -> trgt=4.
    assert tuple(net.edges[shared[0]]) == (1, 4)
    assert tuple(net.edge_cells[shared[0]]) == (0, 1)
    assert net.boundary.all()


def test_tables_have_units_and_rows():
    t = two_squares().tables()
    assert list(t["cells"].columns[:3]) == ["cell_id", "n_sides", "area_sim2"]
    assert len(t["edges"]) == 7 and len(t["vertices"]) == 6
    np.testing.assert_allclose(t["edges"]["length_sim"], 1.0)


def test_periodic_cells_across_the_border():
    # A 3 x 3 torus of unit squares; the cell of corner (2, 2) wraps around both borders.
    box = (3.0, 3.0)
    ids = np.arange(9).reshape(3, 3)  # vertex ids[i, j] at (i + 0.5, j + 0.5)
    v = np.array([(i + 0.5, j + 0.5) for i in range(3) for j in range(3)])
    cells = [
        [ids[i, j], ids[(i + 1) % 3, j], ids[(i + 1) % 3, (j + 1) % 3], ids[i, (j + 1) % 3]]
        for i in range(3)
        for j in range(3)
    ]
    net = CellNetwork.from_polygons(v, np.arange(10) * 4, np.ravel(cells), box=box)
    assert net.n_edges == 18
    np.testing.assert_allclose(nw.cell_areas(net), 1.0)
    np.testing.assert_allclose(nw.cell_perimeters(net), 4.0)
    np.testing.assert_allclose(nw.edge_lengths(net), 1.0)
    np.testing.assert_allclose(nw.cell_centroids(net)[0], [1.0, 1.0])
    np.testing.assert_allclose(nw.cell_centroids(net)[8], [0.0, 0.0], atol=1e-12)
    assert not net.boundary.any()


def test_clockwise_polygon_is_rejected():
    v = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    with pytest.raises(InputError, match="positively oriented"):
        CellNetwork.from_polygons(v, [0, 4], [0, 3, 2, 1])


def test_nan_vertex_is_rejected():
    v = np.array([[0, 0], [1, 0], [1, np.nan], [0, 1]], float)
    with pytest.raises(InputError, match="NaN"):
        CellNetwork.from_polygons(v, [0, 4], [0, 1, 2, 3])


def test_same_direction_shared_edge_is_rejected():
    v = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [2, 0]], float)
    with pytest.raises(InputError, match="same direction"):
        CellNetwork.from_polygons(v, [0, 4, 7], [0, 1, 2, 3, 1, 2, 4])


def test_inconsistent_edge_cells_are_rejected():
    net = two_squares()
    bad = net.edge_cells.copy()
    bad[:, [0, 1]] = bad[:, [1, 0]]
    with pytest.raises(InputError):
        CellNetwork(net.vertices, net.edges, bad, net.cell_offsets, net.cell_vertices,
                    net.cell_edges)


def test_edge_with_one_cell_on_both_sides_is_rejected():
    net = two_squares()
    bad = net.edge_cells.copy()
    shared = np.flatnonzero((bad >= 0).all(axis=1))[0]
    bad[shared] = [0, 0]
    with pytest.raises(InputError, match="distinct"):
        CellNetwork(net.vertices, net.edges, bad, net.cell_offsets, net.cell_vertices,
                    net.cell_edges)


def test_too_few_vertices_is_rejected():
    with pytest.raises(InputError, match="at least 3"):
        CellNetwork.from_polygons(np.zeros((2, 2)), [0, 2], [0, 1])


def test_minimum_image():
    d = nw.minimum_image([[1.6, -1.1], [0.2, 0.9]], (2.0, 2.0))
    np.testing.assert_allclose(d, [[-0.4, 0.9], [0.2, 0.9]])


def test_outer_edges_default_to_medium_and_side_outside_sets_unknown():
    net = two_squares()
    interior = (net.edge_cells >= 0).all(axis=1)
    assert (net.edge_outside[interior] == nw.Outside.INTERIOR).all()
    assert (net.edge_outside[~interior] == nw.Outside.MEDIUM).all()
    assert net.medium_edges.sum() == 6 and not net.uncertain.any()
    # Cell 1's right side (2 -> 5) beyond the field of view; every other outer side medium.
    sides = np.full(8, nw.Outside.MEDIUM)
    sides[5] = nw.Outside.UNKNOWN
    v = net.vertices
    cut = CellNetwork.from_polygons(v, [0, 4, 8], [0, 1, 4, 3, 1, 2, 5, 4], side_outside=sides)
    unknown = np.flatnonzero(cut.edge_outside == nw.Outside.UNKNOWN)
    assert [tuple(cut.edges[e]) for e in unknown] == [(2, 5)]
    assert cut.uncertain.tolist() == [False, True] and cut.boundary.all()
    assert (cut.tables()["edges"]["outside"] == "unknown").sum() == 1


def test_edge_outside_must_agree_with_edge_cells():
    net = two_squares()
    wrong = net.edge_outside.copy()
    wrong[(net.edge_cells >= 0).all(axis=1)] = nw.Outside.MEDIUM
    with pytest.raises(InputError, match="edge_outside disagrees"):
        CellNetwork(net.vertices, net.edges, net.edge_cells, net.cell_offsets,
                    net.cell_vertices, net.cell_edges, edge_outside=wrong)


def _bulged(kappa):
    """Two unit squares whose shared edge 1 -> 4 is an arc of curvature ``kappa``."""
    net = two_squares()
    shared = np.flatnonzero((net.edge_cells >= 0).all(axis=1))
    curvatures = np.zeros(net.n_edges)
    curvatures[shared] = kappa
    return CellNetwork(net.vertices, net.edges, net.edge_cells, net.cell_offsets,
                       net.cell_vertices, net.cell_edges, edge_curvatures=curvatures)


def _dense_arc_polygon_area(kappa, n=200_000):
    """Area of the left cell with the arc replaced by n chords (independent of the formulas)."""
    radius = 1.0 / abs(kappa)
    theta = np.arcsin(0.5 * abs(kappa))  # half the angle the unit chord subtends
    phi = np.linspace(-theta, theta, n)
    # The arc from (1, 0) to (1, 1); positive curvature: centre on the left (-x) side.
    side = np.sign(kappa)
    centre_x = 1.0 - side * radius * np.cos(theta)
    arc = np.column_stack([centre_x + side * radius * np.cos(phi), 0.5 + radius * np.sin(phi)])
    x, y = np.vstack([[0.0, 0.0], arc, [0.0, 1.0]]).T
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    return area, np.sum(np.hypot(*np.diff(arc, axis=0).T))


@pytest.mark.parametrize("kappa", [0.5, -0.5, 1.9, -1.9])
def test_arcs_change_areas_and_perimeters_as_a_densely_sampled_arc(kappa):
    net = _bulged(kappa)
    left_area, arc_len = _dense_arc_polygon_area(kappa)
    # 2e5 chords: the sampled arc's area and length are exact to ~1e-10.
    np.testing.assert_allclose(nw.cell_areas(net), [left_area, 2.0 - left_area], atol=1e-8)
    np.testing.assert_allclose(nw.cell_perimeters(net), 3.0 + arc_len, atol=1e-8)
    # Positive curvature bulges into the right cell (the left cell grows).
    assert (left_area > 1.0) == (kappa > 0)
    np.testing.assert_allclose(nw.edge_lengths(net), 1.0)
    assert nw.arc_lengths(net).max() == pytest.approx(arc_len, abs=1e-8)


def test_a_curvature_no_arc_can_have_is_refused():
    with pytest.raises(InputError, match="curvature larger than 2 / their chord"):
        _bulged(2.5)
    with pytest.raises(InputError, match="edge_curvatures must be"):
        _bulged(np.nan)


@pytest.mark.parametrize("codes", [["unknown"] * 8, [7] * 8, [1.7] * 8])
def test_side_outside_and_edge_outside_take_outside_codes_only(codes):
    net = two_squares()
    with pytest.raises(InputError, match="must hold Outside codes"):
        CellNetwork.from_polygons(net.vertices, [0, 4, 8], [0, 1, 4, 3, 1, 2, 5, 4],
                                  side_outside=codes)
    with pytest.raises(InputError, match="must hold Outside codes"):
        CellNetwork(net.vertices, net.edges, net.edge_cells, net.cell_offsets,
                    net.cell_vertices, net.cell_edges, edge_outside=codes[:7])


@pytest.mark.parametrize("kappa", [0.0, 0.5, -0.5, 1.9])
def test_edge_tangents_are_those_of_the_densely_sampled_arc(kappa):
    net = _bulged(kappa)
    shared = int(np.flatnonzero((net.edge_cells >= 0).all(axis=1))[0])
    tangents = nw.edge_tangents(net)
    np.testing.assert_allclose(np.hypot(*tangents.reshape(-1, 2).T), 1.0)
    if kappa == 0.0:
        np.testing.assert_allclose(tangents[shared], [[0.0, 1.0], [0.0, -1.0]], atol=1e-15)
        return
    # The same arc as in the area test, sampled finely: the first and last chords point
    # along the tangents at srce (1, 0) and trgt (1, 1) to O(1/n).
    radius, theta = 1.0 / abs(kappa), np.arcsin(0.5 * abs(kappa))
    side = np.sign(kappa)
    phi = np.linspace(-theta, theta, 100_001)
    arc = np.column_stack([1.0 - side * radius * np.cos(theta) + side * radius * np.cos(phi),
                           0.5 + radius * np.sin(phi)])
    first, last = arc[1] - arc[0], arc[-2] - arc[-1]
    np.testing.assert_allclose(tangents[shared, 0], first / np.hypot(*first), atol=1e-4)
    np.testing.assert_allclose(tangents[shared, 1], last / np.hypot(*last), atol=1e-4)
