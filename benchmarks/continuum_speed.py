"""Speed of the BISM continuum stress maps (:func:`tfminfer.continuum.bism`) against grid size.

The tractions are random (seeded) on square grids of n x n elements (the cost does
not depend on their values). Columns: the map at a fixed weight without standard
deviations; with the probed standard deviations (default spacing 8: 64 colours x 3
components); the L-curve and the evidence weight rules (without std). Each the best
of ``--repeats`` calls, one thread (SuperLU is single-threaded).

    python benchmarks/continuum_speed.py
    python benchmarks/continuum_speed.py --sizes 64 128 256 --repeats 2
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
    parser.add_argument("--rules", action="store_true",
                        help="also time the L-curve and evidence rules (10-12 solves each)")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    head = f"{'grid':>9} {'unknowns':>9} {'map s':>7} {'map+std s':>10}"
    if args.rules:
        head += f" {'lcurve s':>9} {'evidence s':>11}"
    print(head)
    for n in args.sizes:
        field = TractionField.from_grid(rng.normal(size=(n, n)), rng.normal(size=(n, n)),
                                        element_size=1.0, length_unit="um", traction_unit="Pa")
        plain = best_of(args.repeats, cm.bism, field, posterior_std=False)
        with_std = best_of(1, cm.bism, field, posterior_std=True)
        unknowns = cm.bism(field, posterior_std=False).metadata["n_unknowns"]
        line = f"{n:>4}x{n:<4} {unknowns:>9} {plain:>7.2f} {with_std:>10.2f}"
        if args.rules:
            lcurve = best_of(1, cm.bism, field, weight="lcurve", posterior_std=False)
            evidence = best_of(1, cm.bism, field, weight="evidence", posterior_std=False)
            line += f" {lcurve:>9.2f} {evidence:>11.2f}"
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
