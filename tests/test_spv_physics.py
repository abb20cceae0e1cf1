"""SPV physics against exact results and the literature (Bi et al., PRX 2016).

The phase checks run N = 400 cells at v0 = 0.1, dr = 1, dt = 0.01, as the
literature does. A solid made from random positions ages: for the first
~1500 time units it relaxes by rare avalanches of rearrangements, which would
inflate the long-time diffusivity, so solid-side runs are aged for 1500 time
units before a 500-unit measurement. Seeds are fixed, so each run is
deterministic; tolerances are chosen from the measured spread of repeated
runs, not fitted to one.
"""

import numpy as np
import pytest

from tfminfer import rheology, spv

pytestmark = pytest.mark.slow


def record(state, params, n_steps, every):
    frames, qs = [], []

    def keep(s):
        frames.append(s.displacements.copy())
        qs.append(spv.shape_index(s))

    state = spv.run(state, params, n_steps, on_chunk=keep, chunk=every)
    return state, np.array(frames), np.array(qs)


def phase_run(p0, *, age, measure=50_000, seed=5):
    params = spv.Params(p0=p0, v0=0.1, dr=1.0, dt=0.01)
    state = spv.run(spv.init(400, params, rng=seed), params, age)
    _, disp, qs = record(state, params, measure, 100)
    lags, msd = rheology.msd(disp, interval=100 * params.dt)
    fit = rheology.effective_diffusivity(lags, msd, v0=params.v0, dr=params.dr)
    return fit.d_eff, float(qs.mean()), lags, msd


@pytest.fixture(scope="module")
def solid():
    return phase_run(3.6, age=150_000)


@pytest.fixture(scope="module")
def fluid():
    return phase_run(4.0, age=10_000)


def test_solid_at_p0_3_6(solid):
    d_eff, q, lags, msd = solid
    # Literature: D_eff of order 1e-3 or below, q in 3.79-3.83 whatever p0.
    assert d_eff < 2e-3
    assert 3.79 < q < 3.83
    # The MSD plateaus: from 100 to 250 time units it grows by less than half.
    assert np.interp(250, lags, msd) < 1.5 * np.interp(100, lags, msd)


def test_fluid_at_p0_4_0(fluid):
    d_eff, q, lags, msd = fluid
    assert d_eff > 5e-2
    assert 0.0 < q - 4.0 < 0.02
    # Diffusive: MSD(250) / MSD(100) close to 2.5.
    assert 2.0 < np.interp(250, lags, msd) / np.interp(100, lags, msd) < 3.0


def test_crossover_lies_between_3_7_and_3_9(solid, fluid):
    below, _, _, _ = phase_run(3.7, age=150_000)
    above, _, _, _ = phase_run(3.9, age=10_000)
    assert below < 1e-2 < above
    assert solid[0] < above and below < fluid[0]


def test_free_active_particles_follow_the_persistent_random_walk():
    # ka = kp = 0: no interactions, each cell is a free active Brownian particle.
    params = spv.Params(ka=0.0, kp=0.0, v0=1.0, dr=1.0, dt=0.01)
    state = spv.init(400, params, rng=3)
    _, disp, _ = record(state, params, 3000, 10)
    t = (np.arange(len(disp)) + 1) * 10 * params.dt  # frames after steps 10, 20, ...
    sq = (disp**2).sum(axis=2)  # (frames, cells), displacement from t = 0
    mean = sq.mean(axis=1)
    # Standard error from 20 groups of 20 cells (the cells are independent).
    groups = sq.reshape(len(t), 20, 20).mean(axis=2)
    sem = groups.std(axis=1, ddof=1) / np.sqrt(20)
    exact = rheology.free_abp_msd(t, v0=1.0, dr=1.0)
    # 5 standard errors, plus 1 % for the O(dr dt) bias of holding n fixed over a step.
    assert np.all(np.abs(mean - exact) < 5 * sem + 0.01 * exact)


def test_preferred_area_does_not_change_the_dynamics_at_fixed_box():
    # At fixed box the cell areas sum to A_T, so sum_i (A_i - A0)^2 = sum_i (A_i - 1)^2 +
    # const: the forces do not depend on A0 (the SI's A0 figure), and the virial normal
    # stress sigma_n = (1/A_T) sum [2 K_A A_i (A_i - A0) + ...] shifts by exactly
    # -2 K_A dA0. Forces on several states, to round-off (the A0 terms cancel between the
    # cells around a vertex, 1e-15 relative); then a fluid trajectory over 100 steps. The
    # round-off grows exponentially in a fluid (up to 3e-10 over 30 seeds at 100 steps),
    # while an A0-dependent force of the size of the area term, 2 K_A dA0 ~ 0.8, would move
    # cells by ~0.8 over these 100 steps of dt = 0.01: 1e-7 tells the two apart.
    from tfminfer import stress as st

    base = spv.Params(v0=0.3, p0=3.9, dr=1.0)
    state = spv.run(spv.init(64, base, rng=11, box=8.0), base, 300)
    for _ in range(3):
        state = spv.run(state, base, 200)
        f = [spv.forces(state.positions, state.box, spv.Params(v0=0.3, p0=3.9, a0=a0))
             for a0 in (0.8, 1.2)]
        np.testing.assert_allclose(f[1], f[0], rtol=1e-10, atol=1e-12 * np.abs(f[0]).max())
    runs = []
    for a0 in (0.8, 1.2):
        params = spv.Params(v0=0.3, p0=3.9, dr=1.0, a0=a0)
        runs.append((spv.run(spv.init(64, params, rng=11, box=8.0), params, 100), params))
    (s1, p1), (s2, p2) = runs
    np.testing.assert_allclose(s1.displacements, s2.displacements, atol=1e-7)
    sn = []
    for s, p in runs:
        areas, perims = spv.geometry(s)
        sn.append(st.virial_normal_stress(areas, perims, ka=p.ka, kp=p.kp, a0=p.a0, p0=p.p0))
    assert sn[1] - sn[0] == pytest.approx(-2.0 * p1.ka * (p2.a0 - p1.a0), abs=1e-6)
