"""Speed of label image -> CellNetwork extraction against image size.

Label images are nearest-seed (Voronoi) tilings of random seeds, about 840 px
per cell (a 10 µm cell at 0.3 µm/px), in two flavours: confluent labels, and
the same with one-pixel 0-lines between the cells (a watershed segmentation
with lines), which exercises the gap closing. The project target is segment +
extract + infer a 2048 x 2048 frame with ~5 000 cells in < 15 s; extraction
should take well under 5 s of that.

Run: ``python benchmarks/extract_speed.py [--sizes 512 1024 2048] [--repeats 3]``.
Times are wall-clock, best of the repeats, after one warm-up call that also
compiles (or loads from the numba cache) the boundary tracer.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy import ndimage

from tfminfer.extract import extract_network

PIXELS_PER_CELL = 840


def voronoi_labels(size, rng, *, lines=False):
    """A ``(size, size)`` nearest-seed label image; with ``lines``, 0 on one-pixel boundaries."""
    rng = np.random.default_rng(rng)
    n = max(size * size // PIXELS_PER_CELL, 3)
    seeds = np.ones((size, size), dtype=bool)
    flat = rng.choice(size * size, n, replace=False)
    seeds.reshape(-1)[flat] = False
    _, (rows, cols) = ndimage.distance_transform_edt(seeds, return_indices=True)
    ids = np.zeros((size, size), dtype=np.int32)
    ids.reshape(-1)[flat] = np.arange(1, n + 1)
    labels = ids[rows, cols]
    if lines:
        edge = np.zeros_like(labels, dtype=bool)
        edge[:, 1:] |= labels[:, 1:] != labels[:, :-1]
        edge[1:, :] |= labels[1:, :] != labels[:-1, :]
        labels = np.where(edge, 0, labels)
    return labels, n


def best_time(labels, repeats):
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        net, report = extract_network(labels, pixel_size=0.3)
        best = min(best, time.perf_counter() - t0)
    return best, net, report


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[512, 1024, 2048])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)

    t0 = time.perf_counter()
    extract_network(voronoi_labels(64, 0)[0], pixel_size=0.3)
    print(f"warm-up (numba compile or cache load): {time.perf_counter() - t0:.2f} s")
    print(f"{'image':>11} {'cells':>6} {'kind':>10} {'time [s]':>9} {'V':>7} {'E':>7} "
          f"{'gaps closed':>11}")
    for size in args.sizes:
        for lines in (False, True):
            labels, n = voronoi_labels(size, 1, lines=lines)
            seconds, net, report = best_time(labels, args.repeats)
            gaps = report.repairs["gap_pixels_closed"]
            kind = "lines" if lines else "confluent"
            print(f"{size:>5}x{size:<5} {net.n_cells:>6} {kind:>10} {seconds:>9.2f} "
                  f"{net.n_vertices:>7} {net.n_edges:>7} {gaps:>11}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
