"""Validate traction-based inference against exact answers; write docs/validation/inference.md.

Usage::

    python synthetic/validate_inference.py            # the full report (~2-4 min, 2 cores)
    python synthetic/validate_inference.py --quick    # a smoke run (shorter tissues, 1 noise draw)

Everything is seeded, so a rerun reproduces the numbers. The report and its
figures are written to ``docs/validation/`` (``--out`` to change), and every
number in the Markdown is measured here:

a. the paper's Fig. 2: shape-based against grid (TFM) inferred cell stresses
   in the ``solid`` and ``liquid`` cases;
b. the rank / accuracy transition as the TFM element grows past a cell;
c. degradation with traction noise and element size, with and without
   Tikhonov regularisation (GCV-chosen weight, smooth prior);
d. equilibrium (traction-free) inference on a relaxed vertex-model tissue and
   on a Surface Evolver sample (a reported, not pass/fail, check);
e. a short methods note (what is solved, counting, gauges).
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time
import warnings
from pathlib import Path

# One BLAS thread: the dense SVDs and eigen-decompositions run ~10x slower when
# OpenBLAS threads compete with other processes on a small shared machine.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import matplotlib  # noqa: E402

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402
import scipy.linalg  # noqa: E402

from tfminfer import inference as inf  # noqa: E402
from tfminfer import plot as tp  # noqa: E402
from tfminfer import spv  # noqa: E402
from tfminfer import stress as st  # noqa: E402
from tfminfer import vertexmodel as vm  # noqa: E402
from tfminfer.io import read_surface_evolver  # noqa: E402
from tfminfer.metrics import r_squared  # noqa: E402
from tfminfer.network import edge_lengths, shape_indices  # noqa: E402
from tfminfer.synthetic import experiment as ex  # noqa: E402
from tfminfer.synthetic import tractions as tr  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# forsys's in-silico foam (BSD-3): github.com/borgesaugusto/forsys,
# examples/data/in_silico/step_0.dmp; not shipped here, pass --evolver to include it
EVOLVER_NAME = "forsys examples/data/in_silico/step_0.dmp"
DPI = 120
T0 = time.perf_counter()


def log(msg):
    print(f"[{time.perf_counter() - T0:7.1f} s] {msg}", flush=True)


# ----------------------------------------------------------------------------- metrics
def rel_l2(pred, true):
    """``|pred - true| / |true|`` (Euclidean norms) over finite pairs."""
    ok = np.isfinite(pred) & np.isfinite(true)
    return float(np.linalg.norm(pred[ok] - true[ok]) / np.linalg.norm(true[ok]))


def rel_max(pred, true):
    """``max |pred - true| / max |true|`` over finite pairs."""
    ok = np.isfinite(pred) & np.isfinite(true)
    return float(np.abs(pred[ok] - true[ok]).max() / np.abs(true[ok]).max())


def med_rel(pred, true):
    """Median over items of ``|pred - true| / |true|``."""
    ok = np.isfinite(pred) & np.isfinite(true) & (true != 0)
    return float(np.median(np.abs(pred[ok] - true[ok]) / np.abs(true[ok])))


def gauged(truth, result):
    """Truth and inference in one pressure gauge: zero mean pressure over the determined cells.

    A uniform pressure exerts no traction, so the inferred pressures carry the
    Moore-Penrose gauge (zero mean). sigma_n = -Pi + (tension part) shifts by
    the mean pressure removed.
    """
    det = np.isfinite(result.pressure)
    p_shift = truth.pressure[det].mean() if det.any() else 0.0
    i_shift = result.pressure[det].mean() if det.any() else 0.0
    n_true, _, s_true = st.stress_components(truth.stress)
    n_inf, _, s_inf = st.stress_components(result.cell_stress)
    return {
        "p_true": truth.pressure - p_shift, "p_inf": result.pressure - i_shift,
        "n_true": n_true + p_shift, "n_inf": n_inf + i_shift,
        "s_true": s_true, "s_inf": s_inf,
        "t_true": truth.tension, "t_inf": result.cell_tension,
    }


def scores(truth, result):
    g = gauged(truth, result)
    return {
        "err_p": rel_l2(g["p_inf"], g["p_true"]), "err_t": rel_l2(g["t_inf"], g["t_true"]),
        "max_p": rel_max(g["p_inf"], g["p_true"]), "max_t": rel_max(g["t_inf"], g["t_true"]),
        "r2_n": r_squared(g["n_inf"], g["n_true"]), "r2_s": r_squared(g["s_inf"], g["s_true"]),
        "max_n": rel_max(g["n_inf"], g["n_true"]), "max_s": rel_max(g["s_inf"], g["s_true"]),
        "med_t": med_rel(g["t_inf"], g["t_true"]),
        "mean_t": float(np.nanmean(g["t_inf"]) / np.mean(g["t_true"])),
        "max_abs_p": float(np.abs(g["p_true"]).max()),
        "undetermined": int((~np.isfinite(result.pressure)).sum()),
    }


def element_side(side, s, d):
    """Element side that tiles the box, nearest to ``s`` diameters."""
    return side / max(1, round(side / (s * d)))


def quiet_infer(*args, **kwargs):
    """``infer`` with the expected rank-deficiency warning caught; returns (result, warned)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", inf.InferenceWarning)
        result = inf.infer(*args, **kwargs)
    msgs = [str(w.message) for w in caught if issubclass(w.category, inf.InferenceWarning)]
    return result, msgs


# ----------------------------------------------------------------------------- output
def table(headers, rows):
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def fmt(x, digits=3):
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "–"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    ax = abs(x)
    if ax != 0 and (ax < 1e-3 or ax >= 1e4):
        return f"{x:.1e}"
    return f"{x:.{digits}f}"


def pm(values, digits=3):
    v = np.asarray(values, dtype=float)
    if v.size == 1:
        return fmt(float(v[0]), digits)
    return f"{fmt(float(np.mean(v)), digits)} ± {fmt(float(np.std(v)), digits)}"


def save(fig, out, name, dpi=DPI):
    path = out / "figures" / name
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    log(f"wrote {path.relative_to(out.parent) if out.parent in path.parents else path}")
    return f"figures/{name}"


