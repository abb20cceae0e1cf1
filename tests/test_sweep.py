"""Sweeps: one row per point, reproducible, resumable, same result on any worker."""

import numpy as np
import pandas as pd
import pytest

from tfminfer import InputError
from tfminfer import sweep as sw

SPEC = dict(v0=(0.3,), p0=(3.6, 4.0), n_cells=36, n_steps=2000, relax_steps=200,
            sample_every=50)


def test_rows_and_resume(tmp_path, monkeypatch):
    spec = sw.SweepSpec(**SPEC)
    table = sw.run_sweep(spec, out=tmp_path / "s.csv", workers=1)
    assert len(table) == 2 and set(table["p0"]) == {3.6, 4.0}
    assert {"q", "d_eff", "sigma_n_int", "sigma_n_swim", "tau_m", "eta_eff",
            "tau_traction_euler", "tau_traction_lagrange"} <= set(table.columns)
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


def test_dask_local_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    spec = sw.SweepSpec(**{**SPEC, "p0": (3.8,)})
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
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
    sw.run_sweep(sw.SweepSpec(**{**SPEC, "p0": (3.8,)}), out=tmp_path / "s.csv", workers=1)
    with pytest.raises(InputError, match="different sweep"):
        sw.run_sweep(sw.SweepSpec(**{**SPEC, "p0": (3.9,)}), out=tmp_path / "s.csv")
    assert np.isfinite(pd.read_csv(tmp_path / "s.csv")["q"]).all()
