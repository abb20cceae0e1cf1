"""Per-cell accuracy of the image -> stress pipeline on synthetic experiments with real TFM blur.

Writes ``docs/validation/pipeline.md`` and its figures. Each synthetic experiment
(an SPV tissue of 400 cells, membrane images at the default camera noise,
tractions blurred by a Gaussian point spread of ``sigma`` cell diameters and
noisy at signal-to-noise ratio ``snr``, on elements of half a cell diameter) is
segmented and analysed with :func:`tfminfer.pipeline.analyse`, exactly as a
user's files would be, in several variants (the defaults; the shape prior; the
old model without point spread; pixel-corner junctions; other regularisation
rules). Cells are matched to the truth by label overlap (IoU > 0.9); cells on
the image border (uncertain) are left out; pressures are compared without their
mean, which tractions cannot fix.

With ``--samples DIR`` (the project's shared real samples) the pyTFM colony
KO-05 is analysed too and its mean stress compared with the free-colony
identity ``-(1/2A) trace ∫ x t dA`` over pyTFM's traction area.

    python synthetic/validate_pipeline.py [--quick] [--samples ../shared/samples]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from tfminfer import stress as st
from tfminfer.attenuation import JUNCTION_STD_PX, corrected_infer
from tfminfer.inference import infer
from tfminfer.io import read_segmentation, read_traction
from tfminfer.metrics import r_squared
from tfminfer.network import Outside, cell_areas
from tfminfer.pipeline import Experiment, Options, analyse
from tfminfer.segment import segment
from tfminfer.synthetic import experiment as ex
from tfminfer.tracking import match_labels

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "validation" / "pipeline.md"
FIGURES = ROOT / "docs" / "validation" / "figures"

#: (phase, psf [cell diameters], snr, px per diameter)
GRID = [(phase, sigma, snr, 20.0) for phase in ("liquid", "solid") for sigma in (0.25, 0.5)
        for snr in (10.0, 5.0, None)]
RESOLUTION = [(phase, 0.25, 10.0, px) for phase in ("liquid", "solid") for px in (10.0, 40.0)]
VARIANTS = {
    "default": {},
    "shape prior": {"shape_prior": True, "regularization": None},
    "no psf model": {"psf": 0.0},
    "pixel corners": {"subpixel": False},
}
#: Variants computed from another variant's results (its networks, fields and point
#: spread), re-inferred with the errors-in-variables correction (tfminfer.attenuation) for
#: the junction error given in px per coordinate.
CORRECTED = {"default": {"attenuation corrected": JUNCTION_STD_PX},
             "shape prior": {"shape prior, corrected": JUNCTION_STD_PX}}
RULES = {
    "gcv smooth (default)": {},
    "gcv ridge": {"prior": "ridge"},
    "lcurve smooth": {"regularization": "lcurve"},
    "fixed 0.01": {"regularization": 0.01},
    "none": {"regularization": None},
}


def experiment(phase, sigma, snr, px):
    case = ex.load_case(phase, relax_steps=2000, traction_smoothing=sigma, traction_snr=snr,
                        px_per_diameter=px)
    return ex.make_experiment(case)


def pipeline_input(exp):
    """The experiment as the pipeline sees it: segmented membrane images and the field."""
    membranes = np.stack([f.membrane for f in exp.frames])
    labels = np.stack([segment(m, pixel_size=exp.pixel_size, cell_diameter=exp.case.diameter)
                       for m in membranes])
    return Experiment(labels=labels, fields=[f.field for f in exp.frames], inputs=[],
                      segmented=True, traction_pixel_size=None, coarsening_factor=None,
                      images=membranes)


def junction_errors(exp, frame, network):
    """Distances [px] of the extracted junctions (3 or more edges, none beyond the field
    of view: a border vertex is where an edge leaves the image, not a junction) to the
    nearest true vertex, for those within 2 px of one (the rest are merged or missed
    junctions), and the fraction matched."""
    box = frame.network.box[0]
    degree = np.bincount(network.edges.ravel(), minlength=network.n_vertices)
    on_border = np.zeros(network.n_vertices, dtype=bool)
    on_border[network.edges[network.edge_outside == Outside.UNKNOWN].ravel()] = True
    found = np.mod(network.vertices[(degree >= 3) & ~on_border], box)
    dist, _ = cKDTree(frame.network.vertices, boxsize=box).query(found)
    matched = dist < 2 * exp.pixel_size
    return dist[matched] / exp.pixel_size, float(matched.mean())


def scores(exp, results):
    """Per-cell agreement of the matched interior cells, pooled over frames."""
    got = {"sn": [], "sn_true": [], "p": [], "p_true": [], "t": [], "t_true": [], "w": []}
    flagged = 0
    junctions, matched = [], []
    for frame, res in zip(exp.frames, results.frames, strict=True):
        dist, share = junction_errors(exp, frame, res.network)
        junctions += list(dist)
        matched.append(share)
        inf = res.inference
        pairs, _ = match_labels(frame.labels, res.extraction.labels, min_iou=0.9)
        index = {int(c): i for i, c in enumerate(res.network.cell_ids)}
        rows = [(t - 1, index[lab]) for t, lab in pairs if lab in index
                and not inf.uncertain[index[lab]] and np.isfinite(inf.pressure[index[lab]])]
        ti = np.array([t for t, _ in rows])
        ci = np.array([c for _, c in rows])
        flagged += int(getattr(inf, "prior_dominated", np.zeros(1, bool))[ci].sum())
        p, p_true = inf.pressure[ci], frame.truth.pressure[ti]
        # Tractions leave the pressure constant open: compare without the matched mean.
        got["p"] += list(p - p.mean())
        got["p_true"] += list(p_true - p_true.mean())
        got["sn"] += list(st.stress_components(inf.cell_stress)[0][ci] + p.mean())
        got["sn_true"] += list(st.stress_components(frame.truth.stress)[0][ti] + p_true.mean())
        got["t"] += list(inf.cell_tension[ci])
        got["t_true"] += list(frame.truth.tension[ti])
        got["w"] += list(cell_areas(res.network)[ci])
    a = {k: np.asarray(v) for k, v in got.items()}
    t_rms = np.sqrt(np.mean((a["t"] - a["t_true"]) ** 2) / np.mean(a["t_true"] ** 2))
    w = a["w"] / a["w"].sum()
    tissue, tissue_true = np.sum(w * a["sn"]), np.sum(w * a["sn_true"])
    return {
        "cells": a["sn"].size, "prior_dominated": flagged,
        "sn_r2": r_squared(a["sn"], a["sn_true"]), "p_r2": r_squared(a["p"], a["p_true"]),
        "t_r2": r_squared(a["t"], a["t_true"]),
        "sn_slope": float(np.polyfit(a["sn_true"], a["sn"], 1)[0]),
        "p_slope": float(np.polyfit(a["p_true"], a["p"], 1)[0]),
        "t_slope": float(np.polyfit(a["t_true"], a["t"], 1)[0]),
        "t_rms": float(t_rms), "tissue_error": float(tissue / tissue_true - 1.0),
        "junction_rms_px": float(np.sqrt(np.mean(np.square(junctions)))),
        "junctions_matched": float(np.mean(matched)),
        "points": (a["sn_true"], a["sn"]),
    }


def run_case(spec, variants, corrected=None):
    exp = experiment(*spec)
    data = pipeline_input(exp)
    base = Options(pixel_size=exp.pixel_size, cell_diameter=exp.case.diameter, figures=False)
    out = {}
    psf = None
    for name, change in variants.items():
        options = dataclasses.replace(base, **change)
        if psf is not None and options.psf == "auto":
            options = dataclasses.replace(options, psf=psf)  # the default's estimate
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            results = analyse(data, options=options)
        if results.psf is not None:
            psf = results.psf.psf
            out["psf"] = (results.psf.psf / exp.case.diameter, results.psf.table)
        out[name] = scores(exp, results) | {"seconds": time.perf_counter() - t0}
        print(spec, name, {k: round(v, 3) if isinstance(v, float) else v
                           for k, v in out[name].items() if k != "points"}, flush=True)
        for fix, std_px in (corrected or {}).get(name, {}).items():
            if std_px == "measured":
                # The reference: the extracted junctions' true error per coordinate.
                std_px = out[name]["junction_rms_px"] / np.sqrt(2.0)
            t0 = time.perf_counter()
            fixed = corrected_results(results, options, psf, std_px * exp.pixel_size)
            out[fix] = scores(exp, fixed) | {"seconds": time.perf_counter() - t0}
            print(spec, fix, {k: round(v, 3) if isinstance(v, float) else v
                              for k, v in out[fix].items() if k != "points"}, flush=True)
    return exp, out


def corrected_results(results, options, psf, junction_std):
    """The default's frames re-inferred with the attenuation correction
    (:func:`tfminfer.attenuation.corrected_infer`, as the pipeline would call it)."""
    frames = []
    for frame in results.frames:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fixed = corrected_infer(
                frame.network, frame.field, junction_std=junction_std, psf=psf,
                tension_model=options.tension_model, regularization=options.regularization,
                prior=options.prior, shape_prior=options.shape_prior,
                medium_reach=options.medium_reach,
                outside=None if options.outside == "auto" else options.outside)
        frames.append(dataclasses.replace(frame, inference=fixed))
    return dataclasses.replace(results, frames=frames)


def colony(samples):
    """pyTFM's KO-05 colony: mean stress against the free-colony identity."""
    root = Path(samples) / "pytfm_colony_KO05"
    mask = root / "mask_from_cdb_05.npz"
    seg = read_segmentation(mask, kind="pytfm")
    px = 0.201
    field = read_traction(root / "05tx.npy", pixel_size=px, grid_step=10.497)
    xs, ys = field.grid.centres()
    col = np.clip(np.floor(xs / px).astype(int), 0, seg.area.shape[1] - 1)
    row = np.clip(np.floor(ys / px).astype(int), 0, seg.area.shape[0] - 1)
    inside = seg.area[np.ix_(row, col)]
    forces = field.forces()
    gx, gy = np.meshgrid(xs, ys)
    cx, cy = gx[inside].mean(), gy[inside].mean()
    moment = (np.sum((gx - cx)[inside] * forces[..., 0][inside])
              + np.sum((gy - cy)[inside] * forces[..., 1][inside]))
    area = np.count_nonzero(seg.labels) * px**2
    identity = -0.5 * moment / area
    net_force = forces[inside].sum(axis=0)
    # The net force of the area is not zero (noise, drift): it makes the moment depend
    # on the origin; moving it by one cell radius (~11 µm) shows by how much.
    spread = 0.5 * 11.0 * np.abs(net_force).sum() / area
    rows = []
    data = Experiment(labels=seg.labels[None], fields=[field], inputs=[mask], segmented=False,
                      traction_pixel_size=px, coarsening_factor=None, area=seg.area)
    for psf in ("auto", 0.0, 4.0, 8.0):
        options = Options(pixel_size=px, psf=psf, figures=False)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            results = analyse(data, options=options)
        used = results.psf.psf if results.psf is not None else psf
        inf = results.frames[0].inference
        bound = ", the widest scanned" if results.psf is not None and results.psf.at_bound else ""
        rows.append((f"{psf}" + (f" ({used:.1f} µm{bound})" if psf == "auto" else " µm"),
                     inf.tissue_stress.normal, int(inf.prior_dominated.sum())))
    return identity, spread, net_force, rows, results