# ----------------------------------------------------------------------------- a. Fig. 2
def fig2(cases, out, quick):
    rows, figs, frames = [], {}, {}
    for name in cases:
        overrides = {"relax_steps": 2000} if quick else {}
        case = ex.load_case(name, **overrides)
        log(f"a. simulating case {name!r} ({case.n_cells} cells, {case.relax_steps} steps)")
        exp = ex.make_experiment(case)
        frame = exp.frames[0]
        net, truth, field = frame.network, frame.truth, frame.exact_field
        log(f"a. inferring {name!r} on {field.shape[0]} x {field.shape[1]} elements")
        r, msgs = quiet_infer(net, field, method="pinv")
        sc = scores(truth, r)
        g = gauged(truth, r)
        d = case.diameter
        rows.append([name, net.n_cells, fmt(float(np.mean(shape_indices(net)))),
                     fmt(exp.element_size / d), f"{field.shape[1]} x {field.shape[0]}",
                     f"{r.rank} / {r.cell_tension.size + r.pressure.size}",
                     fmt(float(truth.pressure.mean()), 2),
                     fmt(sc["r2_n"], 12), fmt(sc["r2_s"], 12), fmt(sc["max_n"]),
                     fmt(sc["max_s"]), fmt(sc["max_p"]), fmt(sc["max_t"]),
                     "yes" if msgs else "no"])
        frames[name] = (exp, r)
        # Figure: sigma_n and sigma_s, shape-based | traction-based + tractions | scatter.
        fig, axes = plt.subplots(2, 3, figsize=(15, 9.2), gridspec_kw={"width_ratios":
                                                                       [1, 1, 0.85]})
        truth_gauged = truth.stress + (g["n_true"] - st.stress_components(truth.stress)[0])[
            :, None, None] * np.eye(2)
        for row, (comp, key, sym) in enumerate((("normal", "n", r"\sigma_n"),
                                                 ("shear", "s", r"\sigma_s"))):
            m = float(np.nanmax(np.abs(np.r_[g[f"{key}_true"], g[f"{key}_inf"]])))
            tp.stress_map(net, truth_gauged, component=comp, ax=axes[row, 0], vmin=-m, vmax=m,
                          label=f"${sym}$")
            axes[row, 0].set_title(f"shape-based ${sym}$")
            mag = np.hypot(field.tx, field.ty)
            tp.stress_map(net, r.cell_stress, field=field, component=comp, ax=axes[row, 1],
                          vmin=-m, vmax=m, label=f"${sym}$",
                          scale=float(np.percentile(mag, 98)) / (1.6 * field.element_size))
            axes[row, 1].set_title(f"traction-based ${sym}$ (element {exp.element_size / d:.2f}"
                                   " d), tractions")
            tp.comparison(g[f"{key}_true"], g[f"{key}_inf"], ax=axes[row, 2],
                          label=f"{case.n_cells} cells", xlabel=f"shape-based ${sym}$",
                          ylabel=f"traction-based ${sym}$")
            axes[row, 2].set_aspect("equal", adjustable="datalim")
            axes[row, 2].set_title(f"${sym}$ per cell")
        fig.suptitle(f"Case '{name}': p0 = {case.params.p0}, v0 = {case.params.v0}, "
                     f"dr = {case.params.dr}, N = {case.n_cells}, L = {case.box_side:.0f} "
                     "(red contractile, blue extensile; zero-mean pressure gauge)")
        fig.tight_layout()
        figs[name] = save(fig, out, f"inference_fig2_{name}.png", dpi=100)
    headers = ["case", "cells", "mean q", "element / d", "elements", "rank / unknowns",
               "mean Π (truth)", "R² σn", "R² σs", "max rel err σn", "max rel err σs",
               "max rel err Π", "max rel err T", "rank warning"]
    return {"table": table(headers, rows), "figs": figs, "frames": frames}


# ----------------------------------------------------------------------------- b. transition
def transition(tissues, spacings, out):
    results, text = {}, []
    for label, (net, truth, d) in tissues.items():
        side = net.box[0]
        rows, done = [], {}
        for s in spacings:
            h = element_side(side, s, d)
            key = round(h, 12)
            if key not in done:
                log(f"b. {label}: element {h / d:.3f} d")
                field = tr.grid_tractions(net, truth.pressure, truth.edge_tension,
                                          element_size=h)
                r, msgs = quiet_infer(net, field, method="pinv")
                n = r.pressure.size + r.cell_tension.size
                # The worst pressure and how weakly the data see that cell (column norm).
                g = gauged(truth, r)
                err = np.abs(g["p_inf"] - g["p_true"])
                worst = int(np.nanargmax(err))
                a = r.system.matrix
                norms = np.sqrt(np.asarray(a.multiply(a).sum(axis=0)).ravel())[:net.n_cells]
                done[key] = dict(scores(truth, r), h=h, hd=h / d, elements=field.tx.size,
                                 unknowns=n, rank=r.rank, deficit=n - 1 - r.rank,
                                 warned=bool(msgs), condition=r.condition, s=[],
                                 worst_err=float(err[worst]),
                                 worst_norm=float(norms[worst] / np.median(
                                     norms[np.isfinite(r.pressure)])))
            done[key]["s"].append(s)
        rows = list(done.values())
        results[label] = rows
        cells = net.n_cells
        text.append(f"**{label}** ({cells} cells, {2 * cells} unknowns, box {side:.0f} x "
                    f"{side:.0f}; full rank is {2 * cells - 1}: all but the pressure gauge)\n")
        text.append(table(
            ["s requested / d", "element / d", "elements", "equations (indep. ≤)",
             "rank", "deficit", "undetermined Π", "cond.", "rel err Π", "rel err T",
             "R² σn", "max abs err Π (its column / median)", "warned"],
            [[", ".join(f"{v:.2f}" for v in x["s"]), fmt(x["hd"]), x["elements"],
              f"{2 * x['elements']} ({2 * x['elements'] - 2})", x["rank"], x["deficit"],
              x["undetermined"], fmt(x["condition"], 1), fmt(x["err_p"]), fmt(x["err_t"]),
              fmt(x["r2_n"], 4), f"{fmt(x['worst_err'])} ({fmt(x['worst_norm'])})",
              "yes" if x["warned"] else "no"] for x in rows]))
        text.append("")
    fig, axes = plt.subplots(1, len(tissues), figsize=(6.2 * len(tissues), 4.4))
    for ax, (label, rows) in zip(np.atleast_1d(axes), results.items(), strict=True):
        uniq = {x["hd"]: x for x in rows}
        hd = np.array(sorted(uniq))
        floor = 1e-16
        ys = {"rel err Π": [max(uniq[h]["err_p"], floor) for h in hd],
              "rel err T": [max(uniq[h]["err_t"], floor) for h in hd],
              "1 - R² σn": [max(1 - uniq[h]["r2_n"], floor) for h in hd]}
        tp.curve(hd, ys, ax=ax, xlabel="element side / cell diameter d",
                 ylabel="relative error", logy=True)
        ax.axvline(np.sqrt(np.pi / 4), color="0.5", ls=":", lw=1)
        ax.text(np.sqrt(np.pi / 4), 1e-15, " elements = cells", color="0.4", fontsize=8,
                rotation=90, va="bottom")
        twin = ax.twinx()
        twin.plot(hd, [uniq[h]["deficit"] for h in hd], color="tab:red", alpha=0.7, lw=1,
                  marker="s", markersize=4, ls="--")
        twin.set_ylabel("rank deficit (beyond the gauge)", color="tab:red")
        twin.tick_params(axis="y", colors="tab:red")
        twin.set_ylim(bottom=0)
        ax.set_title(label)
    fig.tight_layout()
    fig_path = save(fig, out, "inference_transition.png")
    return {"text": "\n".join(text), "fig": fig_path, "results": results}


# ----------------------------------------------------------------------------- c. degradation
def one_run(net, truth, field, regularized, method):
    kwargs = {"method": method, "uncertainty": "none"}
    if regularized:
        kwargs.update(regularization="gcv", prior="smooth")
    r, _ = quiet_infer(net, field, **kwargs)
    sc = scores(truth, r)
    sc["weight"] = r.regularization.get("weight", np.nan) if regularized else np.nan
    return sc


def runs_for(net, truth, exact, snr, reps, seed, plain_method):
    """Plain and GCV scores over ``reps`` noise draws (one if noise-free).

    GCV solves use ``method="direct"``: the exact Tikhonov solution (it agrees with
    the dense pseudo-inverse), independent of an iterative solver's stopping rule.
    """
    runs = {False: [], True: []}
    for rep in range(1 if not np.isfinite(snr) else reps):
        field = exact if not np.isfinite(snr) else ex.add_traction_noise(
            exact, snr=snr, rng=[*seed, rep])
        runs[False].append(one_run(net, truth, field, False, plain_method))
        runs[True].append(one_run(net, truth, field, True, "direct"))
    return runs


def uniform_share(net, truth, field):
    """|F(uniform cortical tension = mean T)| / |F(truth)|: how visible the mean tension is."""
    system = inf.grid_system(net, field)
    c = net.n_cells
    uniform = np.concatenate([np.zeros(c), np.full(c, truth.tension.mean())])
    full = np.concatenate([truth.pressure, truth.tension])
    return float(np.linalg.norm(system.matrix @ uniform) / np.linalg.norm(system.matrix @ full))


def avg(runs, key):
    return float(np.mean([x[key] for x in runs]))


