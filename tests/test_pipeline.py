"""End to end: synthetic experiments on disk -> tfminfer infer / run -> tables and maps.

The synthetic ``ci`` case (64 cells, 3 frames) is written to disk and analysed as
a user would: from its label stack or membrane images and its traction field in
each supported file format. Every format must give the same answer as the CSV.
"""

import dataclasses
import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import scipy.io
import tifffile

from tests.test_pytfm_mask import CENTRE, colony_mask
from tests.test_pytfm_mask import write as write_mask
from tests.test_traction import write_mat73
from tfminfer import InputError, pipeline, rheology, timeseries
from tfminfer.cli import main
from tfminfer.continuum import cell_averages
from tfminfer.demo import agreement
from tfminfer.io import (
    read_traction,
    write_calibrated_tiff,
    write_traction_csv,
    write_traction_tiff,
)
from tfminfer.io.tiff import tiff_pixel_size
from tfminfer.pipeline import Options, coarsen
from tfminfer.synthetic import experiment as ex
from tfminfer.traction import TractionField

LENGTH_UM = 10.0  # one simulation length unit in µm (cells ~11 µm across)
TRACTION_PA = 100.0  # one simulation traction unit in Pa


def run(*, traction, out, images=None, labels=None, **options):
    """``pipeline.run`` with the options as keywords, as the CLI's flags give them."""
    return pipeline.run(traction=traction, out=out, images=images, labels=labels,
                        options=Options(**options))


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    exp = ex.make_experiment(ex.load_case("ci"))
    out = tmp_path_factory.mktemp("ci")
    ex.write_experiment(exp, out)
    return exp, out


def physical(field):
    return TractionField(x=field.x * LENGTH_UM, y=field.y * LENGTH_UM,
                         tx=field.tx * TRACTION_PA, ty=field.ty * TRACTION_PA,
                         element_size=field.element_size * LENGTH_UM, length_unit="um",
                         traction_unit="Pa")


@pytest.fixture(scope="module")
def physical_inputs(experiment, tmp_path_factory):
    """The same experiment in µm and Pa, traction fields in several formats."""
    exp, _ = experiment
    out = tmp_path_factory.mktemp("phys")
    fields = [physical(f.field) for f in exp.frames]
    for k, f in enumerate(fields):
        write_traction_csv(f, out / f"t{k}.csv")
    tx = np.stack([f.tx for f in fields])
    ty = np.stack([f.ty for f in fields])
    np.savez(out / "t.npz", tx=tx, ty=ty, x=fields[0].x, y=fields[0].y)
    cells_x, cells_y = np.empty((3, 1), dtype=object), np.empty((3, 1), dtype=object)
    for k in range(3):  # MATLAB cell arrays {3x1} of frames, as PIVlab/TFM toolboxes write
        cells_x[k, 0], cells_y[k, 0] = tx[k], ty[k]
    xx, yy = np.meshgrid(fields[0].x, fields[0].y)
    scipy.io.savemat(out / "t.mat", {"Tx": cells_x, "Ty": cells_y, "x_TFM": xx, "y_TFM": yy})
    write_mat73(out / "t73.mat", {"Tx": list(tx), "Ty": list(ty), "x_TFM": xx, "y_TFM": yy})
    for k, f in enumerate(fields):  # paired TIFF maps per frame, as tfminfer writes them
        write_traction_tiff(f, out / f"t{k}.tif", paired=True)
    pytfm = out / "pytfm"  # pyTFM-style folders of bare npy pairs on a regular grid
    for k, f in enumerate(fields):
        (pytfm / f"{k}").mkdir(parents=True)
        np.save(pytfm / f"{k}" / "05tx.npy", f.tx)
        np.save(pytfm / f"{k}" / "05ty.npy", f.ty)
    labels = np.stack([f.labels for f in exp.frames])
    tifffile.imwrite(out / "labels.tif", labels, photometric="minisblack")
    return exp, out, fields, exp.pixel_size * LENGTH_UM


