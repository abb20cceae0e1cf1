"""Shape-only inference on Surface Evolver foams: from the dumps and through images.

Writes ``docs/validation/shape_inference.md`` and its figure. For every foam in
``tests/data/evolver_foams/`` (made by ``synthetic/evolver/make_foams.py`` with
the real Surface Evolver, exact tensions and pressures) and, with
``--evolver PATH``, any other dump:

1. **From the dump**: ``read_surface_evolver`` with arcs fitted to the chains,
   then :func:`tfminfer.shape_inference.infer_from_shape`; against the file's
   tensions (Pearson r, median relative error after the common scale) and
   pressure differences across edges (Pearson r); the same with straight chords.
2. **Through images**: the foam's pieces drawn at about 20 px per cell
   diameter as a membrane image from their exact positions (optical blur,
   camera noise), segmented, extracted with ``fit_arcs=True`` twice (junctions
   and arcs on the image's ridges; pixel corners), inferred; cells matched to
   the truth by overlap (IoU >= 0.5) and edges by the cells on their two sides.
3. **Real label images** given with ``--labels PATH`` (EpiTools, a ForSys
   skeleton, ...; pixel size 1, the relative tensions do not depend on it), with
   their membrane image where ``--image PATH`` gives one: the share of positive
   interior tensions, their spread against their standard errors, and how the
   outline compares (sanity checks; no truth).

    python synthetic/validate_shape_inference.py [--evolver step_0.dmp]
        [--labels L.tif [--image I.tif]] [--quick]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from tfminfer import CellNetwork  # noqa: E402
from tfminfer import plot as tp  # noqa: E402
from tfminfer.extract import extract_network  # noqa: E402
from tfminfer.io import open_stack, read_segmentation, read_surface_evolver  # noqa: E402
from tfminfer.network import Outside, cell_areas  # noqa: E402
from tfminfer.raster import label_image  # noqa: E402
from tfminfer.segment import segment  # noqa: E402
from tfminfer.shape_inference import infer_from_shape  # noqa: E402
from tfminfer.synthetic.images import membrane_image  # noqa: E402
from tfminfer.tracking import match_labels  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FOAMS = ROOT / "tests" / "data" / "evolver_foams"
OUT = ROOT / "docs" / "validation"
PX_PER_DIAMETER = 20.0
# The foam drawn at several resolutions to show what limits the image path.
RESOLUTION_FOAM = "disc60_curved_h02.dmp"


def pearson(a, b):
    ok = np.isfinite(a) & np.isfinite(b)
    return float(np.corrcoef(a[ok], b[ok])[0, 1]) if ok.sum() > 2 else np.nan


def scaled_error(found, truth):
    """Median |found / truth - 1| after the best common scale (found is relative)."""
    ok = np.isfinite(found) & np.isfinite(truth)
    scale = np.sum(found[ok] * truth[ok]) / np.sum(truth[ok] ** 2)
    return float(np.median(np.abs(found[ok] / (scale * truth[ok]) - 1)))


def pressure_differences(network, pressure):
    """``P_left - P_right`` across the interior edges."""
    ec = network.edge_cells
    inner = (ec >= 0).all(axis=1)
    return pressure[ec[inner, 0]] - pressure[ec[inner, 1]]


def from_dump(path, arcs):
    tissue = read_surface_evolver(path, arcs=arcs)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = infer_from_shape(tissue.network)
    seconds = time.perf_counter() - t0
    net = tissue.network
    return {
        "cells": net.n_cells, "edges": net.n_edges,
        "r_tension": pearson(r.edge_tension, tissue.edge_tension),
        "err_tension": scaled_error(r.edge_tension, tissue.edge_tension),
        "r_dp": pearson(pressure_differences(net, r.pressure),
                        pressure_differences(net, tissue.pressure)),
        "seconds": seconds, "found": r.edge_tension, "truth": tissue.edge_tension,
    }


def render_foam(path, rng, px_per_diameter=PX_PER_DIAMETER):
    """The foam's pieces drawn at ``px_per_diameter`` px per mean cell diameter.

    Returns the dump's tissue (arcs fitted to its chains), the label image of the pieces,
    the membrane image drawn from the pieces themselves (their exact positions, optical
    blur, camera noise; ``membrane_image(network=)``) and the pixel size.
    """
    pieces = read_surface_evolver(path, chords=False).network
    tissue = read_surface_evolver(path)
    diameter = float(np.sqrt(4 * np.mean(cell_areas(pieces)) / np.pi))
    h = diameter / px_per_diameter
    lo = pieces.vertices.min(axis=0) - 2 * diameter
    shifted = _translated(pieces, -lo)
    span = pieces.vertices.max(axis=0) - lo + 2 * diameter
    shape = tuple(int(s) for s in np.ceil(span[::-1] / h))
    truth_labels = label_image(shifted, pixel_size=h, shape=shape)
    image = membrane_image(truth_labels, pixel_size=h, rng=rng, network=shifted)
    return tissue, truth_labels, image, h, diameter


def true_interfaces(tissue):
    """True tension by the pair of true cells on the two sides (-1 = medium); pairs that
    share two interfaces are left out."""
    found = {}
    for (a, b), t in zip(map(tuple, tissue.network.edge_cells), tissue.edge_tension,
                         strict=True):
        found.setdefault(frozenset((int(a), int(b))), []).append(float(t))
    return {k: v[0] for k, v in found.items() if len(v) == 1}


def true_cell_of(truth_labels, labels):
    """Label value in ``labels`` -> true cell index, for the cells matched by IoU >= 0.5."""
    pairs, _ = match_labels(truth_labels, labels, min_iou=0.5)
    return {int(b): int(a) - 1 for a, b in pairs}


def matched_tensions(tissue, truth_labels, net, labels, tension):
    """Inferred and true tensions of the edges matched to the truth: cells by overlap
    (IoU >= 0.5), edges by the cells on their two sides (the medium counts as a side)."""
    true_t = true_interfaces(tissue)
    cell_of = true_cell_of(truth_labels, labels)
    found, truth = [], []
    for (a, b), t in zip(map(tuple, net.edge_cells), tension, strict=True):
        key = frozenset(cell_of.get(int(c) + 1, -2) if c >= 0 else -1 for c in (a, b))
        if -2 in key or key not in true_t or not np.isfinite(t):
            continue
        found.append(t)
        truth.append(true_t[key])
    return np.array(found), np.array(truth), len(cell_of)


def through_images(path, rng, px_per_diameter=PX_PER_DIAMETER):
    """Render the foam, segment, extract with arcs, infer; match to the truth.

    Two extractions of the same segmentation: junctions and arcs fitted together to the
    membrane image's ridges (``subpixel=True, image=...``, the default of the pipeline's
    shape-only path) and pixel-corner junctions with arcs on their own criterion
    (``subpixel=False``, before).
    """
    tissue, truth_labels, image, h, diameter = render_foam(path, rng, px_per_diameter)
    labels = segment(image, pixel_size=h, cell_diameter=diameter, detect_outside=True)
    out = {}
    for key, options in (("ridge", {"subpixel": True, "image": image}),
                         ("corners", {"subpixel": False})):
        t0 = time.perf_counter()
        net, report = extract_network(labels, pixel_size=h, fit_arcs=True, border="medium",
                                      **options)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = infer_from_shape(net)
        seconds = time.perf_counter() - t0
        found, truth, n_cells = matched_tensions(tissue, truth_labels, net, report.labels,
                                                 r.edge_tension)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            measured = infer_from_shape(net, curvatures="measured").edge_tension
        m_found, m_truth, _ = matched_tensions(tissue, truth_labels, net, report.labels,
                                               measured)
        out[key] = {"matched_cells": n_cells, "matched_edges": len(found),
                    "r_tension": pearson(found, truth),
                    "err_tension": scaled_error(found, truth) if len(found) else np.nan,
                    "r_measured": pearson(m_found, m_truth),
                    "err_measured": scaled_error(m_found, m_truth) if len(m_found) else np.nan,
                    "curved": int((net.edge_curvatures != 0).sum()), "seconds": seconds}
    return out


def _translated(network, offset):
    return CellNetwork(network.vertices + offset, network.edges, network.edge_cells,
                       network.cell_offsets, network.cell_vertices, network.cell_edges,
                       cell_ids=network.cell_ids, edge_outside=network.edge_outside,
                       length_unit=network.length_unit)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--evolver", type=Path, action="append", default=[],
                        help="another Surface Evolver dump to include (e.g. step_0.dmp)")
    parser.add_argument("--labels", type=Path, action="append", default=[],
                        help="a real label image or skeleton to run as a sanity check")
    parser.add_argument("--image", type=Path, action="append", default=[],
                        help="the membrane image of the --labels of the same position (in "
                             "order; give none for labels without one)")
    parser.add_argument("--quick", action="store_true", help="skip the images")
    args = parser.parse_args()
    dumps = sorted(FOAMS.glob("*.dmp")) + args.evolver
    if not dumps:
        print(f"no dumps in {FOAMS}; run synthetic/evolver/make_foams.py", file=sys.stderr)
        return 1
    rng = np.random.default_rng(2017)
    rows, scatter = [], []
    for path in dumps:
        arcs, chords = from_dump(path, True), from_dump(path, False)
        image = None if args.quick else through_images(path, rng)
        rows.append((path.name, arcs, chords, image))
        scatter.append((path.name, arcs["found"], arcs["truth"]))
        print(path.name, {k: v for k, v in arcs.items() if k not in ("found", "truth")},
              image, flush=True)
    resolution = [] if args.quick else [
        (px, through_images(FOAMS / RESOLUTION_FOAM, rng, px)) for px in (20, 40, 80)]
    images = args.image + [None] * (len(args.labels) - len(args.image))
    real = [(path.name, image is not None, real_labels(path, image))
            for path, image in zip(args.labels, images, strict=True)]
    _figure(scatter)
    _report(rows, args.quick, resolution, real)
    return 0


def real_labels(path, image_path=None):
    """Shape-only inference on a real segmentation: interior tensions away from the border
    (junctions and arcs on the membrane image's ridges when it is given)."""
    labels = read_segmentation(path).labels
    options = {"subpixel": False}
    if image_path is not None:
        image = open_stack(image_path, what="membrane image")[0]
        options = {"subpixel": True, "image": image}
    net, _ = extract_network(labels, pixel_size=1.0, fit_arcs=True, **options)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = infer_from_shape(net)
    ec = net.edge_cells
    interior = (ec >= 0).all(axis=1)
    away = interior & ~net.uncertain[ec[:, 0]] & ~net.uncertain[np.maximum(ec[:, 1], 0)]
    t, err = r.edge_tension[away], r.edge_tension_stderr[away]
    ok = np.isfinite(t)
    outline = r.edge_tension[net.edge_outside == Outside.MEDIUM]
    return {"cells": net.n_cells, "edges": int(ok.sum()), "positive": float((t[ok] > 0).mean()),
            "median": float(np.median(t[ok])), "iqr": np.percentile(t[ok], [25, 75]),
            "stderr": float(np.nanmedian(err)), "curved": int((net.edge_curvatures != 0).sum()),
            "outline": float(np.nanmedian(outline)) if np.isfinite(outline).any() else np.nan}


def _figure(scatter):
    fig, ax = plt.subplots(figsize=(5, 5))
    for name, found, truth in scatter:
        ok = np.isfinite(found)
        tp.comparison(truth[ok] / truth[ok].mean(), found[ok], ax=ax, label=name, size=6,
                      xlabel="true tension / mean", ylabel="inferred tension (mean 1)")
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(OUT / "figures" / "shape_inference_foams.png", dpi=120)
    plt.close(fig)


def _report(rows, quick, resolution, real):
    def f(x, digits=3):
        return "n/a" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"

    lines = ["# Shape-only inference on Surface Evolver foams", "",
             "Regenerated by `python synthetic/validate_shape_inference.py`. Method: "
             "`docs/shape_inference.md`. Foams: `tests/data/evolver_foams/` (made with the "
             "real Surface Evolver by `synthetic/evolver/make_foams.py`, exact tensions and "
             "pressures). Tension r: Pearson correlation of inferred and true edge tensions; "
             "error: median relative error after the best common scale; ΔP r: correlation "
             "of pressure differences across interior edges.", "",
             "## From the dumps", "",
             "| foam | cells | edges | tension r (arcs) | error (arcs) | ΔP r (arcs) | "
             "tension r (chords) | ΔP r (chords) | solve [s] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, arcs, chords, _ in rows:
        lines.append(f"| {name} | {arcs['cells']} | {arcs['edges']} | {f(arcs['r_tension'])} | "
                     f"{f(100 * arcs['err_tension'], 1)} % | {f(arcs['r_dp'])} | "
                     f"{f(chords['r_tension'])} | {f(chords['r_dp'])} | "
                     f"{f(arcs['seconds'], 3)} |")
    med = {k: float(np.nanmedian([r[1][k] for r in rows]))
           for k in ("r_tension", "err_tension", "r_dp")}
    lines += ["", f"Medians over the foams: tension r {f(med['r_tension'])}, error "
              f"{f(100 * med['err_tension'], 1)} %, ΔP r {f(med['r_dp'])} (issue targets: "
              "≥ 0.97, ≤ 5 %, ≥ 0.95).", "",
              "![inferred against true tensions](figures/shape_inference_foams.png)", ""]
    if not quick:
        lines += ["## Through images", "",
                  f"The foam's pieces drawn at {PX_PER_DIAMETER:.0f} px per mean cell diameter "
                  "as a membrane image from their exact positions (`membrane_image(network=)`, "
                  "the default optical blur and camera noise), `segment(detect_outside=True)`, "
                  "`extract_network(fit_arcs=True, border=\"medium\")` and `infer_from_shape`. "
                  "Two extractions of each segmentation: junctions and arcs fitted together to "
                  "the membrane image's ridges (`subpixel=True, image=...`, the pipeline's "
                  "default for shape-only inference) and, as before, junctions on pixel corners "
                  "with arcs kept where their sagitta reaches 1 px (`subpixel=False`). Cells "
                  "are matched to the truth by overlap (IoU ≥ 0.5), edges by the cells on their "
                  "two sides. Tensions and pressures fitted together with the curvatures "
                  "(`curvatures=\"joint\"`, the default); in brackets the measured arcs' "
                  "tangents as they are (`curvatures=\"measured\"`). Time: extraction and "
                  "solve.", "",
                  "| foam | cells matched | edges matched | curved edges | tension r (measured) "
                  "| error (measured) | time [s] | tension r, corners (measured) | error, "
                  "corners (measured) |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for name, _, _, im in rows:
            ridge, corners = im["ridge"], im["corners"]
            lines.append(f"| {name} | {ridge['matched_cells']} | {ridge['matched_edges']} | "
                         f"{ridge['curved']} | {f(ridge['r_tension'])} "
                         f"({f(ridge['r_measured'])}) | {f(100 * ridge['err_tension'], 1)} % "
                         f"({f(100 * ridge['err_measured'], 1)} %) | {f(ridge['seconds'], 2)} | "
                         f"{f(corners['r_tension'])} ({f(corners['r_measured'])}) | "
                         f"{f(100 * corners['err_tension'], 1)} % "
                         f"({f(100 * corners['err_measured'], 1)} %) |")
        med = {(key, kind): (float(np.nanmedian([r[3][key][f"r_{kind}"] for r in rows])),
                             float(np.nanmedian([r[3][key][f"err_{kind}"] for r in rows])))
               for key in ("ridge", "corners") for kind in ("tension", "measured")}
        ridge, corners = med["ridge", "tension"], med["corners", "tension"]
        lines += ["", f"Medians over the foams with unequal tensions (r) and over all (error): "
                  f"tension r {f(ridge[0])}, error {f(100 * ridge[1], 1)} % on the ridges; "
                  f"{f(corners[0])} and {f(100 * corners[1], 1)} % at the pixel corners "
                  f"(measured curvatures: {f(med['ridge', 'measured'][0])}, "
                  f"{f(100 * med['ridge', 'measured'][1], 1)} %; "
                  f"{f(med['corners', 'measured'][0])}, "
                  f"{f(100 * med['corners', 'measured'][1], 1)} %). Issue target: r ≥ 0.9"
                  f"{'' if ridge[0] >= 0.9 else '; not met'}.", "",
                  f"The same foam ({RESOLUTION_FOAM}) at three resolutions:", "",
                  "| px per cell diameter | curved edges | tension r | error | "
                  "tension r (corners) | error (corners) |", "|---|---|---|---|---|---|"]
        for px, im in resolution:
            ridge, corners = im["ridge"], im["corners"]
            lines.append(f"| {px} | {ridge['curved']} | {f(ridge['r_tension'])} | "
                         f"{f(100 * ridge['err_tension'], 1)} % | {f(corners['r_tension'])} | "
                         f"{f(100 * corners['err_tension'], 1)} % |")
        lines += ["", "Why the joint fit: at 20 px per cell most interfaces of these foams have "
                  "sagittas of 0.1-0.5 px. On the ridges (points within ~0.05 px of the "
                  "membrane) the junctions land within 0.08 px (RMS, disc60_curved_h02), but a "
                  "fitted arc's sagitta is still off by 0.05-0.1 px whatever the edge's length, "
                  "which turns a 12 px edge's end tangents by about a degree. With the true "
                  "curvatures on the measured junctions the median r of the six foams with "
                  "unequal tensions rose from 0.876 to 0.947 (disc60_curved_h02: 0.888 to "
                  "0.997), with the true junctions and the measured curvatures only to 0.900 "
                  "there (the one foam whose vertices map one to one): the curvatures were "
                  "the limit. Young–Laplace ties them to one pressure per cell "
                  "(`docs/shape_inference.md`), and fitting them with the tensions and pressures "
                  "halves the median error.", "",
                  "What still limits it: in the h05 foams 13-15 four-fold vertices and edges "
                  "shorter than 3 px, which the segmentation at 20 px per cell splits or merges "
                  "(junctions up to several px from the truth), and step_0's outer ring, which "
                  "is out of balance in the dump itself.", ""]
    if real:
        lines += ["## Real segmentations (sanity checks, no truth)", "",
                  "Interior edges away from cells on the field of view's edge; tensions "
                  "relative (mean interior tension 1).", "",
                  "| image | cells | edges | curved | positive | median | IQR | median "
                  "std. error | outline median |", "|---|---|---|---|---|---|---|---|---|"]
        for name, with_image, q in real:
            name = f"{name} (with its membrane image)" if with_image else name
            lines.append(f"| {name} | {q['cells']} | {q['edges']} | {q['curved']} | "
                         f"{f(100 * q['positive'], 1)} % | {f(q['median'], 2)} | "
                         f"{f(q['iqr'][0], 2)}-{f(q['iqr'][1], 2)} | {f(q['stderr'], 2)} | "
                         f"{f(q['outline'], 2)} |")
        lines += ["", "Labels alone put the junctions on pixel corners (the label fit measured "
                  "worse on the foams); with the membrane image the junctions and arcs sit "
                  "on its ridges. The joint fit's weak prior on the tensions weighs in "
                  "proportion to the junctions' scatter, which is largest on these real "
                  "segmentations: part of their narrower spread is the prior's (the "
                  "standard errors include it). With the measured curvatures instead, the "
                  "EpiTools interior tensions had IQR 0.24-0.84 from the labels, 0.27-0.99 "
                  "with the image, 1.4-2.8 % of them negative.", ""]
    (OUT / "shape_inference.md").write_text("\n".join(lines))
    print(f"wrote {OUT / 'shape_inference.md'}")


if __name__ == "__main__":
    sys.exit(main())