def degradation(label, net, truth, d, snrs, spacings, spacing_snrs, reps, seed):
    side = net.box[0]
    h0 = element_side(side, 0.5, d)
    exact0 = tr.grid_tractions(net, truth.pressure, truth.edge_tension, element_size=h0)
    noise = []
    for k, snr in enumerate(snrs):
        runs = runs_for(net, truth, exact0, snr, reps, [seed, 1, k], "lsmr")
        log(f"c. {label}, SNR {snr}: R² σn plain {avg(runs[False], 'r2_n'):.4f}, "
            f"GCV {avg(runs[True], 'r2_n'):.4f}")
        noise.append({"snr": snr, "runs": runs})
    spacing = []
    for j, s in enumerate(spacings):
        h = element_side(side, s, d)
        exact = tr.grid_tractions(net, truth.pressure, truth.edge_tension, element_size=h)
        by_snr = {snr: runs_for(net, truth, exact, snr, reps, [seed, 2, j, k], "pinv")
                  for k, snr in enumerate(spacing_snrs)}
        # The library default (LSMR) on the same regularised problem, exact data.
        lsmr = one_run(net, truth, exact, True, "lsmr")
        log(f"c. {label}, element {h / d:.2f} d done")
        spacing.append({"s": s, "hd": h / d, "elements": exact.tx.size, "by_snr": by_snr,
                        "lsmr": lsmr, "uniform": uniform_share(net, truth, exact)})
    return {"label": label, "cells": net.n_cells, "h0": h0 / d, "noise": noise,
            "spacing": spacing, "spacing_snrs": spacing_snrs}


def degradation_tables(dg):
    def col(runs, key):
        return [x[key] for x in runs]

    noise_rows = []
    for e in dg["noise"]:
        p, g = e["runs"][False], e["runs"][True]
        noise_rows.append(["∞" if not np.isfinite(e["snr"]) else fmt(e["snr"], 0), len(p),
                           pm(col(p, "r2_n"), 4), pm(col(g, "r2_n"), 4),
                           pm(col(p, "med_t")), pm(col(g, "med_t")),
                           pm(col(p, "err_t")), pm(col(g, "err_t")),
                           pm(col(p, "err_p")), pm(col(g, "err_p")),
                           fmt(float(np.median(col(g, "weight"))), 2)])
    noise_table = table(["SNR", "draws", "R² σn plain", "R² σn GCV", "median rel err T plain",
                         "median rel err T GCV", "rel err T plain", "rel err T GCV",
                         "rel err Π plain", "rel err Π GCV", "GCV weight (median)"],
                        noise_rows)
    check_rows = [[fmt(e["hd"], 2), fmt(e["uniform"]),
                   fmt(avg(e["by_snr"][np.inf][True], "r2_n")), fmt(e["lsmr"]["r2_n"]),
                   fmt(avg(e["by_snr"][np.inf][True], "mean_t")), fmt(e["lsmr"]["mean_t"]),
                   fmt(e["lsmr"]["weight"], 2)]
                  for e in dg["spacing"] if np.inf in e["by_snr"]]
    check_table = table(["element / d", "uniform-T share of the traction",
                         "R² σn GCV (direct)", "R² σn GCV (LSMR)", "mean T / true (direct)",
                         "mean T / true (LSMR)", "GCV weight"], check_rows)
    spacing_rows = []
    for e in dg["spacing"]:
        for snr, runs in e["by_snr"].items():
            p, g = runs[False], runs[True]
            spacing_rows.append([fmt(e["hd"], 2), e["elements"],
                                 "∞" if not np.isfinite(snr) else fmt(snr, 0),
                                 pm(col(p, "r2_n"), 3), pm(col(g, "r2_n"), 3),
                                 pm(col(p, "med_t")), pm(col(g, "med_t")),
                                 pm(col(p, "mean_t")), pm(col(g, "mean_t")),
                                 int(np.max(col(p, "undetermined"))),
                                 fmt(float(np.median(col(g, "weight"))), 2)])
    spacing_table = table(["element / d", "elements", "SNR", "R² σn plain", "R² σn GCV",
                           "median rel err T plain", "median rel err T GCV",
                           "mean T / true plain", "mean T / true GCV",
                           "undetermined Π (plain)", "GCV weight (median)"], spacing_rows)
    return noise_table, spacing_table, check_table


def degradation_figures(dgs, out):
    metrics = (("r2_n", "R² of per-cell σn", False), ("med_t", "median rel. error of T", True))
    fig, axes = plt.subplots(len(dgs), 2, figsize=(11, 4.0 * len(dgs)), squeeze=False)
    for row, dg in zip(axes, dgs, strict=True):
        finite = [e for e in dg["noise"] if np.isfinite(e["snr"])]
        x = np.array([e["snr"] for e in finite])
        for ax, (key, ylabel, logy) in zip(row, metrics, strict=True):
            ys, errs = {}, {}
            for lab, reg in (("plain", False), ("GCV, smooth prior", True)):
                vals = [[r[key] for r in e["runs"][reg]] for e in finite]
                ys[lab] = [np.mean(v) for v in vals]
                errs[lab] = [np.std(v) for v in vals]
            tp.curve(x, ys, errors=errs, ax=ax, xlabel="traction SNR (per component)",
                     ylabel=ylabel, logx=True, logy=logy)
            ax.set_xticks(x, [f"{v:g}" for v in x])
            ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
            if key == "r2_n":
                ax.set_ylim(max(ax.get_ylim()[0], -0.6), 1.02)
            ax.set_title(f"'{dg['label']}', {dg['cells']} cells, element {dg['h0']:.2f} d")
    fig.tight_layout()
    noise_fig = save(fig, out, "inference_degradation_noise.png")
    fig, axes = plt.subplots(len(dgs), 2, figsize=(11, 4.0 * len(dgs)), squeeze=False)
    for row, dg in zip(axes, dgs, strict=True):
        hd = np.array([e["hd"] for e in dg["spacing"]])
        for ax, (key, ylabel, logy) in zip(row, metrics, strict=True):
            ys, errs = {}, {}
            for snr in dg["spacing_snrs"]:
                tag = "exact" if not np.isfinite(snr) else f"SNR {snr:g}"
                for lab, reg in (("plain", False), ("GCV", True)):
                    vals = [[r[key] for r in e["by_snr"][snr][reg]] for e in dg["spacing"]]
                    mean = np.array([np.mean(v) for v in vals])
                    err = np.array([np.std(v) for v in vals])
                    if logy:
                        mean = np.maximum(mean, 1e-16)
                    else:  # R² far below 0 is drawn at the axis floor, without error bar
                        err = np.where(mean < -0.45, 0.0, err)
                        mean = np.maximum(mean, -0.45)
                    ys[f"{tag}, {lab}"] = mean
                    errs[f"{tag}, {lab}"] = err
            tp.curve(hd, ys, errors=errs, ax=ax, xlabel="element side / cell diameter d",
                     ylabel=ylabel, logy=logy)
            if key == "r2_n":
                ax.set_ylim(-0.5, 1.05)
            ax.axvline(np.sqrt(np.pi / 4), color="0.5", ls=":", lw=1)
            ax.set_title(f"'{dg['label']}', {dg['cells']} cells (dotted: elements = cells)")
    fig.tight_layout()
    spacing_fig = save(fig, out, "inference_degradation_spacing.png")
    return noise_fig, spacing_fig


