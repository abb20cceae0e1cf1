"""Issue 14 hardening of the simulator and of large inference systems.

What a user typed is what the records say (the ``--seed`` beside the noise key
derived from it), impossible cell counts are refused before anything is
allocated, and standard errors of unknowns that only the prior pins are
computed without dividing by their zero data columns.
"""

import dataclasses
import json
import tracemalloc
import warnings

import numpy as np
import pytest

from tfminfer import InputError, spv
from tfminfer import inference as inf
from tfminfer import stress as st
from tfminfer.cli import main
from tfminfer.spv import params as spv_params
from tfminfer.synthetic import experiment as ex
from tfminfer.synthetic import tractions as tr

P = spv.Params()


# ---- the seed a trajectory records ------------------------------------------------------------
def test_run_json_records_the_seed_the_state_was_made_from(tmp_path):
    state = spv.init(20, P, rng=1)
    spv.simulate(state, P, 4, out=tmp_path / "a", save_every=2, init_seed=1)
    meta = json.loads((tmp_path / "a" / "run.json").read_text())
    assert meta["init_seed"] == 1
    assert meta["seed"] == str(state.seed) != "1"  # the derived noise key, as before
    # Round trip: the recorded seed makes the same initial state and noise key again.
    again = spv.init(meta["n_cells"], P, rng=meta["init_seed"])
    np.testing.assert_array_equal(again.positions, state.positions)
    assert str(again.seed) == meta["seed"]
    # Extending the run keeps the record.
    spv.resume(tmp_path / "a", n_steps=6)
    assert json.loads((tmp_path / "a" / "run.json").read_text())["init_seed"] == 1


def test_init_seed_sequences_default_and_bad_values(tmp_path):
    state = spv.init(20, P, rng=[7, 2])
    spv.simulate(state, P, 2, out=tmp_path / "seq", save_every=2, init_seed=(7, 2))
    assert json.loads((tmp_path / "seq" / "run.json").read_text())["init_seed"] == [7, 2]
    spv.simulate(state, P, 2, out=tmp_path / "none", save_every=2)
    assert json.loads((tmp_path / "none" / "run.json").read_text())["init_seed"] is None
    for bad in (-1, 1.5, True, "1", np.random.default_rng(1), [1, -2]):
        with pytest.raises(InputError, match="init_seed"):
            spv.simulate(state, P, 2, out=tmp_path / "bad", save_every=2, init_seed=bad)
    assert not (tmp_path / "bad").exists()  # refused before the folder is made


# ---- cell counts ----------------------------------------------------------------------------
def test_negative_cell_count_names_the_value_without_a_warning(capsys, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # sqrt(-5) of the box used to leak a RuntimeWarning
        with pytest.raises(InputError, match=r"n_cells must be an integer >= 16; got -5"):
            spv.init(-5, P, rng=0)
    assert main(["simulate", "--cells", "-5", "--out", str(tmp_path / "r"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "got -5" in err and "warning" not in err  # it said "got 0" after a warning
    assert not (tmp_path / "r").exists()


def test_cell_count_beyond_memory_is_refused_with_what_it_needs(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(spv_params, "available_memory", lambda: 2**30)
    # 10^6 cells x 2048 bytes = 1.91 GiB > 1 GiB; 2^30 / 2048 = 524288 cells fit.
    with pytest.raises(InputError, match=r"n_cells 1000000 would need about 1\.91 GiB .*"
                                         r"1 GiB are available; use at most 524288 cells"):
        spv.check_n_cells(10**6)
    assert spv.check_n_cells(524288) == 524288
    code = main(["simulate", "--cells", "100000000", "--out", str(tmp_path / "r"), "--quiet"])
    assert code == 2  # was a MemoryError traceback
    assert "would need about 191 GiB" in capsys.readouterr().err
    # Unknown memory: only the lower bound applies.
    monkeypatch.setattr(spv_params, "available_memory", lambda: None)
    assert spv.check_n_cells(10**9) == 10**9


def test_an_impossible_tissue_is_refused_before_allocating():
    # 10^12 cells need 1.8 PiB: no machine has it, and nothing of that size is allocated.
    if spv.available_memory() is None:
        pytest.skip("this system does not say how much memory it has")
    tracemalloc.start()
    try:
        with pytest.raises(InputError, match="would need about"):
            spv.init(10**12, P, rng=0)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 2**20


def test_available_memory_is_a_positive_byte_count():
    free = spv.available_memory()
    assert free is None or (isinstance(free, int) and free > 0)


# ---- large systems: standard errors of prior-pinned unknowns --------------------------------
def test_diagonal_errors_of_prior_pinned_unknowns_are_finite_and_exact():
    # Cells with no usable traction under them (here a masked 3 x 3 cell-diameter patch;
    # in a real frame, e.g. where the traction field is cut) have a zero data column: only
    # the smoothness prior pins them. The diagonal bound that large systems use divided
    # sigma^2 by the data column's squared norm alone, 0 for those cells: a divide-by-zero
    # RuntimeWarning on a 5 140-cell frame and infinite errors. The bound is
    # sigma^2 / diag(A'A + w^2 L'L).
    params = spv.Params(p0=3.8, v0=0.5, dr=0.1)
    net = spv.to_network(spv.run(spv.init(100, params, rng=4), params, 1000))
    truth = st.shape_stress(net, ka=1, kp=1, a0=1, p0=3.8)
    side = net.box[0]
    h = side / round(side / (0.5 * np.sqrt(4 / np.pi)))
    exact = tr.grid_tractions(net, truth.pressure, truth.edge_tension, element_size=h)
    field = ex.add_traction_noise(exact, snr=10, rng=np.random.default_rng(1))
    mask = np.ones(field.shape, dtype=bool)
    mask[6:12, 6:12] = False
    field = dataclasses.replace(field, mask=mask)
    w = 0.05
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = inf.infer(net, field, regularization=w, uncertainty="diagonal")
    assert r.stderr_method == "diagonal"
    a = r.system.matrix.tocsc()
    data_norm2 = np.asarray(a.multiply(a).sum(axis=0)).ravel()
    prior = inf._prior_matrix(r.system, "smooth")
    prior_norm2 = np.asarray(prior.multiply(prior).sum(axis=0)).ravel()
    pinned = r.determined & (data_norm2 <= 1e-24 * data_norm2.max())
    assert pinned.sum() == 8  # the case this test is about (4 cells, pressure and tension)
    stderr = np.concatenate([r.pressure_stderr, r.cell_tension_stderr])
    assert np.all(np.isfinite(stderr)) and np.all(stderr > 0)
    sigma2 = r.residual @ r.residual / (a.shape[0] - a.shape[1])
    expected = np.sqrt(sigma2 / (data_norm2 + w**2 * prior_norm2))
    # Same formula from the system's own matrices: only the summation order differs.
    np.testing.assert_allclose(stderr, expected, rtol=1e-10)
