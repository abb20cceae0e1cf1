"""Cost of saving and reading SPV trajectories (``python benchmarks/trajectory_io.py``).

For N = 400 cells (p0 = 3.8, v0 = 0.1, after 200 relaxation steps) it times
a run of ``--steps`` steps without saving (``spv.run``) and saved every
``--save-every`` steps (``spv.simulate``), then reads the trajectory back
(``spv.read_trajectory``) and reports the read time and its peak traced memory
(tracemalloc, which counts numpy's data buffers) against the size of the
frame files. Targets: saving costs < 20 % over not saving; reading peaks at
< 2x the files' size. ``--frames`` writes a second, long trajectory of that
many frames (saved every step, so the run itself is short) to time reading a
large file.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
import tracemalloc
from pathlib import Path

from tfminfer import spv


def _read(out):
    tracemalloc.start()
    t0 = time.perf_counter()
    traj = spv.read_trajectory(out)
    seconds = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    size = sum(f.stat().st_size for f in Path(out).glob("frames_*.npz"))
    return len(traj.steps), size, seconds, peak


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=400)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--save-every", type=int, default=100)
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    params = spv.Params(p0=3.8, v0=0.1)
    state = spv.run(spv.init(args.cells, params, rng=0), params, 200)
    tmp = Path(tempfile.mkdtemp(prefix="tfminfer-trajectory-io-"))
    try:
        plain, saved = [], []
        for k in range(args.repeats):  # alternate so that machine load hits both alike
            t0 = time.perf_counter()
            spv.run(state, params, args.steps)
            plain.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            spv.simulate(state, params, args.steps, out=tmp / f"run{k}",
                         save_every=args.save_every, overwrite=True)
            saved.append(time.perf_counter() - t0)
        t_plain, t_saved = min(plain), min(saved)
        print(f"N = {args.cells}, {args.steps} steps, save every {args.save_every} "
              f"(best of {args.repeats})")
        print("| case | time [s] | over not saving |")
        print("| --- | --- | --- |")
        print(f"| spv.run (no saving) | {t_plain:.2f} | |")
        print(f"| spv.simulate | {t_saved:.2f} | {100 * (t_saved / t_plain - 1):+.1f} % |")
        rows = [_read(tmp / "run0")]
        spv.simulate(state, params, args.frames - 1, out=tmp / "long", save_every=1)
        rows.append(_read(tmp / "long"))
        print()
        print("| frames | files [MB] | read [s] | peak memory [MB] | peak / files |")
        print("| --- | --- | --- | --- | --- |")
        for frames, size, seconds, peak in rows:
            print(f"| {frames} | {size / 1e6:.1f} | {seconds:.3f} | {peak / 1e6:.1f} | "
                  f"{peak / size:.2f} |")
    finally:
        shutil.rmtree(tmp)


if __name__ == "__main__":
    main()