def scatter_figure(exp_out, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(exp_out), figsize=(4 * len(exp_out), 3.6))
    for ax, (title, (xs, ys)) in zip(np.atleast_1d(axes), exp_out.items(), strict=True):
        ax.plot(xs, ys, ".", ms=3)
        lim = [min(np.min(xs), np.min(ys)), max(np.max(xs), np.max(ys))]
        ax.plot(lim, lim, "k-", lw=0.8)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("true σn")
        ax.set_ylabel("inferred σn")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def table(rows, keys):
    head = "| case | variant | cells | " + " | ".join(k for k, _ in keys) + " |"
    lines = [head, "|" + " --- |" * (3 + len(keys))]
    for case, variant, s in rows:
        lines.append(f"| {case} | {variant} | {s['cells']} | "
                     + " | ".join(fmt(s[k]) for _, k in keys) + " |")
    return lines


def target_lines(rows):
    """The targets at 20 px per cell, each with the measured figure and whether it is met
    (of the cases run: ``--quick`` runs two)."""
    got = {(case, variant): sc for case, variant, sc in rows}
    checks = []
    for phase in ("liquid", "solid"):
        case = label((phase, 0.25, 10.0, 20.0))
        if (case, "default") not in got:
            continue
        sc = got[(case, "default")]
        checks.append((case, "σn R² ≥ 0.95", sc["sn_r2"], sc["sn_r2"] >= 0.95))
        if phase == "liquid":
            checks.append((case, "tension R² ≥ 0.8", sc["t_r2"], sc["t_r2"] >= 0.8))
        checks.append((case, "RMS tension error ≤ 0.25 RMS tension", sc["t_rms"],
                       sc["t_rms"] <= 0.25))
        for sigma in (0.25, 0.5):
            case = label((phase, sigma, 10.0, 20.0))
            if (case, "shape prior") not in got:
                continue
            sc = got[(case, "shape prior")]
            checks.append((case, "shape prior: σn R² ≥ 0.95", sc["sn_r2"], sc["sn_r2"] >= 0.95))
            checks.append((case, "shape prior: tension R² ≥ 0.95", sc["t_r2"],
                           sc["t_r2"] >= 0.95))
    worst = max(((abs(sc["tissue_error"]), case, variant) for case, variant, sc in rows
                 if variant in ("default", "shape prior") and case.endswith(" 20 px")))
    checks.append((f"{worst[1]}, {worst[2]}", "tissue σn within 3 % in every case (worst)",
                   worst[0], worst[0] <= 0.03))
    default = [sc["junction_rms_px"] for case, variant, sc in rows
               if variant == "default" and case.endswith(" 20 px")]
    checks.append(("every case at 20 px", "junction RMS ≤ 0.3 px (largest)", max(default),
                   max(default) <= 0.3))
    lines = ["## Targets (σ 0.25 cell diameters and SNR 10 unless stated, 20 px per cell)", "",
             "| case | target | measured | met |", "| --- | --- | --- | --- |"]
    lines += [f"| {c} | {t} | {v:.3f} | {'yes' if ok else 'no'} |" for c, t, v, ok in checks]
    return lines


