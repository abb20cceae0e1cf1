"""SPV geometry, energy and forces against independent references.

References: scipy's Voronoi of the 3 x 3 tiling (areas, perimeters), central
finite differences of the energy (forces), the analytic hexagonal lattice and
a pure-Python reimplementation of the noise hash.
"""

import numpy as np
import pytest

from tests import spv_reference as ref
from tfminfer import InputError, spv
from tfminfer.network import cell_areas, cell_perimeters
from tfminfer.spv import kernels
from tfminfer.spv.tessellation import build_triangulation, incircle_tolerance

P = spv.Params(p0=3.8)


def random_state(n, seed, box=None, relax_steps=0, params=P):
    state = spv.init(n, params, rng=seed, box=box)
    if relax_steps:
        state = spv.run(state, spv.Params(p0=params.p0, v0=0.0, dt=0.01), relax_steps)
    return state


def triangle_set(tr):
    """Triangles as a set of canonical (ids, relative shifts) tuples."""
    out = set()
    for t in range(len(tr.tri)):
        keys = []
        for r in range(3):
            idx = [(r + k) % 3 for k in range(3)]
            rel = tr.shift[t, idx] - tr.shift[t, idx[0]]
            keys.append((tuple(tr.tri[t, idx]), tuple(rel.ravel())))
        out.add(min(keys))
    return out


@pytest.mark.parametrize(
    ("n", "box"), [(16, None), (50, None), (200, None), (40, (10.0, 4.0))]
)
def test_areas_perimeters_match_scipy_voronoi(n, box):
    state = random_state(n, seed=n)
    areas, perims = spv.geometry(state)
    ref_a, ref_p = ref.areas_perimeters(state.positions, state.box)
    np.testing.assert_allclose(areas, ref_a, rtol=1e-9)
    np.testing.assert_allclose(perims, ref_p, rtol=1e-9)
    # Periodic invariants: the tiles cover the box; 2N triangles, 6N neighbours.
    np.testing.assert_allclose(areas.sum(), np.prod(state.box), rtol=1e-12)
    assert len(state.triangulation.tri) == 2 * n


@pytest.mark.parametrize(
    ("n", "seed", "relax", "box"),
    [(16, 1, 0, None), (16, 2, 300, None), (60, 3, 0, None), (200, 4, 0, None),
     (200, 5, 500, None), (20, 6, 0, (2.0, 2.0))],
)
def test_forces_equal_finite_differences(n, seed, relax, box):
    state = random_state(n, seed, box=box, relax_steps=relax)
    f = spv.forces(state.positions, state.box, P)
    fd = ref.fd_forces(lambda x: spv.energy(x, state.box, P), state.positions, h=1e-6)
    # Central differences at h = 1e-6 are accurate to ~1e-9 of the force scale; a
    # topology change within +-h would show up as an O(1) mismatch.
    assert np.abs(f - fd).max() < 1e-6 * np.abs(f).max()
    np.testing.assert_allclose(f.sum(axis=0), 0.0, atol=1e-10 * np.abs(f).max())


def test_energy_matches_independent_voronoi():
    state = random_state(30, seed=9)
    e = spv.energy(state.positions, state.box, P)
    assert e == pytest.approx(ref.energy(state.positions, state.box, 1, 1, 1, 3.8), rel=1e-10)


def test_forces_match_finite_differences_of_independent_energy():
    state = random_state(16, seed=11)
    f = spv.forces(state.positions, state.box, P)
    fd = ref.fd_forces(lambda x: ref.energy(x, state.box, 1, 1, 1, 3.8), state.positions)
    assert np.abs(f - fd).max() < 1e-6 * np.abs(f).max()


@pytest.mark.parametrize(("nx", "ny"), [(4, 4), (6, 8), (20, 20)])
def test_hexagonal_lattice_is_exact(nx, ny):
    pos, box = spv.hexagonal_lattice(nx, ny)
    state = spv.from_positions(pos, box)
    areas, perims = spv.geometry(state)
    np.testing.assert_allclose(areas, 1.0, rtol=1e-12)
    np.testing.assert_allclose(perims, np.sqrt(8 * np.sqrt(3)), rtol=1e-12)
    f = spv.forces(pos, box, spv.Params(p0=3.5))
    np.testing.assert_allclose(f, 0.0, atol=1e-12)
    e = spv.energy(pos, box, spv.Params(p0=3.5))
    assert e / (nx * ny) == pytest.approx((np.sqrt(8 * np.sqrt(3)) - 3.5) ** 2, rel=1e-12)
    assert spv.shape_index(state) == pytest.approx(3.722419, abs=1e-6)