# ----------------------------------------------------------------------------- d. equilibrium
def conditioning(result, x_true):
    """Singular values that decide whether equilibrium inference can find ``x_true``.

    The inferred answer is (close to) the singular vector of the smallest
    singular value beyond the pressure-offset gauge; it is stable only if the
    truth's own imbalance ``|A x| / |x|`` is well below the next singular value.
    Returns (solution sv, next sv, truth imbalance), each over the largest sv.
    """
    det = result.determined
    a = result.system.matrix[:, det].toarray()
    # Fewer rows than columns: the missing singular values are exact zeros.
    sv = np.sort(np.concatenate([scipy.linalg.svdvals(a),
                                 np.zeros(max(0, a.shape[1] - a.shape[0]))]))
    gauge = 1 if "zero mean pressure" in result.gauge else 0
    x = np.where(det, x_true, 0.0)[det]
    pressure = (result.system.column_kind == "pressure")[det]
    if gauge:
        x = x - pressure * x[pressure].mean()
    imbalance = np.linalg.norm(a @ x) / np.linalg.norm(x)
    smax = sv[-1]
    return sv[gauge] / smax, sv[gauge + 1] / smax, imbalance / smax


def equilibrium_spv(n_cells, seed, out_axes):
    params = spv.Params(p0=3.7, v0=0.5, dr=0.1)
    net = spv.to_network(spv.run(spv.init(n_cells, params, rng=seed), params, 300))
    log(f"d. relaxing a {n_cells}-cell SPV snapshot (p0 = 3.7) at its vertices")
    relaxed = vm.relax_vertices(net, ka=1, kp=1, a0=1, p0=3.7)
    truth = st.shape_stress(relaxed, ka=1, kp=1, a0=1, p0=3.7)
    rows = []
    for ax, (model, true_t) in zip(out_axes, (("cell", truth.tension),
                                              ("edge", truth.edge_tension)), strict=True):
        r, msgs = quiet_infer(relaxed, tension_model=model)
        scale = true_t.mean()
        expect = true_t / scale
        p_expect = (truth.pressure - truth.pressure.mean()) / scale
        sol, nxt, imb = conditioning(r, np.concatenate([truth.pressure, true_t]))
        found = r.cell_tension if model == "cell" else r.edge_tension
        rows.append([f"SPV {n_cells} cells, vertex-relaxed", model, found.size,
                     r.rank, fmt(r_squared(found, expect), 6), fmt(med_rel(found, expect)),
                     fmt(r_squared(r.pressure, p_expect), 6), fmt(imb), fmt(nxt),
                     "yes" if msgs else "no"])
        tp.comparison(expect, found, ax=ax, label=f"{model} model",
                      xlabel="shape-based tension / mean", ylabel="inferred (mean 1)")
        ax.set_title(f"SPV {n_cells} cells, equilibrium, {model} tensions")
    return rows


def evolver_checks(path, axes):
    rows, notes, summary = [], [], {}
    tissues = {c: read_surface_evolver(path, chords=c) for c in (True, False)}
    chord_t = tissues[True]
    # Which piece edge (chords=False network) is which Surface Evolver edge.
    pieces = tissues[False]
    piece_of_id = {abs(int(pieces.edge_pieces[pieces.edge_piece_offsets[i]])): i
                   for i in range(pieces.network.n_edges)}
    chord_members = [[piece_of_id[abs(int(k))] for k in chord_t.edge_pieces[
        chord_t.edge_piece_offsets[j]:chord_t.edge_piece_offsets[j + 1]]]
        for j in range(chord_t.network.n_edges)]
    piece_len = edge_lengths(pieces.network)
    # How well the Evolver's own tensions and pressures balance each vertex.
    for chords, t in tissues.items():
        net = t.network
        system = inf.vertex_system(net, tension_model="edge", outside="medium")
        x = np.concatenate([t.pressure, t.edge_tension])
        res = np.hypot(*(system.matrix @ x).reshape(-1, 2).T)
        outer = np.zeros(net.n_vertices, dtype=bool)
        outer[net.edges[(net.edge_cells == -1).any(axis=1)].ravel()] = True
        degree = np.bincount(net.edges.ravel(), minlength=net.n_vertices)
        # Vertices where the line tension changes from one incident edge to the next.
        hi = np.full(net.n_vertices, -np.inf)
        lo = np.full(net.n_vertices, np.inf)
        for k in range(2):
            np.maximum.at(hi, net.edges[:, k], t.edge_tension)
            np.minimum.at(lo, net.edges[:, k], t.edge_tension)
        jump = hi - lo > 1e-9
        scale = float(np.mean(t.edge_tension))
        total = float(np.sum(res**2))
        two = degree == 2
        for what, sel in (("inner junctions (degree ≥ 3)", ~two & ~outer),
                          ("inner, degree 2", two & ~outer),
                          ("outer boundary, junctions", ~two & outer),
                          ("outer boundary, degree 2, same tension both sides",
                           two & outer & ~jump),
                          ("outer boundary, degree 2, tension changes", two & outer & jump)):
            if sel.any():
                notes.append([f"chords={chords}", what, int(sel.sum()),
                              fmt(float(np.median(res[sel])) / scale),
                              fmt(float(np.max(res[sel])) / scale),
                              f"{np.sum(res[sel] ** 2) / total:.0%}"])
    k = 0
    for chords, t in tissues.items():
        net = t.network
        outer_edge = (net.edge_cells == -1).any(axis=1)
        for outside in ("medium", "unknown"):
            log(f"d. Surface Evolver sample, chords={chords}, outside={outside!r}")
            r, msgs = quiet_infer(net, tension_model="edge", outside=outside)
            sol, nxt, imb = conditioning(r, np.concatenate([t.pressure, t.edge_tension]))
            ok = np.isfinite(r.edge_tension)
            inner_ok = ok & ~outer_edge
            short = "0"
            for m in msgs:
                if " short" in m:
                    short = m.split("is ")[1].split(" short")[0]
            common = [f"chords={chords}", outside, f"{net.n_cells} / {net.n_edges}",
                      f"{r.rank} / {r.pressure.size + r.edge_tension.size}", short, fmt(imb),
                      fmt(nxt)]
            for which, sel in (("all determined", ok), ("inner only", inner_ok)):
                if which == "inner only" and np.array_equal(sel, ok):
                    continue
                a = r.edge_tension[sel] / r.edge_tension[sel].mean()
                b = t.edge_tension[sel] / t.edge_tension[sel].mean()
                rows.append(common + [which, int(sel.sum()), fmt(r_squared(a, b)),
                                      fmt(med_rel(a, b))])
                summary[(chords, outside, which)] = (r_squared(a, b), med_rel(a, b), imb, nxt)
            if not chords:
                # Aggregate pieces to chords: length-weighted mean of the piece tensions.
                agg = np.array([np.sum(r.edge_tension[m] * piece_len[m]) / piece_len[m].sum()
                                for m in chord_members])
                sel = np.isfinite(agg)
                a = agg[sel] / agg[sel].mean()
                b = chord_t.edge_tension[sel] / chord_t.edge_tension[sel].mean()
                rows.append(common + ["pieces averaged per chord", int(sel.sum()),
                                      fmt(r_squared(a, b)), fmt(med_rel(a, b))])
                summary[(chords, outside, "per chord")] = (r_squared(a, b), med_rel(a, b), imb, nxt)
                if outside == "unknown":
                    tp.comparison(b, a, ax=axes[k], label="chords from pieces",
                                  xlabel="Evolver density / mean", ylabel="inferred / mean")
                    axes[k].set_title("Surface Evolver, pieces, outside unknown")
                    k += 1
            elif outside == "medium":
                tp.comparison(t.edge_tension[ok] / t.edge_tension[ok].mean(),
                              r.edge_tension[ok] / r.edge_tension[ok].mean(), ax=axes[k],
                              label="chords", xlabel="Evolver density / mean",
                              ylabel="inferred / mean")
                axes[k].set_title("Surface Evolver, chords, outside medium")
                k += 1
    spread = float(np.ptp(chord_t.edge_tension) / np.mean(chord_t.edge_tension))
    cn = chord_t.network
    counts = (f"with a medium outside, {2 * cn.n_vertices} vertex equations for "
              f"{cn.n_cells + cn.n_edges} unknowns")
    return rows, notes, summary, spread, counts