# Without regularisation the cells along the field-of-view border leave a few
# combinations undetermined; the inference says so with an InferenceWarning.
@pytest.mark.filterwarnings("ignore::tfminfer.inference.InferenceWarning")
def test_infer_from_labels_in_every_format(physical_inputs, tmp_path):
    exp, src, fields, px = physical_inputs
    results = {}
    h = fields[0].element_size
    inputs = {
        "csv": [src / f"t{k}.csv" for k in range(3)],
        "npz": src / "t.npz",
        "mat": src / "t.mat",
        "mat73": src / "t73.mat",
        "tiff": [src / f"t{k}_tx.tif" for k in range(3)],
        "pytfm": [src / "pytfm" / f"{k}" for k in range(3)],
    }
    for name, traction in inputs.items():
        # Coordinates given in um are read as pixels of 1 um; bare pyTFM grids need their step.
        extra = {"traction_pixel_size": 1.0} if name in ("npz", "mat", "mat73") else {}
        if name == "pytfm":
            extra = {"traction_pixel_size": h, "traction_grid_step": 1.0}
        run(labels=src / "labels.tif", traction=traction, out=tmp_path / name, pixel_size=px,
            figures=False, regularization=None, **extra)
        results[name] = pd.read_csv(tmp_path / name / "cells.csv")
    base = results["csv"]
    assert {"track_id", "pressure_nN_per_um", "tension_nN", "sigma_n_nN_per_um",
            "area_um2", "shape_index", "uncertain"} <= set(base.columns)
    for name, table in results.items():
        # TIFF maps store float32 (7 digits), amplified by the system's condition number;
        # relative to the largest tension, as a near-zero tension has no relative digits.
        rtol = 2e-5 if name == "tiff" else 1e-6
        np.testing.assert_allclose(table["tension_nN"], base["tension_nN"], rtol=rtol,
                                   atol=rtol * np.abs(base["tension_nN"]).max(), err_msg=name)
    # Units: tension [nN] = sim tension x traction [Pa] x length^2 [um^2] x 1e-3.
    meta = json.loads((tmp_path / "csv" / "metadata.json").read_text())
    assert meta["units"]["tension"] == "nN" and len(meta["inputs"]) == 4  # labels + 3 CSV


@pytest.mark.filterwarnings("ignore::tfminfer.inference.InferenceWarning")
def test_exact_labels_give_exact_interior_tensions(physical_inputs, tmp_path):
    exp, src, fields, px = physical_inputs
    run(labels=src / "labels.tif", traction=[src / f"t{k}.csv" for k in range(3)],
        out=tmp_path, pixel_size=px, figures=False, regularization=None)
    cells = pd.read_csv(tmp_path / "cells.csv")
    frame = exp.frames[0]
    t0 = cells[(cells["frame"] == 0) & ~cells["uncertain"] & (cells["cell_id"] <= 64)]
    truth = frame.truth.tension[t0["cell_id"].to_numpy() - 1] * TRACTION_PA * LENGTH_UM**2 * 1e-3
    # Extracted polygons have pixel-accurate vertices (about 1/20 of a cell), so the
    # tensions agree to tens of percent cell by cell; their mean to a few percent.
    assert np.median(t0["tension_nN"] / truth) == pytest.approx(1.0, abs=0.15)
    tissue = pd.read_csv(tmp_path / "tissue.csv")
    assert len(tissue) == 3 and "sigma_n_nN_per_um" in tissue


def test_run_segments_tracks_and_is_reproducible(experiment, tmp_path):
    exp, src = experiment
    args = dict(images=src / "membrane.tif",
                traction=[src / f"traction_{k:04d}.csv" for k in range(3)],
                pixel_size=exp.pixel_size, cell_diameter=exp.case.diameter, frame_interval=0.5)
    run(out=tmp_path / "a", **args)
    run(out=tmp_path / "b", **args)
    for name in ("cells.csv", "edges.csv", "tissue.csv", "sigma_n.tif", "labels.tif",
                 "stress_map_0000.png", "metadata.json"):
        a = hashlib.sha256((tmp_path / "a" / name).read_bytes()).hexdigest()
        b = hashlib.sha256((tmp_path / "b" / name).read_bytes()).hexdigest()
        assert a == b, name
    cells = pd.read_csv(tmp_path / "a" / "cells.csv")
    # Tracks: most cells keep their id over the three frames.
    counts = cells.groupby("track_id")["frame"].nunique()
    assert (counts == 3).mean() > 0.8
    score = agreement(exp, tmp_path / "a")
    assert score["cells_matched"] > 100
    # Measured 0.96 with junctions on the membrane ridges (0.80 at pixel corners).
    assert score["sigma_n_r2"] > 0.9
    assert score["tissue_sigma_n"] == pytest.approx(score["tissue_sigma_n_true"], rel=0.15)
    with tifffile.TiffFile(tmp_path / "a" / "sigma_n.tif") as tif:
        assert tif.asarray().dtype == np.float32 and tif.asarray().shape[0] == 3
    # The exported tables feed the rheology directly: frame times and tracked centroids.
    tissue = pd.read_csv(tmp_path / "a" / "tissue.csv")
    time = next(c for c in tissue.columns if c.startswith("time_"))
    assert timeseries.uniform_interval(tissue[time]) == pytest.approx(0.5)
    xy = cells[[next(c for c in cells.columns if c.startswith(f"centroid_{a}_"))
                for a in "xy"]].to_numpy()
    _, tracks = timeseries.track_array(cells["frame"].to_numpy(),
                                       cells["track_id"].to_numpy(), xy)
    lags, m = rheology.msd(tracks, times=tissue[time])
    # lag 1 by hand: every track present in two consecutive frames, each pair once
    direct = []
    for k in (0, 1):
        a = cells[cells.frame == k].set_index("track_id")
        b = cells[cells.frame == k + 1].set_index("track_id")
        common = a.index.intersection(b.index)
        cols = [c for c in cells.columns if c.startswith("centroid_")]
        direct.append(((b.loc[common, cols].to_numpy() - a.loc[common, cols].to_numpy()) ** 2)
                      .sum(axis=1))
    assert lags[1] == pytest.approx(0.5)
    assert m[1] == pytest.approx(np.concatenate(direct).mean(), rel=1e-9)


