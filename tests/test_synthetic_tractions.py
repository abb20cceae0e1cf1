"""Exact tractions: vertex forces against finite differences, grid forces against
an independent boundary integral, sums and additivity."""

import dataclasses

import numpy as np
import pytest
from scipy.spatial import cKDTree

from tfminfer import InputError, spv
from tfminfer import stress as st
from tfminfer.network import cell_areas, cell_perimeters, edge_vectors
from tfminfer.synthetic import tractions as tr

KA, KP, A0, P0 = 1.0, 1.0, 1.0, 3.8


def tissue(n=36, seed=1, steps=200, p0=3.8):
    params = spv.Params(p0=p0, v0=0.5)
    state = spv.run(spv.init(n, params, rng=seed), params, steps)
    net = spv.to_network(state)
    s = st.shape_stress(net, ka=KA, kp=KP, a0=A0, p0=p0)
    return state, net, s


def vm_energy(net, vertices):
    moved = dataclasses.replace(net, vertices=vertices)
    a, p = cell_areas(moved), cell_perimeters(moved)
    return np.sum(KA * (a - A0) ** 2 + KP * (p - P0) ** 2)


def test_vertex_tractions_are_minus_the_vertex_model_gradient():
    _, net, s = tissue()
    t = tr.vertex_tractions(net, s.pressure, s.edge_tension)
    h = 1e-6
    fd = np.zeros_like(t)
    for a in range(net.n_vertices):
        for k in range(2):
            v = net.vertices.copy()
            v[a, k] += h
            ep = vm_energy(net, v)
            v[a, k] -= 2 * h
            fd[a, k] = -(ep - vm_energy(net, v)) / (2 * h)
    # Central differences at h = 1e-6: truncation ~1e-12, round-off ~1e-10.
    assert np.abs(t - fd).max() < 1e-7 * np.abs(t).max()
    np.testing.assert_allclose(t.sum(axis=0), 0.0, atol=1e-12)


def boundary_forces(state, net, s, h):
    """Interaction force through each element boundary, computed independently.

    Tension: edges with exactly one end inside the element pull outward along the
    edge. Pressure: -Pi n_out integrated over the boundary, split where edges
    cross it; the cell of each boundary piece is the nearest SPV centre (the
    cells are Voronoi tiles), so no polygon geometry is shared with the code.
    """
    box = np.asarray(net.box)
    nx, ny = (np.ceil(box / h - 1e-9)).astype(int)
    tree = cKDTree(state.positions, boxsize=box)
    src = net.vertices[net.edges[:, 0]]
    vec = edge_vectors(net)
    images = [np.array([i * box[0], j * box[1]]) for i in (-1, 0, 1) for j in (-1, 0, 1)]
    forces = np.zeros((ny, nx, 2))
    for iy in range(ny):
        for ix in range(nx):
            x0, y0 = ix * h, iy * h
            x1, y1 = min(x0 + h, box[0]), min(y0 + h, box[1])

            def inside(p, x0=x0, y0=y0, x1=x1, y1=y1):
                return (p[:, 0] >= x0) & (p[:, 0] < x1) & (p[:, 1] >= y0) & (p[:, 1] < y1)

            f = np.zeros(2)
            for o in images:
                a, b = src + o, src + o + vec
                ia, ib = inside(a), inside(b)
                one = ia ^ ib
                unit = vec[one] / np.hypot(*vec[one].T)[:, None]
                sign = np.where(ia[one], 1.0, -1.0)
                f += (s.edge_tension[one, None] * unit * sign[:, None]).sum(axis=0)
            corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
            for k in range(4):
                p, q = corners[k], corners[(k + 1) % 4]
                side = q - p
                ts = [0.0, 1.0]
                for o in images:
                    a = src + o
                    den = vec[:, 0] * side[1] - vec[:, 1] * side[0]
                    ok = np.abs(den) > 1e-15
                    w = p - a
                    u = (w[:, 0] * side[1] - w[:, 1] * side[0])[ok] / den[ok]  # along edge
                    v = (w[:, 0] * vec[ok, 1] - w[:, 1] * vec[ok, 0]) / den[ok]  # along side
                    ts += list(v[(u > 0) & (u < 1) & (v > 0) & (v < 1)])
                ts = np.sort(ts)
                mids = p + 0.5 * (ts[1:] + ts[:-1])[:, None] * side
                cells = tree.query(np.mod(mids, box))[1]
                n_out = np.array([side[1], -side[0]]) / np.hypot(*side)
                # the square runs counter-clockwise in (x, y): outward normal is (dy, -dx)
                f -= (s.pressure[cells] * np.diff(ts)).sum() * np.hypot(*side) * n_out
            forces[iy, ix] = f
    return forces


