"""Continuum stress maps (BISM, :mod:`tfminfer.continuum`) against exact and cell-resolved stresses.

Writes the numbers of ``docs/validation/continuum.md`` (printed as Markdown tables)
and its figures ``docs/validation/figures/continuum_*.png``:

1. An analytic free stress field (``σ = sym ∇w``, zero ``σ·n`` on the edges of a
   square): its exact element-mean divergence is inverted on grids of 16² .. 128²
   elements; the error is the largest difference over all elements (edges included)
   as a share of the peak stress.
2. SPV tissues (the ``liquid`` and ``solid`` cases, 400 cells, 2000 relaxation steps, as
   ``synthetic/validate_pipeline.py``) with tractions blurred by a Gaussian point
   spread of ``psf`` cell diameters and noisy at signal-to-noise ratio ``snr``, on
   elements of ``h`` cell diameters. The periodic box's edge carries stress, so the
   maps use ``boundary="unknown"``; a uniform stress exerts no traction, so every
   comparison removes the (area) mean. Compared, for both priors of ``bism``
   (``ridge`` and ``smooth``): the BISM map with the exact cell
   stresses coarse-grained to the elements (the piecewise-constant cell stress
   averaged over each element, 8 x 8 sub-samples), the BISM per-cell averages
   (:func:`tfminfer.continuum.cell_averages` over the exact label image) with the
   exact cell stresses, and the cell-resolved inference
   (:func:`tfminfer.inference.infer` with the true network and the true point spread)
   in both forms. ``r`` is Pearson's correlation, ``slope`` the least-squares slope
   of estimate on truth.
3. A free colony (the cells of a window of an SPV tissue, medium around, exact
   tractions, optionally blurred and noisy): the BISM mean over the colony against the
   first-moment identity ``-M / A`` and the exact tissue stress.
4. The posterior standard deviations against the actual errors of the maps.
5. The weight rules (fixed, L-curve, evidence) of both priors on the SPV tissues.
6. The prior's deviatoric weight (``bism(deviatoric=...)``) on the SPV tissues.

    python synthetic/validate_continuum.py [--quick]
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402

from tfminfer import continuum as cm  # noqa: E402
from tfminfer import inference as inf  # noqa: E402
from tfminfer import raster, spv  # noqa: E402
from tfminfer import stress as st  # noqa: E402
from tfminfer.network import CellNetwork, cell_areas, cell_polygons  # noqa: E402
from tfminfer.plot_continuum import side_by_side  # noqa: E402
from tfminfer.synthetic import experiment as ex  # noqa: E402
from tfminfer.synthetic import tractions as tr  # noqa: E402
from tfminfer.traction import TractionField  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ROOT / "docs" / "validation" / "figures"
SUB = 8  # sub-samples per element side for coarse-graining the exact cell stress
DEFAULT_PRIOR = "smooth"  # bism's default: the figures and the colony use it


# --------------------------------------------------------------------------------------
# 1. Analytic field
# --------------------------------------------------------------------------------------


def analytic_stress(x, y, lx, ly):
    kx, ky = np.pi / lx, np.pi / ly
    sxx = kx * np.sin(2 * kx * x) * np.cos(ky * y)
    syy = ky * np.cos(kx * x) * np.sin(2 * ky * y)
    sxy = -0.5 * (ky * np.sin(kx * x) ** 2 * np.sin(ky * y)
                  + kx * np.sin(kx * x) * np.sin(ky * y) ** 2)
    return sxx, syy, sxy


def analytic_field(n, side):
    """Element-mean ``div σ`` (face fluxes by Gauss-Legendre) on n x n elements, sim units."""
    h = side / n
    g, w = np.polynomial.legendre.leggauss(6)
    edges = np.arange(n + 1) * h
    along = edges[:-1, None] + h * (g[None] + 1) / 2
    vertical = [np.sum(c * w, -1) * h / 2 for c in
                analytic_stress(edges[None, :, None], along[:, None, :], side, side)]
    horizontal = [np.sum(c * w, -1) * h / 2 for c in
                  analytic_stress(along[None, :, :], edges[:, None, None], side, side)]
    fx = np.diff(vertical[0], axis=1) + np.diff(horizontal[2], axis=0)
    fy = np.diff(vertical[2], axis=1) + np.diff(horizontal[1], axis=0)
    return TractionField.from_grid(fx / h**2, fy / h**2, element_size=h, length_unit="sim",
                                   traction_unit="sim")


def analytic_table(sizes):
    rows = []
    for n in sizes:
        field = analytic_field(n, 10.0)
        x, y = np.meshgrid(field.x, field.y)
        exact = analytic_stress(x, y, 10.0, 10.0)
        peak = max(np.abs(e).max() for e in exact)
        for prior in cm.PRIORS:
            errors = {}
            for boundary in ("free", "unknown"):
                # A tiny weight: at 1e-6 the ridge prior's shrinkage of the largest scales,
                # 1 / (1 + w n² / π²), is already 0.16 % on 128².
                m = cm.bism(field, boundary=boundary, weight=1e-9, posterior_std=False,
                            prior=prior)
                diff = np.max([np.abs(a - e) for a, e in zip((m.sxx, m.syy, m.sxy), exact,
                                                             strict=True)], axis=0)
                inner = diff[n // 5:-(n // 5), n // 5:-(n // 5)]
                errors[boundary] = (diff.max() / peak, inner.max() / peak)
            rows.append((n, prior, *errors["free"], *errors["unknown"]))
    print("\n### Analytic free field (weight 1e-9)\n")
    print("| elements | prior | free: max error | free: inner 60 % | unknown: max "
          "| unknown: inner |")
    print("|---|---|---|---|---|---|")
    for n, prior, a, b, c, d in rows:
        print(f"| {n}² | {prior} | {a:.2%} | {b:.2%} | {c:.1%} | {d:.1%} |")
    return rows


# --------------------------------------------------------------------------------------
# 2. SPV tissues
# --------------------------------------------------------------------------------------


def coarse_grained(network, stress, grid):
    """Element means ``(3, ny, nx)`` (xx, yy, xy) of the piecewise-constant cell stress."""
    ny, nx = grid.shape
    cells = raster.cells_on_grid(network, spacing=grid.spacing / SUB,
                                 shape=(ny * SUB, nx * SUB), origin=grid.origin)
    inside = cells >= 0
    out = []
    for a, b in ((0, 0), (1, 1), (0, 1)):
        v = np.where(inside, stress[np.maximum(cells, 0), a, b], 0.0)
        out.append(v.reshape(ny, SUB, nx, SUB).mean(axis=(1, 3)))
    return np.stack(out)


def agreement(estimate, truth, weights=None):
    """Pearson r and slope of estimate on truth, both without their (weighted) mean."""
    e, t = np.ravel(estimate), np.ravel(truth)
    w = np.ones_like(t) if weights is None else np.ravel(weights)
    ok = np.isfinite(e) & np.isfinite(t)
    e, t, w = e[ok], t[ok], w[ok]
    e = e - np.average(e, weights=w)
    t = t - np.average(t, weights=w)
    r = float(np.sum(w * e * t) / np.sqrt(np.sum(w * e * e) * np.sum(w * t * t)))
    return r, float(np.sum(w * e * t) / np.sum(w * t * t))


def normal_and_shear(s):
    """(σn, σxy) of stacked (xx, yy, xy) values."""
    return 0.5 * (s[0] + s[1]), s[2]


def spv_case(phase, psf, snr, h, *, weight=1e-6):
    case = ex.load_case(phase, relax_steps=2000, traction_smoothing=psf, traction_snr=snr,
                        element_size=h)
    exp = ex.make_experiment(case)
    frame = exp.frames[0]
    net, truth, field = frame.network, frame.truth, frame.field
    maps, times = {}, {}
    for prior in cm.PRIORS:
        started = time.perf_counter()
        maps[prior] = cm.bism(field, boundary="unknown", weight=weight, posterior_std=False,
                              prior=prior)
        times[prior] = time.perf_counter() - started
    started = time.perf_counter()
    with warnings.catch_warnings():
        # Rank warnings of the cell-resolved system (a few combinations of tensions exert no
        # force on the grid) are its own business here: its numbers are in the table.
        warnings.simplefilter("ignore", inf.InferenceWarning)
        inferred = inf.infer(net, field, psf=psf * case.diameter)
    infer_time = time.perf_counter() - started
    grid = field.grid
    true_map = coarse_grained(net, truth.stress, grid)
    cell_map = coarse_grained(net, np.nan_to_num(inferred.cell_stress), grid)
    index = np.unique(frame.labels[frame.labels > 0]) - 1  # cell_averages' labels, 0-based
    true_cells = np.stack([truth.stress[index, 0, 0], truth.stress[index, 1, 1],
                           truth.stress[index, 0, 1]])
    inf_cells = np.stack([inferred.cell_stress[index, 0, 0], inferred.cell_stress[index, 1, 1],
                          inferred.cell_stress[index, 0, 1]])
    areas = cell_areas(net)
    out = {"phase": phase, "psf": psf, "snr": snr, "h": h, "grid": grid.shape,
           "time": times, "infer_time": infer_time}
    compared = [("map_cells", cell_map, true_map, None),
                ("cell_cells", inf_cells, true_cells, areas)]
    for prior, stress_map in maps.items():
        averages = cm.cell_averages(stress_map, frame.labels, pixel_size=exp.pixel_size)
        compared += [(f"map_{prior}", np.stack([stress_map.sxx, stress_map.syy, stress_map.sxy]),
                      true_map, None),
                     (f"cell_{prior}", np.stack([averages.sxx, averages.syy, averages.sxy]),
                      true_cells, areas)]
        if prior == DEFAULT_PRIOR:
            out["_plot"] = (stress_map, frame.labels, averages, truth, inferred,
                            exp.pixel_size)
    for name, est, ref, w in compared:
        (en, es), (tn, ts) = normal_and_shear(est), normal_and_shear(ref)
        out[name] = (*agreement(en, tn, w), *agreement(es, ts, w))
    return out


def spv_table(cases):
    rows = [spv_case(*c) for c in cases]

    def cell(r, key, k):
        return f"{r[key][2 * k]:.2f} ({r[key][2 * k + 1]:.2f})"

    print("\n### SPV tissues: r (slope) of σn and σxy, means removed\n")
    print("| phase | psf [d] | snr | h [d] | grid | method | σn map | σn per cell | σxy map "
          "| σxy per cell | time [s] |")
    print("|" + "---|" * 11)
    for r in rows:
        snr = "∞" if r["snr"] is None else f"{r['snr']:g}"
        head = f"| {r['phase']} | {r['psf']:g} | {snr} | {r['h']:g} | {r['grid'][0]}² |"
        for method, seconds in [*((f"BISM {p}", r["time"][p]) for p in cm.PRIORS),
                                ("inference", r["infer_time"])]:
            key = method.split()[-1] if method.startswith("BISM") else "cells"
            columns = " | ".join(cell(r, f"{kind}_{key}", k) for k in (0, 1)
                                 for kind in ("map", "cell"))
            print(f"{head} {method} | {columns} | {seconds:.2f} |")
    return rows


def weight_table(cases):
    print("\n### Weight rules (BISM map σn against the coarse-grained truth)\n")
    print("| phase | psf [d] | snr | prior | rule | weight | r | slope |")
    print("|---|---|---|---|---|---|---|---|")
    for phase, psf, snr in cases:
        case = ex.load_case(phase, relax_steps=2000, traction_smoothing=psf, traction_snr=snr)
        frame = ex.make_experiment(case).frames[0]
        truth = coarse_grained(frame.network, frame.truth.stress, frame.field.grid)
        for prior in cm.PRIORS:
            for rule in (1e-6, 1e-3, 1e-1, 1.0, "lcurve", "evidence"):
                m = cm.bism(frame.field, boundary="unknown", weight=rule, posterior_std=False,
                            prior=prior)
                r, slope = agreement(m.sn, normal_and_shear(truth)[0])
                snr_s = "∞" if snr is None else f"{snr:g}"
                print(f"| {phase} | {psf:g} | {snr_s} | {prior} | {rule} | "
                      f"{m.metadata['weight']:.2g} | {r:.3f} | {slope:.3f} |")


def deviatoric_table(cases):
    """The prior's deviatoric weight (``bism(deviatoric=...)``) on the SPV tissues."""
    print("\n### Deviatoric weight (h = 0.5 d, weight 1e-6; σn and σxy maps, means removed)\n")
    print("| phase | psf [d] | snr | prior | deviatoric | σn r | σn slope | σxy r | σxy slope "
          "| log evidence at its best weight |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for phase, psf, snr in cases:
        case = ex.load_case(phase, relax_steps=2000, traction_smoothing=psf, traction_snr=snr)
        frame = ex.make_experiment(case).frames[0]
        tn, ts = normal_and_shear(coarse_grained(frame.network, frame.truth.stress,
                                                 frame.field.grid))
        for prior in cm.PRIORS:
            for deviatoric in (1.0, 3.0, 10.0, 100.0):
                m = cm.bism(frame.field, boundary="unknown", posterior_std=False, prior=prior,
                            deviatoric=deviatoric)
                e = cm.bism(frame.field, boundary="unknown", posterior_std=False, prior=prior,
                            deviatoric=deviatoric, weight="evidence")
                (r, slope), (rs, ss) = agreement(m.sn, tn), agreement(m.sxy, ts)
                snr_s = "∞" if snr is None else f"{snr:g}"
                print(f"| {phase} | {psf:g} | {snr_s} | {prior} | {deviatoric:g} | {r:.3f} | "
                      f"{slope:.3f} | {rs:.3f} | {ss:.3f} | {e.metadata['log_evidence']:.1f} "
                      f"(w {e.metadata['weight']:.2g}) |")


def std_table(phases):
    """How well the posterior std describes the actual error of the map (means removed)."""
    print("\n### Posterior standard deviation against the actual error (psf 0.25 d, snr 10)\n")
    print("| phase | prior | component | rms of error / std | within 1 std | within 2 std |")
    print("|---|---|---|---|---|---|")
    for phase in phases:
        case = ex.load_case(phase, relax_steps=2000, traction_smoothing=0.25, traction_snr=10.0)
        frame = ex.make_experiment(case).frames[0]
        t = coarse_grained(frame.network, frame.truth.stress, frame.field.grid)
        for prior in cm.PRIORS:
            m = cm.bism(frame.field, boundary="unknown", prior=prior)
            for name, est, ref, sd in (("σn", m.sn, 0.5 * (t[0] + t[1]), m.sn_std),
                                       ("σxy", m.sxy, t[2], m.sxy_std)):
                z = ((est - est.mean()) - (ref - ref.mean())) / sd
                print(f"| {phase} | {prior} | {name} | {np.sqrt(np.mean(z**2)):.2f} | "
                      f"{np.mean(np.abs(z) < 1):.0%} | {np.mean(np.abs(z) < 2):.0%} |")


# --------------------------------------------------------------------------------------
# 3. Free colony: the first-moment identity
# --------------------------------------------------------------------------------------


def window_network(net, lo, hi):
    """The cells of a periodic network whose polygons lie inside ``[lo, hi)²``, open."""
    poly = cell_polygons(net)
    owner = net.cell_of_corner
    inside = np.ones(net.n_cells, dtype=bool)
    out = (poly < lo).any(axis=1) | (poly >= hi).any(axis=1)
    inside[np.unique(owner[out])] = False
    keep = np.flatnonzero(inside)
    corners = [net.cell_vertices[net.cell_offsets[c]:net.cell_offsets[c + 1]] for c in keep]
    used, inverse = np.unique(np.concatenate(corners), return_inverse=True)
    offsets = np.concatenate([[0], np.cumsum([len(c) for c in corners])])
    return CellNetwork.from_polygons(net.vertices[used], offsets, inverse, cell_ids=keep)


def colony_table():
    params = spv.Params(p0=3.7, v0=0.0)
    net = spv.to_network(spv.run(spv.init(196, params, rng=11), params, 2000))
    colony = window_network(net, 1.5, 14.0 - 1.5)
    truth = st.shape_stress(colony, ka=params.ka, kp=params.kp, a0=params.a0, p0=params.p0)
    area = float(cell_areas(colony).sum())
    exact = st.tissue_stress(colony, truth.stress).tensor
    d = float(np.sqrt(4 / np.pi))
    h = 0.5 * d
    # Medium around the colony: 2 cell diameters beyond its vertices on every side.
    lo = colony.vertices.min(axis=0) - 2 * d
    shape = tuple(int(v) for v in np.ceil((colony.vertices.max(axis=0) + 2 * d - lo) / h))[::-1]
    field = tr.grid_tractions(colony, truth.pressure, truth.edge_tension, element_size=h,
                              origin=tuple(lo), shape=shape)
    print("\n### Free colony: tissue stress (σxx, σyy, σxy) over the colony area\n")
    print(f"{colony.n_cells} cells, area {area:.1f}, field of view {shape[1]} x {shape[0]} "
          f"elements of {h:.3f}.\n")
    print("| tractions | prior | exact cells | -M/A (data) | BISM free | BISM − (−M/A) |")
    print("|---|---|---|---|---|---|")
    for (psf, snr), prior in ((c, p) for c in ((0.0, None), (0.5, None), (0.5, 5.0))
                              for p in cm.PRIORS):
        f = field
        if psf > 0:
            f = ex.smooth_tractions(f, sigma=psf * d, periodic=False)
        if snr is not None:
            # One noise draw per case, the same for both priors.
            f = ex.add_traction_noise(f, snr=snr, rng=np.random.default_rng(5))
        m = cm.bism(f, boundary="free", posterior_std=False, prior=prior)
        fov = shape[0] * shape[1] * h * h
        bism_mean = m.mean() * fov / area
        moment = f.first_moment()
        identity = -0.5 * (moment + moment.T) / area
        name = f"psf {psf:g} d, snr {'∞' if snr is None else f'{snr:g}'}"

        def fmt(t):
            return f"{t[0, 0]:.4f}, {t[1, 1]:.4f}, {t[0, 1]:.4f}"
        print(f"| {name} | {prior} | {fmt(exact)} | {fmt(identity)} | {fmt(bism_mean)} | "
              f"{np.abs(bism_mean - identity).max() / np.abs(identity).max():.1e} |")


# --------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------


def figures(row):
    bism_map, labels, averages, truth, inferred, pixel = row["_plot"]
    sn_inf = st.stress_components(inferred.cell_stress)[0]
    sn_true = st.stress_components(truth.stress)[0]
    # The periodic tissue fixes neither mean (a uniform stress exerts no traction): each
    # panel is drawn without its mean, as the comparisons are made.
    shifted = cm.StressMap(**{**bism_map.__dict__, "sn": bism_map.sn - np.mean(bism_map.sn)})
    ids = np.arange(1, sn_true.size + 1)
    areas = np.bincount(labels.ravel(), minlength=ids.size + 1)[1:]
    for name, values, title in (("continuum_side_by_side.png", sn_inf, "cell-resolved (infer)"),
                                ("continuum_vs_truth.png", sn_true, "exact (shape-based)")):
        centred = values - np.average(np.nan_to_num(values), weights=areas)
        fig = side_by_side(shifted, labels, centred, pixel_size=pixel, cell_labels=ids,
                           titles=(f"continuum (BISM, {bism_map.metadata['prior']} prior)",
                                   title))
        fig.suptitle(f"{row['phase']}, point spread {row['psf']:g} d, snr {row['snr']}, "
                     f"elements {row['h']:g} d: σn without its mean")
        fig.savefig(FIGURES / name, dpi=110)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer cases")
    args = parser.parse_args(argv)
    FIGURES.mkdir(parents=True, exist_ok=True)
    analytic_table((16, 32) if args.quick else (16, 32, 64, 128))
    phases = ("liquid",) if args.quick else ("liquid", "solid")
    spreads = ((0.0, None), (0.25, 10.0), (0.5, 10.0), (0.5, 3.0))
    cases = [(p, psf, snr, 0.5) for p in phases for psf, snr in spreads]
    cases += [(p, 0.25, 10.0, h) for p in phases for h in (0.25, 1.0)]
    rows = spv_table(cases)
    figures(next(r for r in rows if r["phase"] == "liquid" and r["psf"] == 0.25
                 and r["h"] == 0.5))
    std_table(phases)
    colony_table()
    weight_table([(p, psf, snr) for p in phases for psf, snr in ((0.25, 10.0), (0.5, 3.0))])
    deviatoric_table([(p, psf, snr) for p in phases
                      for psf, snr in ((0.0, None), (0.25, 10.0), (0.5, 3.0))])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
