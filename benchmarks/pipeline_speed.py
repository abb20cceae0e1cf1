"""Whole-frame speed: segment + extract + infer one 2048 x 2048 frame of ~5 000 cells.

The frame is synthetic: an SPV tissue of 5 000 cells rendered as a membrane
image at 2048 x 2048 px (about 26 px per cell diameter) with its traction field
at half a cell diameter, blurred by a point spread of a quarter cell diameter.
Timings exclude making the frame and the one-off numba compile (a warm-up frame
runs first); extraction with sub-pixel junctions and inference as the pipeline
runs them (the point-spread model, the outside read from the network's
edge_outside, regularisation "auto" = GCV on a central window, posterior
standard errors), and also without regularisation. The point-spread estimate
(``estimate_psf``), which the pipeline makes once per movie, is timed apart.

    python benchmarks/pipeline_speed.py
"""

from __future__ import annotations

import sys
import time

import numpy as np

from tfminfer import raster, spv
from tfminfer import stress as st
from tfminfer.extract import extract_network
from tfminfer.inference import infer
from tfminfer.point_spread import estimate_psf
from tfminfer.segment import segment
from tfminfer.synthetic import images, tractions


def frame(n, px):
    params = spv.Params(p0=3.8, v0=0.5, dr=0.1)
    state = spv.run(spv.init(n, params, rng=1), params, 200)
    net = spv.to_network(state)
    truth = st.shape_stress(net, ka=1, kp=1, a0=1, p0=3.8)
    side = net.box[0]
    pixel = side / px
    labels = raster.label_image(net, pixel_size=pixel)
    image = images.membrane_image(labels, pixel_size=pixel, rng=2, periodic=True)
    d = np.sqrt(4 / np.pi)
    h = side / round(side / (0.5 * d))
    field = tractions.blurred_grid_tractions(net, truth.pressure, truth.edge_tension,
                                             element_size=h, psf=0.25 * d)
    return image, field, pixel, d


def analyse(image, field, pixel, d, regularization):
    t0 = time.perf_counter()
    labels = segment(image, pixel_size=pixel, cell_diameter=d)
    t1 = time.perf_counter()
    net, _ = extract_network(labels, pixel_size=pixel, length_unit="sim", subpixel=True)
    t2 = time.perf_counter()
    res = infer(net, field, psf=0.25 * d, regularization=regularization)
    t3 = time.perf_counter()
    return net, t1 - t0, t2 - t1, t3 - t2, res


def main():
    import warnings

    warnings.simplefilter("ignore")
    analyse(*frame(300, 400), None)  # compile every kernel once
    image, field, pixel, d = frame(5000, 2048)
    print(f"{'regularization':>14} {'cells':>6} {'segment s':>9} {'extract s':>9} "
          f"{'infer s':>8} {'total s':>8}")
    for reg in (None, "auto"):
        net, ts, te, ti, res = analyse(image, field, pixel, d, reg)
        print(f"{str(reg):>14} {net.n_cells:>6} {ts:>9.2f} {te:>9.2f} {ti:>8.2f} "
              f"{ts + te + ti:>8.2f}", flush=True)
    t0 = time.perf_counter()
    est = estimate_psf(net, field)
    print(f"point-spread estimate: {time.perf_counter() - t0:.2f} s for {len(est.table)} widths; "
          f"psf = {est.psf / d:.3f} cell diameters (true 0.25)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
