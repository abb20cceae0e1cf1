"""The main job, ``tfminfer demo``: the most useful thing tfminfer does end to end.

1. The simulator: a solid-like and a fluid-like tissue of 400 cells (v0 = 0.1,
   dr = 1, p0 = 3.6 and 4.0) are relaxed, simulated for 200 time units with
   their trajectories saved, and reduced to the observables that characterise
   the phase (shape index, energy, mean-square displacement, effective
   diffusivity), each shown beside what the SPV literature reports.
2. The synthetic experiment of the small ``ci`` case: membrane and label
   images, exact and observed traction fields and the ground-truth stresses,
   written as a user's pipeline would read them.
3. The whole analysis pipeline on those files, as a user would run it on an
   experiment (``tfminfer run``): segmentation of the membrane images,
   network extraction, tracking, traction-based inference and export of
   tables, maps and figures; then the agreement of the inferred per-cell
   stresses and tensions with the ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import tifffile

from tfminfer import pipeline, rheology, spv
from tfminfer import stress as st
from tfminfer._atomic import atomic_write_json
from tfminfer.errors import InputError
from tfminfer.metrics import r_squared
from tfminfer.synthetic import experiment
from tfminfer.tracking import match_labels

__all__ = ["DemoReport", "agreement", "run_demo"]

#: Motility of both tissues: the literature values in CASES are for these, whatever the
#: library's defaults.
MOTILITY = {"v0": 0.1, "dr": 1.0}
CASES = {
    # name: (p0, what the literature reports for v0 = 0.1, dr = 1)
    "solid": (3.6, "solid: q ~ 3.81 whatever p0; D_eff <~ 1e-3 once aged (~1500 time "
                   "units; this short run from random centres is still ageing)"),
    "fluid": (4.0, "fluid: D_eff > 5e-2, q slightly above p0"),
}


@dataclass
class DemoReport:
    """Numbers the demo measured, per case, and where it wrote its files."""

    out: Path
    rows: dict = field(default_factory=dict)
    synthetic: dict = field(default_factory=dict)
    agreement: dict = field(default_factory=dict)
    pipeline_summary: str = ""

    def summary(self) -> str:
        lines = [
            "tfminfer demo: Self-Propelled Voronoi tissues, N = 400, v0 = 0.1, dr = 1",
            f"{'case':>6} {'p0':>5} {'q':>7} {'E/N':>9} {'MSD(1)':>9} {'MSD(50)':>9} "
            f"{'D_eff':>9}  expected",
        ]
        for name, r in self.rows.items():
            lines.append(
                f"{name:>6} {r['p0']:>5.2f} {r['shape_index']:>7.4f} {r['energy_per_cell']:>9.4f} "
                f"{r['msd_t1']:>9.2e} {r['msd_t50']:>9.2e} {r['d_eff']:>9.2e}  {r['expected']}"
            )
        syn = self.synthetic
        if syn:
            lines.append(
                f"synthetic experiment '{syn['case']}': {syn['n_cells']} cells, "
                f"{syn['n_frames']} frames, images {syn['image_shape'][1]} x "
                f"{syn['image_shape'][0]} px, traction grid {syn['grid_shape'][1]} x "
                f"{syn['grid_shape'][0]}, tissue sigma_n = {syn['sigma_n']:.4f} (exact), "
                f"in {self.out / 'synthetic'}"
            )
        if self.agreement:
            a = self.agreement
            lines.append(
                f"pipeline (segment -> extract -> infer) on the synthetic images: "
                f"{a['cells_matched']} interior cells matched to the truth (IoU > 0.9); "
                f"per-cell sigma_n R^2 = {a['sigma_n_r2']:.3f}, tension R^2 = "
                f"{a['tension_r2']:.3f}, tissue sigma_n {a['tissue_sigma_n']:.4f} inferred vs "
                f"{a['tissue_sigma_n_true']:.4f} true (over the same cells), "
                f"results in {self.out / 'pipeline'}")
        lines.append(f"trajectories and summary.json in {self.out}")
        return "\n".join(lines)


def run_demo(*, out="tfminfer-demo", seed=2017, n_cells=400, relax_steps=2000,
             steps=20000, save_every=50, progress=False) -> DemoReport:
    """Simulate the demo tissues and write their trajectories and a summary.

    Parameters
    ----------
    out : path
        Output folder; ``solid/`` and ``fluid/`` trajectories and
        ``summary.json`` are written there (replacing earlier demo output).
    seed : int
        Seed of the initial conditions and noise.
    n_cells, relax_steps, steps, save_every : int
        Tissue size, relaxation steps before recording, recorded steps and
        the save interval.
    progress : bool
        Show progress bars.

    Returns
    -------
    DemoReport
    """
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"{out}: cannot make the demo's folder there ({err.strerror or err}); "
                         "give --out a folder in a place you can write to") from None
    report = DemoReport(out=out)
    for k, (name, (p0, expected)) in enumerate(CASES.items()):
        params = spv.Params(p0=p0, **MOTILITY)
        state = spv.init(n_cells, params, rng=[seed, k])
        state = spv.run(state, params, relax_steps, progress=progress)
        state = spv.simulate(state, params, steps, out=out / name, save_every=save_every,
                             progress=progress, overwrite=True)
        traj = spv.read_trajectory(out / name)
        frame_dt = save_every * params.dt
        lags, msd = rheology.msd(traj.displacements, interval=frame_dt)
        fit = rheology.effective_diffusivity(lags, msd, v0=params.v0, dr=params.dr)
        q = rheology.shape_index_series(traj.areas, traj.perimeters)
        energy = spv.energy(state.positions, state.box, params)
        report.rows[name] = {
            "p0": p0,
            "shape_index": float(np.mean(q)),
            "energy_per_cell": energy / n_cells,
            "msd_t1": float(np.interp(1.0, lags, msd)),
            "msd_t50": float(np.interp(50.0, lags, msd)),
            "d_eff": fit.d_eff,
            "expected": expected,
        }
    exp = experiment.make_experiment(experiment.load_case("ci"), progress=progress)
    experiment.write_experiment(exp, out / "synthetic")
    first = exp.frames[0]
    options = pipeline.Options(pixel_size=exp.pixel_size, cell_diameter=exp.case.diameter,
                               frame_interval=exp.case.frame_every * exp.case.params.dt)
    run_report = pipeline.run(
        images=out / "synthetic" / "membrane.tif",
        traction=[out / "synthetic" / f"traction_{k:04d}.csv" for k in range(len(exp.frames))],
        out=out / "pipeline", options=options, progress=progress)
    report.agreement = agreement(exp, out / "pipeline")
    report.pipeline_summary = run_report.summary()
    report.synthetic = {
        "case": exp.case.name,
        "n_cells": exp.case.n_cells,
        "n_frames": len(exp.frames),
        "image_shape": list(first.labels.shape),
        "grid_shape": list(first.field.shape),
        "sigma_n": first.tissue.normal,
    }
    atomic_write_json(out / "summary.json", {
        "description": f"tfminfer demo: SPV tissues, N = {n_cells}, v0 = 0.1, dr = 1",
        "units": {"length": "sqrt(a0)", "time": "1/(mu ka a0)", "energy": "ka a0^2"},
        "seed": seed,
        "cases": report.rows,
        "synthetic": report.synthetic,
        "pipeline_agreement": report.agreement,
    })
    return report


def agreement(exp, results) -> dict:
    """Compare the pipeline's per-cell results with the synthetic ground truth.

    Segmented cells are matched to true cells by label overlap (IoU > 0.9);
    cells flagged ``uncertain`` (next to the image border, beyond which the
    tissue is unknown to the pipeline) are left out. Pressures are compared
    without their mean, which tractions cannot see.
    """
    cells = pd.read_csv(Path(results) / "cells.csv")
    labels = np.asarray(tifffile.imread(Path(results) / "labels.tif"))
    if labels.ndim == 2:
        labels = labels[None]
    inferred_n, true_n, inferred_t, true_t, areas = [], [], [], [], []
    for k, frame in enumerate(exp.frames):
        pairs, _ = match_labels(frame.labels, labels[k], min_iou=0.9)
        table = cells[(cells["frame"] == k) & ~cells["uncertain"]].set_index("cell")
        table.index = table.index + 1  # labels.tif: label = cell + 1
        normal = st.stress_components(frame.truth.stress)[0]
        rows = [(t - 1, table.loc[lab]) for t, lab in pairs
                if lab in table.index and np.isfinite(table.loc[lab, "sigma_n_sim"])]
        if not rows:
            continue
        idx = np.array([t for t, _ in rows])
        got = pd.DataFrame([r for _, r in rows])
        # The pressure constant is not determined by tractions: compare in the
        # gauge where the matched cells' pressures have zero mean.
        inferred_n += list(got["sigma_n_sim"] + got["pressure_sim"].mean())
        true_n += list(normal[idx] + frame.truth.pressure[idx].mean())
        inferred_t += list(got["tension_sim"])
        true_t += list(frame.truth.tension[idx])
        areas += list(got["area_sim2"])

    w = np.asarray(areas)
    return {
        "cells_matched": len(true_n),
        "sigma_n_r2": r_squared(inferred_n, true_n),
        "tension_r2": r_squared(inferred_t, true_t),
        "tissue_sigma_n": float(np.sum(w * np.asarray(inferred_n)) / w.sum()),
        "tissue_sigma_n_true": float(np.sum(w * np.asarray(true_n)) / w.sum()),
        "note": "sigma_n compared with the matched cells' mean pressure removed (tractions "
                "cannot determine it); uncertain border cells excluded",
    }
