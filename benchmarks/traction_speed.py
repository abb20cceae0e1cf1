"""Speed of the exact synthetic tractions: vertex and gridded, against N.

The tissue is an SPV snapshot (relaxed from random centres); timings exclude
the simulation and the one-off numba compile and include everything
``grid_tractions`` does (tension point forces, exact clipping of every edge's
pressure-jump line load into the elements, the TractionField).

    python benchmarks/traction_speed.py
    python benchmarks/traction_speed.py --sizes 1000 10000 100000
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from _timing import best_of

from tfminfer import spv
from tfminfer import stress as st
from tfminfer.synthetic import tractions


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000])
    parser.add_argument("--element", type=float, nargs="+", default=[0.5, 1.0, 2.0],
                        help="element sides in cell diameters")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    print(f"{'N':>7} {'h/d':>5} {'grid':>9} {'vertex s':>9} {'grid s':>9}")
    for n in args.sizes:
        params = spv.Params(p0=3.8, v0=0.0)
        state = spv.run(spv.init(n, params, rng=1), params, 200)
        net = spv.to_network(state)
        s = st.shape_stress(net, ka=1, kp=1, a0=1, p0=3.8)
        d = np.sqrt(4 / np.pi)
        tractions.grid_tractions(net, s.pressure, s.edge_tension, element_size=d)  # compile
        tv = best_of(args.repeats, tractions.vertex_tractions, net, s.pressure,
                     s.edge_tension)
        for e in args.element:
            h = e * d
            tg = best_of(args.repeats, tractions.grid_tractions, net, s.pressure,
                         s.edge_tension, element_size=h)
            ng = int(np.ceil(net.box[0] / h))
            print(f"{n:>7} {e:>5.2f} {f'{ng}x{ng}':>9} {tv:>9.4f} {tg:>9.4f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
