"""Speed of label image -> CellNetwork extraction against image size.

Label images are nearest-seed (Voronoi) tilings of random seeds, about 840 px
per cell (a 10 µm cell at 0.3 µm/px), in two flavours: confluent labels, and
the same with one-pixel 0-lines between the cells (a watershed segmentation
with lines), which exercises the gap closing; the confluent labels once more with
``fit_arcs=True`` (an arc fitted to every edge; the Voronoi edges are straight, but
the fit costs the same whatever it finds). The project targets are segment +
extract + infer a 2048 x 2048 frame with ~5 000 cells in < 15 s, extraction well
under 5 s of that, and the geometry-only path (extraction with arc fits, then the
shape-only solve, tfminfer.shape_inference) for 10 000 cells in < 5 s: ``--solve`` times that on a
2896 x 2896 image (~10 000 cells; ``--solve-pixels 314`` for 20 px per cell diameter), from
the labels alone and with their membrane image (``membrane_image``, its drawing not timed):
junctions and arcs on the membranes' ridges.

Run: ``python benchmarks/extract_speed.py [--sizes 512 1024 2048] [--repeats 3]
[--solve]``. Times are wall-clock, best of the repeats, after one warm-up call
that also compiles (or loads from the numba cache) the boundary tracer.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy import ndimage

from tfminfer.extract import extract_network
from tfminfer.shape_inference import infer_from_shape
from tfminfer.synthetic.images import membrane_image

PIXELS_PER_CELL = 840


def voronoi_labels(size, rng, *, lines=False, pixels=PIXELS_PER_CELL):
    """A ``(size, size)`` nearest-seed label image of ``pixels`` px per cell; with ``lines``,
    0 on one-pixel boundaries."""
    rng = np.random.default_rng(rng)
    n = max(size * size // pixels, 3)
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


def best_time(labels, repeats, *, fit_arcs=False):
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        net, report = extract_network(labels, pixel_size=0.3, fit_arcs=fit_arcs)
        best = min(best, time.perf_counter() - t0)
    return best, net, report


def geometry_only_time(labels, repeats, image=None):
    """Best times of extraction with arcs (on the ridges of ``image`` if given: sub-pixel
    junctions and arcs fitted together) and of the shape-only solve that follows it."""
    best_extract = best_solve = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        net, _ = extract_network(labels, pixel_size=0.3, fit_arcs=True,
                                 subpixel=image is not None, image=image)
        t1 = time.perf_counter()
        infer_from_shape(net)
        best_extract = min(best_extract, t1 - t0)
        best_solve = min(best_solve, time.perf_counter() - t1)
    return best_extract, best_solve, net


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[512, 1024, 2048])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--solve", action="store_true",
                        help="also time extraction with arcs + shape-only solve, 10 000 cells")
    parser.add_argument("--solve-pixels", type=int, nargs="+", default=[PIXELS_PER_CELL],
                        help="pixels per cell of the --solve images (314: 20 px per cell "
                             "diameter; default 840, ~33 px)")
    args = parser.parse_args(argv)

    t0 = time.perf_counter()
    extract_network(voronoi_labels(64, 0)[0], pixel_size=0.3)
    print(f"warm-up (numba compile or cache load): {time.perf_counter() - t0:.2f} s")
    print(f"{'image':>11} {'cells':>6} {'kind':>10} {'time [s]':>9} {'V':>7} {'E':>7} "
          f"{'gaps closed':>11}")
    for size in args.sizes:
        for kind in ("confluent", "lines", "fit_arcs"):
            labels, n = voronoi_labels(size, 1, lines=kind == "lines")
            seconds, net, report = best_time(labels, args.repeats,
                                             fit_arcs=kind == "fit_arcs")
            gaps = report.repairs["gap_pixels_closed"]
            print(f"{size:>5}x{size:<5} {net.n_cells:>6} {kind:>10} {seconds:>9.2f} "
                  f"{net.n_vertices:>7} {net.n_edges:>7} {gaps:>11}")
    for pixels in args.solve_pixels if args.solve else []:
        size = int(round(np.sqrt(10_000 * pixels)))  # ~10 000 cells
        labels, _ = voronoi_labels(size, 1, pixels=pixels)
        image = membrane_image(labels, pixel_size=0.3, rng=0)
        diameter = np.sqrt(4 * pixels / np.pi)
        for source, im in (("labels", None), ("membrane image", image)):
            extract_s, solve_s, net = geometry_only_time(labels, args.repeats, im)
            print(f"geometry-only from the {source}, {size}x{size} ({diameter:.0f} px per cell "
                  f"diameter), {net.n_cells} cells: extraction with arcs {extract_s:.2f} s + "
                  f"shape-only solve {solve_s:.2f} s = {extract_s + solve_s:.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
