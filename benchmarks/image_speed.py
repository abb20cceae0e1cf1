"""Synthetic image speed: seconds for label_image and membrane_image against N.

The tissue is an SPV monolayer (``spv.init(N, spv.Params(), rng=1)`` relaxed
for 200 steps at ``v0 = 0``), imaged at about ``--px`` pixels per mean cell
diameter ``sqrt(4 mean_area / pi)`` with ``pixel_size = L / m`` so the image is
seamless. One warm-up call on a small tissue first, so numba compilation is
excluded; each figure is the best of ``--repeats`` calls. Single process.

    python benchmarks/image_speed.py                 # N = 1 000 and 10 000
    python benchmarks/image_speed.py --sizes 400 --repeats 1
"""

from __future__ import annotations

import argparse
import math
import sys

from _timing import best_of


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 10_000])
    parser.add_argument("--px", type=float, default=20.0, help="pixels per cell diameter")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)

    import numpy as np

    from tfminfer import spv
    from tfminfer.network import cell_areas
    from tfminfer.raster import label_image
    from tfminfer.synthetic.images import membrane_image

    warm = spv.to_network(spv.run(spv.init(64, spv.Params(), rng=0), spv.Params(v0=0), 20))
    membrane_image(label_image(warm, pixel_size=0.1), pixel_size=0.1, rng=0)

    header = (
        f"{'N':>7} {'image shape':>13} {'px/diam':>7} {'label_image s':>13} "
        f"{'membrane_image s':>16} {'  (noise-free) s':>16}"
    )
    print(header)
    print("-" * len(header))
    for n in args.sizes:
        state = spv.run(spv.init(n, spv.Params(), rng=1), spv.Params(v0=0), 200)
        net = spv.to_network(state)
        diameter = math.sqrt(4.0 * cell_areas(net).mean() / math.pi)
        length = net.box[0]
        h = length / math.ceil(length * args.px / diameter)
        labels = label_image(net, pixel_size=h)
        t_label = best_of(args.repeats, label_image, net, pixel_size=h)
        t_membrane = best_of(args.repeats, membrane_image, labels, pixel_size=h, rng=1)
        t_clean = best_of(
            args.repeats, membrane_image, labels, pixel_size=h, rng=1, poisson=False,
            read_noise=0.0, dtype=np.float32,
        )
        shape = f"{labels.shape[0]} x {labels.shape[1]}"
        print(
            f"{n:>7} {shape:>13} {diameter / h:>7.1f} {t_label:>13.3f} "
            f"{t_membrane:>16.3f} {t_clean:>16.3f}"
        )
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
