"""SPV dynamics: the integrator against a numpy Euler step, replay, checkpoint and resume."""

import numpy as np
import pytest

from tests import spv_reference as ref
from tfminfer import InputError, spv
from tfminfer.spv import trajectory as trj

P = spv.Params(p0=3.8, v0=0.3, dr=1.0, dt=0.01)


def assert_same_state(a, b):
    for name in ("positions", "displacements", "theta"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.step == b.step and a.seed == b.seed


def test_one_step_equals_numpy_euler_maruyama():
    s0 = spv.init(40, P, rng=4)
    s1 = spv.step(s0, P)
    f = spv.forces(s0.positions, s0.box, P)
    v = P.mu * f + P.v0 * s0.polarity
    expect = np.mod(s0.positions + P.dt * v, s0.box)
    np.testing.assert_allclose(s1.positions, expect, atol=1e-13)
    np.testing.assert_allclose(s1.displacements, P.dt * v, atol=1e-15)
    xi = ref.normal_noise(s0.seed, 0, 40)
    np.testing.assert_allclose(s1.theta, s0.theta + np.sqrt(2 * P.dr * P.dt) * xi, atol=1e-15)
    assert s1.step == 1
    # The input state is not modified.
    assert s0.step == 0 and not s0.displacements.any()


def test_same_seed_same_trajectory_bit_for_bit():
    a = spv.run(spv.init(64, P, rng=7), P, 300)
    b = spv.run(spv.init(64, P, rng=7), P, 300)
    assert_same_state(a, b)
    c = spv.run(spv.init(64, P, rng=8), P, 300)
    assert not np.array_equal(a.positions, c.positions)


def test_split_runs_equal_one_run():
    s = spv.init(64, P, rng=3)
    whole = spv.run(s, P, 250)
    split = spv.run(spv.run(spv.run(s, P, 100), P, 1), P, 149)
    assert_same_state(whole, split)


def test_fluid_keeps_a_delaunay_triangulation():
    fluid = spv.Params(p0=4.0, v0=1.0, dr=1.0)
    s = spv.run(spv.init(100, fluid, rng=1), fluid, 2000)
    areas, perims = spv.geometry(s)
    ref_a, ref_p = ref.areas_perimeters(s.positions, s.box)
    np.testing.assert_allclose(areas, ref_a, rtol=1e-9)
    np.testing.assert_allclose(perims, ref_p, rtol=1e-9)


def test_unwrapped_displacements_track_wrapped_positions():
    s0 = spv.init(50, spv.Params(v0=1.0, p0=4.0), rng=2)
    s1 = spv.run(s0, spv.Params(v0=1.0, p0=4.0), 2000)
    moved = s0.positions + s1.displacements
    np.testing.assert_allclose(np.mod(moved, s1.box), s1.positions, atol=1e-9)
    assert np.any(np.abs(moved - s1.positions) > s1.box[0] / 2)  # some cells wrapped


class Killed(Exception):
    pass


def test_checkpoint_resume_is_bit_identical(tmp_path, monkeypatch):
    s0 = spv.init(50, P, rng=5)
    full = spv.simulate(s0, P, 500, out=tmp_path / "full", save_every=50)
    # Kill the second run at its fourth save, after the frames, before the checkpoint.
    real_save = trj._save_checkpoint
    calls = {"n": 0}

    def dying_save(path, state):
        calls["n"] += 1
        if calls["n"] == 4:
            raise Killed
        real_save(path, state)

    monkeypatch.setattr(trj, "_save_checkpoint", dying_save)
    with pytest.raises(Killed):
        spv.simulate(s0, P, 500, out=tmp_path / "part", save_every=50)
    monkeypatch.setattr(trj, "_save_checkpoint", real_save)
    resumed = spv.resume(tmp_path / "part")
    assert_same_state(full, resumed)
    a = spv.read_trajectory(tmp_path / "full")
    b = spv.read_trajectory(tmp_path / "part")
    np.testing.assert_array_equal(a.steps, np.arange(0, 501, 50))
    np.testing.assert_array_equal(a.steps, b.steps)
    for name in ("positions", "displacements", "theta", "areas", "perimeters"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_allclose(a.areas.sum(axis=1), np.prod(s0.box), rtol=1e-12)
    # Resuming a finished run changes nothing.
    assert_same_state(spv.resume(tmp_path / "full"), full)


def test_trajectory_chunks_and_tail(tmp_path, monkeypatch):
    monkeypatch.setattr(trj, "_CHUNK_BYTES", 50 * 7 * 8 * 3)  # three frames per chunk
    s0 = spv.init(50, P, rng=6)
    spv.simulate(s0, P, 70, out=tmp_path, save_every=10)
    assert len(sorted(tmp_path.glob("frames_[0-9]*.npz"))) == 2
    assert (tmp_path / "frames_tail.npz").exists()
    t = spv.read_trajectory(tmp_path)
    np.testing.assert_array_equal(t.steps, np.arange(0, 71, 10))
    np.testing.assert_allclose(t.times, t.steps * P.dt)


def test_simulate_refuses_to_overwrite(tmp_path):
    s0 = spv.init(20, P, rng=1)
    spv.simulate(s0, P, 10, out=tmp_path, save_every=5)
    with pytest.raises(InputError, match="resume"):
        spv.simulate(s0, P, 10, out=tmp_path, save_every=5)
    spv.simulate(s0, P, 10, out=tmp_path, save_every=5, overwrite=True)


def test_resume_of_a_non_trajectory_is_clear(tmp_path):
    with pytest.raises(InputError, match="run.json"):
        spv.resume(tmp_path)
    (tmp_path / "run.json").write_text("{not json")
    with pytest.raises(InputError, match="run.json"):
        spv.resume(tmp_path)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"dt": -0.01}, "dt"), ({"dt": 0}, "dt"), ({"mu": 0}, "mu"), ({"kp": -1}, "kp"),
     ({"a0": float("nan")}, "a0"), ({"v0": "fast"}, "v0")],
)
def test_bad_params_name_the_parameter(kwargs, match):
    with pytest.raises(InputError, match=match):
        spv.Params(**kwargs)


