"""The main job, ``tfminfer demo``: the most useful thing tfminfer does end to end.

1. The simulator: a solid-like and a fluid-like tissue of 400 cells (v0 = 0.1,
   dr = 1, p0 = 3.6 and 4.0) are relaxed, simulated for 200 time units with
   their trajectories saved, and reduced to the observables that characterise
   the phase (shape index, energy, mean-square displacement, effective
   diffusivity), each shown beside what the SPV literature reports.
2. The synthetic experiment of the small ``ci`` case: membrane and label
   images, exact and observed traction fields and the ground-truth stresses,
   written as a user's pipeline would read them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tfminfer import rheology, spv
from tfminfer._atomic import atomic_write_json
from tfminfer.synthetic import experiment

__all__ = ["DemoReport", "run_demo"]

CASES = {
    # name: (p0, what the literature reports for v0 = 0.1, dr = 1)
    "solid": (3.6, "solid: MSD plateaus, D_eff <~ 1e-3, q ~ 3.81 whatever p0"),
    "fluid": (4.0, "fluid: D_eff > 5e-2, q slightly above p0"),
}


@dataclass
class DemoReport:
    """Numbers the demo measured, per case, and where it wrote its files."""

    out: Path
    rows: dict = field(default_factory=dict)
    synthetic: dict = field(default_factory=dict)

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
    report = DemoReport(out=out)
    for k, (name, (p0, expected)) in enumerate(CASES.items()):
        params = spv.Params(p0=p0, v0=0.1, dr=1.0, dt=0.01)
        state = spv.init(n_cells, params, rng=[seed, k])
        state = spv.run(state, params, relax_steps, progress=progress)
        state = spv.simulate(state, params, steps, out=out / name, save_every=save_every,
                             progress=progress, overwrite=True)
        traj = spv.read_trajectory(out / name)
        frame_dt = save_every * params.dt
        lags, msd = rheology.msd(traj.displacements, frame_interval=frame_dt)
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
    })
    return report