@pytest.mark.filterwarnings("ignore::tfminfer.inference.InferenceWarning")
def test_cli_infer_and_run(physical_inputs, experiment, tmp_path, capsys):
    exp, src, _, px = physical_inputs
    code = main(["infer", "--labels", str(src / "labels.tif"), "--traction",
                 *[str(src / f"t{k}.csv") for k in range(3)], "--pixel-size", str(px),
                 "--out", str(tmp_path / "i"), "--no-figures", "--quiet"])
    assert code == 0 and "3 frame(s)" in capsys.readouterr().out
    exp2, src2 = experiment
    code = main(["run", "--images", str(src2 / "membrane.tif"), "--traction",
                 str(src2 / "traction_0000.csv"), "--pixel-size", str(exp2.pixel_size),
                 "--cell-diameter", str(exp2.case.diameter), "--out", str(tmp_path / "r"),
                 "--quiet"])
    # One traction file for a three-frame stack: a clear error, exit status 2.
    assert code == 2 and "3 frame(s)" in capsys.readouterr().err


def test_real_world_mistakes(physical_inputs, tmp_path):
    exp, src, fields, px = physical_inputs
    traction = [src / f"t{k}.csv" for k in range(3)]
    out = tmp_path / "out"
    with pytest.raises(InputError, match="pixel size"):
        run(labels=src / "labels.tif", traction=traction, out=out, pixel_size=px * 500)
    with pytest.raises(InputError, match="does not cover"):
        run(labels=src / "labels.tif", traction=traction, out=out, pixel_size=px,
            offset=(200.0, 0.0))
    with pytest.raises(InputError, match="traction input has 2"):
        run(labels=src / "labels.tif", traction=traction[:2], out=out, pixel_size=px)
    bad = tmp_path / "bad.tif"
    bad.write_bytes(b"not a tiff")
    with pytest.raises(InputError, match="bad.tif"):
        run(labels=bad, traction=traction, out=out, pixel_size=px)
    with pytest.raises(InputError, match="either images"):
        run(traction=traction, out=out, pixel_size=px)
    # Runs that failed before any frame was finished leave nothing behind.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.tif"]