def fmt(v):
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def label(spec):
    phase, sigma, snr, px = spec
    return f"{phase} σ {sigma} SNR {'∞' if snr is None else int(snr)} {int(px)} px"


def attenuation_table(specs):
    """The 20 px cases with and without the attenuation correction, as markdown rows."""
    rows = []
    corrected = {"default": CORRECTED["default"] | {"corrected, true junction error": "measured"},
                 "shape prior": CORRECTED["shape prior"]}
    variants = {name: VARIANTS[name] for name in ("default", "shape prior")}
    for spec in specs:
        _, out = run_case(spec, variants, corrected)
        out.pop("psf")
        rows += [(label(spec), name, s) for name, s in out.items()]
    keys = [("σn R²", "sn_r2"), ("σn slope", "sn_slope"), ("T R²", "t_r2"),
            ("T slope", "t_slope"), ("RMS T error / RMS T", "t_rms"),
            ("tissue σn error", "tissue_error"), ("junction RMS [px]", "junction_rms_px"),
            ("s", "seconds")]
    print("\n".join(table(rows, keys)))
    return 0


def vertex_noise_table(phase, sigma=0.25, snr=10.0, noise_px=(0.0, 0.1, 0.2, 0.4),
                       seeds=(1, 2)):
    """The true network with Gaussian vertex noise (px per coordinate): the attenuation and
    its correction without segmentation, with the GCV weight and at the weight GCV picks
    without noise, as markdown rows averaged over the seeds."""
    exp = experiment(phase, sigma, snr, 20.0)
    frame = exp.frames[0]
    net, field, truth = frame.network, frame.field, frame.truth
    psf, px = sigma * exp.case.diameter, exp.pixel_size
    areas = cell_areas(net)
    sn_true = st.stress_components(truth.stress)[0] + truth.pressure.mean()

    def score(inf):
        sn = st.stress_components(inf.cell_stress)[0] + inf.pressure.mean()
        return (float(np.polyfit(truth.tension, inf.cell_tension, 1)[0]),
                r_squared(inf.cell_tension, truth.tension), r_squared(sn, sn_true),
                float(np.sum(areas * sn) / np.sum(areas * sn_true) - 1.0))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        still = infer(net, field, psf=psf, regularization="auto").regularization["weight"]
        lines = [f"{label((phase, sigma, snr, 20.0))}, true network (GCV weight without noise "
                 f"{still:.3g})", "",
                 "| vertex noise [px] | weight | fit | T slope | T R² | σn R² | tissue σn error |",
                 "| --- | --- | --- | --- | --- | --- | --- |"]
        for s_px in noise_px:
            for weight in ("auto", still):
                got = {"plain": [], "corrected": []}
                for seed in seeds:
                    rng = np.random.default_rng([seed, int(1000 * s_px)])
                    noisy = dataclasses.replace(net, vertices=net.vertices + rng.normal(
                        scale=s_px * px, size=net.vertices.shape))
                    got["plain"].append(score(infer(noisy, field, psf=psf,
                                                    regularization=weight)))
                    got["corrected"].append(score(corrected_infer(
                        noisy, field, junction_std=s_px * px, psf=psf,
                        regularization=weight)))
                for fit, values in got.items():
                    mean = np.mean(values, axis=0)
                    lines.append(f"| {s_px} | {'GCV' if weight == 'auto' else 'fixed'} | {fit} | "
                                 + " | ".join(f"{v:.3f}" for v in mean) + " |")
    print("\n".join(lines), flush=True)
    return 0


