"""Displacements through the command line: `tfminfer traction` and `infer --displacements`.

The ``ci`` synthetic experiment's exact tractions (Pa on a µm grid) are turned into the
substrate displacements of a 12 kPa half-space
(:func:`tfminfer.fttc.displacements_from_traction`; periodic, like the tissue) and written as
ImageJ PIV tables in pixels. FTTC of them is checked against the tractions
they came from, and the two ways of analysing them (tractions written by ``traction``
then read by ``infer --traction``; ``infer --displacements`` directly) must give the same
tables byte for byte.
"""

import json

import numpy as np
import pandas as pd
import pytest
import tifffile

from tests.test_pipeline import LENGTH_UM, physical
from tfminfer import InputError, pipeline
from tfminfer.cli import main
from tfminfer.fttc import FttcOptions, displacements_from_traction
from tfminfer.io import read_traction
from tfminfer.synthetic import experiment as ex

pytestmark = pytest.mark.filterwarnings("ignore::tfminfer.inference.InferenceWarning")
PIV_PX = 0.5  # µm per pixel of the PIV tables


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    exp = ex.make_experiment(ex.load_case("ci"))
    src = tmp_path_factory.mktemp("fttc")
    fields = [physical(f.field) for f in exp.frames]
    for k, f in enumerate(fields):
        # Periodic (unpadded) forward model of a periodic tissue: the inverse without
        # padding is then exact but for the weight.
        d = displacements_from_traction(f, young=12e3, poisson=0.49, pad=False)
        xx, yy = np.meshgrid(d.x / PIV_PX, d.y / PIV_PX)
        table = np.column_stack([xx.ravel(), yy.ravel(), d.ux.ravel() / PIV_PX,
                                 d.uy.ravel() / PIV_PX])
        np.savetxt(src / f"PIV{k + 1}.txt", table, fmt="%.10g")
    tifffile.imwrite(src / "labels.tif", np.stack([f.labels for f in exp.frames]),
                     photometric="minisblack")
    return src, fields, exp.pixel_size * LENGTH_UM


def test_traction_command_recovers_the_tractions_the_displacements_came_from(inputs, tmp_path):
    src, fields, _ = inputs
    piv = [str(src / f"PIV{k + 1}.txt") for k in range(3)]
    gel = ["--young", "12000", "--poisson", "0.49", "--weight", "1e-12", "--pad", "none"]
    assert main(["traction", "--displacements", *piv, "--pixel-size", str(PIV_PX),
                 "--displacement-units", "px", *gel, "--out", str(tmp_path / "t"),
                 "--quiet"]) == 0
    for k, f in enumerate(fields):
        back = read_traction(tmp_path / "t" / f"traction_{k:04d}.csv")
        np.testing.assert_allclose(back.x, f.x, atol=1e-9)
        err = np.hypot(back.tx - f.tx, back.ty - f.ty)
        # A weak weight on noiseless displacements of the same grid: the inversion is
        # exact up to the weight's shrinkage (1e-5 relative) and the tables' 10 digits.
        assert np.sqrt((err**2).sum() / (f.tx**2 + f.ty**2).sum()) < 1e-4
    meta = json.loads((tmp_path / "t" / "metadata.json").read_text())
    assert meta["parameters"]["fttc"]["young_Pa"] == 12000.0
    assert meta["parameters"]["fttc"]["thickness_um"] == "inf"
    assert [r["weight_m_per_Pa"] for r in meta["frames"]] == [1e-12] * 3


def test_infer_from_displacements_is_infer_from_the_tractions_computed(inputs, tmp_path,
                                                                      capsys):
    src, _, px = inputs
    piv = [str(src / f"PIV{k + 1}.txt") for k in range(3)]
    gel = ["--young", "12000", "--poisson", "0.49", "--thickness", "inf", "--weight", "gcv"]
    common = ["--labels", str(src / "labels.tif"), "--pixel-size", str(px), "--psf", "0",
              "--no-figures", "--quiet", "--workers", "1"]
    assert main(["traction", "--displacements", *piv, "--pixel-size", str(PIV_PX),
                 "--displacement-units", "px", *gel, "--out", str(tmp_path / "t"),
                 "--quiet"]) == 0
    computed = [str(tmp_path / "t" / f"traction_{k:04d}.csv") for k in range(3)]
    assert main(["infer", *common, "--traction", *computed, "--out", str(tmp_path / "a")]) == 0
    assert main(["infer", *common, "--displacements", *piv, "--traction-pixel-size",
                 str(PIV_PX), "--displacement-units", "px", *gel,
                 "--out", str(tmp_path / "b")]) == 0
    for name in ("cells.csv", "edges.csv", "tissue.csv", "sigma_n.tif"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    meta = json.loads((tmp_path / "b" / "metadata.json").read_text())
    assert meta["parameters"]["fttc"]["poisson"] == 0.49
    assert all(row["fttc_weight_m_per_Pa"] > 0 for row in meta["frames"])
    assert len(pd.read_csv(tmp_path / "b" / "cells.csv")) > 0


def test_bad_gels_are_named(inputs, tmp_path, capsys):
    src, _, px = inputs
    piv = str(src / "PIV1.txt")
    base = ["traction", "--displacements", piv, "--pixel-size", "0.5", "--displacement-units",
            "px", "--out", str(tmp_path / "t")]
    for flags, said in ((["--young", "12000"], "--poisson"),
                        (["--young", "12000", "--poisson", "0.7"], "poisson"),
                        (["--young", "-3", "--poisson", "0.5"], "young"),
                        (["--young", "12000", "--poisson", "0.5", "--thickness", "0"],
                         "thickness"),
                        (["--young", "12000", "--poisson", "0.5", "--thickness", "thick"],
                         "--thickness"),
                        (["--young", "12000", "--poisson", "0.5", "--weight", "best"],
                         "--weight")):
        assert main([*base, *flags]) == 2
        assert said in capsys.readouterr().err
    with pytest.raises(InputError, match="need the gel"):
        pipeline.load_experiment(labels=src / "labels.tif", displacements=piv,
                                 options=pipeline.Options(pixel_size=px))
    with pytest.raises(InputError, match="not both"):
        pipeline.load_experiment(labels=src / "labels.tif", displacements=piv, traction=piv,
                                 options=pipeline.Options(
                                     pixel_size=px, fttc=FttcOptions(young=1e4, poisson=0.5)))
