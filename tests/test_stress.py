"""Stresses: analytic lattices, exact identities (virial, tissue sum), swim and boundary stress."""

import numpy as np
import pytest

from tfminfer import CellNetwork, InputError, spv
from tfminfer import stress as st
from tfminfer.network import cell_areas, cell_perimeters, edge_vectors

P_HEX = np.sqrt(8 * np.sqrt(3))  # perimeter of a unit-area regular hexagon


def hex_network(cell_area=1.0, nx=6, ny=6):
    pos, box = spv.hexagonal_lattice(nx, ny, cell_area=cell_area)
    return spv.to_network(spv.from_positions(pos, box))


def spv_network(n=200, seed=3, p0=3.8, steps=400):
    params = spv.Params(p0=p0, v0=0.3)
    return spv.to_network(spv.run(spv.init(n, params, rng=seed), params, steps))


def test_hexagons_at_target_shape_have_zero_stress():
    net = hex_network()
    s = st.shape_stress(net, ka=1.0, kp=1.0, a0=1.0, p0=P_HEX)
    np.testing.assert_allclose(s.stress, 0.0, atol=1e-12)
    np.testing.assert_allclose(s.pressure, 0.0, atol=1e-12)
    np.testing.assert_allclose(s.tension, 0.0, atol=1e-12)


@pytest.mark.parametrize(("area", "p0"), [(1.0, 3.5), (1.0, 3.8), (1.21, 3.7), (0.8, 3.2)])
def test_dilated_hexagons_have_the_analytic_isotropic_stress(area, p0):
    net = hex_network(cell_area=area)
    s = st.shape_stress(net, ka=1.0, kp=1.0, a0=1.0, p0=p0)
    perim = P_HEX * np.sqrt(area)
    # sigma = [2 ka (A - a0) + kp P (P - p0) / A] I for a regular hexagon.
    expect = 2 * (area - 1.0) + perim * (perim - p0) / area
    np.testing.assert_allclose(s.stress, np.broadcast_to(expect * np.eye(2), s.stress.shape),
                               atol=1e-12)
    if area == 1.0 and p0 == 3.5:
        assert expect == pytest.approx(0.82794, abs=1e-5)  # unit-area regular hexagon at p0 = 3.5


def test_square_cells_by_hand():
    # Two unit squares side by side, open tissue; every edge tension 1, no pressure.
    v = np.array([[0, 0], [1, 0], [2, 0], [0, 1], [1, 1], [2, 1]], float)
    net = CellNetwork.from_polygons(v, [0, 4, 8], [0, 1, 4, 3, 1, 2, 5, 4])
    sig = st.cell_stress(net, np.zeros(2), np.ones(net.n_edges))
    # Each square: two outer horizontal edges in full, one outer vertical edge in
    # full and the shared one by half, so sigma = diag(2, 1.5). It is the surface
    # tension stress of the 2 x 1 rectangle: 2 edges cut per unit height, 3 per 2 widths.
    np.testing.assert_allclose(sig, np.diag([2.0, 1.5])[None].repeat(2, 0), atol=1e-15)
    sig = st.cell_stress(net, np.array([0.5, -1.0]), np.zeros(net.n_edges))
    np.testing.assert_allclose(sig[:, 0, 0], [-0.5, 1.0])
    np.testing.assert_allclose(sig[:, 0, 1], 0.0)
    # The outside adds no tension: boundary edges carry one cell's tension.
    et = st.edge_tensions_from_cells(net, np.array([1.0, 2.0]))
    shared = (net.edge_cells >= 0).all(axis=1)
    np.testing.assert_allclose(et[shared], 3.0)
    np.testing.assert_allclose(np.sort(et[~shared]), [1, 1, 1, 2, 2, 2])


@pytest.mark.parametrize("p0", [3.4, 3.8, 4.1])
def test_virial_identity_holds_to_round_off(p0):
    net = spv_network(p0=p0)
    s = st.shape_stress(net, ka=1.0, kp=1.0, a0=1.0, p0=p0)
    tissue = st.tissue_stress(net, s.stress)
    virial = st.virial_normal_stress(cell_areas(net), cell_perimeters(net), ka=1, kp=1, a0=1,
                                     p0=p0)
    assert tissue.normal == pytest.approx(virial, rel=1e-12, abs=1e-14)
    assert tissue.area == pytest.approx(np.prod(net.box), rel=1e-12)


def test_tissue_stress_equals_the_edge_sum_form():
    # SI Eq. tissue_stress: sigma = -Pi_T I + (1/A_T) sum over edges T l (x) l / |l|.
    net = spv_network(seed=9)
    s = st.shape_stress(net, ka=1.0, kp=1.0, a0=1.0, p0=3.8)
    areas = cell_areas(net)
    total = areas.sum()
    vec = edge_vectors(net)
    length = np.hypot(*vec.T)
    edge_sum = np.einsum("e,ea,eb->ab", s.edge_tension / length, vec, vec) / total
    expect = -np.sum(s.pressure * areas) / total * np.eye(2) + edge_sum
    np.testing.assert_allclose(st.tissue_stress(net, s.stress).tensor, expect, atol=1e-13)