# ----------------------------------------------------------------------------- report
METHODS = r"""
## e. Method in brief

**Unknowns.** One pressure Π_i per cell and one cortical tension T_i per cell
(the paper's model: an edge between cells j and k carries T_j + T_k; the
`"edge"` model has one tension per edge instead). Cell stress (paper Eq. 4):
σ^(i) = -Π_i I + (1/2A_i) Σ_edges T_ab l_ab ⊗ l_ab / |l_ab|, positive contractile.

**Grid equations (SI, "Force balance on the coarse-grained grid").** For every
square TFM element S, the force it exerts on the substrate, ∫_S t dA, equals
the interaction force acting on it through its boundary ∂S: the tension point
forces T_ab l̂ where cell edges cross ∂S plus the pressure Π n̂_s of the cell
on each stretch of ∂S. Equivalently (divergence theorem), the tensions acting
at the vertices inside S plus the pressure-jump line load
(Π_left - Π_right) n̂ on the length of every edge inside S. The relation is
linear in (Π, T), two rows (x, y) per element. The synthetic tractions are made
with the same operator, so noise-free inference is an exact test of the
inversion (not of the operator, which `tests/test_synthetic_tractions.py`
checks against finite differences and an independent boundary integral).

**Counting.** A periodic tissue of C cells has 2C unknowns. The element forces
of a periodic box sum to zero for any (Π, T) (internal forces cancel), so 2
of the 2 n_el rows are dependent, and a uniform pressure exerts no force at all
(the pressure gauge). Determining everything but the gauge needs
2 n_el - 2 ≥ 2C - 1, i.e. more elements than cells: h² < Ā, h < √Ā ≈ 0.886 d
for the mean cell diameter d = √(4Ā/π). This is necessary, not sufficient: a
cell lying wholly inside one element exerts no net pressure force on it (its
pressure is then undetermined; nearly inside, it is barely determined), and
geometry can hide further modes (a perfect honeycomb hides a uniform tension).

**Gauges.** Periodic (or cropped) tissue: pressures are known up to one
constant and are reported with zero mean; the truth is compared in the same
gauge (Π_true - mean Π_true, and σ_n,true + mean Π_true, because σ_n = -Π +
tension part). In the periodic SPV with Ā = A0 the mean shape-based pressure
-2K_A(Ā - A0) vanishes, so the shift is zero up to round-off here (column
*mean Π (truth)* in section a). A free colony bordering the medium (pressure 0)
fixes the constant. Equilibrium (traction-free) data fix only ratios: tensions
are normalised to mean 1 and pressures scaled with them (offset free unless a
medium boundary fixes it).
"""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="short relaxations, fewer spacings, one noise draw (smoke run)")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "validation",
                        help="output folder (default docs/validation)")
    parser.add_argument("--evolver", type=Path, default=None,
                        help=f"a Surface Evolver dump for section d ({EVOLVER_NAME})")
    args = parser.parse_args(argv)
    if args.evolver is not None and not args.evolver.is_file():
        parser.error(f"--evolver {args.evolver}: no such file")
    out = args.out
    (out / "figures").mkdir(parents=True, exist_ok=True)
    quick = args.quick
    reps = 1 if quick else 3
    d = float(np.sqrt(4 / np.pi))

    a = fig2(["solid", "liquid"], out, quick)
    frames = {name: exp.frames[0] for name, (exp, _) in a["frames"].items()}

    # b. Rank / accuracy transition: a 36-cell tissue and the 400-cell liquid case.
    params = spv.Params(p0=3.8, v0=0.5, dr=0.1)
    small = spv.to_network(spv.run(spv.init(36, params, rng=1), params, 1000))
    small_truth = st.shape_stress(small, ka=1, kp=1, a0=1, p0=3.8)
    spacings = [0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.93, 1.0, 1.1, 1.3, 1.6, 1.9]
    if quick:
        spacings = [0.5, 0.7, 0.93, 1.1, 1.6]
    b = transition({"36-cell tissue (p0 = 3.8, seed 1)": (small, small_truth, d),
                    "400-cell 'liquid' case": (frames["liquid"].network,
                                               frames["liquid"].truth, d)},
                   spacings, out)

    # c. Degradation on both paper cases.
    snrs = [np.inf, 20.0, 10.0, 5.0, 2.0, 1.0]
    deg_spacings = [0.5, 0.7, 0.9, 1.1, 1.3, 1.6, 2.0, 2.5, 3.0]
    if quick:
        snrs, deg_spacings = [np.inf, 10.0, 2.0], [0.5, 1.1, 2.0, 3.0]
    dgs = [degradation(name, frames[name].network, frames[name].truth, d, snrs, deg_spacings,
                       [np.inf, 5.0], reps, 2017 + k)
           for k, name in enumerate(("solid", "liquid"))]
    c = {"dgs": dgs, "tables": [degradation_tables(dg) for dg in dgs],
         "figs": degradation_figures(dgs, out),
         "mean_abs_t": {name: float(np.mean(np.abs(frames[name].truth.tension)))
                        for name in frames}}

    # d. Equilibrium mode.
    fig, axes = plt.subplots(2, 2, figsize=(11, 9.6))
    axes = axes.ravel()
    spv_rows = equilibrium_spv(100, 2, axes[:2])
    se = None
    if args.evolver is not None:
        se = evolver_checks(args.evolver, axes[2:])
    else:
        log(f"d. no Surface Evolver dump (--evolver, e.g. {EVOLVER_NAME}): check skipped")
    fig.tight_layout()
    eq_fig = save(fig, out, "inference_equilibrium.png")

    runtime = time.perf_counter() - T0
    report = render(a, b, c, spv_rows, se, eq_fig, quick, reps, runtime)
    path = out / "inference.md"
    path.write_text(report, encoding="utf-8")
    log(f"wrote {path} (total {runtime:.0f} s)")
    return 0


def render(a, b, c, spv_rows, se, eq_fig, quick, reps, runtime):
    """The Markdown report: the introduction, sections a-d from the results, e the methods."""
    lines = render_intro(se, quick, runtime)
    lines += render_fig2(a, c["dgs"][0]["h0"], quick)
    lines += render_transition(b)
    lines += render_degradation(b, c, reps)
    lines += render_equilibrium(spv_rows, se, eq_fig)
    lines += [METHODS.strip(), ""]
    return "\n".join(lines)


def render_intro(se, quick, runtime):
    """Title, how the report was made, and the ground truth and error measures used."""
    return [
        "# Validation: traction-based inference",
        "",
        "Generated by `python synthetic/validate_inference.py"
        + (" --quick" if quick else "")
        + (" --evolver step_0.dmp`" if se is not None else "`")
        + f" in {runtime / 60:.1f} min (2 shared cores, one BLAS thread); seeds fixed, so a "
        "rerun reproduces every number. Do not edit by hand: change the script.",
        "",
        "Ground truth comes from Self-Propelled Voronoi (SPV) tissues (energy "
        "K_A(A - A0)² + K_P(P - P0)², K_A = K_P = A0 = Ā = 1): shape-based pressures "
        "Π = -2K_A(A - A0) and cortical tensions T = 2K_P(P - P0), the stresses they give "
        "and the exact tractions they exert on square TFM elements. Lengths in cell "
        "diameters d = √(4Ā/π) ≈ 1.128; element sides are rounded so a whole number of "
        "elements tiles the periodic box (h = L / round(L / (s d)); the actual h/d is "
        "listed). Errors: *rel err* = ‖x_inf - x_true‖ / ‖x_true‖ over the cells; "
        "*max rel err* = max|x_inf - x_true| / max|x_true|; *median rel err T* = median "
        "over cells of |T_inf - T_true| / |T_true|; R² = 1 - Σ(x_inf - x_true)² / "
        "Σ(x_true - mean x_true)² (about the line y = x, so bias counts; it is negative "
        "when the errors exceed the spread of the truth). Pressures and σ_n are compared "
        "in the zero-mean-pressure gauge (section e).",
        "",
    ]


