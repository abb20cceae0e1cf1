"""Sweeps: one row per point, reproducible, resumable, same result on any worker."""

import numpy as np
import pandas as pd
import pytest

from tfminfer import InputError, workers
from tfminfer import sweep as sw

SPEC = dict(v0=(0.3,), p0=(3.6, 4.0), n_cells=36, n_steps=2000, relax_steps=200,
            sample_every=50)


def test_rows_and_resume(tmp_path, monkeypatch):
    spec = sw.SweepSpec(**SPEC)
    table = sw.run_sweep(spec, out=tmp_path / "s.csv", workers=1)
    assert len(table) == 2 and set(table["p0"]) == {3.6, 4.0}
    assert {"q", "d_eff", "sigma_n_int", "sigma_n_swim", "tau_m", "eta_eff",
            "tau_traction_euler", "tau_traction_lagrange"} <= set(table.columns)
    # Correlation times are only searched within half the record.
    half = SPEC["n_steps"] * 0.01 / 2
    for col in ("tau_m", "tau_traction_euler", "tau_traction_lagrange"):
        reached = table[f"{col}_reached"].astype(bool)
        assert (table.loc[reached, col] <= half).all() and table.loc[~reached, col].isna().all()
    # The swim stress is extensile, the interaction stress of these tissues contractile.
    assert (table["sigma_n_swim"] < 0).all() and (table["sigma_n_int"] > 0).all()
    # A rerun computes nothing: finished points are read back from the table.
    calls = []
    monkeypatch.setattr(sw, "run_point", lambda p, s: calls.append(p))
    again = sw.run_sweep(spec, out=tmp_path / "s.csv", workers=1)
    assert calls == []
    pd.testing.assert_frame_equal(again, table)


def test_points_do_not_depend_on_the_worker(tmp_path):
    spec = sw.SweepSpec(**SPEC)
    serial = sw.run_sweep(spec, out=tmp_path / "a.csv", workers=1)
    parallel = sw.run_sweep(spec, out=tmp_path / "b.csv", workers=2)
    pd.testing.assert_frame_equal(serial, parallel)


def test_a_point_does_not_depend_on_the_rest_of_the_grid(tmp_path):
    # the seed follows the parameters, not the position in the grid
    both = sw.run_sweep(sw.SweepSpec(**SPEC), out=tmp_path / "a.csv", workers=1)
    alone = sw.run_sweep(sw.SweepSpec(**{**SPEC, "p0": (4.0,)}), out=tmp_path / "b.csv",
                         workers=1)
    pd.testing.assert_frame_equal(both[both.p0 == 4.0].reset_index(drop=True), alone)
    other = sw.run_sweep(sw.SweepSpec(**{**SPEC, "p0": (4.0,), "seed": 1}),
                         out=tmp_path / "c.csv", workers=1)
    assert other.q[0] != alone.q[0]


def test_a0_changes_the_preferred_area_not_the_density(tmp_path):
    spec = sw.SweepSpec(**{**SPEC, "p0": (3.8,), "a0": (0.8, 1.2), "mean_area": 1.5})
    table = sw.run_sweep(spec, out=tmp_path / "s.csv", workers=1)
    np.testing.assert_allclose(table["area"], 36 * 1.5)
    # A0 only offsets the pressure: sigma_n = (1/A_T) sum 2 K_A A_i (A_i - A0) + (perimeter
    # terms independent of A0), so d sigma_n / d A0 = -2 K_A whatever the density. The runs
    # differ in their seeds too: the slope holds within the block errors of the two means.
    t = table.sort_values("a0")
    slope = np.diff(t.sigma_n_int)[0] / 0.4
    tol = 3 * np.hypot(*t.sigma_n_int_err) / 0.4
    assert slope == pytest.approx(-2.0, abs=max(tol, 0.05))
    with pytest.raises(InputError, match="mean_area"):
        sw.SweepSpec(**{**SPEC, "mean_area": 0.0})


def test_block_errors_are_reported(tmp_path):
    table = sw.run_sweep(sw.SweepSpec(**{**SPEC, "p0": (4.0,)}), out=tmp_path / "s.csv",
                         workers=1)
    # 40 samples fill 5 blocks: every mean, the swim and total ones included, gets a finite,
    # positive error (NaN would mean the series was too short, 0 a constant series)
    for col in ("q", "sigma_n_int", "sigma_n_swim", "sigma_n_total"):
        err = table[f"{col}_err"][0]
        assert np.isfinite(err) and err > 0


def test_resume_recognises_grids_with_long_decimals(tmp_path, monkeypatch):
    p0 = tuple(np.linspace(3.6, 4.0, 3) + 1e-12)  # values that "%.10g" would not round-trip
    spec = sw.SweepSpec(**{**SPEC, "p0": p0})
    table = sw.run_sweep(spec, out=tmp_path / "s.csv", workers=1)
    assert sorted(table.p0) == sorted(p0)
    monkeypatch.setattr(sw, "run_point", lambda p, s: pytest.fail("recomputed a point"))
    assert len(sw.run_sweep(spec, out=tmp_path / "s.csv", workers=1)) == 3


