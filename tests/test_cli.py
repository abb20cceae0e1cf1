"""The command line: demo, simulate, resume, and clear errors."""

import json

import numpy as np
import pytest
import tifffile

from tfminfer import spv
from tfminfer.cli import main


def test_simulate_refuses_a_tissue_that_cannot_fit_by_its_flag(tmp_path, capsys):
    for n, said in (("-5", "got -5"), ("100000000000", "would need about")):
        assert main(["simulate", "--cells", n, "--out", str(tmp_path / "r"), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert said in err and "--cells" in err
    assert not (tmp_path / "r").exists()


def test_simulate_and_resume(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["simulate", "--cells", "30", "--p0", "3.9", "--v0", "0.2", "--steps", "60",
            "--save-every", "20", "--seed", "3", "--out", str(out), "--quiet"]
    assert main(args) == 0
    assert "step 60" in capsys.readouterr().out
    meta = json.loads((out / "run.json").read_text())
    assert meta["params"]["p0"] == 3.9 and meta["n_steps"] == 60
    assert meta["init_seed"] == 3  # the user's seed, beside the derived noise key
    traj = spv.read_trajectory(out)
    np.testing.assert_array_equal(traj.steps, [0, 20, 40, 60])
    assert main(["simulate", "--resume", "--out", str(out), "--quiet"]) == 0
    # A second run into the same folder is refused with a hint, not overwritten.
    assert main(args) == 2
    assert "--resume" in capsys.readouterr().err


def test_bad_parameter_is_a_clear_error(tmp_path, capsys):
    code = main(["simulate", "--cells", "30", "--dt", "-1", "--out", str(tmp_path), "--quiet"])
    assert code == 2
    err = capsys.readouterr().err
    assert "dt" in err and "> 0" in err


@pytest.mark.slow
def test_demo_runs_and_tells_solid_from_fluid(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "solid" in text and "fluid" in text
    summary = json.loads((tmp_path / "summary.json").read_text())
    solid, fluid = summary["cases"]["solid"], summary["cases"]["fluid"]
    # The demo's short run (200 time units) still separates the phases by more
    # than an order of magnitude in D_eff; see test_spv_physics for the tight checks.
    assert fluid["d_eff"] > 10 * solid["d_eff"]
    assert 3.78 < solid["shape_index"] < 3.86
    assert 0 < fluid["shape_index"] - 4.0 < 0.02
    assert (tmp_path / "solid" / "checkpoint.npz").exists()
    assert summary["synthetic"]["n_frames"] == 3
    for name in ("membrane.tif", "labels.tif", "traction_0000.csv", "truth_cells.csv"):
        assert (tmp_path / "synthetic" / name).exists()
    # The whole pipeline ran on the synthetic files and agrees with the truth
    # (measured R^2 0.96 for sigma_n; docs/validation/pipeline.md).
    agreement = summary["pipeline_agreement"]
    assert agreement["cells_matched"] > 100 and agreement["sigma_n_r2"] > 0.9
    for name in ("cells.csv", "sigma_n.tif", "stress_map_0000.png", "metadata.json"):
        assert (tmp_path / "pipeline" / name).exists()
    assert "pipeline" in text


def test_synthesize_writes_an_experiment(tmp_path, capsys):
    assert main(["synthesize", "ci", "--frames", "1", "--out", str(tmp_path), "--quiet"]) == 0
    assert "64 cells, 1 frame(s)" in capsys.readouterr().out
    assert (tmp_path / "metadata.json").exists()
    assert main(["synthesize", "nope", "--out", str(tmp_path)]) == 2
    assert "bundled cases" in capsys.readouterr().err


def test_sweep_writes_a_table_and_refuses_bad_grids(tmp_path, capsys):
    import pandas as pd

    out = tmp_path / "sweep.csv"
    args = ["sweep", "--v0", "0.3", "--p0", "3.7", "3.9", "--cells", "36", "--steps", "1000",
            "--relax", "100", "--sample-every", "25", "--mean-area", "2", "--workers", "1",
            "--out", str(out), "--quiet"]
    assert main([*args, "--figure", str(tmp_path / "maps.png")]) == 0
    assert "2 points" in capsys.readouterr().out
    assert (tmp_path / "maps.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = pd.read_csv(out)
    assert sorted(table.p0) == [3.7, 3.9] and (table.area == 72).all()
    assert main([*args[:4], "-3.7", *args[6:]]) == 2
    assert "p0" in capsys.readouterr().err


def test_messages_name_the_flags_not_the_python_arguments(tmp_path, capsys):
    # A bare traction grid without coordinates: the reader asks for grid_step=..., which
    # the command line calls --traction-grid-step.
    labels = np.zeros((40, 40), dtype=np.uint16)
    labels[:, :20], labels[:, 20:] = 1, 2
    tifffile.imwrite(tmp_path / "labels.tif", labels)
    np.save(tmp_path / "05tx.npy", np.ones((8, 8)))
    np.save(tmp_path / "05ty.npy", np.zeros((8, 8)))
    code = main(["infer", "--labels", str(tmp_path / "labels.tif"), "--traction",
                 str(tmp_path / "05tx.npy"), "--pixel-size", "1", "--out",
                 str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "--traction-grid-step" in err and "grid_step=" not in err


def test_progress_names_the_stage_of_a_single_frame(tmp_path, capsys):
    # A one-frame run showed "infer 0/1" for the whole frame.
    labels = np.zeros((60, 60), dtype=np.uint16)
    labels[:, :20], labels[:, 20:40], labels[:, 40:] = 1, 2, 3
    labels[30:, 20:40] = 4
    tifffile.imwrite(tmp_path / "labels.tif", labels)
    assert main(["infer", "--labels", str(tmp_path / "labels.tif"), "--pixel-size", "1",
                 "--out", str(tmp_path / "out"), "--no-figures"]) == 0
    err = capsys.readouterr().err
    assert "frame 1/1: extract" in err and "frame 1/1: infer" in err


def test_a_negative_seed_is_a_clear_error(tmp_path, capsys):
    # It ended in a traceback from the random generator.
    code = main(["simulate", "--seed", "-1", "--n-cells", "20", "--steps", "10", "--out",
                 str(tmp_path / "run")])
    assert code == 2 and "--seed must be an integer" in capsys.readouterr().err


def test_image_shape_and_variables_flags_reach_the_readers(tmp_path, capsys):
    # The readers' image_shape= and variables= had no flags: the messages named Python.
    labels = np.zeros((40, 40), dtype=np.uint16)
    labels[:, :20], labels[:, 20:] = 1, 2
    tifffile.imwrite(tmp_path / "labels.tif", labels)
    np.save(tmp_path / "05tx.npy", np.ones((8, 8)))
    np.save(tmp_path / "05ty.npy", np.zeros((8, 8)))
    base = ["infer", "--labels", str(tmp_path / "labels.tif"), "--pixel-size", "1",
            "--no-figures", "--quiet", "--workers", "1", "--psf", "0"]
    assert main([*base, "--traction", str(tmp_path / "05tx.npy"), "--image-shape", "40", "40",
                 "--out", str(tmp_path / "a")]) == 0, capsys.readouterr().err
    meta = (tmp_path / "a" / "metadata.json").read_text()
    assert '"traction_image_shape_px": [\n      40,\n      40\n    ]' in meta
    np.savez(tmp_path / "odd.npz", forcex=np.ones((8, 8)), forcey=np.zeros((8, 8)))
    assert main([*base, "--traction", str(tmp_path / "odd.npz"), "--traction-grid-step", "5",
                 "--out", str(tmp_path / "b")]) == 2
    assert "--variables" in capsys.readouterr().err
    assert main([*base, "--traction", str(tmp_path / "odd.npz"), "--traction-grid-step", "5",
                 "--variables", "tx=forcex", "ty=forcey", "--out", str(tmp_path / "b")]) == 0
    assert main([*base, "--traction", str(tmp_path / "odd.npz"), "--variables", "tx",
                 "--out", str(tmp_path / "c")]) == 2
    assert "ROLE=NAME" in capsys.readouterr().err


def test_mask_value_flags_reach_the_reader_and_no_message_names_python(tmp_path, capsys):
    # A pyTFM-style mask drawn with 3 (outline) and 4 (borders): the reader's message
    # named outline_value= and boundary_value=, which the command line had no flags for.
    mask = np.zeros((60, 60), dtype=np.uint8)
    mask[3, 3:57] = mask[56, 3:57] = mask[3:57, 3] = mask[3:57, 56] = 3
    mask[8, 8:52] = mask[51, 8:52] = mask[8:52, 8] = mask[8:52, 51] = 4
    mask[8:52, 30] = 4
    tifffile.imwrite(tmp_path / "mask.tif", mask)
    base = ["infer", "--labels", str(tmp_path / "mask.tif"), "--label-kind", "pytfm",
            "--pixel-size", "1", "--no-figures", "--quiet", "--workers", "1"]
    assert main([*base, "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert "--outline-value V" in err and "--boundary-value V" in err and "_value=" not in err
    assert main([*base, "--outline-value", "3", "--boundary-value", "4",
                 "--out", str(tmp_path / "b")]) == 0, capsys.readouterr().err
    cells = (tmp_path / "b" / "cells.csv").read_text().splitlines()
    assert len(cells) == 3  # header and the two cells either side of the border
    meta = (tmp_path / "b" / "metadata.json").read_text()
    assert '"boundary_value": 4' in meta and '"outline_value": 3' in meta
    # A binary file named .csv: the message says what to do on the command line.
    (tmp_path / "t.csv").write_bytes(b"\x00\x01" * 100)
    assert main([*base, "--outline-value", "3", "--boundary-value", "4", "--traction",
                 str(tmp_path / "t.csv"), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert "format=" not in err and "extension of its format" in err


def test_a_usage_error_is_two_lines_not_the_whole_usage_block(capsys):
    # The usage block of `infer` runs to 30 lines before the one that says what is wrong.
    with pytest.raises(SystemExit) as exit_:
        main(["infer", "--labels", "x.tif"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2
    assert err.splitlines() == ["tfminfer infer: error: the following arguments are required: "
                                "--out", "(tfminfer infer --help lists the options)"]