@pytest.mark.parametrize("h", [0.5, 0.7, 1.3])
def test_grid_forces_equal_the_boundary_integral(h):
    state, net, s = tissue(n=36, seed=4)
    forces, coverage, _, outside = tr.grid_forces(net, s.pressure, s.edge_tension,
                                                  element_size=h)
    expect = boundary_forces(state, net, s, h)
    scale = np.abs(forces).max()
    np.testing.assert_allclose(forces, expect, atol=1e-10 * scale)
    np.testing.assert_allclose(forces.sum(axis=(0, 1)), 0.0, atol=1e-12 * forces.size * scale)
    np.testing.assert_allclose(outside, 0.0)
    L = net.box[0]
    if abs(L / h - round(L / h)) > 1e-9:
        assert (coverage < 1).any()
        np.testing.assert_allclose(coverage.sum() * h * h, L * L, rtol=1e-12)


def test_grid_is_additive_under_coarsening():
    _, net, s = tissue(n=100, seed=5)
    L = net.box[0]
    fine, _, _, _ = tr.grid_forces(net, s.pressure, s.edge_tension, element_size=L / 20)
    coarse, _, _, _ = tr.grid_forces(net, s.pressure, s.edge_tension, element_size=L / 10)
    np.testing.assert_allclose(fine.reshape(10, 2, 10, 2, 2).sum(axis=(1, 3)), coarse,
                               atol=1e-12 * np.abs(coarse).max())


def test_grid_tractions_field():
    _, net, s = tissue(n=64, seed=2)
    field = tr.grid_tractions(net, s.pressure, s.edge_tension, element_size=0.45)
    assert field.length_unit == "sim" and field.traction_unit == "sim"
    forces, coverage, _, _ = tr.grid_forces(net, s.pressure, s.edge_tension, element_size=0.45)
    np.testing.assert_allclose(field.forces(), forces, atol=1e-14)
    np.testing.assert_allclose(field.coverage, coverage)
    assert field.metadata["partial_elements"] == np.count_nonzero(coverage < 1)
    np.testing.assert_allclose(field.x[:2], [0.225, 0.675])


def test_open_network_grid_and_lost_force():
    from tfminfer import CellNetwork

    v = np.array([[0, 0], [1, 0], [2, 0], [0, 1], [1, 1], [2, 1]], float)
    net = CellNetwork.from_polygons(v, [0, 4, 8], [0, 1, 4, 3, 1, 2, 5, 4])
    pressure = np.array([1.0, 0.5])
    tension = np.ones(net.n_edges)
    forces, _, origin, outside = tr.grid_forces(net, pressure, tension, element_size=0.5)
    assert forces.shape == (3, 5, 2)
    np.testing.assert_allclose(origin, [0, 0])
    # A free tissue in isolation exerts no net force on the substrate.
    np.testing.assert_allclose(forces.sum(axis=(0, 1)), 0.0, atol=1e-14)
    np.testing.assert_allclose(outside, 0.0, atol=1e-14)
    with pytest.raises(InputError, match="outside the grid"):
        tr.grid_tractions(net, pressure, tension, element_size=0.5, shape=(1, 1))


def test_bad_inputs():
    _, net, s = tissue(n=20, seed=3, steps=10)
    with pytest.raises(InputError, match="element_size"):
        tr.grid_forces(net, s.pressure, s.edge_tension, element_size=0.0)
    with pytest.raises(InputError, match="pressure"):
        tr.vertex_tractions(net, s.pressure[:-1], s.edge_tension)
    bad = s.pressure.copy()
    bad[0] = np.nan
    with pytest.raises(InputError, match="finite"):
        tr.grid_forces(net, bad, s.edge_tension, element_size=0.5)