def test_point_seeds_are_distinct_fixed_width_words():
    base = {"v0": 0.2, "p0": 4.5, "dr": 1.0, "a0": 1.0, "seed": 0}
    words = sw.point_seed(base)
    assert len(words) == 10 and all(0 <= w < 2**32 for w in words)
    others = [{**base, "p0": 4.5 + 1e-15}, {**base, "v0": 1e-12}, {**base, "v0": 0.0},
              {**base, "seed": 2**40}, {**base, "dr": 1.0 + 2**-40}]
    assert len({tuple(sw.point_seed(p)) for p in [base, *others]}) == 1 + len(others)


def test_dask_local_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    spec = sw.SweepSpec(**{**SPEC, "p0": (3.8,)})
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=":0") as cluster, \
            distributed.Client(cluster) as client:
        table = sw.run_sweep(spec, out=tmp_path / "d.csv", scheduler=client)
    local = sw.run_sweep(spec, out=tmp_path / "e.csv", workers=1)
    pd.testing.assert_frame_equal(table, local)


def test_bad_sweeps(tmp_path):
    with pytest.raises(InputError, match="dt"):
        sw.SweepSpec(**{**SPEC, "dt": -1.0})
    with pytest.raises(InputError, match="p0"):
        sw.SweepSpec(**{**SPEC, "p0": (-3.0,)})
    with pytest.raises(InputError, match="samples"):
        sw.SweepSpec(**{**SPEC, "n_steps": 100})
    for seed in (-1, 1.7, True):
        with pytest.raises(InputError, match="seed"):
            sw.SweepSpec(**{**SPEC, "seed": seed})
    sw.run_sweep(sw.SweepSpec(**{**SPEC, "p0": (3.8,)}), out=tmp_path / "s.csv", workers=1)
    # ...and says what differs (it said only "s.json differs").
    with pytest.raises(InputError, match=r"different sweep.*p0: \[3\.8\] there, \[3\.9\] now"):
        sw.run_sweep(sw.SweepSpec(**{**SPEC, "p0": (3.9,)}), out=tmp_path / "s.csv")
    # a table from a tfminfer that computed the observables differently is not resumed
    import json

    meta = json.loads((tmp_path / "s.json").read_text())
    del meta["observables"]
    (tmp_path / "s.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="other definitions of the observables"):
        sw.run_sweep(sw.SweepSpec(**{**SPEC, "p0": (3.8,)}), out=tmp_path / "s.csv")
    assert np.isfinite(pd.read_csv(tmp_path / "s.csv")["q"]).all()
    # A sibling record that is not an object (it ended in AttributeError) is no sweep of ours.
    (tmp_path / "t.json").write_text("[1, 2]")
    with pytest.raises(InputError, match="not a JSON object"):
        sw.run_sweep(sw.SweepSpec(**{**SPEC, "p0": (3.8,)}), out=tmp_path / "t.csv")


def test_an_unreachable_scheduler_is_a_clear_error(tmp_path, monkeypatch):
    # (distributed is in the test extras.) Nothing listens on port 1: the client gives up
    # after SCHEDULER_TIMEOUT (30 s before, then an OSError traceback).
    monkeypatch.setattr(workers, "SCHEDULER_TIMEOUT", "1s")
    with pytest.raises(InputError, match="cannot reach the dask scheduler"):
        sw.run_sweep(sw.SweepSpec(**{**SPEC, "p0": (3.8,)}), out=tmp_path / "s.csv",
                     scheduler="tcp://127.0.0.1:1")


def test_spec_defaults_and_checks_are_those_of_params():
    from tfminfer import spv

    spec, model = sw.SweepSpec(), spv.Params()
    assert (spec.v0, spec.p0, spec.dr, spec.a0, spec.dt) == \
        ((model.v0,), (model.p0,), (model.dr,), (model.a0,), model.dt)
    point = {**spec.points()[0], "v0": 0.3}
    assert spec.params(point) == spv.Params(v0=0.3, p0=model.p0, dr=model.dr, a0=model.a0,
                                            dt=model.dt)
    with pytest.raises(InputError, match="Params.v0 must be a finite number >= 0"):
        sw.SweepSpec(**{**SPEC, "v0": ("fast",)})
    with pytest.raises(InputError, match=f"sweep n_cells must be an integer >= {spv.MIN_CELLS}"):
        sw.SweepSpec(**{**SPEC, "n_cells": 8})


def test_command_line_flags_use_the_library_names_and_defaults():
    from tfminfer.cli import _parser

    base = ["sweep", "--v0", "0.1", "--p0", "3.8", "--out", "t.csv"]
    new = _parser().parse_args(base + ["--n-cells", "36", "--relax-steps", "5"])
    old = _parser().parse_args(base + ["--cells", "36", "--relax", "5"])
    assert (new.n_cells, new.relax_steps) == (old.n_cells, old.relax_steps) == (36, 5)
    spec = sw.SweepSpec()
    default = _parser().parse_args(base)
    assert (default.n_cells, default.relax_steps, default.dt, default.dr) == \
        (spec.n_cells, spec.relax_steps, spec.dt, list(spec.dr))
    from tfminfer import spv

    sim = _parser().parse_args(["simulate", "--n-cells", "30", "--out", "run"])
    assert sim.n_cells == 30
    assert spv.Params(**{k: getattr(sim, k) for k in spv.Params().to_dict()}) == spv.Params()
