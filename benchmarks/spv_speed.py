"""SPV engine speed and memory: microseconds per cell per step against N, solid and fluid.

Each (N, phase) runs in a fresh subprocess so that its peak resident memory is
its own. The tissue is relaxed first (random start, then ``--relax`` time
units), then timed over enough steps for about ``--seconds`` of wall time.
Parameters as in cellGPU's reference timings: v0 = 0.1, dr = 1, dt = 0.01,
solid p0 = 3.6, fluid p0 = 4.0. Single thread.

    python benchmarks/spv_speed.py            # full table (a few minutes)
    python benchmarks/spv_speed.py --sizes 100 400 --seconds 1
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

PHASES = {"solid": 3.6, "fluid": 4.0}


def measure(n, p0, relax_time, seconds):
    import resource
    import time

    import numpy as np

    from tfminfer import spv
    from tfminfer.spv import dynamics

    rebuilds = {"n": 0}
    real_build = dynamics.build_triangulation

    def counting_build(*args, **kwargs):
        rebuilds["n"] += 1
        return real_build(*args, **kwargs)

    params = spv.Params(p0=p0, v0=0.1, dr=1.0, dt=0.01)
    spv.run(spv.init(16, params, rng=0), params, 2)
    base_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    state = spv.init(n, params, rng=1)
    state = spv.run(state, params, int(relax_time / params.dt))
    probe = 200
    t0 = time.perf_counter()
    state = spv.run(state, params, probe)
    per_step = (time.perf_counter() - t0) / probe
    steps = max(probe, int(seconds / per_step))
    before = spv.to_network(state)
    dynamics.build_triangulation = counting_build
    t0 = time.perf_counter()
    state = spv.run(state, params, steps)
    elapsed = time.perf_counter() - t0
    dynamics.build_triangulation = real_build
    after = spv.to_network(state)

    def pairs(net):
        c = net.edge_cells
        return set(map(tuple, np.sort(c, axis=1)))

    changed = len(pairs(before) ^ pairs(after)) / 2
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {
        "us_per_cell_step": elapsed / steps / n * 1e6,
        "steps": steps,
        "q": spv.shape_index(state),
        "rebuilds": rebuilds["n"],
        "neighbour_pairs_changed": changed,
        "peak_rss_mb": peak / 1024,
        "baseline_rss_mb": base_rss / 1024,
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 400, 1000, 4000, 16000])
    parser.add_argument("--relax", type=float, default=20.0, help="relaxation time units")
    parser.add_argument("--seconds", type=float, default=4.0, help="timed wall time per case")
    parser.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        n, phase = int(args.child[0]), args.child[1]
        print(json.dumps(measure(n, PHASES[phase], args.relax, args.seconds)))
        return 0
    # Compile the kernels once so that no child pays for it inside its timing.
    subprocess.run([sys.executable, "-c", "from tfminfer import spv; "
                    "s = spv.init(16, spv.Params(), rng=0); spv.run(s, spv.Params(), 2)"],
                   check=True)
    header = (f"{'N':>6} {'phase':>6} {'us/cell/step':>13} {'steps':>7} {'q':>7} "
              f"{'rebuilds':>8} {'nbr changes':>11} {'peak RSS MB':>11} {'RSS-base MB':>11}")
    print(header)
    print("-" * len(header))
    for n in args.sizes:
        for phase in PHASES:
            out = subprocess.run(
                [sys.executable, __file__, "--child", str(n), phase, "--relax",
                 str(args.relax), "--seconds", str(args.seconds)],
                check=True, capture_output=True, text=True,
            )
            r = json.loads(out.stdout.strip().splitlines()[-1])
            print(f"{n:>6} {phase:>6} {r['us_per_cell_step']:>13.3f} {r['steps']:>7} "
                  f"{r['q']:>7.4f} {r['rebuilds']:>8} {r['neighbour_pairs_changed']:>11.0f} "
                  f"{r['peak_rss_mb']:>11.1f} {r['peak_rss_mb'] - r['baseline_rss_mb']:>11.1f}",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