def main(args):
    if args.vertex_noise:
        return vertex_noise_table(args.vertex_noise)
    if args.attenuation:
        specs = [s for s in GRID if args.attenuation == "all" or s[0] == args.attenuation]
        return attenuation_table(specs)
    grid = GRID[:2] if args.quick else GRID
    resolution = [] if args.quick else RESOLUTION
    rows, psf_rows, rule_rows, scatter = [], [], [], {}
    for spec in grid + resolution:
        variants = VARIANTS if spec in grid else {"default": {}}
        exp, out = run_case(spec, variants, CORRECTED if spec in grid else None)
        psf_est, psf_table = out.pop("psf")
        psf_rows.append((label(spec), spec[1], psf_est, len(psf_table)))
        for name, s in out.items():
            rows.append((label(spec), name, s))
            if spec[1:] == (0.25, 10.0, 20.0) and name in ("default", "no psf model"):
                scatter[f"{spec[0]}, {name}"] = s["points"]
    for spec in [("liquid", 0.25, 10.0, 20.0), ("solid", 0.25, 10.0, 20.0)][: 1 if args.quick
                                                                           else 2]:
        exp, out = run_case(spec, RULES)
        out.pop("psf")
        for name, s in out.items():
            rule_rows.append((label(spec), name, s))
    targets = target_lines(rows)
    keys = [("σn R²", "sn_r2"), ("σn slope", "sn_slope"), ("P R²", "p_r2"),
            ("P slope", "p_slope"), ("T R²", "t_r2"), ("T slope", "t_slope"),
            ("RMS T error / RMS T", "t_rms"), ("tissue σn error", "tissue_error"),
            ("prior-dominated", "prior_dominated"), ("junction RMS [px]", "junction_rms_px"),
            ("s", "seconds")]
    lines = HEADER + targets + ["", "## All cases", ""] + table(rows, keys) + [
        "", "![inferred against true normal stress, σ 0.25, SNR 10]"
        "(figures/pipeline_sigma_n.png)", "", "### Point-spread estimates", "",
                                          "| case | true σ [d] | estimated σ [d] | widths "
                                          "tried |", "| --- | --- | --- | --- |"]
    lines += [f"| {c} | {t} | {e:.3f} | {n} |" for c, t, e, n in psf_rows]
    lines += ["", "### Regularisation rules", "", *RULES_TEXT, ""] + table(rule_rows, keys)
    if args.samples:
        identity, spread, net, crows, res = colony(args.samples)
        lines += ["", "## Real data: pyTFM colony KO-05", "", *COLONY_TEXT, "",
                  f"Free-colony identity over pyTFM's traction area: σn = {identity:.2f} nN/µm "
                  f"(± {spread:.2f} from the area's net force of "
                  f"({net[0]:.0f}, {net[1]:.0f}) nN with the origin moved by a cell radius); "
                  "pyTFM's own mean normal stress: 4.40 nN/µm.", "",
                  "| psf | tissue σn [nN/µm] | vs identity | prior-dominated cells |",
                  "| --- | --- | --- | --- |"]
        lines += [f"| {p} | {s:.2f} | {s / identity - 1:+.1%} | {k} |" for p, s, k in crows]
        from tfminfer.plot import save_stress_map

        frame = res.frames[0]
        save_stress_map(FIGURES / "pipeline_ko05_stress.png", frame.network,
                        frame.inference.cell_stress, field=frame.field,
                        title="KO-05: inferred normal stress [nN/µm], tractions (arrows)")
        lines += ["", "![KO-05 stress map](figures/pipeline_ko05_stress.png)"]
    lines += ["", *FOOTER, ""]
    if not args.quick:
        scatter_figure(scatter, FIGURES / "pipeline_sigma_n.png")
        OUT.write_text("\n".join(lines))
        print(f"wrote {OUT}")
    else:
        print("\n".join(lines))
    return 0


