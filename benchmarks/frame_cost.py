"""Cost per frame, stage by stage, at 2048², 4096² and 8192² px (about 5 000, 20 000 and
80 000 cells), and the peak memory of analysing one frame.

Each frame is synthetic (an SPV tissue rendered as a membrane image, its traction field
at half a cell diameter blurred by a quarter cell diameter, SNR 10, in simulation units)
and written once to ``--folder``. A fresh process then runs the pipeline's stages on it
as ``tfminfer run`` does (default options): read, segment, extract (sub-pixel
junctions), estimate the point-spread width, infer (GCV weight, posterior errors) and
write the outputs (one-frame :func:`tfminfer.pipeline.run` minus the stages before);
its peak resident memory is sampled every 0.1 s (and per stage, from inside, every 0.05 s).
"infer" is the cell-resolved inference alone (``Options(continuum=False)``); the BISM
map and its averages over the cells follow as their own stages.

    python benchmarks/frame_cost.py [--sizes 2048 4096 8192] [--folder /tmp/frames] [--psf 0.25]

``--psf`` (cell diameters) skips the point-spread scan, whose wide candidates need ~10 GB on
an 8192^2 frame.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from _timing import PeakMemory

STAGES = r"""
import dataclasses, json, sys, threading, time, warnings
warnings.simplefilter("ignore")
from pathlib import Path
import numpy as np
import psutil
from tfminfer import pipeline
from tfminfer.io.images import open_stack
from tfminfer.io import read_traction
from tfminfer.segment import segment
src = Path(sys.argv[1]); meta = json.loads((src / "frame.json").read_text())
options = pipeline.Options(pixel_size=meta["pixel_size"], cell_diameter=meta["diameter"],
                           figures=False)
proc = psutil.Process()
peak = [0.0]
def sample():
    while True:
        peak[0] = max(peak[0], proc.memory_info().rss / 2**20)
        time.sleep(0.05)
threading.Thread(target=sample, daemon=True).start()
times, peaks = {}, {}
t = [time.perf_counter()]
def done(stage):
    times[stage] = time.perf_counter() - t[0]
    peaks[stage] = max(peak[0], proc.memory_info().rss / 2**20)
    peak[0] = 0.0
    t[0] = time.perf_counter()
image = open_stack(src / "membrane.tif", what="images")[0]
field = read_traction(src / "traction.csv")
done("read")
labels = segment(image, pixel_size=options.pixel_size, cell_diameter=options.cell_diameter)
done("segment")
network, report = pipeline._extract_frame(labels, field, options, image=image, source="frame")
done("extract")
if sys.argv[3] == "scan":
    estimate = pipeline._estimate_psf_of_frame(network, labels, image, field, None, options,
                                               source="frame")
    used = dataclasses.replace(options, psf=estimate.psf)
else:
    estimate = None
    used = dataclasses.replace(options, psf=float(sys.argv[3]) * meta["diameter"])
done("psf estimate")
res = pipeline._infer_frame(network, report, labels, field,
                            options=dataclasses.replace(used, continuum=False), frame=0,
                            tracks=None, source="frame", area=None)
done("infer")
stress_map = pipeline._continuum(network, field, used, None)
res = dataclasses.replace(res, continuum=stress_map)
done("continuum (BISM)")
averages = pipeline.cell_averages(stress_map, report.labels, pixel_size=options.pixel_size)
done("continuum cell averages")
# The record's cell averages are the ones just timed.
pipeline.cell_averages = lambda *args, **kwargs: averages
record = pipeline._record(res, used)
experiment = pipeline.load_experiment(images=src / "membrane.tif", traction=src / "traction.csv",
                                      options=options)
pipeline.write_records_folder([record], Path(sys.argv[2]), experiment=experiment,
                              options=options, psf=estimate)
