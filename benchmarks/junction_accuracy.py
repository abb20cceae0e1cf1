"""Junction accuracy of extract_network: pixel corners, label-only and image-guided junctions.

On the synthetic "liquid" SPV experiment (periodic, 400 cells, tfminfer.synthetic) at
several resolutions. The membrane image is drawn at the network's exact edges
(``membrane_image(network=)``: optical blur and camera noise at the case's defaults); the
table compares, for the exact label image (extracted as periodic) and for the membrane
image segmented as the pipeline does (``segment(image, pixel_size, cell_diameter)``,
extracted as an open image), the junctions on their pixel corners (``subpixel=False``),
fitted to the traced label boundaries (``subpixel=True``) and fitted to the boundaries
moved onto the membrane's intensity ridge (``subpixel=True, image=membrane``).
``--old-images`` draws the membranes along the pixelated label boundaries instead (the
generator before ``network=``; they hold no sub-pixel information).
Extracted junctions (degree >= 3; for the open image, more than 3 px from the border) are
matched to the nearest true vertex within 2 px; the table gives the matched fraction and
the RMS and 90th-percentile distance in pixels and the RMS in cell diameters.

    python benchmarks/junction_accuracy.py [--px 10 20 40] [--relax-steps 2000] [--old-images]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from tfminfer.extract import extract_network
from tfminfer.network import minimum_image
from tfminfer.segment import segment
from tfminfer.synthetic import experiment, images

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


def old_membrane(case, frame, pixel_size):
    """The frame's membrane image drawn along the pixelated label boundaries."""
    d = case.diameter
    return images.membrane_image(
        frame.labels, pixel_size=pixel_size, rng=[case.seed, 2], line_width=case.line_width * d,
        psf_sigma=case.psf_sigma * d, background=case.background, peak=case.peak,
        read_noise=case.read_noise, periodic=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--px", type=float, nargs="+", default=[10.0, 20.0, 40.0],
                        help="pixels per cell diameter")
    parser.add_argument("--relax-steps", type=int, default=2000)
    parser.add_argument("--old-images", action="store_true",
                        help="membranes along the pixelated label boundaries")
    args = parser.parse_args(argv)
    print(f"{'px/cell':>7} {'labels':>9} {'junctions':>9} {'method':>10} {'matched':>8} "
          f"{'RMS [px]':>8} {'p90 [px]':>8} {'RMS [diam]':>10} {'time [s]':>8}")
    for px in args.px:
        case = experiment.load_case("liquid", relax_steps=args.relax_steps,
                                    px_per_diameter=px)
        exp = experiment.make_experiment(case)
        frame, h = exp.frames[0], exp.pixel_size
        per_diameter = case.diameter / h
        membrane = old_membrane(case, frame, h) if args.old_images else frame.membrane
        segmented = segment(membrane, pixel_size=h, cell_diameter=case.diameter)
        for name, labels, periodic in (("exact", frame.labels, True),
                                       ("segmented", segmented, False)):
            for method, options in (("corner", dict(subpixel=False)),
                                    ("labels", dict(subpixel=True)),
                                    ("image", dict(subpixel=True, image=membrane))):
                t0 = time.perf_counter()
                net, _ = extract_network(labels, pixel_size=h, periodic=periodic,
                                         length_unit="sim", **options)
                seconds = time.perf_counter() - t0
                err = junction_errors(net, frame.network, h, periodic)
                ok = err < MATCH_PX
                rms = float(np.sqrt(np.mean(err[ok] ** 2)))
                print(f"{per_diameter:7.1f} {name:>9} {err.size:9d} {method:>10} "
                      f"{ok.mean():8.3f} {rms:8.3f} {np.percentile(err[ok], 90):8.3f} "
                      f"{rms / per_diameter:10.4f} {seconds:8.3f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