def test_bad_run_arguments():
    with pytest.raises(InputError, match=r"n_cells must be an integer >= 16; got 8"):
        spv.init(8, P, rng=0)
    with pytest.raises(InputError, match="n_cells"):
        spv.init(20.5, P, rng=0)
    s = spv.init(20, P, rng=0)
    with pytest.raises(InputError, match="n_steps"):
        spv.run(s, P, -1)
    with pytest.raises(InputError, match="params"):
        spv.run(s, {"dt": 0.01}, 1)
    with pytest.raises(InputError, match="theta"):
        spv.from_positions(s.positions, s.box, theta=np.zeros(3))


def test_seed_is_the_noise_key_in_both_constructors():
    # init draws its noise key from rng unless one is given; from_positions takes it as is.
    a = spv.init(40, P, rng=4, seed=123)
    b = spv.init(40, P, rng=4)
    assert a.seed == 123 and b.seed != 123
    np.testing.assert_array_equal(a.positions, b.positions)
    c = spv.from_positions(a.positions, a.box, theta=a.theta, seed=123)
    assert c.seed == 123
    np.testing.assert_array_equal(spv.run(a, P, 20).positions, spv.run(c, P, 20).positions)
    for bad in (-1, 2**64, 1.5, True):
        with pytest.raises(InputError, match="seed must be an integer in 0 .. 2\\*\\*64 - 1"):
            spv.from_positions(a.positions, a.box, seed=bad)
        with pytest.raises(InputError, match="seed"):
            spv.init(40, P, rng=4, seed=bad)


def test_params_from_dict_and_run_checks():
    assert spv.Params.from_dict({"p0": 3.9}) == spv.Params(p0=3.9)
    with pytest.raises(InputError, match=r"case x: unknown params \['P0'\]; valid are"):
        spv.Params.from_dict({"P0": 3.9}, source="case x")
    with pytest.raises(InputError, match="Params.dt must be a positive finite number.*> 0"):
        spv.Params(dt=-1.0)
    assert spv.check_n_cells(spv.MIN_CELLS) == spv.MIN_CELLS
    with pytest.raises(InputError, match=f"n_cells must be an integer >= {spv.MIN_CELLS}"):
        spv.check_n_cells(spv.MIN_CELLS - 1)
    assert spv.check_seed(np.uint64(2**64 - 1)) == 2**64 - 1
