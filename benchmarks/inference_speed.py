"""Inference speed and memory: assembly plus solve against N, grid spacing half a cell diameter.

The tissue is an SPV snapshot (random centres relaxed with v0 = 0.5 for a
while), its exact grid tractions (about four elements per cell) are inverted
with the default sparse LSMR solver and the cell-tension model; the table
gives the wall time of `grid_system` + `solve` (standard errors: the cheap
diagonal bound, which is the default above the dense limit), the growth of the
peak resident memory during assembly and solve, and the accuracy against the
shape-based truth. Each N runs in its own subprocess.

    python benchmarks/inference_speed.py
    python benchmarks/inference_speed.py --sizes 1000 10000 100000 --methods lsmr direct

``--frames FOLDER ...`` times instead the pipeline's infer stage (default options: GCV weight,
local posterior) on frames written by ``benchmarks/frame_cost.py`` (``membrane.tif``,
``traction.csv``, ``frame.json``), with the psf given in cell diameters (``--psf``, default
0.25, the frames' own), once on the solver of the system's size (two-level conjugate
gradients above ``inference.TWO_LEVEL_MIN`` unknowns) and once on LSMR alone: CPU seconds of
the stage and of its solve, and the solve's iterations. The network is extracted once per
frame and kept beside it (``network.pkl``).

    python benchmarks/inference_speed.py --frames /tmp/tfminfer_frame_cost/2048
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys


def measure(n, method):
    import resource
    import time

    import numpy as np

    from tfminfer import inference as inf
    from tfminfer import spv
    from tfminfer import stress as st
    from tfminfer.synthetic import tractions as tr

    params = spv.Params(p0=3.8, v0=0.5, dr=0.1)
    state = spv.run(spv.init(n, params, rng=1), params, 300)
    net = spv.to_network(state)
    truth = st.shape_stress(net, ka=1, kp=1, a0=1, p0=3.8)
    side = net.box[0]
    d = np.sqrt(4 / np.pi)
    h = side / round(side / (0.5 * d))
    field = tr.grid_tractions(net, truth.pressure, truth.edge_tension, element_size=h)
    small = spv.to_network(spv.run(spv.init(64, params, rng=2), params, 10))
    s_small = st.shape_stress(small, ka=1, kp=1, a0=1, p0=3.8)
    inf.infer(small, tr.grid_tractions(small, s_small.pressure, s_small.edge_tension,
                                       element_size=0.5), method=method)  # compile, warm caches
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    system = inf.grid_system(net, field)
    t1 = time.perf_counter()
    x, info = inf.solve(system, method=method, uncertainty="diagonal")
    t2 = time.perf_counter()
    peak = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) * 1024
    c = net.n_cells
    p_true = truth.pressure - truth.pressure.mean()
    return {
        "assembly_s": t1 - t0,
        "solve_s": t2 - t1,
        "peak_mb": peak / 2**20,
        "rows": system.matrix.shape[0],
        "unknowns": system.matrix.shape[1],
        "pressure_err": float(np.abs(x[:c] - p_true).max() / np.abs(p_true).max()),
        "tension_err": float(np.abs(x[c:] - truth.tension).max() / np.abs(truth.tension).max()),
        "iterations": info.get("iterations", 0),
    }


def measure_frame(folder, solver, psf):
    import pickle
    import time
    import warnings
    from pathlib import Path

    from tfminfer import inference as inf
    from tfminfer import pipeline
    from tfminfer.io import read_traction
    from tfminfer.io.images import open_stack
    from tfminfer.segment import segment

    warnings.simplefilter("ignore")
    src = Path(folder)
    meta = json.loads((src / "frame.json").read_text())
    options = pipeline.Options(pixel_size=meta["pixel_size"], cell_diameter=meta["diameter"],
                               figures=False, continuum=False, psf=psf * meta["diameter"])
    field = read_traction(src / "traction.csv")
    cached = src / "network.pkl"
    if cached.exists():
        network, report, labels = pickle.loads(cached.read_bytes())
    else:
        image = open_stack(src / "membrane.tif", what="images")[0]
        labels = segment(image, pixel_size=options.pixel_size,
                         cell_diameter=options.cell_diameter)
        network, report = pipeline._extract_frame(labels, field, options, image=image,
                                                  source="frame")
        cached.write_bytes(pickle.dumps((network, report, labels)))
    if solver == "lsmr":
        inf.TWO_LEVEL_MIN = 2**62
    solves = []

    def timed(name):
        solver_function = getattr(inf, name)

        def run(*args, **kwargs):
            t = time.process_time()
            out = solver_function(*args, **kwargs)
            solves.append((name, time.process_time() - t, out[1].get("iterations", 0)))
            return out

        return run

    # The solvers are counted where solve calls them (the stage keeps no iteration count).
    for name in ("_two_level_cg", "_lsmr"):
        setattr(inf, name, timed(name))
    t = time.process_time()
    res = pipeline._infer_frame(network, report, labels, field, options=options, frame=0,
                                tracks=None, source="frame", area=None)
    stage = time.process_time() - t
    r = res.inference
    return {"cells": int(network.n_cells), "stage_cpu_s": stage,
            "solves": [list(x) for x in solves], "weight": r.regularization.get("weight"),
            "pressure": r.pressure.tolist(), "tension": r.cell_tension.tolist()}


def frames(args):
    import numpy as np

    print("| frame | cells | solver | infer stage CPU s | solves (CPU s, iterations) | "
          "max diff / max |x| |")
    print("| --- | --- | --- | --- | --- | --- |")
    for folder in args.frames:
        results = {}
        for solver in ("default", "lsmr"):
            out = subprocess.run([sys.executable, __file__, "--frame-child", folder, solver,
                                  repr(args.psf)], check=True, capture_output=True, text=True)
            results[solver] = json.loads(out.stdout.strip().splitlines()[-1])
        ref = np.r_[results["lsmr"]["pressure"], results["lsmr"]["tension"]]
        for solver, r in results.items():
            x = np.r_[r["pressure"], r["tension"]]
            ok = np.isfinite(ref)
            diff = np.abs(x[ok] - ref[ok]).max() / np.abs(ref[ok]).max()
            solves = "; ".join(f"{name.strip('_')} {cpu:.2f} s, {it}" for name, cpu, it
                               in r["solves"])
            print(f"| {folder} | {r['cells']} | {solver} | {r['stage_cpu_s']:.1f} | {solves} | "
                  f"{diff:.1e} |", flush=True)
    return 0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 100000])
    parser.add_argument("--methods", nargs="+", default=["lsmr"])
    parser.add_argument("--frames", nargs="+", help="frame folders (frame_cost.py's) whose "
                        "infer stage to time instead of SPV tissues")
    parser.add_argument("--psf", type=float, default=0.25,
                        help="point-spread width of --frames [cell diameters]")
    parser.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    parser.add_argument("--frame-child", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.frame_child:
        folder, solver, psf = args.frame_child
        print(json.dumps(measure_frame(folder, solver, float(psf))))
        return 0
    if args.frames:
        return frames(args)
    if args.child:
        print(json.dumps(measure(int(args.child[0]), args.child[1])))
        return 0
    header = (f"{'N':>7} {'method':>7} {'rows':>8} {'unknowns':>8} {'assembly s':>10} "
              f"{'solve s':>8} {'total s':>8} {'iters':>6} {'+RSS MB':>8} {'P err':>9} "
              f"{'T err':>9}")
    print(header)
    print("-" * len(header))
    for n in args.sizes:
        for method in args.methods:
            out = subprocess.run([sys.executable, __file__, "--child", str(n), method],
                                 check=True, capture_output=True, text=True)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            print(f"{n:>7} {method:>7} {r['rows']:>8} {r['unknowns']:>8} "
                  f"{r['assembly_s']:>10.3f} {r['solve_s']:>8.3f} "
                  f"{r['assembly_s'] + r['solve_s']:>8.3f} {r['iterations']:>6} "
                  f"{r['peak_mb']:>8.1f} {r['pressure_err']:>9.1e} {r['tension_err']:>9.1e}",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