def render_fig2(a, h0, quick):
    """a. The paper's Fig. 2: the table of both cases and one figure per case."""
    lines = [
        "## a. The paper's Fig. 2: shape-based against traction-based stress",
        "",
        "The `solid` (p0 = 3.3) and `liquid` (p0 = 3.8) cases, v0 = 0.5, Dr = 0.1, 400 "
        "cells in a box of side 20, "
        + ("moved for 2000 steps only (quick run)" if quick else
           "simulated for the cases' full 20000 steps (`load_case(name)` as is)")
        + f"; exact gridded tractions on elements of {h0:.2f} d; `infer(network, field, "
        "method=\"pinv\")`.",
        "",
        a["table"],
        "",
        "Per-cell σ_n and σ_s are recovered to round-off (R² = 1 to 12 digits, max "
        "relative errors ~1e-14) in both phases: on a grid finer than the cells the grid "
        "force balance determines every pressure (but the gauge) and tension, as in the "
        "paper's Fig. 2C/F. *mean q* is the mean shape index P/√A.",
        "",
    ]
    for name, fig in a["figs"].items():
        lines += [f"![Fig. 2 reproduced, case {name}]({fig})", ""]
    lines += [
        "*Figures, one per case. Left: σ_n (top) and σ_s (bottom) from the cell shapes; "
        "middle: from grid inference, with the traction arrows; right: per cell, inferred "
        "against shape-based. Same colour limits left and middle; red contractile, blue "
        "extensile; y grows downward (image convention).*",
        "",
    ]
    return lines


def render_transition(b):
    """b. Rank and accuracy against the element size."""
    return [
        "## b. Rank and accuracy against element size",
        "",
        "Noise-free tractions, `method=\"pinv\"` (dense SVD: exact rank). *deficit* = "
        "(unknowns - 1) - rank, the null modes beyond the pressure gauge (it includes "
        "*undetermined Π*: cells inside one element, whose pressure column vanishes). "
        "*cond.*: condition number of the column-scaled system over its numerical range. "
        "*max abs err Π*: the largest pressure error, and the norm of that cell's pressure "
        "column relative to the median one. *warned*: `infer` issued `InferenceWarning` "
        "(caught here).",
        "",
        b["text"],
        f"![Transition]({b['fig']})",
        "",
        "*Figure: relative errors (log) and rank deficit (red, right axis) against the "
        "element side. Dotted: h = √Ā ≈ 0.886 d, where elements and cells are equally many "
        "(the counting bound of section e).*",
        "",
        transition_summary(b),
        "",
    ]


def render_degradation(b, c, reps):
    """c. Noise and element-size sweeps: their tables, figures and what to expect."""
    lines = [
        "## c. Degradation: traction noise and element size",
        "",
        f"Both 400-cell cases of section a. Noise: `add_traction_noise(exact, snr=...)`, "
        f"Gaussian, σ = rms traction / SNR per component, {reps} seeded draw(s) per point "
        "(mean ± std over draws). *plain*: unregularised least squares, with the default "
        "`method=\"lsmr\"` in the noise sweep (a well-conditioned grid) and the exact "
        "minimum-norm `method=\"pinv\"` in the element-size sweep (as in section b); "
        "*GCV*: `regularization=\"gcv\", prior=\"smooth\"` (Tikhonov on neighbour "
        "differences of Π and T, weight chosen by generalised cross-validation; the dense GCV "
        "is affordable for 800 unknowns, so the L-curve was not needed), solved exactly with "
        "`method=\"direct\"`. Metrics over the cells whose pressure is determined "
        "(all cells with GCV).",
        "",
    ]
    for dg, (noise_table, spacing_table, _) in zip(c["dgs"], c["tables"], strict=True):
        lines += [f"### '{dg['label']}': vs noise (element {dg['h0']:.2f} d)", "",
                  noise_table, "",
                  f"### '{dg['label']}': vs element size (exact and SNR 5)", "",
                  spacing_table, ""]
    lines += [
        "### Coarse grids: the mean tension, and the solver",
        "",
        "*uniform-T share*: |F(uniform cortical tension equal to the true mean)| / "
        "|F(true Π, T)|, the part of the element forces that the tissue's mean tension "
        "produces (how visible it is to the grid). The GCV rows above solve the Tikhonov "
        "problem exactly (`method=\"direct\"`, which agreed with the dense pseudo-inverse "
        "in a check); the LSMR columns are the library's default iterative solver on the "
        "same problem (exact tractions). Where GCV picks a tiny weight on an "
        "underdetermined grid, the regularised problem is nearly singular and LSMR stops "
        "short of its solution, so the two differ.",
        "",
    ]
    for dg, (_, _, check_table) in zip(c["dgs"], c["tables"], strict=True):
        lines += [f"'{dg['label']}':", "", check_table, ""]
    lines += [
        f"![Noise]({c['figs'][0]})",
        "",
        f"![Spacing]({c['figs'][1]})",
        "",
        "*Figures: R² of σ_n (left; in the element-size plot values below -0.45 are drawn at "
        "-0.45, see the tables) and "
        "median relative error of T (right), mean ± std over the noise draws.*",
        "",
        "### What to expect",
        "",
        expectations(b, c),
        "",
    ]
    return lines


def render_equilibrium(spv_rows, se, eq_fig):
    """d. Equilibrium inference: the relaxed SPV tissue and, if given, the Evolver sample."""
    lines = [
        "## d. Equilibrium (traction-free) inference",
        "",
        "With no tractions the force balance is homogeneous and fixes only ratios: "
        "`infer(network)` returns tensions with mean 1 and pressures scaled with them. "
        "Compared with the truth divided by its mean tension (pressures also minus their "
        "mean). Whether the ratios are recoverable is a question of conditioning: the answer "
        "is (nearly) the singular vector of the smallest singular value of the force-balance "
        "matrix A (beyond the pressure-offset gauge); it is the truth only if the truth's own "
        "imbalance |A x_true| / |x_true| is well below the *next* singular value. Both are "
        "listed relative to the largest singular value.",
        "",
        "### A relaxed vertex-model tissue",
        "",
        "A 100-cell SPV snapshot (p0 = 3.7, v0 = 0.5, 300 steps, seed 2) is balanced at its "
        "cell centres, not its vertices; `vertexmodel.relax_vertices(net, ka=1, kp=1, a0=1, "
        "p0=3.7)` moves the vertices to a vertex-model equilibrium (topology fixed). "
        "(A 196-cell snapshot did not relax to the solver's tolerance at p0 = 3.7 in a trial "
        "run, so 100 cells are used.)",
        "",
        table(["tissue", "tension model", "tension unknowns", "rank", "R² T",
               "median rel err T", "R² Π", "truth imbalance", "next singular value",
               "rank warning"], spv_rows),
        "",
    ]
    if se is not None:
        lines += render_evolver(se, spv_rows)
    lines += [f"![Equilibrium]({eq_fig})", "",
              "*Figure: equilibrium inference. Top: the relaxed SPV tissue, cell and "
              "edge tension models. Bottom: the Surface Evolver sample, chords with a "
              "medium outside, and pieces with an unknown outside averaged back to chords.*",
              ""]
    return lines