def test_coarsen_sums_forces(physical_inputs):
    _, _, fields, _ = physical_inputs
    f = fields[0]
    c = coarsen(f, 2)
    ny, nx = (s // 2 for s in f.shape)
    np.testing.assert_allclose(c.forces().sum(axis=(0, 1)),
                               f.forces()[: 2 * ny, : 2 * nx].sum(axis=(0, 1)), atol=1e-9)
    assert c.element_size == pytest.approx(2 * f.element_size)
    with pytest.raises(InputError, match="positive integer"):
        coarsen(f, 0)


@pytest.mark.filterwarnings("ignore::tfminfer.inference.InferenceWarning")
def test_the_three_steps_are_run_and_the_cli_flags_map_to_options(physical_inputs, tmp_path,
                                                                   capsys):
    exp, src, fields, px = physical_inputs
    traction = [src / f"t{k}.csv" for k in range(3)]
    options = Options(pixel_size=px, figures=False, regularization=None)
    experiment = pipeline.load_experiment(labels=src / "labels.tif", traction=traction,
                                          options=options)
    assert experiment.labels.shape[0] == 3 and len(experiment.fields) == 3
    assert not experiment.segmented and experiment.coarsening_factor is None
    results = pipeline.analyse(experiment, options=options)
    assert len(results.frames) == 3 and set(results.cells["frame"]) == {0, 1, 2}
    pipeline.write_results(results, tmp_path / "steps", experiment=experiment, options=options)
    pipeline.run(labels=src / "labels.tif", traction=traction, out=tmp_path / "run",
                 options=options)
    for name in ("cells.csv", "edges.csv", "tissue.csv", "labels.tif", "metadata.json"):
        assert (tmp_path / "steps" / name).read_bytes() == (tmp_path / "run" / name).read_bytes()
    # --traction-sign -1 and --substrate-on-cells both flip every traction: pressures and
    # tensions change sign, byte for byte the same tables.
    args = ["infer", "--labels", str(src / "labels.tif"), "--traction", *map(str, traction),
            "--pixel-size", str(px), "--regularization", "none", "--no-figures", "--quiet"]
    assert main([*args, "--out", str(tmp_path / "sign"), "--traction-sign", "-1"]) == 0
    assert main([*args, "--out", str(tmp_path / "flag"), "--substrate-on-cells"]) == 0
    with pytest.raises(SystemExit):  # contradictory sign flags are refused by the parser
        main([*args, "--out", str(tmp_path / "both"), "--traction-sign", "1",
              "--substrate-on-cells"])
    assert "not allowed with argument" in capsys.readouterr().err
    flipped = pd.read_csv(tmp_path / "sign" / "cells.csv")
    assert flipped.equals(pd.read_csv(tmp_path / "flag" / "cells.csv"))
    plain = pd.read_csv(tmp_path / "run" / "cells.csv")
    np.testing.assert_allclose(flipped["tension_nN"], -plain["tension_nN"], rtol=1e-9,
                               atol=1e-12 * plain["tension_nN"].abs().max())
    meta = json.loads((tmp_path / "sign" / "metadata.json").read_text())
    assert meta["parameters"]["traction_sign"] == -1


@pytest.mark.parametrize("kwargs, match", [
    ({"pixel_size": 0}, "pixel_size must be a positive"),
    ({"pixel_size": 1, "traction_sign": 2}, "traction_sign must be 1 or -1"),
    ({"pixel_size": 1, "outside": "beyond"}, "outside must be one of"),
    ({"pixel_size": 1, "grid": -1.0}, "grid must be a positive"),
    ({"pixel_size": 1, "offset": (1.0, np.nan)}, "offset must be two finite"),
    ({"pixel_size": 1, "figures": "no"}, "figures must be True or False"),
    ({"pixel_size": 1, "regularization": "bogus"}, "regularization must be one of"),
    ({"pixel_size": 1, "regularization": -1.0}, "regularization must be a finite number"),
    ({"pixel_size": 1, "prior": "bogus"}, "prior must be one of"),
    ({"pixel_size": 1, "traction_units": 5}, "traction_units must be a unit name"),
    ({"pixel_size": 1, "medium_reach": -2.0}, "medium_reach must be a finite number >= 0"),
])
def test_options_are_checked_once(kwargs, match):
    with pytest.raises(InputError, match=match):
        Options(**kwargs)


def test_options_are_keyword_only_and_record_integers():
    with pytest.raises(TypeError):
        Options(0.5)  # options are keyword-only
    assert Options(pixel_size=0.5, traction_sign=-1.0).parameters()["traction_sign"] == -1


@pytest.mark.filterwarnings("ignore::tfminfer.shape_inference.ShapeWarning")
def test_without_tractions_the_cli_infers_from_shape(physical_inputs, tmp_path, capsys):
    exp, src, _, px = physical_inputs
    out = tmp_path / "shape"
    code = main(["infer", "--labels", str(src / "labels.tif"), "--pixel-size", str(px),
                 "--tension-model", "edge", "--out", str(out), "--no-figures", "--quiet"])
    assert code == 0 and "shape only" in capsys.readouterr().out
    cells = pd.read_csv(out / "cells.csv")
    edges = pd.read_csv(out / "edges.csv")
    # A relative scale, named as such: nothing claims nN.
    assert {"pressure_rel_per_um", "sigma_n_rel_per_um"} <= set(cells.columns)
    assert {"tension_rel", "curvature_per_um"} <= set(edges.columns)
    assert not any("nN" in c for c in [*cells.columns, *edges.columns])
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["units"]["tension"].startswith("relative") and len(meta["inputs"]) == 1
    # The scale: mean tension 1 over the interior edges away from the cells on the image
    # border (uncertain); the border's own edges undetermined.
    for k, frame in edges.groupby("frame"):
        uncertain = cells[cells["frame"] == k].set_index("cell")["uncertain"]
        left, right = frame["cell_left"], frame["cell_right"]
        away = (left >= 0) & (right >= 0)
        away &= ~left.map(uncertain).fillna(True).astype(bool)
        away &= ~right.map(uncertain).fillna(True).astype(bool)
        known = frame["tension_rel"].dropna()
        assert frame.loc[away, "tension_rel"].mean() == pytest.approx(1.0)
        assert len(known) > 0.7 * len(frame)


def test_shape_only_extraction_uses_the_membrane_image_when_there_is_one():
    """Options.subpixel None: junctions and arcs on the ridges of the image the labels were
    segmented from; pixel corners for labels alone; an explicit choice wins."""
    from tests.test_arc_junctions import _membrane_foam

    image, labels, h = _membrane_foam("disc30_curved_h0.dmp", np.random.default_rng(2))
    options = Options(pixel_size=h)
    _, ridges = pipeline._extract(labels, options, image=image, length_unit="um",
                                  fit_arcs=True)
    assert ridges.repairs["subpixel"] and ridges.repairs["ridge_arcs"] > 0
    _, corners = pipeline._extract(labels, options, image=None, length_unit="um",
                                   fit_arcs=True)
    assert not corners.repairs["subpixel"] and corners.repairs["ridge_arcs"] == 0
    _, chosen = pipeline._extract(labels, dataclasses.replace(options, subpixel=False),
                                  image=image, length_unit="um", fit_arcs=True)
    assert not chosen.repairs["subpixel"]


@pytest.mark.filterwarnings("ignore::tfminfer.shape_inference.ShapeWarning")
def test_an_rgb_skeleton_tiff_is_one_image_not_a_stack(tmp_path, capsys):
    # A (Y, X, 3) skeleton (ForSys style) read as labels: one frame with every cell of
    # the truth it was drawn from, not Y frames of (X, 3) images.
    data = Path(__file__).parent / "data" / "segment"
    truth = tifffile.imread(data / "truth.tif")
    out = tmp_path / "skeleton"
    assert main(["infer", "--labels", str(data / "skeleton_rgb.tif"), "--pixel-size", "0.5",
                 "--out", str(out), "--no-figures", "--quiet"]) == 0
    capsys.readouterr()
    cells = pd.read_csv(out / "cells.csv")
    assert set(cells["frame"]) == {0} and len(cells) == truth.max()


def test_a_pytfm_mask_gives_the_colony_and_its_traction_area(tmp_path):
    # Four quadrant cells inside pyTFM's traction-area ring (tests/test_pytfm_mask.py),
    # at 0.5 um per pixel, with contractile tractions pointing at the colony centre.
    mask, truth, area = colony_mask()
    path = write_mask(tmp_path / "mask.npz", mask)
    px, step = 0.5, 2.0
    xs = np.arange(0.5 * step, mask.shape[1] * px, step)
    ys = np.arange(0.5 * step, mask.shape[0] * px, step)
    gx, gy = np.meshgrid(xs, ys)
    dx, dy = gx - CENTRE[0] * px, gy - CENTRE[1] * px
    r = np.hypot(dx, dy)
    magnitude = np.where(r < 16.0, -50.0 * r / 16.0, 0.0)  # Pa, inward
    field = TractionField(x=xs, y=ys, tx=magnitude * dx / np.maximum(r, 1e-9),
                          ty=magnitude * dy / np.maximum(r, 1e-9), element_size=step,
                          length_unit="um", traction_unit="Pa")
    write_traction_csv(field, tmp_path / "t.csv")
    options = Options(pixel_size=px, psf=0.0, regularization=None, figures=False)
    experiment = pipeline.load_experiment(labels=path, traction=tmp_path / "t.csv",
                                          options=options)
    np.testing.assert_array_equal(experiment.area, area)  # detected as a pyTFM mask
    results = pipeline.analyse(experiment, options=options)
    inference = results.frames[0].inference
    assert results.frames[0].network.n_cells == 4 and inference.medium.any()
    # The first-moment rows take the measured moment over the elements whose centres
    # fall on pixels of the drawn area, computed here from the known disk.
    inside = area[(gy / px).astype(int), (gx / px).astype(int)]
    forces = field.forces()
    origin = np.array([gx[inside].mean(), gy[inside].mean()])
    expected = [np.sum((gx - origin[0])[inside] * forces[..., 0][inside]),
                np.sum((gy - origin[1])[inside] * forces[..., 1][inside])]
    moments = inference.system.diagnostics["moment_rows"]
    np.testing.assert_allclose(moments["first_moment_xx_yy_xy"][:2], expected, rtol=1e-12)
    assert "misshapen" in results.cells and "prior_dominated" in results.cells


def test_options_refuse_bad_point_spreads_and_shape_prior_with_regularisation():
    with pytest.raises(InputError, match="psf"):
        Options(pixel_size=1.0, psf=-1.0)
    with pytest.raises(InputError, match="psf"):
        Options(pixel_size=1.0, psf="wide")
    with pytest.raises(InputError, match="shape_prior"):
        Options(pixel_size=1.0, shape_prior=True)  # regularization "auto" by default
    assert Options(pixel_size=1.0, shape_prior=True, regularization=None).shape_prior
    with pytest.raises(InputError, match="label_kind"):
        Options(pixel_size=1.0, label_kind="cellprofiler")


@pytest.mark.parametrize("factor", [5.0, 60.0])
def test_an_absurd_traction_grid_is_refused(physical_inputs, factor):
    # Elements of five cell diameters, or the grid of a traction pixel size mistyped by
    # a factor of 60 (elements and field scaled alike), give no per-cell answer; before,
    # the run went through with sigma_n of -3.2e4 nN/um.
    exp, src, fields, px = physical_inputs
    d = exp.case.diameter * px / exp.pixel_size  # cell diameter [um]
    step = 5.0 * d if factor == 5.0 else fields[0].element_size * factor
    n = 4 if factor == 5.0 else fields[0].shape[1]
    centres = (np.arange(n) + 0.5) * step
    field = TractionField(x=centres, y=centres, tx=np.ones((n, n)), ty=np.zeros((n, n)),
                          element_size=step, length_unit="um", traction_unit="Pa")
    options = Options(pixel_size=px, psf=0.0, figures=False)
    with pytest.raises(InputError, match="cell diameters"):
        pipeline.analyse_frame(exp.frames[0].labels, field, options=options)


# A chessboard of squares balances its tensions in more than one way (the warning says so).
@pytest.mark.filterwarnings("ignore::tfminfer.shape_inference.ShapeWarning")
def test_cell_ids_are_the_input_labels(tmp_path):
    # A single-frame label file with ids 100, 107, 114, ... (Cellpose and others number
    # freely): cells.csv's cell_id must be those ids, as for label stacks; they were
    # renumbered 1..n.
    labels = np.zeros((60, 60), dtype=np.uint16)
    ids = []
    for k, (r, c) in enumerate([(r, c) for r in range(0, 60, 20) for c in range(0, 60, 20)]):
        labels[r:r + 20, c:c + 20] = 100 + 7 * k
        ids.append(100 + 7 * k)
    tifffile.imwrite(tmp_path / "labels.tif", labels)
    options = Options(pixel_size=1.0, figures=False)
    experiment = pipeline.load_experiment(labels=tmp_path / "labels.tif", traction=None,
                                          options=options)
    results = pipeline.analyse(experiment, options=options)
    assert sorted(results.cells["cell_id"]) == ids


@pytest.mark.filterwarnings("ignore::tfminfer.inference.InferenceWarning")
def test_a_reused_output_folder_is_replaced_whole(physical_inputs, tmp_path, monkeypatch):
    exp, src, fields, px = physical_inputs
    out = tmp_path / "results"
    options = Options(pixel_size=px, psf=0.0, regularization=None)
    three = [src / f"t{k}.csv" for k in range(3)]
    pipeline.run(labels=src / "labels.tif", traction=three, out=out, options=options)
    assert (out / "stress_map_0002.png").exists()
    # One frame into the same folder: nothing of the three-frame run may remain.
    single = tmp_path / "one.tif"
    tifffile.imwrite(single, tifffile.imread(src / "labels.tif")[0])
    pipeline.run(labels=single, traction=three[0], out=out, options=options)
    assert not (out / "stress_map_0002.png").exists()
    assert set(pd.read_csv(out / "cells.csv")["frame"]) == {0}
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    # A run that fails while writing leaves the earlier output exactly as it was.

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(pipeline, "write_metadata", broken)
    with pytest.raises(OSError, match="disk full"):
        pipeline.run(labels=src / "labels.tif", traction=three, out=out, options=options)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    # The analysed frames wait in the run's work folder; the same run again only writes.
    work = tmp_path / ".results.run"
    assert sorted(p.name for p in work.glob("frame_*.npz")) == [
        f"frame_{k:05d}.npz" for k in range(3)]
    monkeypatch.undo()
    pipeline.run(labels=src / "labels.tif", traction=three, out=out, options=options)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
    assert set(pd.read_csv(out / "cells.csv")["frame"]) == {0, 1, 2}


def test_a_folder_of_other_files_is_not_an_output(physical_inputs, tmp_path):
    exp, src, fields, px = physical_inputs
    notes = tmp_path / "mine" / "notes.txt"
    notes.parent.mkdir()
    notes.write_text("my own file")
    with pytest.raises(InputError, match="not tfminfer results"):
        pipeline.run(labels=src / "labels.tif", traction=[src / f"t{k}.csv" for k in range(3)],
                     out=notes.parent, options=Options(pixel_size=px, psf=0.0))
    assert notes.read_text() == "my own file"


def test_a_cell_larger_than_the_image_is_refused_at_once(experiment, tmp_path):
    # --cell-diameter 1e4 (a unit slip) on a 142 px image took 15.6 GB for 67 s.
    exp, src = experiment
    with pytest.raises(InputError, match="larger than the image"):
        pipeline.load_experiment(images=src / "membrane.tif", traction=None,
                                 options=Options(pixel_size=exp.pixel_size, cell_diameter=1e4))


def test_a_pixel_size_contradicting_the_tiff_calibration_is_named(physical_inputs, tmp_path,
                                                                   capsys):
    # A label TIFF calibrated at 0.65 um per pixel read with --pixel-size 0.3 changed
    # sigma_n 2.5x without a word; an ImageJ resolution of 0 raised ZeroDivisionError.
    exp, src, fields, px = physical_inputs
    labels = tifffile.imread(src / "labels.tif")
    calibrated = tmp_path / "calibrated.tif"
    write_calibrated_tiff(calibrated, labels.astype(np.uint16), pixel_size=0.65, unit="um",
                          metadata={"axes": "TYX", "finterval": 30.0}, photometric="minisblack")
    with pytest.warns(pipeline.CalibrationWarning, match=r"pixel_size 0.3 µm overrides the 0.65"):
        pipeline.load_experiment(labels=calibrated, traction=None,
                                 options=Options(pixel_size=0.3, frame_interval=30.0))
    with pytest.warns(pipeline.CalibrationWarning, match="frame_interval 60 s overrides the 30"):
        pipeline.load_experiment(labels=calibrated, traction=None,
                                 options=Options(pixel_size=0.65, frame_interval=60.0))
    # The command line uses the file's calibration when no --pixel-size is given.
    assert pipeline.file_calibration(calibrated)["pixel_size"] == pytest.approx(0.65)
    code = main(["infer", "--labels", str(calibrated), "--out", str(tmp_path / "out"),
                 "--no-figures", "--quiet"])
    assert code == 0, capsys.readouterr().err
    meta = json.loads((tmp_path / "out" / "metadata.json").read_text())
    assert meta["parameters"]["pixel_size"] == pytest.approx(0.65)
    assert meta["parameters"]["frame_interval_s"] == pytest.approx(30.0)
    assert "0.65 µm per pixel" in capsys.readouterr().out
    uncalibrated = tmp_path / "plain.tif"
    tifffile.imwrite(uncalibrated, labels, photometric="minisblack")
    assert main(["infer", "--labels", str(uncalibrated), "--out", str(tmp_path / "o2")]) == 2
    assert "--pixel-size" in capsys.readouterr().err
    experiment = pipeline.load_experiment(labels=calibrated, traction=None,
                                          options=Options(pixel_size=0.65))
    assert experiment.labels.shape == labels.shape
    zero = tmp_path / "zero.tif"
    tifffile.imwrite(zero, labels[0].astype(np.uint16), imagej=True, resolution=(0, 0),
                     metadata={"unit": "um"})
    assert tiff_pixel_size(zero) is None
    pipeline.load_experiment(labels=zero, traction=None, options=Options(pixel_size=0.3))
    # A traction TIFF pair with that resolution is uncalibrated: it asks for its grid.
    for part in ("tx", "ty"):
        tifffile.imwrite(tmp_path / f"t_{part}.tif", np.ones((4, 4), np.float32), imagej=True,
                         resolution=(0, 0), metadata={"unit": "um"})
    with pytest.raises(InputError, match="no coordinates"):
        read_traction(tmp_path / "t_tx.tif", pixel_size=1.0)


@pytest.mark.filterwarnings("ignore::tfminfer.inference.InferenceWarning")
def test_output_stacks_are_frames_with_their_interval(physical_inputs, tmp_path):
    # Fiji read labels.tif as 3 channels (CYX) and knew no frame interval.
    exp, src, fields, px = physical_inputs
    pipeline.run(labels=src / "labels.tif", traction=[src / f"t{k}.csv" for k in range(3)],
                 out=tmp_path, options=Options(pixel_size=px, psf=0.0, regularization=None,
                                               frame_interval=30.0, figures=False))
    for name in ("labels.tif", "sigma_n.tif"):
        with tifffile.TiffFile(tmp_path / name) as tif:
            meta = tif.imagej_metadata
            assert tif.series[0].axes == "TYX", name
            assert meta["frames"] == 3 and meta.get("channels", 1) == 1, name
            assert meta["finterval"] == 30.0, name


def test_a_stack_of_boundary_masks_is_read_frame_by_frame(tmp_path):
    # A 2-frame stack of 1-px boundary lines was taken for a label stack (cells 0 and 1,
    # then a LinAlgError); each frame is a 3 x 3 grid of cells.
    lines = np.zeros((2, 61, 61), dtype=np.uint8)
    lines[:, ::20, :] = 1
    lines[:, :, ::20] = 1
    tifffile.imwrite(tmp_path / "boundaries.tif", lines)
    experiment = pipeline.load_experiment(labels=tmp_path / "boundaries.tif", traction=None,
                                          options=Options(pixel_size=1.0))
    assert experiment.labels.shape == (2, 61, 61)
    for frame in experiment.labels:
        assert np.unique(frame[frame > 0]).size == 9


def test_an_output_folder_follows_the_umask(tmp_path):
    from tfminfer._output_folder import replacing_folder

    old = os.umask(0o027)
    try:
        with replacing_folder(tmp_path / "out", format="tfminfer-results/1",
                              what="results") as folder:
            (folder / "metadata.json").write_text('{"format": "tfminfer-results/1"}')
    finally:
        os.umask(old)
    assert (tmp_path / "out").stat().st_mode & 0o777 == 0o750


def test_continuum_maps_and_their_cell_averages_are_written(physical_inputs, tmp_path):
    # BISM beside the cell-resolved inference: calibrated maps on the traction grid, the
    # map averaged over each cell in cells.csv, and the side-by-side figure per frame.
    exp, src, fields, px = physical_inputs
    traction = [src / f"t{k}.csv" for k in range(3)]
    pipeline.run(labels=src / "labels.tif", traction=traction, out=tmp_path / "on",
                 options=Options(pixel_size=px, psf=0.0), workers=1)
    out = tmp_path / "on"
    sn = tifffile.imread(out / "continuum_sigma_n.tif")
    assert sn.shape == (3, *fields[0].shape) and sn.dtype == np.float32
    std = tifffile.imread(out / "continuum_sigma_n_std.tif")
    assert np.all(std[np.isfinite(std)] > 0)
    with tifffile.TiffFile(out / "continuum_sigma_n.tif") as tif:
        assert tif.pages[0].tags["XResolution"].value[1] / tif.pages[0].tags[
            "XResolution"].value[0] == pytest.approx(fields[0].element_size, rel=1e-6)
    cells = pd.read_csv(out / "cells.csv")
    col = "continuum_sigma_n_nN_per_um"
    assert col in cells and cells[col].notna().mean() > 0.9
    # Each frame's map and cell averages are those of BISM on that frame's field (the same
    # experiment analysed in memory, frame by frame): float32 rounding in the TIFF, the
    # CSV's 17 digits exact. BISM's accuracy itself is tested in test_continuum.
    experiment = pipeline.load_experiment(labels=src / "labels.tif", traction=traction,
                                          options=Options(pixel_size=px, psf=0.0))
    results = pipeline.analyse(experiment, options=Options(pixel_size=px, psf=0.0))
    for k, res in enumerate(results.frames):
        np.testing.assert_allclose(sn[k], res.continuum.sn, rtol=1e-6,
                                   atol=1e-6 * np.nanmax(np.abs(res.continuum.sn)))
        avg = cell_averages(res.continuum, res.extraction.labels, pixel_size=px)
        rows = cells.loc[cells.frame == k, col].to_numpy()  # network order
        np.testing.assert_allclose(rows[avg.labels - 1], avg.sn, rtol=1e-12)
    assert not np.allclose(sn[0], sn[1])  # the frames differ: a mix-up would show
    assert (out / "continuum_0002.png").exists()
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["parameters"]["continuum"] is True
    pipeline.run(labels=src / "labels.tif", traction=traction, out=tmp_path / "off",
                 options=Options(pixel_size=px, psf=0.0, continuum=False, figures=False))
    assert not list((tmp_path / "off").glob("continuum*"))
    assert col not in pd.read_csv(tmp_path / "off" / "cells.csv")


def test_the_junction_error_correction_is_the_attenuation_modules(physical_inputs, tmp_path,
                                                                  monkeypatch):
    # Options.junction_error hands the frame to attenuation.corrected_infer (validated in
    # test_attenuation and docs/validation/attenuation.md): here only that the pipeline
    # passes the error in µm and the inference options through, and that 0 px is the
    # plain inference exactly.
    from tfminfer.attenuation import corrected_infer

    exp, src, fields, px = physical_inputs
    labels = exp.frames[0].labels
    opts = Options(pixel_size=px, psf=0.0, continuum=False, junction_error=0.11)
    res = pipeline.analyse_frame(labels, fields[0], options=opts)
    want = corrected_infer(res.network, fields[0], junction_std=0.11 * px, psf=0.0)
    np.testing.assert_array_equal(res.inference.cell_tension, want.cell_tension)
    plain = pipeline.analyse_frame(labels, fields[0], options=Options(
        pixel_size=px, psf=0.0, continuum=False)).inference
    assert not np.allclose(res.inference.cell_tension, plain.cell_tension, rtol=1e-6)
    zero = pipeline.analyse_frame(labels, fields[0], options=dataclasses.replace(
        opts, junction_error=0.0)).inference
    np.testing.assert_array_equal(zero.cell_tension, plain.cell_tension)
    with pytest.raises(InputError, match="sub-pixel"):
        Options(pixel_size=px, junction_error=0.1, subpixel=False)
    monkeypatch.setattr(pipeline, "ATTENUATION_MAX_CELLS", 10)
    with pytest.warns(UserWarning, match="without the junction-error correction"):
        big = pipeline.analyse_frame(labels, fields[0], options=opts).inference
    np.testing.assert_array_equal(big.cell_tension, plain.cell_tension)
    monkeypatch.undo()
    assert main(["infer", "--labels", str(src / "labels.tif"), "--traction",
                 *[str(src / f"t{k}.csv") for k in range(3)], "--pixel-size", repr(px),
                 "--psf", "0", "--no-continuum", "--no-figures",
                 "--quiet", "--workers", "1", "--correct-junction-error", "--frames", "0",
                 "--out", str(tmp_path / "cli")]) == 0
    meta = json.loads((tmp_path / "cli" / "metadata.json").read_text())
    assert meta["parameters"]["junction_error_px"] == 0.11
    assert meta["frames"][0]["junction_error_correction"] > 0