done("record + write")
print(json.dumps({"cells": int(network.n_cells), "times": times, "peaks": peaks}))
"""


def make_frame(folder: Path, side: int, n_cells: int) -> dict:
    from tfminfer import raster, spv
    from tfminfer import stress as st
    from tfminfer.io import write_calibrated_tiff, write_traction_csv
    from tfminfer.synthetic import images, tractions

    meta_file = folder / "frame.json"
    if meta_file.exists():
        return json.loads(meta_file.read_text())
    folder.mkdir(parents=True, exist_ok=True)
    params = spv.Params(p0=3.8, v0=0.5, dr=0.1)
    state = spv.run(spv.init(n_cells, params, rng=1), params, 200)
    net = spv.to_network(state)
    truth = st.shape_stress(net, ka=1, kp=1, a0=1, p0=3.8)
    pixel = net.box[0] / side
    labels = raster.label_image(net, pixel_size=pixel)
    image = images.membrane_image(labels, pixel_size=pixel, rng=2, periodic=True,
                                  network=net)
    del labels
    write_calibrated_tiff(folder / "membrane.tif", image, pixel_size=pixel, unit="sim")
    d = float(np.sqrt(4 / np.pi))
    h = net.box[0] / round(net.box[0] / (0.5 * d))
    field = tractions.blurred_grid_tractions(net, truth.pressure, truth.edge_tension,
                                             element_size=h, psf=0.25 * d)
    rng = np.random.default_rng(3)
    scale = np.sqrt(np.mean(field.tx**2 + field.ty**2) / 2) / 10.0
    noisy = type(field).from_grid(field.tx + rng.normal(0, scale, field.tx.shape),
                                  field.ty + rng.normal(0, scale, field.ty.shape),
                                  element_size=h, length_unit="sim", traction_unit="sim",
                                  origin=(field.x[0] - h / 2, field.y[0] - h / 2))
    write_traction_csv(noisy, folder / "traction.csv")
    meta = {"pixel_size": pixel, "diameter": d, "cells": n_cells, "side": side}
    meta_file.write_text(json.dumps(meta))
    return meta


def measure(folder: Path, psf=None):
    out = folder / "out"
    proc = subprocess.Popen([sys.executable, "-c", STAGES, str(folder), str(out),
                             "scan" if psf is None else repr(psf)],
                            stdout=subprocess.PIPE, text=True)
    with PeakMemory(proc.pid) as memory:
        text, _ = proc.communicate()
    if proc.returncode:
        raise SystemExit(f"the analysis of {folder} failed ({proc.returncode})")
    return json.loads(text.strip().splitlines()[-1]), memory.peak


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[2048, 4096, 8192])
    p.add_argument("--folder", type=Path, default=Path("/tmp/tfminfer_frame_cost"))
    p.add_argument("--psf", type=float, default=None,
                   help="point-spread width [cell diameters] to use instead of estimating it "
                        "(the scan's wide candidates are the costliest part of a large frame)")
    args = p.parse_args(argv)
    cells = {2048: 5000, 4096: 20000, 8192: 80000}
    rows = []
    for side in args.sizes:
        n = cells.get(side, int(5000 * (side / 2048) ** 2))
        make_frame(args.folder / str(side), side, n)
        result, peak = measure(args.folder / str(side), args.psf)
        rows.append((side, result, peak))
        times = result["times"]
        total = sum(times.values())
        shares = ", ".join(f"{k} {v:.2f} s ({100 * v / total:.0f} %, peak "
                           f"{result['peaks'][k]:.0f} MB)" for k, v in times.items())
        print(f"{side}² px, {result['cells']} cells: {total:.1f} s, peak {peak:.0f} MB; "
              f"{shares}", flush=True)
    names = list(rows[0][1]["times"])
    print("\n| image | cells | " + " | ".join(f"{n} s" for n in names) +
          " | total s | peak MB |")
    print("| --- " * (len(names) + 4) + "|")
    for side, result, peak in rows:
        t = result["times"]
        print(f"| {side}² | {result['cells']} | " + " | ".join(f"{t[n]:.2f}" for n in names) +
              f" | {sum(t.values()):.1f} | {peak:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
