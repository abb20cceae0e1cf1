"""Movies: frames per minute with 1 and 2 workers (and a Dask LocalCluster), peak memory.

A synthetic movie (the ``ci`` case scaled up: 5 000 cells, 2048 x 2048 px membrane
images, tractions at half a cell diameter blurred by a quarter cell diameter, SNR 10)
is written once with :func:`tfminfer.synthetic.experiment.write_experiment`; then
``tfminfer.pipeline.run`` segments, extracts, infers and writes it (default options:
``psf="auto"``, estimated on frame 0; no PNG figures) in a fresh process per row, whose
peak memory is the largest sum of the resident sizes of the process and its workers
(sampled every 0.1 s). Rows: 1 and 2 local workers and a 2-worker LocalCluster on the
full movie, then the first 10 frames for the memory comparison.

    python benchmarks/movie_speed.py [--frames 50] [--cells 5000] [--folder /tmp/movie]
    python benchmarks/movie_speed.py --runs 10:local:1 50:local:1   # some rows only
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from _timing import PeakMemory

RUN = """
import sys, json, pathlib, warnings
warnings.simplefilter("ignore")
from tfminfer import pipeline
src, out, n, workers, cluster = (pathlib.Path(sys.argv[1]), sys.argv[2], int(sys.argv[3]),
                                 int(sys.argv[4]), sys.argv[5] == "dask")
meta = json.loads((src / "metadata.json").read_text())
options = pipeline.Options(pixel_size=meta["pixel_size"], cell_diameter=meta["cell_diameter"],
                           figures=False)
traction = [src / f"traction_{k:04d}.csv" for k in range(n)]
images = src / ("membrane.tif" if n == meta["n_frames"] else f"membrane_{n}.tif")
if cluster:
    from distributed import LocalCluster
    with LocalCluster(n_workers=workers, threads_per_worker=1, dashboard_address=":0") as c:
        pipeline.run(images=images, traction=traction, out=out, options=options,
                     scheduler=c.scheduler_address, restart=True)
else:
    pipeline.run(images=images, traction=traction, out=out, options=options, workers=workers,
                 restart=True)
"""


def make_movie(folder: Path, n_frames: int, n_cells: int) -> dict:
    from tfminfer.io import write_calibrated_tiff
    from tfminfer.synthetic import experiment as ex

    meta_file = folder / "metadata.json"
    if meta_file.exists():
        meta = json.loads(meta_file.read_text())
        if meta.get("n_frames") == n_frames and meta.get("n_cells") == n_cells:
            return meta
    diameter = np.sqrt(4 / np.pi)
    px_per_diameter = 2048 / np.sqrt(n_cells) * diameter
    case = ex.load_case("ci", n_cells=n_cells, n_frames=n_frames, relax_steps=500,
                        frame_every=20, px_per_diameter=px_per_diameter,
                        traction_smoothing=0.25, traction_snr=10.0)
    exp = ex.make_experiment(case, progress=True)
    ex.write_experiment(exp, folder)
    membrane = np.stack([f.membrane for f in exp.frames[:10]])
    write_calibrated_tiff(folder / "membrane_10.tif", membrane, pixel_size=exp.pixel_size,
                          unit="sim", metadata={"axes": "TYX"})
    meta = json.loads(meta_file.read_text())
    meta.update(n_frames=n_frames, n_cells=n_cells, pixel_size=exp.pixel_size,
                cell_diameter=float(diameter))
    meta_file.write_text(json.dumps(meta))
    return meta


def measure(folder: Path, n: int, workers: int, kind: str) -> tuple[float, float]:
    """Wall time [s] and peak resident memory of the process tree [MB] of one run."""
    out = folder.parent / f"{folder.name}_out_{kind}_{workers}_{n}"
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", RUN, str(folder), str(out), str(n),
                             str(workers), kind])
    with PeakMemory(proc.pid) as memory:
        code = proc.wait()
    if code:
        raise SystemExit(f"the run with {workers} worker(s) failed ({code})")
    return time.perf_counter() - t0, memory.peak


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=50)
    p.add_argument("--cells", type=int, default=5000)
    p.add_argument("--folder", type=Path, default=Path("/tmp/tfminfer_movie_benchmark"))
    p.add_argument("--runs", nargs="+", metavar="FRAMES:RUNNER:WORKERS",
                   help="rows to run (RUNNER local or dask; FRAMES the movie's or 10); default "
                        "all: the movie on 1 and 2 local workers and 2 Dask workers, 10 frames "
                        "on 1 and 2 local workers")
    args = p.parse_args(argv)
    runs = ([(args.frames, "local", 1), (args.frames, "local", 2), (args.frames, "dask", 2),
             (10, "local", 1), (10, "local", 2)] if args.runs is None else
            [(int(n), kind, int(w)) for n, kind, w in (r.split(":") for r in args.runs)])
    meta = make_movie(args.folder, args.frames, args.cells)
    print(f"movie: {args.frames} frames of 2048 x 2048 px, {args.cells} cells "
          f"({meta['pixel_size']:.4g} per px)")
    print("| frames | runner | workers | wall s | frames/min | speed-up | peak MB |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    serial = None
    for n, kind, workers in runs:
        wall, peak = measure(args.folder, n, workers, kind)
        if n == args.frames and workers == 1:
            serial = wall
        speed = f"{serial / wall:.2f}" if n == args.frames and serial else "-"
        print(f"| {n} | {kind} | {workers} | {wall:.1f} | {60 * n / wall:.1f} | {speed} | "
              f"{peak:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
