"""Speed of the rheology: FFT correlations and MSD against record length, one sweep point.

Targets: the autocorrelation of 10^6 samples under 1 s, and a
10 x 10 (v0, p0) sweep of 100-cell tissues over 10^5 steps each in about an
hour on 2 cores. The full sweep is timed by ``synthetic/reproduce_paper.py``
(its wall time goes into ``docs/validation/rheology.md``); here one point is
timed so the sweep can be estimated on any machine:
``100 points x t_point / workers``.

    OPENBLAS_NUM_THREADS=1 python benchmarks/rheology_speed.py
    OPENBLAS_NUM_THREADS=1 python benchmarks/rheology_speed.py --point-steps 0   # no SPV point
"""

from __future__ import annotations

import argparse
import sys
import time
from functools import partial

import numpy as np
from _timing import best_of

from tfminfer import rheology, traction_patches


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--point-steps", type=int, default=100_000,
                        help="recorded steps of the timed sweep point (0: skip it)")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    print(f"{'what':<44} {'n':>9} {'s':>8}")
    for n in args.sizes:
        x = rng.normal(size=n)
        gappy = x.copy()
        gappy[rng.random(n) < 0.05] = np.nan
        rows = [("autocorrelation, scalar", partial(rheology.autocorrelation, x)),
                ("autocorrelation, scalar, 5 % NaN gaps", partial(rheology.autocorrelation,
                                                                   gappy)),
                ("traction_autocorrelation, 7 patches x 2",
                 partial(traction_patches.traction_autocorrelation,
                         rng.normal(size=(n // 7, 7, 2)))),
                ("msd, 100 tracks x 2 (n / 100 frames)",
                 partial(rheology.msd, np.cumsum(rng.normal(size=(n // 100, 100, 2)), axis=0)))]
        for name, fn in rows:
            print(f"{name:<44} {n:>9} {best_of(args.repeats, fn):>8.3f}", flush=True)
    if args.point_steps:
        from tfminfer.sweep import SweepSpec, run_point

        spec = SweepSpec(v0=(0.2,), p0=(3.8,), n_steps=args.point_steps, relax_steps=5_000)
        run_point(dict(spec.points()[0]), SweepSpec(v0=(0.2,), p0=(3.8,), n_steps=1000,
                                                    relax_steps=10))  # compile
        for p0 in (3.6, 4.0):
            point = {**spec.points()[0], "p0": p0}
            t0 = time.perf_counter()
            run_point(point, spec)
            sec = time.perf_counter() - t0
            print(f"{f'sweep point, 100 cells, p0 = {p0:g}':<44} {args.point_steps:>9} "
                  f"{sec:>8.2f}   -> 10 x 10 on 2 workers ~ {100 * sec / 2 / 60:.0f} min",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
