"""Speed and memory of FTTC (traction_from_displacements) against the grid size.

Times are the best of a few calls on a random displacement field (the cost does not
depend on the values); "given" uses a fixed weight, "gcv"/"lcurve" include choosing
it, "finite" is a 300 um gel with a given weight. The peak is the largest memory
allocated by NumPy during one call with a given weight (tracemalloc), also per grid
point of the (unpadded) field.

    python benchmarks/fttc_speed.py
    python benchmarks/fttc_speed.py --sizes 256 512 1024 2048 --pad both
"""

from __future__ import annotations

import argparse
import tracemalloc
import warnings

import numpy as np
from _timing import best_of

from tfminfer.displacement import DisplacementField
from tfminfer.fttc import WeightWarning, traction_from_displacements

E, NU = 1.0e4, 0.49


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[256, 512, 1024])
    parser.add_argument("--pad", choices=["yes", "no", "both"], default="both")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    # white-noise displacements put the weight criteria at a search bound; the cost is the same
    warnings.simplefilter("ignore", WeightWarning)
    pads = {"yes": [True], "no": [False], "both": [False, True]}[args.pad]
    print(f"{'grid':>6} {'pad':>5} {'fft grid':>11} {'given s':>8} {'finite s':>8} "
          f"{'gcv s':>7} {'lcurve s':>8} {'peak MB':>8} {'B/point':>8}")
    rng = np.random.default_rng(0)
    for n in args.sizes:
        ux, uy = rng.standard_normal((2, n, n)) * 0.1
        u = DisplacementField.from_grid(ux, uy, element_size=1.0, length_unit="um")
        for pad in pads:
            kw = dict(young=E, poisson=NU, pad=pad)
            t_given = best_of(args.repeats, traction_from_displacements, u, weight=1e-10, **kw)
            t_finite = best_of(args.repeats, traction_from_displacements, u, weight=1e-10,
                               thickness=300.0, **kw)
            t_gcv = best_of(args.repeats, traction_from_displacements, u, weight="gcv", **kw)
            t_lc = best_of(args.repeats, traction_from_displacements, u, weight="lcurve", **kw)
            tracemalloc.start()
            out = traction_from_displacements(u, weight=1e-10, **kw)
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
            shape = "x".join(map(str, out.metadata["fft_shape"]))
            print(f"{n:>5}² {str(pad):>5} {shape:>11} {t_given:>8.3f} {t_finite:>8.3f} "
                  f"{t_gcv:>7.3f} {t_lc:>8.3f} {peak / 2**20:>8.0f} {peak / n**2:>8.0f}")


if __name__ == "__main__":
    main()