def test_translation_and_relabelling_invariance():
    state = random_state(80, seed=5)
    box = state.box
    e0 = spv.energy(state.positions, box, P)
    f0 = spv.forces(state.positions, box, P)
    a0, p0 = spv.geometry(state)
    shifted = state.positions + np.array([0.37 * box[0], -1.91 * box[1]])
    assert spv.energy(shifted, box, P) == pytest.approx(e0, rel=1e-12)
    np.testing.assert_allclose(spv.forces(shifted, box, P), f0, atol=1e-10)
    perm = np.random.default_rng(0).permutation(80)
    assert spv.energy(state.positions[perm], box, P) == pytest.approx(e0, rel=1e-12)
    np.testing.assert_allclose(spv.forces(state.positions[perm], box, P), f0[perm], atol=1e-10)
    moved = spv.from_positions(shifted[perm], box)
    a1, p1 = spv.geometry(moved)
    np.testing.assert_allclose(a1, a0[perm], rtol=1e-10)
    np.testing.assert_allclose(p1, p0[perm], rtol=1e-10)


def test_noise_is_the_documented_hash():
    got = kernels.normal_noise(np.uint64(123456789), 42, 7)
    np.testing.assert_array_equal(got, ref.normal_noise(123456789, 42, 7))
    big = kernels.normal_noise(np.uint64(7), 0, 200_000)
    # Mean and variance of 2e5 standard normals: standard errors 0.0022 and 0.0032.
    assert abs(big.mean()) < 0.01 and abs(big.var() - 1) < 0.015
    other = kernels.normal_noise(np.uint64(7), 1, 200_000)
    assert abs(np.corrcoef(big, other)[0, 1]) < 0.01


def test_flips_restore_the_delaunay_triangulation():
    state = random_state(300, seed=2, relax_steps=200)
    rng = np.random.default_rng(1)
    moved = state.positions + rng.normal(scale=0.02, size=state.positions.shape)
    wrap = np.floor(moved / state.box).astype(np.int64)
    pos = moved - wrap * state.box
    tr = state.triangulation.copy()
    # Image shifts follow the wrap, as in the integrator.
    tr.shift[...] += wrap[tr.tri]
    assert kernels.min_orientation(pos, state.box, tr.tri, tr.shift) > 0
    eps = incircle_tolerance(state.box, 300)
    status, flips = kernels.repair(pos, state.box, tr.tri, tr.shift, tr.nbr, tr.nbr_corner,
                                   eps, 10_000)
    assert status == kernels.OK and flips > 0
    assert triangle_set(tr) == triangle_set(build_triangulation(pos, state.box))


def test_to_network_matches_engine_geometry():
    state = random_state(100, seed=8, relax_steps=100)
    net = spv.to_network(state)
    areas, perims = spv.geometry(state)
    assert net.n_cells == 100 and net.n_vertices == 200 and net.n_edges == 300
    np.testing.assert_allclose(cell_areas(net), areas, rtol=1e-10)
    np.testing.assert_allclose(cell_perimeters(net), perims, rtol=1e-10)
    np.testing.assert_array_equal(net.cell_ids, np.arange(100))


def test_to_network_refuses_self_neighbouring_cells():
    # 16 cells in a 16 x 1 strip: every cell touches its own image across y.
    pos = np.column_stack([np.arange(16) + 0.5, np.full(16, 0.5)])
    pos += np.random.default_rng(0).normal(scale=0.05, size=pos.shape)
    state = spv.from_positions(pos, (16.0, 1.0))
    areas, _ = spv.geometry(state)
    np.testing.assert_allclose(areas.sum(), 16.0, rtol=1e-12)
    f = spv.forces(state.positions, state.box, P)
    fd = ref.fd_forces(lambda x: spv.energy(x, state.box, P), state.positions)
    assert np.abs(f - fd).max() < 1e-6 * np.abs(f).max()
    with pytest.raises(InputError, match="own periodic image"):
        spv.to_network(state)


def test_bad_positions_raise():
    with pytest.raises(InputError, match="at least 16"):
        spv.forces(np.random.default_rng(0).random((10, 2)), (3, 3), P)
    bad = np.random.default_rng(0).random((20, 2)) * 4
    bad[3, 0] = np.nan
    with pytest.raises(InputError, match="NaN"):
        spv.energy(bad, (4, 4), P)
    with pytest.raises(InputError, match=r"shape \(N, 2\)"):
        spv.energy(np.zeros((20, 3)), (4, 4), P)
    with pytest.raises(InputError, match="box"):
        spv.energy(np.random.default_rng(1).random((20, 2)), (4, -1), P)