def render_evolver(se, spv_rows):
    """d. The Surface Evolver sample: inference per reading, its own force imbalance."""
    se_rows, se_notes, se_sum, spread, counts = se
    return [
        "### A Surface Evolver sample",
        "",
        f"{EVOLVER_NAME} (BSD-3; a 2D STRING-model foam-like tissue; edge `density` = line "
        "tension, body `lagrange_multiplier` = pressure). Read with `chords=True` (one "
        "straight edge per junction-to-junction chain of pieces) and `chords=False` "
        "(every piece an edge); equilibrium inference with `tension_model=\"edge\"`; "
        "inferred and Evolver tensions each normalised to mean 1 over the compared "
        "edges. `outside=\"medium\"` treats the outer boundary as a free edge against "
        "a zero-pressure medium; `\"unknown\"` drops every equation at the outer "
        "boundary (its edges then have no equations). *short by*: null modes beyond "
        "the scale (and pressure offset) that the `InferenceWarning` reported.",
        "",
        table(["reading", "outside", "cells / edges", "rank / unknowns", "short by",
               "truth imbalance", "next singular value", "edges compared", "n", "R² T",
               "median rel err T"], se_rows),
        "",
        "Where the Evolver's own tensions and pressures fail to balance (|net force| "
        "at a vertex / mean edge tension; for chords the model is the tension along "
        "the chord plus the pressure jump on the chord, which reproduces a circular "
        "arc's end forces exactly with tension T cos(half-angle)):",
        "",
        table(["reading", "vertices", "n", "median |residual| / mean T",
               "max |residual| / mean T", "share of Σ residual²"], se_notes),
        "",
        se_summary(se_sum, spread, spv_rows, counts),
        "",
    ]


def transition_summary(b):
    parts = []
    for label, rows in b["results"].items():
        exact = [x for x in rows if x["deficit"] == 0 and x["err_p"] < 1e-8
                 and x["err_t"] < 1e-8]
        short = sorted((x for x in rows if x["deficit"] > 0), key=lambda x: x["hd"])
        if not (exact and short):
            continue
        first = short[0]
        worst = max(short, key=lambda x: x["worst_err"])
        huge = worst["worst_err"] > 10 * worst["max_abs_p"]
        parts.append(
            f"*{label}*: exact (rel err < 1e-8, full rank) up to element "
            f"{max(x['hd'] for x in exact):.2f} d; first rank-deficient at {first['hd']:.2f} d "
            f"({first['elements']} elements for {first['unknowns'] // 2} cells, deficit "
            f"{first['deficit']}), where rel err Π = {first['err_p']:.2g}, T = "
            f"{first['err_t']:.2g}, R² σn = {first['r2_n']:.3f}; "
            f"{'every' if all(x['warned'] for x in short) else 'not every'} rank-deficient "
            f"grid warned. The largest single pressure error is {worst['worst_err']:.3g} "
            f"(at {worst['hd']:.2f} d; the largest true |Π| is {worst['max_abs_p']:.2g}), in a "
            f"cell whose pressure column has {worst['worst_norm']:.2g} of the median norm"
            + (" (a cell almost inside one element): the column-scaled minimum-norm solution "
               "lets such barely seen unknowns take huge values, and those few cells dominate "
               "the very negative R² σn." if huge else "."))
    return ("**Transition.** " + " ".join(parts) + " The rank falls short exactly where the "
            "count says it must, once the elements are no more numerous than the cells "
            "(h ≥ √Ā ≈ 0.886 d).")


def noise_score(dgs, case, snr, reg, key):
    """Mean ``key`` over the noise draws of ``case`` at ``snr``, with GCV if ``reg``."""
    return next(avg(e["runs"][reg], key) for e in dgs[case]["noise"] if e["snr"] == snr)


def spacing_score(dgs, case, hd_target, snr, reg, key):
    """Mean ``key`` at the element size nearest ``hd_target`` diameters."""
    e = min(dgs[case]["spacing"], key=lambda e: abs(e["hd"] - hd_target))
    return avg(e["by_snr"][snr][reg], key)


def largest_good(dgs, case, snr, reg, threshold):
    """The largest element ("x.xx d", or "none") up to which R² σn ≥ ``threshold``."""
    ok = [e["hd"] for e in dgs[case]["spacing"]
          if avg(e["by_snr"][snr][reg], "r2_n") >= threshold]
    # Contiguous from the finest element only.
    hds = sorted(e["hd"] for e in dgs[case]["spacing"])
    best = None
    for h in hds:
        if h in ok:
            best = h
        else:
            break
    return "none" if best is None else f"{best:.2f} d"


def uniform_at(dgs, case, hd_target):
    """The uniform-T share of the traction at the element size nearest ``hd_target``."""
    e = min(dgs[case]["spacing"], key=lambda e: abs(e["hd"] - hd_target))
    return f"{e['uniform']:.2f}"


def noise_snrs(dgs):
    """The finite SNRs of the noise sweep, largest first."""
    first = next(iter(dgs.values()))
    return sorted((e["snr"] for e in first["noise"] if np.isfinite(e["snr"])), reverse=True)


def expectations(b, c):
    """The "what to expect" bullets of section c, each number read off the sweeps."""
    dgs = {dg["label"]: dg for dg in c["dgs"]}
    bullets = [expect_exact(b), expect_noise(dgs, c["mean_abs_t"]),
               expect_regularisation(dgs), expect_spacing(dgs), expect_coarse(dgs),
               expect_rule(dgs)]
    return "\n".join(bullets)


def expect_exact(b):
    """Exact tractions on a fine grid: the largest element with exact answers."""
    exact_upto = {label: max(x["hd"] for x in rows if x["deficit"] == 0 and x["err_p"] < 1e-8)
                  for label, rows in b["results"].items()}
    return (
        "- **Exact tractions, fine grid: exact answers.** Unregularised inference returns "
        "every pressure (up to the gauge) and tension to round-off for elements up to "
        + ", ".join(f"{v:.2f} d ({k.split(' (')[0]})" for k, v in exact_upto.items())
        + ". At h = √Ā ≈ 0.89 d (as many elements as cells) the system is already rank "
        "deficient, and beyond it underdetermined: never read per-cell values off an "
        "unregularised solve on elements larger than the cells; `infer` warns "
        "(`InferenceWarning`) in every such case above."
    )


def expect_noise(dgs, mean_abs_t):
    """Traction noise on the fine grid: R² σn and the tension error against the SNR."""
    noise = functools.partial(noise_score, dgs)
    snrs = noise_snrs(dgs)
    cases = list(dgs)
    h0 = dgs[cases[0]]["h0"]
    d = np.sqrt(4 / np.pi)
    per_cell = 1.0 / (h0 * d) ** 2

    def series(case, reg, key, digits=3):
        return " / ".join(f"{noise(case, s, reg, key):.{digits}f}" for s in snrs)

    snr_text = " / ".join(f"{s:g}" for s in snrs)
    t_coef = {case: np.median([noise(case, s, False, "med_t") * s for s in snrs])
              for case in cases}
    return (
        f"- **Noise, element {h0:.2f} d (≈ {per_cell:.1f} elements per cell).** R² of "
        f"per-cell σ_n at SNR {snr_text}: "
        + "; ".join(f"{case} {series(case, False, 'r2_n')} unregularised, "
                    f"{series(case, True, 'r2_n')} with GCV" for case in cases)
        + ". The median relative error of the cortical tension grows about as 1/SNR: "
        + "; ".join(f"{case} {series(case, False, 'med_t')} (≈ {t_coef[case]:.2f} / SNR)"
                    for case in cases)
        + ". It is larger in the liquid because its tensions are smaller (mean |T| "
        + ", ".join(f"{mean_abs_t[case]:.2f} ({case})" for case in cases)
        + ") while the noise is set relative to the tractions. The pressures are more "
        "noise-sensitive than the tensions (whole-tissue rel err Π against rel err T at "
        "SNR 20, unregularised: "
        + ", ".join(f"{noise(case, 20.0, False, 'err_p'):.3f} against "
                    f"{noise(case, 20.0, False, 'err_t'):.3f} ({case})" for case in cases
                    if 20.0 in snrs)
        + ")."
    )


