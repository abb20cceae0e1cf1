"""Segmentation speed: seconds for ``segment`` on a 2048 x 2048 synthetic membrane frame.

The tissue is an SPV monolayer (``spv.init(N, spv.Params(), rng=1)`` relaxed for 200
steps at ``v0 = 0``), rasterised with ``raster.label_image(net, pixel_size=L / 2048)``
(about 33 px per cell diameter for N = 5 000) and imaged with the default
``images.membrane_image`` noise (periodic). ``segment`` gets the true mean cell
diameter. One warm-up call on a crop first, so numba compilation is excluded; each
figure is the best of ``--repeats`` calls, wall time and CPU time of this process
(on a shared machine the wall time also counts the time other processes held the
cores). The last columns check the result against the exact labels: the fraction of
cells (4-connected pieces of at least a quarter of the mean area) recovered with IoU
above 0.9. The project's budget for segmentation + network extraction + inference of
such a frame is 15 s; segmentation aims at 5 s or less.

    python benchmarks/segment_speed.py                  # N = 5 000 on 2048 x 2048
    python benchmarks/segment_speed.py --sizes 1000 5000 --repeats 1
"""

from __future__ import annotations

import argparse
import math
import sys
import time


def best_of(repeats, fn, *args, **kwargs):
    """Shortest wall and CPU time [s] of ``repeats`` calls, and the last result."""
    walls, cpus, result = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        result = fn(*args, **kwargs)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return min(walls), min(cpus), result


def recovered(truth, labels, mean_area_px):
    """Fraction of true cell pieces (>= mean_area / 4) whose best-overlap label has IoU > 0.9."""
    import numpy as np
    from skimage.measure import label

    t = label(truth, background=0, connectivity=1).reshape(-1).astype(np.int64)
    p = labels.reshape(-1).astype(np.int64)
    n_p = int(p.max()) + 1
    pairs, overlap = np.unique(t * n_p + p, return_counts=True)
    ti, pi = pairs // n_p, pairs % n_p
    order = np.lexsort((-overlap, ti))
    ti, pi, overlap = ti[order], pi[order], overlap[order]
    first = np.r_[True, ti[1:] != ti[:-1]] & (ti > 0) & (pi > 0)
    ti, pi, overlap = ti[first], pi[first], overlap[first]
    area_t, area_p = np.bincount(t), np.bincount(p, minlength=n_p)
    iou = overlap / (area_t[ti] + area_p[pi] - overlap)
    scored = area_t[ti] >= 0.25 * mean_area_px
    n_scored = int(np.sum(area_t[1:] >= 0.25 * mean_area_px))
    return float(np.sum(iou[scored] > 0.9)) / max(1, n_scored)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[5000], help="cell counts N")
    parser.add_argument("--side", type=int, default=2048, help="image side [px]")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)

    from tfminfer import raster, spv
    from tfminfer.segment import segment
    from tfminfer.synthetic import images

    header = (f"{'N':>6} {'image shape':>13} {'px/diam':>7} {'wall s':>7} {'CPU s':>7} "
              f"{'cells found':>11} {'IoU>0.9':>8}")
    print(header)
    print("-" * len(header))
    warmed = False
    for n in args.sizes:
        state = spv.run(spv.init(n, spv.Params(), rng=1), spv.Params(v0=0), 200)
        net = spv.to_network(state)
        length = net.box[0]
        h = length / args.side
        diameter = math.sqrt(4.0 * length * net.box[1] / n / math.pi)
        truth = raster.label_image(net, pixel_size=h)
        image = images.membrane_image(truth, pixel_size=h, rng=1, periodic=True)
        if not warmed:
            segment(image[:256, :256], pixel_size=h, cell_diameter=diameter)
            warmed = True
        wall, cpu, labels = best_of(args.repeats, segment, image, pixel_size=h,
                                    cell_diameter=diameter)
        d_px = diameter / h
        fraction = recovered(truth, labels, math.pi * d_px**2 / 4.0)
        shape = f"{image.shape[0]} x {image.shape[1]}"
        print(f"{n:>6} {shape:>13} {d_px:>7.1f} {wall:>7.2f} {cpu:>7.2f} "
              f"{int(labels.max()):>11} {fraction:>8.3f}")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