HEADER = [
    "# Validation: the whole image -> stress pipeline on synthetic TFM experiments",
    "",
    "Generated by `python synthetic/validate_pipeline.py --samples ../shared/samples`.",
    "Each synthetic experiment is an SPV tissue of 400 cells (the paper's liquid, p0 = 3.8,",
    "and solid, p0 = 3.4, moved for 2000 steps), imaged as a membrane stain at the default",
    "camera noise, with tractions blurred by a Gaussian point spread of σ cell diameters",
    "(applied to the continuous traction: `blurred_grid_tractions`, independent of the",
    "inference's model) and Gaussian noise at the given SNR, on elements of half a cell",
    "diameter. The membrane images are segmented and analysed by",
    "`tfminfer.pipeline.analyse` as a user's files would be. Variants: **default** (point",
    "spread estimated by cross-validation, sub-pixel junctions, smoothness prior with GCV",
    "weight), **shape prior** (the vertex-model law with per-cell deviations,",
    "`tfminfer.shape_prior`), **no psf model** (psf = 0, the model before the point spread",
    "existed), **pixel corners** (junctions at pixel corners). Cells cut by the image border",
    "(uncertain) and cells not matched to a true cell (IoU > 0.9) are left out. P and σn",
    "are compared without the matched cells' mean pressure. Slopes are of inferred against",
    "true (1: no shrinkage). Tissue σn error: area-weighted mean over the compared cells.",
    "",
]
RULES_TEXT = [
    "The same experiments with the default point spread and junctions, and other rules for",
    "the regularisation: the smoothness prior penalises differences between neighbouring",
    "cells, so it leaves the mean untouched and shrinks only contrasts; the ridge prior",
    "shrinks values towards zero.",
]
COLONY_TEXT = [
    "The colony's 12 cells are read from pyTFM's mask (`--labels mask_from_cdb_05.npz`: 1",
    "outlines the traction area, 2 draws the cell borders), with the colony outline",
    "following the cells and the traction area in the first-moment rows; tractions from",
    "`05tx.npy`/`05ty.npy` (a 189 x 193 grid at 2.11 µm; pixel 0.201 µm). For a free colony",
    "the area-weighted mean stress is fixed by the tractions alone, which makes it a check",
    "with no model in it. The estimated point spread is wide (pyTFM smooths with PIV",
    "windows of 20 µm and a Gaussian filter, and the width also absorbs what the model",
    "lacks, such as traction from lamellipodia): give `--psf` when the TFM settings are",
    "known. The MDCK monolayer sample has tractions but no membrane images or labels, so",
    "it cannot be analysed per cell here.",
]
FOOTER = [
    "## Reading the tables",
    "",
    "- **The point spread has to be in the model.** Without it (`no psf model`) the blurred",
    "  tractions are read as a weaker, smoother tissue and no per-cell value survives, at any",
    "  SNR; with it, the liquid tissue's cells are recovered at σ = 0.25 and 0.5 cell",
    "  diameters. The width is estimated to within about 2 % of the truth (table above), and",
    "  it has to be: a width a few percent off scales the tensions by about as much.",
    "- **Sub-pixel junctions** (on the membranes' intensity ridges) against pixel corners",
    "  raise σn R² by about 0.1 and bring the tension RMS error from ~20 % to ~10 %. The",
    "  junction column is the RMS distance of the interior junctions found to the true",
    "  vertices; `benchmarks/junction_accuracy.py` has the same figure against px per cell.",
    "- **10 px per cell** is too coarse: junction errors of about 0.04 cell diameters are",
    "  more than the inverse problem tolerates (the traction of a vertex is the small",
    "  difference of its edges' large tension forces). 40 px per cell is as good as 20.",
    "- **Tissue mean stress.** Within ~1-2 % in the liquid; low by 2-10 % in the solid, more",
    "  at lower SNR and wider spread. Two causes, each measured apart: (1) errors in the",
    "  junction positions attenuate the fitted tensions (errors in the variables: on the",
    "  true network of the solid case, random vertex noise of 0.18 px lowers the tissue σn",
    "  by 5 % and the shape prior's K_P by 6 %), and (2) the smoothness prior shrinks tension",
    "  contrasts, and in the cell stress a cell's tension multiplies its perimeter over area,",
    "  with which it correlates, so shrinking contrasts lowers the mean (the larger the",
    "  weight, the lower; see the rules table). `tfminfer.attenuation` corrects (1)",
    "  (`--correct-junction-error`, off by default): docs/validation/attenuation.md.",
    "- **The shape prior** gives the best pressures (R² 0.99 in the solid) and tensions at",
    "  σ = 0.25, but its σn R² is lower than the default's: its fitted K_P carries the",
    "  attenuation of (1), and in these tissues σn is a small difference of a pressure and",
    "  a tension term, so a few percent on K_P is a large σn error. On the true network the",
    "  shape prior is exact (σn R² 0.998, K_P 0.99, in a separate run of the solid case).",
    "- **Regularisation rules.** GCV with the smoothness prior (default) and the L-curve are",
    "  close; a fixed small weight does slightly better in the solid (less shrinkage of",
    "  contrasts); the ridge prior shrinks the tensions' mean; no regularisation is unusable",
    "  (cells next to the field-of-view border take values thousands of times too large).",
    "- **Flags.** `prior-dominated` counts the compared cells whose values the prior decides",
    "  more than the data (resolution < 1/2): many at σ = 0.5 and SNR 5, where the blur and",
    "  noise leave little per-cell information; their standard errors say so too.",
]


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="two cases, printed instead of written")
    parser.add_argument("--samples", default=None, help="folder of the shared real samples")
    parser.add_argument("--attenuation", choices=("all", "liquid", "solid"), default=None,
                        help="only the 20 px cases with and without the attenuation "
                             "correction, printed as a table")
    parser.add_argument("--vertex-noise", choices=("liquid", "solid"), default=None,
                        help="the true network of the psf 0.25, SNR 10 case with Gaussian "
                             "vertex noise, with and without the attenuation correction")
    sys.exit(main(parser.parse_args()))
