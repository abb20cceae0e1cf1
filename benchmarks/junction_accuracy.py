"""Junction accuracy of extract_network: pixel corners (subpixel=False) against sub-pixel junctions.

On the synthetic "liquid" SPV experiment (periodic, 400 cells, tfminfer.synthetic) at
several resolutions: the exact label image (extracted as periodic) and the membrane image
(optical blur and camera noise at the case's defaults) segmented as the pipeline does
(``segment(image, pixel_size, cell_diameter)``, extracted as an open image). Extracted
junctions (degree >= 3; for the open image, more than 3 px from the border) are matched
to the nearest true vertex within 2 px; the table gives the matched fraction and the RMS
and 90th-percentile distance in pixels and in cell diameters.

    python benchmarks/junction_accuracy.py [--px 10 20 40] [--relax-steps 2000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from tfminfer.extract import extract_network
from tfminfer.network import minimum_image
from tfminfer.segment import segment
from tfminfer.synthetic import experiment

MATCH_PX = 2.0  # a junction farther than this from every true vertex is unmatched
BORDER_PX = 3.0  # open images: junctions this close to the border are left out


def junction_errors(net, truth, pixel_size, periodic):
    """Distance [px] of each extracted junction to the nearest true vertex."""
    degree = np.bincount(net.edges.ravel(), minlength=net.n_vertices)
    v = net.vertices[degree >= 3]
    if not periodic:
        box = np.asarray(truth.box)
        v = v[((v > BORDER_PX * pixel_size) & (v < box - BORDER_PX * pixel_size)).all(axis=1)]
    d = minimum_image(v[:, None, :] - truth.vertices[None], truth.box)
    return np.hypot(d[..., 0], d[..., 1]).min(axis=1) / pixel_size


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--px", type=float, nargs="+", default=[10.0, 20.0, 40.0],
                        help="pixels per cell diameter")
    parser.add_argument("--relax-steps", type=int, default=2000)
    args = parser.parse_args(argv)
    print(f"{'px/cell':>7} {'image':>8} {'junctions':>10} {'matched':>8} "
          f"{'RMS corner':>10} {'RMS fit':>8} {'p90 corner':>10} {'p90 fit':>8} "
          f"{'RMS fit [diam]':>14} {'fit [s]':>7}")
    for px in args.px:
        case = experiment.load_case("liquid", relax_steps=args.relax_steps,
                                    px_per_diameter=px)
        exp = experiment.make_experiment(case)
        frame, h = exp.frames[0], exp.pixel_size
        per_diameter = case.diameter / h
        segmented = segment(frame.membrane, pixel_size=h, cell_diameter=case.diameter)
        for name, labels, periodic in (("labels", frame.labels, True),
                                       ("membrane", segmented, False)):
            row = {}
            for subpixel in (False, True):
                t0 = time.perf_counter()
                net, _ = extract_network(labels, pixel_size=h, periodic=periodic,
                                         length_unit="sim", subpixel=subpixel)
                seconds = time.perf_counter() - t0
                err = junction_errors(net, frame.network, h, periodic)
                ok = err < MATCH_PX
                row[subpixel] = (err.size, ok.mean(), float(np.sqrt(np.mean(err[ok] ** 2))),
                                 float(np.percentile(err[ok], 90)), seconds)
            n, matched, rms_fit, p90_fit, seconds = row[True]
            _, _, rms_corner, p90_corner, _ = row[False]
            print(f"{per_diameter:7.1f} {name:>8} {n:10d} {matched:8.3f} {rms_corner:10.3f} "
                  f"{rms_fit:8.3f} {p90_corner:10.3f} {p90_fit:8.3f} "
                  f"{rms_fit / per_diameter:14.4f} {seconds:7.3f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
