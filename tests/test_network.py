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