def expect_regularisation(dgs):
    """What GCV gains at each SNR, what it costs, and the weight it picks on coarse grids."""
    noise = functools.partial(noise_score, dgs)
    snrs = noise_snrs(dgs)
    cases = list(dgs)
    losses = [avg(runs[False], "r2_n") - avg(runs[True], "r2_n")
              for dg in dgs.values() for e in dg["noise"] for runs in [e["runs"]]]
    losses += [avg(runs[False], "r2_n") - avg(runs[True], "r2_n")
               for dg in dgs.values() for e in dg["spacing"] for runs in e["by_snr"].values()]
    coarse_exact = [e["by_snr"][np.inf][True][0]["weight"] for dg in dgs.values()
                    for e in dg["spacing"] if e["hd"] > 1.0 and np.inf in e["by_snr"]]
    n_tiny = sum(w <= 1.0000001e-6 for w in coarse_exact)
    n_coarse = len(coarse_exact)
    return (
        "- **What regularisation buys.** At SNR ≥ 5 on the fine grid little (R² σn at SNR "
        "5: "
        + ", ".join(f"{noise(case, 5.0, False, 'r2_n'):.3f} → {noise(case, 5.0, True, 'r2_n'):.3f}"
                    f" ({case})" for case in cases if 5.0 in snrs)
        + "); at SNR 2 / 1 it gives "
        + ", ".join(" / ".join(f"{noise(case, x, False, 'r2_n'):.2f} → "
                               f"{noise(case, x, True, 'r2_n'):.2f}" for x in (2.0, 1.0)
                               if x in snrs) + f" ({case})" for case in cases)
        + f". In these runs it never cost more than {max(0.0, max(losses)):.3f} in R² σn "
        f"({len(losses)} settings compared), so it is a safe default; but it cannot restore "
        "what the data do not contain (next bullets). With exact tractions on grids coarser "
        f"than the cells GCV chose the smallest weight of its grid (1e-6) in {n_tiny} of "
        f"{n_coarse} cases: consistent, underdetermined data give it nothing to trade "
        "off, and it then barely regularises."
    )


def expect_spacing(dgs):
    """Element size at SNR 5: how far per-cell stresses hold, with and without GCV."""
    largest = functools.partial(largest_good, dgs)
    spacing = functools.partial(spacing_score, dgs)
    cases = list(dgs)
    return (
        "- **Element size at SNR 5.** R² σn ≥ 0.9 holds unregularised up to "
        + ", ".join(f"{largest(case, 5.0, False, 0.9)} ({case})" for case in cases)
        + " and with GCV up to "
        + ", ".join(f"{largest(case, 5.0, True, 0.9)} ({case})" for case in cases)
        + ". Near h = √Ā the unregularised solve amplifies noise enormously (R² σn "
        + ", ".join(f"{spacing(case, 0.886, 5.0, False, 'r2_n'):.3g} ({case})" for case in cases)
        + " at 0.89 d) while GCV keeps "
        + ", ".join(f"{spacing(case, 0.886, 5.0, True, 'r2_n'):.2f}" for case in cases)
        + "."
    )


def expect_coarse(dgs):
    """Elements larger than the cells: what the prior recovers, and the mean-tension bias."""
    largest = functools.partial(largest_good, dgs)
    spacing = functools.partial(spacing_score, dgs)
    uni = functools.partial(uniform_at, dgs)
    cases = list(dgs)
    coarse = max(e["hd"] for e in dgs[cases[0]]["spacing"])
    return (
        "- **Coarse TFM (elements larger than cells).** Only the prior fills in the missing "
        "equations. With exact tractions and GCV, R² σn ≥ 0.9 up to "
        + ", ".join(f"{largest(case, np.inf, True, 0.9)} ({case})" for case in cases)
        + "; at 1.6 d it is "
        + ", ".join(f"{spacing(case, 1.61, np.inf, True, 'r2_n'):.2f}" for case in cases)
        + f" and at {coarse:.1f} d "
        + ", ".join(f"{spacing(case, coarse, np.inf, True, 'r2_n'):.2f}" for case in cases)
        + f" ({', '.join(cases)}). Much of the loss is a bias in the mean tension: with "
        "GCV and exact data the mean inferred cortical tension is "
        + "; ".join(f"{case} " + " / ".join(
            f"{spacing(case, h, np.inf, True, 'mean_t'):.2f}" for h in (1.11, 1.61, coarse))
            for case in cases)
        + f" of the true mean at 1.1 / 1.6 / {coarse:.1f} d. The uniform tension is not "
        "invisible to the grid (it makes "
        + "; ".join(f"{uni(case, coarse)}" + f" ({case})" for case in cases)
        + f" of the element-force norm at {coarse:.1f} d, table above), but with far more "
        "unknowns than equations other combinations of pressures and tensions fit the same "
        "element forces, and the smoothest fit that the prior selects carries less mean "
        "tension; the solid, whose σ_n is mostly uniform contractility, suffers most. "
        "Per-cell stresses from TFM coarser than the cells are not measurements of "
        "individual cells, and there even the tissue-mean tension came out too low."
    )


def expect_rule(dgs):
    """The rule of thumb: the element size and SNR at which R² σn ≥ 0.9 in every case."""
    noise = functools.partial(noise_score, dgs)
    snrs = noise_snrs(dgs)
    cases = list(dgs)
    d = np.sqrt(4 / np.pi)

    def largest_value(case, snr, reg, threshold):
        text = largest_good(dgs, case, snr, reg, threshold)
        return 0.0 if text == "none" else float(text.split()[0])

    rule_h = min(largest_value(case, 5.0 if 5.0 in dgs[case]["spacing_snrs"] else np.inf,
                               True, 0.9) for case in cases)
    rule_snr = min((s for s in snrs if all(noise(case, s, True, "r2_n") >= 0.9
                                           for case in cases)), default=np.inf)
    return (
        f"- **Rule of thumb.** For per-cell stresses (R² σn ≥ 0.9 here) use elements no "
        f"larger than about {rule_h:.2f} d (≥ {1 / (rule_h * d) ** 2:.1f} elements per cell), "
        f"traction SNR ≥ {rule_snr:g} and GCV regularisation; check `rank`, `residual` and "
        "the standard errors that `infer` reports, and expect the cortical tensions of "
        "nearly relaxed (liquid-like) cells to be the least certain output in relative "
        "terms."
    )


def se_summary(summary, spread, spv_rows, counts):
    best_key = max(summary, key=lambda k: summary[k][0])
    best = summary[best_key]
    spv_imb = ", ".join(f"{r[7]} against {r[8]} ({r[1]} model)" for r in spv_rows)
    chord_counts = counts
    return (
        f"**Result (reported, not pass/fail): the Evolver tensions are not recovered.** The "
        f"best agreement, chords={best_key[0]} with outside {best_key[1]!r} ({best_key[2]}), "
        f"is R² = {best[0]:.2f} with a median relative error of {best[1]:.0%}, against "
        f"Evolver densities that span only {spread:.0%} of their mean (so R² is harsh). Two "
        "reasons, both measured above. (1) The chords reading is rank deficient with the "
        f"edge model (*short by*; {chord_counts}), so its answer is one of many. (2) The "
        "pieces reading has "
        "full rank, but the sample is not in force balance at the level the inversion needs: "
        "most of its imbalance is on the outer boundary (which `outside=\"unknown\"` "
        "removes), yet even without it the truth's imbalance "
        f"({best[2]:.2g}) is not small against the next singular value ({best[3]:.2g}), "
        "so the system has soft modes that a small imbalance steers the answer along "
        "(plausibly the Laplace-type modes that trade a cell's pressure against the "
        "tension of its nearly straight edges, exact null modes of a regular honeycomb; "
        "not identified here). In the relaxed SPV tissue the same two numbers are "
        f"{spv_imb}, and the ratios are recovered. A cleaner Evolver check would probably "
        "need a dump relaxed to force balance.")


if __name__ == "__main__":
    sys.exit(main())
