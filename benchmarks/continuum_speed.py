"""Speed of the BISM continuum stress maps (:func:`tfminfer.continuum.bism`) against grid size.

The tractions are random (seeded) on square grids of n x n elements (the cost does
not depend on their values). For each prior (``--priors``): the map at a fixed weight
without standard deviations; with the probed standard deviations (default spacing 8:
64 colours x 3 components, 16 colours per solve, plus 27 low-rank solves for the smooth
prior); the L-curve and the evidence weight rules (without std). Each the best of
``--repeats`` calls (run it with ``OMP_NUM_THREADS=1``: the ridge prior's SuperLU is
single-threaded and the smooth prior's multifrontal factor limits its BLAS to one
thread).

    python benchmarks/continuum_speed.py
    python benchmarks/continuum_speed.py --sizes 64 128 256 --repeats 2 --rules
"""

from __future__ import annotations

import argparse

import numpy as np
from _timing import best_of

from tfminfer import continuum as cm
from tfminfer.traction import TractionField


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 128, 256])
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--priors", nargs="+", default=list(cm.PRIORS), choices=cm.PRIORS)
    parser.add_argument("--rules", action="store_true",
                        help="also time the L-curve and evidence rules (10-12 solves each)")
    parser.add_argument("--no-std", action="store_true", help="skip the map with std")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    head = f"{'grid':>9} {'prior':>7} {'unknowns':>9} {'map s':>7} {'map+std s':>10}"
    if args.rules:
        head += f" {'lcurve s':>9} {'evidence s':>11}"
    print(head)
    for n in args.sizes:
        field = TractionField.from_grid(rng.normal(size=(n, n)), rng.normal(size=(n, n)),
                                        element_size=1.0, length_unit="um", traction_unit="Pa")
        for prior in args.priors:
            plain = best_of(args.repeats, cm.bism, field, posterior_std=False, prior=prior)
            with_std = (float("nan") if args.no_std else
                        best_of(1, cm.bism, field, posterior_std=True, prior=prior))
            unknowns = cm.bism(field, posterior_std=False, prior=prior).metadata["n_unknowns"]
            line = f"{n:>4}x{n:<4} {prior:>7} {unknowns:>9} {plain:>7.2f} {with_std:>10.2f}"
            if args.rules:
                lcurve = best_of(1, cm.bism, field, weight="lcurve", posterior_std=False,
                                 prior=prior)
                evidence = best_of(1, cm.bism, field, weight="evidence", posterior_std=False,
                                   prior=prior)
                line += f" {lcurve:>9.2f} {evidence:>11.2f}"
            print(line, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
