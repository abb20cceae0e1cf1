"""Synthetic experiments: cases, ground truth consistency, realism options, files on disk."""

import json

import numpy as np
import pandas as pd
import pytest
import tifffile

from tfminfer import InputError
from tfminfer import stress as st
from tfminfer.io import read_traction
from tfminfer.synthetic import experiment as ex


@pytest.fixture(scope="module")
def ci():
    return ex.make_experiment(ex.load_case("ci"))


def test_bundled_cases_are_the_papers():
    assert {"ci", "liquid", "solid"} <= set(ex.case_names())
    solid, liquid = ex.load_case("solid"), ex.load_case("liquid")
    assert (solid.params.v0, solid.params.p0, solid.params.dr) == (0.5, 3.3, 0.1)
    assert solid.n_cells == 400
    assert (liquid.params.v0, liquid.params.p0, liquid.params.dr) == (0.5, 3.8, 0.1)
    assert ex.load_case("ci", n_frames=5).n_frames == 5


def test_case_errors(tmp_path):
    with pytest.raises(InputError, match="bundled cases"):
        ex.load_case("no-such-case")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"name": "bad", "elementsize": 1.0}))
    with pytest.raises(InputError, match="unknown case fields"):
        ex.load_case(bad)
    bad.write_text(json.dumps({"name": "bad", "element_size": -1.0}))
    with pytest.raises(InputError, match="element_size"):
        ex.load_case(bad)
    bad.write_text("{oops")
    with pytest.raises(InputError, match="JSON"):
        ex.load_case(bad)


def test_frames_are_consistent(ci):
    assert len(ci.frames) == 3
    steps = [f.step for f in ci.frames]
    assert steps == [2000, 2050, 2100]
    for f in ci.frames:
        # Exact tractions of a periodic tissue balance to round-off.
        np.testing.assert_allclose(f.exact_field.net_force(), 0, atol=1e-12)
        np.testing.assert_allclose(f.vertex_tractions.sum(axis=0), 0, atol=1e-12)
        # The image is confluent: every pixel has a cell, labels are cell index + 1.
        assert set(np.unique(f.labels)) == set(range(1, 65))
        assert (f.labels > 0).all()
        assert f.membrane.dtype == np.uint16 and f.membrane.shape == f.labels.shape
        np.testing.assert_allclose(
            f.tissue.normal,
            st.virial_normal_stress(f.truth.areas, f.truth.perimeters, ka=1, kp=1, a0=1, p0=3.8),
            rtol=1e-12)
    assert ci.pixel_size == pytest.approx(ci.frames[0].network.box[0] / 142, rel=0.01)


def test_smoothing_keeps_the_net_force_and_noise_has_the_asked_snr(ci):
    field = ci.frames[0].exact_field
    smooth = ex.smooth_tractions(field, sigma=0.5, periodic=True)
    np.testing.assert_allclose(smooth.forces().sum(axis=(0, 1)), field.forces().sum(axis=(0, 1)),
                               atol=1e-12)
    assert np.abs(smooth.tx).max() < np.abs(field.tx).max()
    noisy = ex.add_traction_noise(field, snr=2.0, rng=5)
    again = ex.add_traction_noise(field, snr=2.0, rng=5)
    np.testing.assert_array_equal(noisy.tx, again.tx)
    rms = np.sqrt(np.mean(field.tx**2 + field.ty**2) / 2)
    resid = np.concatenate([(noisy.tx - field.tx).ravel(), (noisy.ty - field.ty).ravel()])
    # 450 Gaussian samples: the sample std is within 10 % of sigma (3.0 standard errors).
    assert resid.std() == pytest.approx(rms / 2.0, rel=0.1)
    assert noisy.metadata["snr"] == 2.0 and not noisy.metadata["exact"]


def test_written_files_round_trip(ci, tmp_path):
    meta = ex.write_experiment(ci, tmp_path)
    assert meta["n_frames"] == 3 and "simulation units" in meta["units"]["length"]
    on_disk = json.loads((tmp_path / "metadata.json").read_text())
    assert on_disk["case"]["name"] == "ci"
    f0 = ci.frames[0]
    back = read_traction(tmp_path / "traction_0000.csv")
    np.testing.assert_allclose(back.tx, f0.field.tx, rtol=1e-15, atol=1e-300)
    np.testing.assert_allclose(back.x, f0.field.x)
    with tifffile.TiffFile(tmp_path / "labels.tif") as tif:
        labels = tif.asarray()
        res = tif.pages[0].tags["XResolution"].value
    assert labels.shape == (3, *f0.labels.shape)
    np.testing.assert_array_equal(labels[0], f0.labels)
    assert res[0] / res[1] == pytest.approx(1 / ci.pixel_size, rel=1e-6)
    cells = pd.read_csv(tmp_path / "truth_cells.csv")
    assert len(cells) == 3 * 64 and "sigma_n_sim" in cells
    np.testing.assert_allclose(cells.query("frame == 0")["pressure_sim"], f0.truth.pressure)
    tissue = pd.read_csv(tmp_path / "truth_tissue.csv")
    np.testing.assert_allclose(tissue["sigma_n_sim"][0], f0.tissue.normal)


def test_too_coarse_pixels_are_refused():
    with pytest.raises(InputError, match="pixel"):
        ex.make_experiment(ex.load_case("ci", px_per_diameter=3.0, n_frames=1, relax_steps=0))


def test_experiment_is_reproducible():
    case = ex.load_case("ci", n_frames=1, relax_steps=200)
    a, b = ex.make_experiment(case), ex.make_experiment(case)
    np.testing.assert_array_equal(a.frames[0].membrane, b.frames[0].membrane)
    np.testing.assert_array_equal(a.frames[0].network.vertices, b.frames[0].network.vertices)


def test_writing_replaces_an_experiment_but_not_other_folders(ci, tmp_path):
    out = tmp_path / "exp"
    ex.write_experiment(ci, out)
    (out / "traction_0009.csv").write_text("left from a longer experiment")
    ex.write_experiment(ci, out)  # replaced whole: the stray frame is gone
    assert not (out / "traction_0009.csv").exists()
    results = tmp_path / "results"
    results.mkdir()
    (results / "metadata.json").write_text(json.dumps({"format": "tfminfer-results/1"}))
    (results / "cells.csv").write_text("frame,cell\n")
    with pytest.raises(InputError, match="not tfminfer synthetic experiment"):
        ex.write_experiment(ci, results)
    assert (results / "cells.csv").read_text() == "frame,cell\n"


def test_a_case_file_that_is_not_an_object_is_refused(tmp_path):
    # A JSON list used to end in AttributeError: 'list' object has no attribute 'update'.
    path = tmp_path / "case.json"
    path.write_text("[1, 2]")
    with pytest.raises(InputError, match="JSON object"):
        ex.load_case(path)