def test_free_colony_stress_is_minus_the_traction_first_moment():
    from tests.networks import window_network
    from tfminfer.synthetic import tractions as tr

    net = spv_network(n=144, seed=5)
    colony, _ = window_network(net, 1.0, net.box[0] - 1.0)
    s = st.shape_stress(colony, ka=1.0, kp=1.0, a0=1.0, p0=3.8)
    t = tr.vertex_tractions(colony, s.pressure, s.edge_tension)
    np.testing.assert_allclose(t.sum(axis=0), 0.0, atol=1e-12)  # a free colony is balanced
    moment = np.einsum("ai,aj->ij", colony.vertices, t)
    total = st.tissue_stress(colony, s.stress)
    np.testing.assert_allclose(total.tensor * total.area, -moment, atol=1e-11)


def test_stress_components():
    n, d, s = st.stress_components(np.array([[[3.0, 1.0], [2.0, 1.0]]]))
    assert (n[0], d[0], s[0]) == (2.0, 1.0, 1.5)
    with pytest.raises(InputError, match=r"\(\.\.\., 2, 2\)"):
        st.stress_components(np.zeros((3, 3)))


def test_swim_stress_of_free_particles_is_the_ideal_active_pressure():
    params = spv.Params(ka=0.0, kp=0.0, v0=1.0, dr=1.0, dt=0.01)
    state = spv.init(400, params, rng=12)
    pol, disp = [], []

    def keep(s):
        pol.append(s.polarity)
        disp.append(s.displacements.copy())

    spv.run(state, params, 30_000, on_chunk=keep, chunk=50)
    area = float(np.prod(state.box))
    series = st.swim_stress(np.array(pol), np.array(disp), v0=1.0, mu=1.0, total_area=area,
                            lag=40)  # 20 time units = 20 / dr
    normal, _, shear = st.stress_components(series)
    ideal = -(400 / area) * 1.0**2 / (2 * 1.0 * 1.0)
    # <n . dr> over 20/dr is v0 (1 - e^-20) / dr; the time average over 280 time
    # units of 400 cells has a standard error of about 1.5 % of the mean.
    assert normal.mean() == pytest.approx(ideal, rel=0.06)
    assert abs(shear.mean()) < 0.06 * abs(ideal)


def test_swim_stress_rejects_bad_lags():
    with pytest.raises(InputError, match="lag"):
        st.swim_stress(np.zeros((5, 3, 2)), np.zeros((5, 3, 2)), v0=1, mu=1, total_area=1,
                       lag=5)


def test_boundary_stress_normal_part_is_the_virial_but_shear_differs():
    params = spv.Params(p0=3.75, v0=0.0)
    state = spv.run(spv.init(100, params, rng=21), params, 300)
    net = spv.to_network(state)
    s = st.shape_stress(net, ka=1.0, kp=1.0, a0=1.0, p0=3.75)
    shape = st.tissue_stress(net, s.stress)
    boundary = st.boundary_stress(state.positions, state.box, params, strain=1e-6)
    n, _, shear = st.stress_components(boundary)
    # Central difference error O(eps^2) plus round-off ~1e-15 E / eps.
    assert n == pytest.approx(shape.normal, rel=1e-6)
    # Rotation invariance makes the boundary stress symmetric.
    assert boundary[0, 1] == pytest.approx(boundary[1, 0], abs=1e-6)
    # The Voronoi constraint changes the shear part (SI, "Effect of Voronoi constraint").
    assert abs(shear - shape.shear) > 0.1 * abs(shape.shear)


@pytest.mark.parametrize("n_sides", [3, 5, 12])
def test_a_circular_drop_in_young_laplace_balance_is_stress_free(n_sides):
    # A cell whose sides are arcs of one circle of radius R (tension T, pressure T / R,
    # the medium outside): no traction, so its mean stress -(1/A) integral x t dA is 0.
    radius, tension = 2.0, 1.5
    phi = 2 * np.pi * np.arange(n_sides) / n_sides
    net = CellNetwork.from_polygons(radius * np.column_stack([np.cos(phi), np.sin(phi)]),
                                    [0, n_sides], np.arange(n_sides))
    # Counter-clockwise sides bulge outwards, to their right: positive curvature.
    net = CellNetwork(net.vertices, net.edges, net.edge_cells, net.cell_offsets,
                      net.cell_vertices, net.cell_edges,
                      edge_curvatures=np.where(net.edge_cells[:, 0] == 0, 1.0, -1.0) / radius)
    np.testing.assert_allclose(cell_areas(net), np.pi * radius**2, rtol=1e-12)
    stress = st.cell_stress(net, [tension / radius], np.full(net.n_edges, tension))
    np.testing.assert_allclose(stress, 0.0, atol=1e-12)
