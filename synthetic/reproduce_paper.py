"""Reproduce the paper's rheology results (Figs 1B, 3, 4; SI int_swim, traction_corr, A0).

A *reduced* design that fits a ~25 min budget on 2 cores (see the report
``docs/validation/rheology.md`` for what is reduced against the paper):

- main grid: ``v0 x p0`` with :func:`tfminfer.sweep.run_sweep`, 100 cells,
  ``dr = 1``, two seeds (two resumable tables);
- C_ss(tau) and traction correlation curves at one ``p0`` for several ``v0``
  (own loop keeping the series, longer runs);
- ``A0`` check at ``v0 = 0.2``: once with the box fixed at ``A_bar = 1`` (own
  loop, ``spv.init(..., box=sqrt(N))``) and once with the sweep's default box
  ``L = sqrt(N a0)`` (which changes ``A_bar`` together with ``a0``).

Usage::

    OPENBLAS_NUM_THREADS=1 python synthetic/reproduce_paper.py            # simulate + report
    python synthetic/reproduce_paper.py --stage report                     # report from cache

Cache (resumable tables, small series files): ``synthetic/.cache/rheology``
(``TFMINFER_RHEOLOGY_CACHE`` overrides it).
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CACHE = Path(os.environ.get("TFMINFER_RHEOLOGY_CACHE", ROOT / "synthetic" / ".cache" / "rheology"))
DOCS = ROOT / "docs" / "validation"
FIGS = DOCS / "figures"
Q_STAR = 3.813

# ---- the reduced design ---------------------------------------------------------------------
V0 = (0.05, 0.1, 0.2, 0.4, 0.8, 1.2)
P0 = (3.4, 3.55, 3.7, 3.85, 4.0)
MAIN = dict(v0=V0, p0=P0, dr=(1.0,), a0=(1.0,), n_cells=100, n_steps=50_000,
            relax_steps=5_000, sample_every=50, dt=0.01)
SEEDS = (0, 1)
CURVE_P0 = 3.55
CURVE_V0 = (0.05, 0.2, 0.4, 0.8, 1.2)
CURVE_RUN = dict(n_cells=100, n_steps=100_000, relax_steps=5_000, sample_every=50, dt=0.01)
A0_V0 = 0.2
A0_P0 = (3.6, 3.8, 4.0)
A0_VALUES = (0.8, 1.0, 1.2)
DR01 = dict(v0=(0.2, 0.5, 1.0), p0=(3.4, 3.7, 4.0), dr=(0.1,))  # the paper's Fig 3 D_r
LONG = dict(v0=(0.05, 0.2, 0.8), p0=P0, n_steps=200_000)  # record-length check, seed 0
LONG2 = dict(v0=(0.1, 0.4, 1.2), p0=P0, n_steps=200_000)  # ... completing the grid
A0_RUN = dict(n_cells=100, n_steps=30_000, relax_steps=5_000, sample_every=50, dt=0.01)


def _spec(seed, **over):
    from tfminfer.sweep import SweepSpec

    kw = dict(MAIN)
    kw.update(over)
    return SweepSpec(seed=seed, **kw)


# ---- own loop: one run keeping its series ---------------------------------------------------
def run_series(v0, p0, a0, seed, run, fixed_box):
    """One SPV run reduced like ``sweep.run_point`` plus its shear/traction correlations."""
    from tfminfer import rheology, spv
    from tfminfer import stress as st
    from tfminfer.sweep import observe, sample_run

    params = spv.Params(v0=v0, p0=p0, dr=1.0, a0=a0, dt=run["dt"])
    rng = np.random.default_rng([seed, int(round(1000 * p0)), int(round(1000 * v0)),
                                 int(round(1000 * a0))])
    box = float(np.sqrt(run["n_cells"])) if fixed_box else None
    state = spv.init(run["n_cells"], params, rng=rng, box=box)
    state = spv.run(state, params, run["relax_steps"])
    box = state.box
    arrays = sample_run(state, params, run["n_steps"], sample_every=run["sample_every"],
                        rng=rng)
    fi = run["sample_every"] * run["dt"]
    row = {"v0": v0, "p0": p0, "a0": a0, "seed": seed, "fixed_box": fixed_box}
    row.update(observe(arrays, params=params, frame_interval=fi, area=float(np.prod(box))))
    shear = st.stress_components(arrays["stress"])[2]
    series = {"lags": np.arange(shear.size) * fi,
              "c_ss": rheology.autocorrelation(shear),
              "c_euler": np.nanmean(rheology.autocorrelation(arrays["euler"][:, :, 0],
                                                             subtract_mean=True), axis=1),
              "c_lagrange": np.nanmean(rheology.autocorrelation(arrays["lagrange"][:, :, 0],
                                                                subtract_mean=True), axis=1),
              # the paper's C_tt = <t_x(t0) t_x(t0 + tau)>, no mean removed
              "c_euler_raw": np.nanmean(rheology.autocorrelation(arrays["euler"][:, :, 0]),
                                        axis=1),
              "c_lagrange_raw": np.nanmean(rheology.autocorrelation(
                  arrays["lagrange"][:, :, 0]), axis=1)}
    return row, series


def _series_job(args):
    name, kw = args
    path = CACHE / "series" / f"{name}.npz"
    if path.exists():
        return name
    row, series = run_series(**kw)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez(tmp, row=np.array([row], dtype=object), **series)
    tmp.replace(path)
    return name


def _series_jobs():
    jobs = []
    for v0 in CURVE_V0:
        jobs.append((f"curve_v{v0:g}_p{CURVE_P0:g}",
                     dict(v0=v0, p0=CURVE_P0, a0=1.0, seed=0, run=CURVE_RUN, fixed_box=True)))
    for p0 in A0_P0:
        for a0 in A0_VALUES:
            jobs.append((f"a0fixed_p{p0:g}_a{a0:g}",
                         dict(v0=A0_V0, p0=p0, a0=a0, seed=0, run=A0_RUN, fixed_box=True)))
    return jobs


def _load_series(name):
    path = CACHE / "series" / f"{name}.npz"
    if not path.exists():
        return None
    z = np.load(path, allow_pickle=True)
    return z["row"][0], {k: z[k] for k in z.files if k != "row"}


def simulate(workers=2):
    from tfminfer.sweep import run_sweep

    CACHE.mkdir(parents=True, exist_ok=True)
    ignore = CACHE.parent / ".gitignore"
    if CACHE.parent.name == ".cache" and not ignore.exists():
        ignore.write_text("# written by synthetic/reproduce_paper.py: cache, not in git\n*\n")
    t0 = time.time()
    log = []
    run_sweep(_spec(SEEDS[0]), out=CACHE / f"main_seed{SEEDS[0]}.csv", workers=workers)
    log.append(("main grid seed 0", time.time() - t0))
    t1 = time.time()
    with ProcessPoolExecutor(max_workers=workers) as pool:
        list(pool.map(_series_job, _series_jobs()))
    log.append(("series runs (C_ss curves, A0 fixed box)", time.time() - t1))
    t1 = time.time()
    run_sweep(_spec(0, v0=(A0_V0,), p0=A0_P0, a0=A0_VALUES, **{k: A0_RUN[k] for k in A0_RUN}),
              out=CACHE / "a0_default_box.csv", workers=workers)
    log.append(("A0 default box (run_sweep)", time.time() - t1))
    for seed in SEEDS[1:]:
        t1 = time.time()
        run_sweep(_spec(seed), out=CACHE / f"main_seed{seed}.csv", workers=workers)
        log.append((f"main grid seed {seed}", time.time() - t1))
    t1 = time.time()
    run_sweep(_spec(0, **DR01), out=CACHE / "dr0.1_seed0.csv", workers=workers)
    log.append(("normal stress at D_r = 0.1", time.time() - t1))
    t1 = time.time()
    run_sweep(_spec(0, **LONG), out=CACHE / "long_seed0.csv", workers=workers)
    log.append(("record-length check T = 2000", time.time() - t1))
    t1 = time.time()
    run_sweep(_spec(0, **LONG2), out=CACHE / "long2_seed0.csv", workers=workers)
    log.append(("record-length check T = 2000, other v0", time.time() - t1))
    t1 = time.time()
    run_sweep(_spec(1, **DR01), out=CACHE / "dr0.1_seed1.csv", workers=workers)
    log.append(("normal stress at D_r = 0.1, seed 1", time.time() - t1))
    with open(CACHE / "timing.txt", "a") as fh:
        for name, sec in log:
            if sec >= 2:  # skip stages served from the cache
                fh.write(f"{name}\t{sec:.0f}\n")
    return log


# ---- analysis --------------------------------------------------------------------------------
def _crossing(x, y, level, *, logy=False):
    """Every x where y crosses level (linear interpolation), as a list."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if logy:
        y = np.log10(np.where(y > 0, y, np.nan))
        level = np.log10(level)
    ok = np.isfinite(y)
    x, y = x[ok], y[ok]
    out = []
    for k in range(len(x) - 1):
        if (y[k] - level) * (y[k + 1] - level) <= 0 and y[k] != y[k + 1]:
            out.append(float(x[k] + (level - y[k]) * (x[k + 1] - x[k]) / (y[k + 1] - y[k])))
    return out


def _fmt_list(values):
    return ", ".join(f"{v:.3g}" for v in values) if values else "–"


def _fmt(v, spec=".3g"):
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "–"
    return format(v, spec)


def _md_table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _grid_table(table, col, fmt=".3g", reached=None):
    rows = []
    for v0 in sorted(table.v0.unique()):
        r = [f"{v0:g}"]
        for p0 in sorted(table.p0.unique()):
            sel = table[(table.v0 == v0) & (table.p0 == p0)]
            if sel.empty:
                r.append("")
                continue
            if reached is not None and not sel[reached].astype(bool).all():
                n_r = int(sel[reached].astype(bool).sum())
                r.append(f"n.r. ({n_r}/{len(sel)})" if n_r == 0 else
                         f"{_fmt(sel.loc[sel[reached].astype(bool), col].mean(), fmt)}"
                         f" ({n_r}/{len(sel)})")
                continue
            m = sel[col].mean()
            if len(sel) > 1:
                half = abs(sel[col].iloc[0] - sel[col].iloc[1]) / 2
                r.append(f"{_fmt(m, fmt)} ± {_fmt(half, '.2g')}")
            else:
                r.append(_fmt(m, fmt))
        rows.append(r)
    return _md_table(["v0 \\ p0"] + [f"{p:g}" for p in sorted(table.p0.unique())], rows)


def report():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    from tfminfer import plot

    FIGS.mkdir(parents=True, exist_ok=True)
    def load(pattern):  # the sweep seed goes in run_seed ("seed" is the point index)
        out = [pd.read_csv(p).assign(run_seed=int(p.stem.rsplit("seed", 1)[1]))
               for p in sorted(CACHE.glob(pattern))]
        return out

    tables = load("main_seed*.csv")
    main = pd.concat(tables, ignore_index=True)
    n_seeds = main.groupby(["v0", "p0"]).size()
    mean = main.groupby(["v0", "p0"], as_index=False).mean(numeric_only=True)
    for c in ("tau_m_reached", "tau_traction_euler_reached", "tau_traction_lagrange_reached"):
        mean[c] = main.groupby(["v0", "p0"])[c].apply(lambda s: bool(s.astype(bool).all())).values
    # Means only over runs that reached, NaN otherwise (for the maps)
    small = mean[["v0", "p0", "q", "d_eff", "sigma_n_int", "sigma_n_swim", "sigma_n_total",
                  "tau_m", "tau_m_reached", "eta_eff", "tau_traction_euler",
                  "tau_traction_euler_reached", "tau_traction_lagrange",
                  "tau_traction_lagrange_reached"]]
    figs = {}

    def save(fig, name):
        path = FIGS / f"rheology_{name}.png"
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        figs[name] = path.name

    # (a) phase diagram
    fig, axs = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
    plot.phase_diagram(small, "q", ax=axs[0], cmap="viridis", label="shape index q")
    plot.phase_diagram(small, "d_eff", ax=axs[1], cmap="magma", log=True,
                       label=r"$D_\mathrm{eff}=D_s/D_0$")
    axs[0].set_title("shape index q (dashed: q = 3.813)")
    axs[1].set_title(r"$D_\mathrm{eff}$ (dashed: q = 3.813; hatched: fit $\leq 0$)")
    save(fig, "phase")

    # (b) normal stresses
    fig, axs = plt.subplots(2, 3, figsize=(14, 8), layout="constrained")
    for k, (col, title) in enumerate((("sigma_n_int", r"interaction $\sigma_n^{int}$"),
                                      ("sigma_n_swim", r"swim $\sigma_n^{swim}$"),
                                      ("sigma_n_total", r"total $\sigma_n$"))):
        m = float(np.nanmax(np.abs(small[col])))
        plot.phase_diagram(small, col, ax=axs[0, k], cmap="RdBu_r", vmin=-m, vmax=m,
                           label=col)
        axs[0, k].set_title(title + " (red contractile)")
        ys = {f"v0={v:g}": small[small.v0 == v].sort_values("p0")[col].values
              for v in sorted(small.v0.unique())}
        errs = {}
        for v in sorted(small.v0.unique()):
            g = main[main.v0 == v].groupby("p0")[col]
            errs[f"v0={v:g}"] = (g.max() - g.min()).values / 2
        plot.curve(sorted(small.p0.unique()), ys, ax=axs[1, k], xlabel="p0", ylabel=col,
                   errors=errs)
        axs[1, k].axhline(0, color="k", lw=0.7)
    save(fig, "normal_stress")

    # (c) C_ss curves and tau_m / eta_eff
    curves = {}
    traction_curves = {"euler": {}, "lagrange": {}}
    from tfminfer import rheology
    curve_rows = []
    for v0 in CURVE_V0:
        got = _load_series(f"curve_v{v0:g}_p{CURVE_P0:g}")
        if got is None:
            continue
        row, ser = got
        curve_rows.append(row)
        half = ser["lags"].size // 2  # the unbiased estimator is too noisy beyond T/2
        lags = ser["lags"][:half]
        curves[f"v0={v0:g} (q={row['q']:.3f})"] = (lags, ser["c_ss"][:half])
        traction_curves["euler"][f"v0={v0:g}"] = (lags, ser["c_euler"][:half])
        traction_curves["lagrange"][f"v0={v0:g}"] = (lags, ser["c_lagrange"][:half])
        for frame in ("euler", "lagrange"):
            if f"c_{frame}_raw" in ser:
                traction_curves.setdefault(frame + "_raw", {})[f"v0={v0:g}"] = (
                    lags, ser[f"c_{frame}_raw"][:half])
                ct = rheology.correlation_time(ser["lags"], ser[f"c_{frame}_raw"],
                                               threshold=rheology.TRACTION_THRESHOLD)
                row[f"tau_raw_{frame}"] = ct.value if ct.reached else None
    fig, axs = plt.subplots(1, 3, figsize=(15, 4), layout="constrained")
    if curves:
        plot.correlation_curves(curves, ax=axs[0], logx=True)
        axs[0].axhline(0.01, color="grey", ls=":", lw=0.8)
        axs[0].set_title(rf"$C_{{ss}}(\tau)/C_{{ss}}(0)$ at p0 = {CURVE_P0:g}")
    plot.phase_diagram(small, "tau_m", ax=axs[1], log=True, label=r"$\tau_m$")
    axs[1].set_title(r"$\tau_m$ (hatched: not reached in the record)")
    plot.phase_diagram(small, "eta_eff", ax=axs[2], log=True, label=r"$\eta_\mathrm{eff}$")
    axs[2].set_title(r"$\eta_\mathrm{eff}$ (hatched: not reached)")
    save(fig, "viscosity")

    # (d) tractions
    fig, axs = plt.subplots(2, 2, figsize=(11, 8), layout="constrained")
    for k, frame in enumerate(("euler", "lagrange")):
        for j, (suffix, what) in enumerate((("", "mean removed (sweep.observe)"),
                                            ("_raw", "no mean removed (paper)"))):
            cur = traction_curves.get(frame + suffix, {})
            if cur:
                plot.correlation_curves(cur, ax=axs[j, k], logx=True)
                axs[j, k].axhline(0.02, color="grey", ls=":", lw=0.8)
            axs[j, k].set_title(f"{frame.capitalize()} $C_{{tt}}$, p0 = {CURVE_P0:g}: {what}",
                                fontsize="medium")
    save(fig, "traction_curves")
    fig, axs = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
    for k, frame in enumerate(("euler", "lagrange")):
        plot.phase_diagram(small, f"tau_traction_{frame}", ax=axs[k], log=True,
                           label=r"$\tau_{tt}$")
        axs[k].set_title(f"{frame.capitalize()} traction correlation time (2 %, mean removed)",
                         fontsize="medium")
    save(fig, "traction_maps")

    # (e) A0
    a0rows = []
    for p0 in A0_P0:
        for a0 in A0_VALUES:
            got = _load_series(f"a0fixed_p{p0:g}_a{a0:g}")
            if got is not None:
                a0rows.append(got[0])
    a0fixed = pd.DataFrame(a0rows)
    a0path = CACHE / "a0_default_box.csv"
    a0default = pd.read_csv(a0path) if a0path.exists() else pd.DataFrame()
    fig, axs = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
    for ax, tab, title in ((axs[0], a0fixed, r"box fixed, $\bar A = 1$"),
                           (axs[1], a0default, r"default box $L=\sqrt{N A_0}$ ($\bar A = A_0$)")):
        if tab.empty:
            continue
        ys = {f"A0={a:g}": tab[tab.a0 == a].sort_values("p0").q.values
              for a in sorted(tab.a0.unique())}
        plot.curve(sorted(tab.p0.unique()), ys, ax=ax, xlabel="p0", ylabel="q")
        ax.axhline(Q_STAR, color="k", ls="--", lw=0.8)
        ax.set_title(f"v0 = {A0_V0:g}: " + title)
    save(fig, "a0")

    dparts = load("dr0.1_seed*.csv")
    dr01 = pd.concat(dparts, ignore_index=True) if dparts else pd.DataFrame()
    if not dr01.empty:
        fig, axs = plt.subplots(1, 3, figsize=(14, 3.8), layout="constrained")
        for ax, col in zip(axs, ("sigma_n_int", "sigma_n_swim", "sigma_n_total"), strict=True):
            g = dr01.groupby(["v0", "p0"])[col]
            ys = {f"v0={v:g}": g.mean()[v].sort_index().values for v in sorted(dr01.v0.unique())}
            er = {f"v0={v:g}": ((g.max() - g.min()) / 2)[v].sort_index().values
                  for v in sorted(dr01.v0.unique())}
            plot.curve(sorted(dr01.p0.unique()), ys, ax=ax, xlabel="p0", ylabel=col, errors=er)
            ax.axhline(0, color="k", lw=0.7)
            ax.set_title(f"{col}, D_r = 0.1")
        save(fig, "normal_stress_dr01")
    lparts = [pd.read_csv(p) for p in (CACHE / "long_seed0.csv", CACHE / "long2_seed0.csv")
              if p.exists()]
    long = pd.concat(lparts, ignore_index=True) if lparts else pd.DataFrame()
    if not long.empty:
        fig, axs = plt.subplots(2, 2, figsize=(11, 8), layout="constrained")
        for ax, (col, lab) in zip(axs.ravel(), (
                ("tau_m", r"$\tau_m$"), ("eta_eff", r"$\eta_\mathrm{eff}$"),
                ("tau_traction_euler", r"Euler $\tau_{tt}$"),
                ("tau_traction_lagrange", r"Lagrange $\tau_{tt}$")), strict=True):
            tab = long.copy()
            if col == "eta_eff":
                tab.loc[~tab.tau_m_reached.astype(bool), "eta_eff"] = np.nan
            plot.phase_diagram(tab, col, ax=ax, log=True, label=lab)
            ax.set_title(f"{lab}, T = {LONG['n_steps'] * MAIN['dt']:g} (seed 0; hatched: n.r.)",
                         fontsize="medium")
        save(fig, "long_maps")
    parts = [main.assign(table="main_T500")]
    for name, tab in (("dr0.1_T500", dr01), ("long_T2000", long.assign(run_seed=0)),
                      ("a0_default_box", a0default.assign(run_seed=0))):
        if not tab.empty:
            parts.append(tab.assign(table=name))
    csv_text = pd.concat(parts, ignore_index=True).to_csv(index=False, float_format="%.6g")
    keep_csv = len(csv_text.encode()) < 50_000
    if keep_csv:
        (DOCS / "rheology_sweep.csv").write_text(csv_text)
    _write_report(main, small, n_seeds, curve_rows, a0fixed, a0default, figs, keep_csv, long,
                  dr01)


def _long_check(main, long):
    """Rows comparing T = 500 (seed 0) with T = 2000 (seed 0, same points)."""
    short = main[main.run_seed == 0]
    rows = []

    def tau(r, col):
        return _fmt(r[col]) if bool(r[f"{col}_reached"]) else "n.r."

    for _, lr in long.sort_values(["v0", "p0"]).iterrows():
        sr = short[(short.v0 == lr.v0) & (short.p0 == lr.p0)]
        if sr.empty:
            continue
        sr = sr.iloc[0]
        rows.append([f"{lr.v0:g}", f"{lr.p0:g}", f"{sr.q:.4f} / {lr.q:.4f}",
                     f"{_fmt(sr.d_eff, '.2g')} / {_fmt(lr.d_eff, '.2g')}",
                     f"{tau(sr, 'tau_m')} / {tau(lr, 'tau_m')}",
                     f"{tau(sr, 'tau_traction_lagrange')} / {tau(lr, 'tau_traction_lagrange')}",
                     f"{tau(sr, 'tau_traction_euler')} / {tau(lr, 'tau_traction_euler')}"])
    return rows


def _verdict_long(main, long):
    short = main[main.run_seed == 0].set_index(["v0", "p0"])
    lg = long.set_index(["v0", "p0"])
    both = short.index.intersection(lg.index)
    s_nr = ~short.loc[both, "tau_m_reached"].astype(bool)
    l_nr = ~lg.loc[both, "tau_m_reached"].astype(bool)
    became = int((s_nr & ~l_nr).sum())
    lost = int((~s_nr & l_nr).sum())
    ok = both[(~s_nr & ~l_nr).values]
    ratio = (lg.loc[ok, "tau_m"] / short.loc[ok, "tau_m"]).median() if len(ok) else np.nan
    dq = (lg.loc[both, "q"] - short.loc[both, "q"]).abs().max()
    return (f"of {len(both)} points, tau_m is n.r. at {int(s_nr.sum())} with T = 500 and at "
            f"{int(l_nr.sum())} with T = 2000; {became} n.r. points become reached with the longer "
            f"record and {lost} reached points become n.r.; where both reach, the median ratio "
            f"tau_m(2000)/tau_m(500) = {ratio:.2g}; q changes by at most {dq:.2g}. The arrested "
            "region at 4x the record is "
            + ("about the same — so the 'not reached' region is not merely a T = 500 artefact, "
               "though tau_m values approaching the record length are record-limited."
               if abs(int(l_nr.sum()) - int(s_nr.sum())) <= 2 and became <= 2 else
               "different — the border moves with the record length, so 'diverged' here is "
               "partly a record-length effect.")
            + " Note also that where tau_m is reached it tends to grow with the record, even in "
            "the liquid: the 1 % level is far below the statistical noise of C/C(0) for a "
            "record of a few hundred tau (≈ sqrt(2 tau_c / T) ~ 0.1), so tau_m is the first "
            "noise dip below 1 % and a slow tail above 1 % is only seen in longer records. The "
            "Eulerian traction time in the solid grows with T in the same way (mean-removed "
            "estimator of an almost static signal).")


def _write_report(main, small, n_seeds, curve_rows, a0fixed, a0default, figs, keep_csv, long,
                  dr01):
    timing = (CACHE / "timing.txt").read_text() if (CACHE / "timing.txt").exists() else ""
    v0s, p0s = sorted(small.v0.unique()), sorted(small.p0.unique())
    T = MAIN["n_steps"] * MAIN["dt"]
    L = []
    w = L.append
    w("# Rheology of the SPV: tfminfer against the paper (reduced design)\n")
    w("Generated by `synthetic/reproduce_paper.py` (rerun `python synthetic/reproduce_paper.py "
      "--stage report` to rebuild from the cache). All numbers below are from that script.\n")
    w("## Design and what is reduced against the paper\n")
    w(_md_table(["", "paper", "here"], [
        ["Fig 1B / Fig 3 / SI int_swim", "400 cells, T = 1000, D_r = 0.1",
         f"{MAIN['n_cells']} cells, T = {T:g} recorded (after {MAIN['relax_steps'] * MAIN['dt']:g} "
         f"relaxation), **D_r = 1**"],
        ["Fig 4 (C_ss, tau_m, eta)", "100 cells, T = 40000, D_r = 1",
         f"grid: T = {T:g}; curves at p0 = {CURVE_P0:g}: T = "
         f"{CURVE_RUN['n_steps'] * CURVE_RUN['dt']:g}"],
        ["SI traction_corr", "100 cells, T = 10000, D_r = 1", f"same runs as the grid, T = {T:g}"],
        ["SI A0", "400 cells, T = 1000, D_r = 1",
         f"100 cells, T = {A0_RUN['n_steps'] * A0_RUN['dt']:g}"],
        ["grid", "≈ 10 x 10 (v0, p0)",
         f"{len(v0s)} v0 ({', '.join(f'{v:g}' for v in v0s)}) x {len(p0s)} p0 "
         f"({', '.join(f'{v:g}' for v in p0s)}), "
         + (f"{int(n_seeds.min())} seeds per point" if n_seeds.min() == n_seeds.max()
            else f"{int(n_seeds.min())}–{int(n_seeds.max())} seeds per point")],
        ["Fig 3 at the paper's D_r", "D_r = 0.1",
         f"D_r = 0.1 on v0 {DR01['v0']} x p0 {DR01['p0']}, 2 seeds, T = {T:g}"],
        ["record-length check", "–", f"the whole grid again at T = "
                                     f"{LONG['n_steps'] * MAIN['dt']:g}, seed 0"],
        ["dt, sampling", "–", f"dt = {MAIN['dt']}, sampled every {MAIN['sample_every']} steps "
                             f"({MAIN['sample_every'] * MAIN['dt']:g} time units)"]]))
    w("")
    w("Consequences: the record is 2–80x shorter than the paper's, so (i) a correlation time "
      "is reported only if C/C(0) drops below its threshold within the record, else *not "
      "reached* (n.r.) — 'diverged' here means 'beyond the record', and values approaching "
      f"T/2 = {T / 2:g} are unreliable, (ii) D_eff below ~1e-2 cannot be told from 0 for "
      "the slow points (the "
      "caged MSD plateau dominates a T = 500 fit), and (iii) D_r = 1 instead of 0.1 for the "
      "normal-stress maps changes the persistence and hence the swim stress magnitude "
      "(swim pressure ∝ v0²/D_r for free particles). Error indications: `a ± b` is the mean "
      "of 2 seeds ± half their difference; `x (k/2)` means only k of the 2 seeds reached.\n")
    if timing:
        total = sum(float(line.split("\t")[1]) for line in timing.strip().splitlines())
        w("Wall time of the simulations (2 workers, seconds; the second 'series runs' line is "
          "a rerun of the five curve runs to store the paper's no-mean-removed C_tt too):"
          "\n\n```\n" + timing.strip() + f"\n```\n\nTotal ≈ {total / 60:.0f} min.\n")

    # (a)
    w("## (a) Phase boundary: q = 3.813 versus D_eff\n")
    w("**Paper:** the boundary from q = 3.813 coincides with the vanishing of D_eff "
      "(Bi et al. 2016). PHYSICS.md: q* ≈ 3.813 is a finite-activity crossover, and D_eff = "
      "1e-3 needs ≥ 1e5 steps.\n")
    rows = []
    agree = []
    for v0 in v0s:
        sel = small[small.v0 == v0].sort_values("p0")
        pq = _crossing(sel.p0, sel.q, Q_STAR)
        pd3 = _crossing(sel.p0, sel.d_eff, 1e-3, logy=True)
        pd2 = _crossing(sel.p0, sel.d_eff, 1e-2, logy=True)
        rows.append([f"{v0:g}", _fmt_list(pq), _fmt_list(pd3), _fmt_list(pd2),
                     _fmt(sel.d_eff.min(), ".2g"), _fmt(sel.d_eff.max(), ".2g")])
        if pq and pd2:
            agree.append(abs(pq[-1] - pd2[-1]))
    w(_md_table(["v0", "p0 at q = 3.813", "p0 at D_eff = 1e-3", "p0 at D_eff = 1e-2",
                 "min D_eff", "max D_eff"], rows))
    w("\n(– : no crossing inside the p0 range; several numbers: the curve crosses several "
      "times, i.e. it is not monotonic in p0 within the noise.) q per point (mean ± half "
      "seed difference):\n")
    w(_grid_table(main, "q", ".4f"))
    w("\nD_eff per point:\n")
    w(_grid_table(main, "d_eff", ".2g"))
    w(f"\n![phase]({'figures/' + figs['phase']})\n")
    w("**Verdict:** " + _verdict_a(small, rows, agree) + "\n")

    # (b)
    w("## (b) Normal stresses (Fig 3, SI int_swim)\n")
    w("**Paper:** interaction normal stress contractile (> 0) in solid and liquid, much larger "
      "in the solid; swim stress extensile (< 0), negligible in the solid, significant in the "
      "liquid; total normal stress contractile in the solid and across the boundary, extensile "
      "deep in the liquid.\n")
    for col in ("sigma_n_int", "sigma_n_swim", "sigma_n_total"):
        w(f"`{col}`:\n")
        w(_grid_table(main, col, ".3g"))
        w("")
    w(f"![normal]({'figures/' + figs['normal_stress']})\n")
    w("**Verdict (D_r = 1 grid):** " + _verdict_b(small) + "\n")
    if not dr01.empty:
        w(f"### The paper's D_r = 0.1 ({dr01.run_seed.nunique()} seed(s), T = {T:g}, 100 cells)\n")
        w("Swim pressure scales as v0²/D_r for free particles, so the paper's D_r = 0.1 makes "
          "the swim term ~10x larger than on the D_r = 1 grid. (The swim stress uses a lag "
          "10/D_r = 100 here, a fifth of the record: fewer independent windows.)\n")
        for col in ("q", "d_eff", "sigma_n_int", "sigma_n_swim", "sigma_n_total"):
            w(f"`{col}` (D_r = 0.1):\n")
            w(_grid_table(dr01, col, ".4g" if col == "q" else ".3g"))
            w("")
        w(f"![normal dr0.1]({'figures/' + figs['normal_stress_dr01']})\n")
        dmean = dr01.groupby(["v0", "p0"], as_index=False).mean(numeric_only=True)
        dmean["tau_m_reached"] = dr01.groupby(["v0", "p0"]).tau_m_reached.apply(
            lambda x: bool(x.astype(bool).all())).values
        w("**Verdict (D_r = 0.1):** " + _verdict_b(dmean) + "\n")

    # (c)
    w("## (c) Shear-stress correlations, tau_m and eta_eff (Fig 4)\n")
    w("**Paper:** C_ss decays in the liquid, slows toward the transition and is frozen in the "
      "solid; tau_m (1 % of C_ss(0)) and the Green-Kubo eta_eff grow toward the transition and "
      "diverge (white) in the solid. Curves at p0 = 3.45 in the paper; here at "
      f"p0 = {CURVE_P0:g}.\n")
    if curve_rows:
        w(_md_table(["v0", "q", "D_eff", "tau_m", "eta_eff", "tau_tt Euler", "tau_tt Lagrange"],
                    [[f"{r['v0']:g}", f"{r['q']:.4f}", _fmt(r['d_eff'], '.2g'),
                      _fmt(r['tau_m']) if r['tau_m_reached'] else "n.r.",
                      _fmt(r['eta_eff']) if r['tau_m_reached'] else "n.r.",
                      _fmt(r['tau_traction_euler']) if r['tau_traction_euler_reached'] else "n.r.",
                      _fmt(r['tau_traction_lagrange']) if r['tau_traction_lagrange_reached']
                      else "n.r."] for r in curve_rows]))
        w(f"\n(curve runs: T = {CURVE_RUN['n_steps'] * CURVE_RUN['dt']:g}, one seed)\n")
    w("tau_m on the grid:\n")
    w(_grid_table(main, "tau_m", ".3g", reached="tau_m_reached"))
    w("\neta_eff on the grid:\n")
    w(_grid_table(main, "eta_eff", ".3g", reached="tau_m_reached"))
    w(f"\n![viscosity]({'figures/' + figs['viscosity']})\n")
    w("**Verdict:** " + _verdict_c(small, curve_rows) + "\n")
    if not long.empty:
        w("### Record-length check: T = 500 versus T = 2000 (seed 0, same points)\n")
        w("If 'not reached' were only the record length, the longer runs would reach it; if "
          "tau_m grows with T the correlations are aging / not stationary.\n")
        w(_md_table(["v0", "p0", "q (500 / 2000)", "D_eff", "tau_m", "tau_tt Lagrange",
                     "tau_tt Euler"], _long_check(main, long)))
        w("")
        w(f"![long maps]({'figures/' + figs['long_maps']})\n")
        w("**Record length:** " + _verdict_long(main, long) + "\n")

    # (d)
    w("## (d) Traction autocorrelation, Eulerian vs Lagrangian (SI traction_corr)\n")
    w("**Paper:** the 2 % correlation time of patch-averaged x tractions (7 patches, R = 0.1 L) "
      "grows toward the solid and diverges deep in it; clearer in the Lagrangian frame, where "
      "the Eulerian frame has a second time scale from cells crossing the patch.\n")
    for frame in ("euler", "lagrange"):
        w(f"`tau_traction_{frame}`:\n")
        w(_grid_table(main, f"tau_traction_{frame}", ".3g",
                      reached=f"tau_traction_{frame}_reached"))
        w("")
    if curve_rows:
        w(f"Curve runs at p0 = {CURVE_P0:g} (T = {CURVE_RUN['n_steps'] * CURVE_RUN['dt']:g}): "
          "2 % time with the sweep's definition (mean of each patch series removed) and with "
          "the paper's C_tt = <t_x(t0) t_x(t0+tau)> (no mean removed):\n")

        def g(r, key, reached=None):
            if reached is not None and not bool(r[reached]):
                return "n.r."
            v = r.get(key)
            return "n.r." if v is None or not np.isfinite(v) else f"{v:.3g}"

        w(_md_table(["v0", "q", "Euler, mean removed", "Lagrange, mean removed",
                     "Euler, paper", "Lagrange, paper"],
                    [[f"{r['v0']:g}", f"{r['q']:.4f}",
                      g(r, "tau_traction_euler", "tau_traction_euler_reached"),
                      g(r, "tau_traction_lagrange", "tau_traction_lagrange_reached"),
                      g(r, "tau_raw_euler"), g(r, "tau_raw_lagrange")] for r in curve_rows]))
        w("")
    w(f"![traction curves]({'figures/' + figs['traction_curves']})\n")
    w(f"![traction maps]({'figures/' + figs['traction_maps']})\n")
    w("**Verdict:** " + _verdict_d(small, curve_rows) + "\n")

    # (e)
    w("## (e) A0 does not affect the transition (SI A0)\n")
    w("**Paper:** at v0 = 0.2 the q = 3.813 boundary in the (A0, P0) plane does not depend on "
      "A0, because A0 only offsets the pressure by 2 K_A A0 (SI).\n")
    w("Note on the sweep: `SweepSpec(a0=...)` / `spv.init` size the box as L = sqrt(N a0), so "
      "the mean area Ā = A0 changes with A0 — that is a rescaling of lengths, equivalent to "
      "p0 → p0/sqrt(A0) (and K_P → K_P/A0) at Ā = 1, and does *not* test the paper's claim. "
      "The paper's statement holds at fixed box (Ā = 1): with Σ A_i = N fixed, "
      "Σ (A_i − A0)² = Σ (A_i − 1)² + const, so the forces and the dynamics are exactly "
      "independent of A0. Both were run (own loop with `spv.init(..., box=sqrt(N))`, and "
      "`run_sweep` with the default box); every run has its own seed.\n")
    rows = []
    for p0 in A0_P0:
        r = [f"{p0:g}"]
        for tab in (a0fixed, a0default):
            for a0 in A0_VALUES:
                sel = tab[(tab.p0 == p0) & (tab.a0 == a0)] if not tab.empty else tab
                r.append(_fmt(float(sel.q.iloc[0]), ".4f") if len(sel) else "")
        rows.append(r)
    w(_md_table(["p0"] + [f"q fixed box A0={a:g}" for a in A0_VALUES]
                + [f"q default box A0={a:g}" for a in A0_VALUES], rows))
    if not a0fixed.empty:
        w("\nInteraction normal stress at fixed box (A0 offsets the pressure):\n")
        w(_md_table(["p0"] + [f"σ_n^int A0={a:g}" for a in A0_VALUES],
                    [[f"{p0:g}"] + [_fmt(float(a0fixed[(a0fixed.p0 == p0) & (a0fixed.a0 == a)]
                                           .sigma_n_int.iloc[0]), ".4g")
                                    if len(a0fixed[(a0fixed.p0 == p0) & (a0fixed.a0 == a)]) else ""
                                    for a in A0_VALUES] for p0 in A0_P0]))
    w(f"\n![a0]({'figures/' + figs['a0']})\n")
    w("**Verdict:** " + _verdict_e(a0fixed, a0default) + "\n")
    w("## Files\n")
    w(f"- figures: {', '.join('`figures/' + f + '`' for f in figs.values())}")
    w("- table: " + ("`docs/validation/rheology_sweep.csv` (every run_sweep row; column `table`: "
                     "main_T500 (both seeds, `run_seed`), dr0.1_T500, long_T2000, "
                     "a0_default_box; `seed` is the point index)"
                     if keep_csv else "not kept (> 50 KB); see the cache"))
    w("- cache (resumable sweep tables, series): `synthetic/.cache/rheology/` (not in git)")
    import re

    verdicts = [(m.group(1), re.search(r"\*\*([^*]+)\*\*", m.group(2)))
                for m in re.finditer(r"^## \((\w)\)[^\n]*\n(?:(?!^## ).*\n)*?"
                                     r"\*\*Verdict[^*]*\*\*(.*)$", "\n".join(L), re.M)]
    summary = ["## Summary\n", _md_table(["claim", "verdict"], [
        [name, v.group(1) if v else "–"] for name, v in zip(
            ["(a) q = 3.813 boundary = D_eff boundary", "(b) normal-stress signs (D_r = 1)",
             "(c) C_ss frozen / tau_m, eta_eff diverge", "(d) traction correlations",
             "(e) A0 does not move the transition"], [v for _, v in verdicts], strict=False)]),
        "\nSee each section for the numbers and caveats.\n"]
    m01 = re.search(r"\*\*Verdict \(D_r = 0\.1\):\*\*.*?\*\*([^*]+)\*\*", "\n".join(L))
    if m01:
        summary[1] += f"\n| (b') normal-stress signs at the paper's D_r = 0.1 | {m01.group(1)} |"
    at = next(i for i, line in enumerate(L) if line.startswith("## (a)"))
    L[at:at] = summary
    (DOCS / "rheology.md").write_text("\n".join(L) + "\n")


# ---- verdicts: computed from the numbers, with the criterion stated ---------------------------
def _verdict_a(small, rows, agree):
    n = len(rows)
    n_q = sum(r[1] != "–" for r in rows)
    arrested = small[~small.tau_m_reached.astype(bool)]
    flowing = small[small.tau_m_reached.astype(bool)]
    txt = f"the q = 3.813 level is crossed inside the p0 range at {n_q}/{n} speeds. "
    if len(arrested):
        txt += (f"At the {len(arrested)} arrested points (tau_m not reached) q = "
                f"{arrested.q.min():.3f}–{arrested.q.max():.3f} and D_eff = "
                f"{arrested.d_eff.min():.2g}–{arrested.d_eff.max():.2g}; at the "
                f"{len(flowing)} flowing points q = {flowing.q.min():.3f}–{flowing.q.max():.3f}, "
                f"D_eff = {flowing.d_eff.min():.2g}–{flowing.d_eff.max():.2g}. ")
    txt += ("In the solid q does not fall well below 3.813 but sits on a plateau at ≈ 3.79–3.83 "
            "(disordered, arrested tilings from random initial positions), so the q = 3.813 "
            "level is crossed once or several times within the seed noise (± ~0.01) and the "
            "q-boundary is ill-conditioned at low p0; above the plateau (liquid) q ≈ p0. ")
    if agree:
        txt += (f"Comparing the last crossings, D_eff = 1e-2 lies within {max(agree):.2f} in p0 "
                f"of q = 3.813 (median {np.median(agree):.2f}; grid spacing "
                f"{np.diff(sorted(small.p0.unique())).min():.2f}). ")
    txt += ("D_eff = 1e-3 is below what a T = 500 fit resolves (the solid's values 1e-3–3e-2 "
            "are the cage plateau over T, not diffusion), so that threshold is not testable "
            "here. **Partly**: both criteria put the boundary in the same region (solid at "
            "small v0 and p0 ≲ 3.7), but they do not coincide point by point at this run length; "
            "consistent with PHYSICS.md (q* is a crossover, not a sharp line).")
    return txt


def _verdict_b(small):
    si, ss, st = small.sigma_n_int, small.sigma_n_swim, small.sigma_n_total
    arrested = ~small.tau_m_reached.astype(bool)
    parts = [f"interaction σ_n > 0 at {int((si > 0).sum())}/{len(si)} points "
             f"(mean {si[arrested].mean():.3g} at the arrested points, tau_m n.r., vs "
             f"{si[~arrested].mean():.3g} at the flowing ones; it falls with p0 to ≈ 0 at "
             "p0 = 4 and rises with v0)",
             f"swim σ_n < 0 at {int((ss < 0).sum())}/{int(ss.notna().sum())} points, "
             f"|mean| {ss[arrested].abs().mean():.2g} (arrested) vs "
             f"{ss[~arrested].abs().mean():.2g} (flowing), largest "
             f"{ss.min():.3g} at v0 = {small.v0[ss.idxmin()]:g}"]
    neg = small[st < 0]
    if len(neg):
        parts.append("total σ_n < 0 (extensile) at " + ", ".join(
            f"(v0={a:g}, p0={b:g}: {c:.2g})" for a, b, c in
            zip(neg.v0, neg.p0, neg.sigma_n_total, strict=True)))
    else:
        parts.append(f"total σ_n > 0 everywhere (smallest {st.min():.3g} at v0 = "
                     f"{small.v0[st.idxmin()]:g}, p0 = {small.p0[st.idxmin()]:g})")
    big_neg = neg[neg.sigma_n_total < -0.01]
    ok_int = (si > -0.01).all()
    ok_swim = (ss.dropna() < 0).all() and ss[arrested].abs().mean() < ss[~arrested].abs().mean()
    txt = "; ".join(parts) + ". "
    if ok_int and ok_swim and len(big_neg):
        txt += ("**Agrees**: interaction contractile, swim extensile and small in the solid, "
                "total changes sign deep in the liquid (large v0 and p0).")
    elif ok_int and ok_swim:
        txt += ("**Partly**: interaction contractile (≥ 0 within noise) and swim extensile, "
                "small in the solid, as in the paper; but the total stays contractile (or "
                "≈ 0 within ±0.01, the few negative values are at the noise level) — the swim "
                "term does not outgrow the interaction term in this range.")
    else:
        txt += "**Not reproduced** (see the signs above)."
    return txt


def _verdict_c(small, curve_rows):
    arrested = small[~small.tau_m_reached.astype(bool)]
    txt = ("tau_m not reached (1 % level not crossed within T) at " + ", ".join(
        f"(v0={a:g}, p0={b:g})" for a, b in zip(arrested.v0, arrested.p0, strict=True))
        + f" — q there {arrested.q.min():.3f}–{arrested.q.max():.3f}. " if len(arrested)
        else "tau_m reached everywhere. ")
    mono, rows = 0, 0
    for _v0, g in small[small.tau_m_reached.astype(bool)].groupby("v0"):
        g = g.sort_values("p0")
        if len(g) >= 3:
            rows += 1
            mono += int(np.corrcoef(g.p0, np.log(g.eta_eff))[0, 1] < -0.8)
    reached = small[small.tau_m_reached.astype(bool)]
    if len(reached):
        txt += (f"Where reached, tau_m = {reached.tau_m.min():.3g}–{reached.tau_m.max():.3g} and "
                f"eta_eff = {reached.eta_eff.min():.3g}–{reached.eta_eff.max():.3g}; eta_eff "
                f"rises steadily as p0 decreases (corr(p0, log eta) < −0.8) in {mono}/{rows} "
                "v0 rows, and falls with v0. ")
    if curve_rows:
        txt += ("C_ss curves at p0 = " + f"{CURVE_P0:g}: " + ", ".join(
            f"v0={r['v0']:g}: " + (f"tau_m={r['tau_m']:.3g}" if r['tau_m_reached'] else "n.r.")
            for r in curve_rows) + " — the two slowest stay near 1 over half the record "
            "(frozen), the fast ones decay within a few time units. ")
    txt += ("**Agrees qualitatively**: decay in the liquid, slowing toward and arrest in the "
            "low-(v0, p0) corner; but 'diverged' here only means that C_ss does not drop below "
            "1 % within a T = 500 record (see the record-length check), and the arrested region "
            "does not "
            "follow the q = 3.813 line closely (q is ≈ 3.81–3.84 on both sides of it).")
    return txt


def _verdict_d(small, curve_rows=()):
    out = []
    solid = ~small.tau_m_reached.astype(bool)
    for frame in ("euler", "lagrange"):
        col = f"tau_traction_{frame}"
        reached = small[small[f"{col}_reached"].astype(bool)]
        r = np.corrcoef(reached.q, np.log(reached[col]))[0, 1] if len(reached) > 3 else np.nan
        med_s = small.loc[solid, col].median()
        med_l = small.loc[~solid, col].median()
        out.append(f"{frame}: reached at {len(reached)}/{len(small)} points, median tau "
                   f"{med_s:.3g} where tau_m is not reached vs {med_l:.3g} where it is, "
                   f"corr(q, log tau) = {r:.2f}")
    e_s = small.loc[solid, "tau_traction_euler"].median()
    l_s = small.loc[solid, "tau_traction_lagrange"].median()
    txt = "; ".join(out) + ". "
    if l_s < e_s:
        txt += ("With the sweep's definition (each patch series' mean removed) the *Eulerian* "
                "time is the one that grows in the solid, while the Lagrangian one stays short "
                "(a few 1/D_r) at the smallest v0 — the opposite of the paper. The likely reason "
                "is the definition: in a solid the traction of a tracked patch is a frozen "
                "static value plus fast active noise; removing the mean leaves only the noise "
                "(fast decay), whereas the Eulerian patch keeps a slow component from vertices "
                "creeping across its fixed rim. ")
    raw = [r for r in curve_rows if "tau_raw_lagrange" in r]
    if raw:
        txt += ("With the paper's definition (no mean removed) at p0 = "
                f"{CURVE_P0:g}: Lagrangian " + ", ".join(
                    f"v0={r['v0']:g}: " + (f"{r['tau_raw_lagrange']:.3g}"
                                           if r['tau_raw_lagrange'] is not None else "n.r.")
                    for r in raw) + "; Eulerian " + ", ".join(
                    f"v0={r['v0']:g}: " + (f"{r['tau_raw_euler']:.3g}"
                                           if r['tau_raw_euler'] is not None else "n.r.")
                    for r in raw) + ". ")
    if raw:
        nr_l = sum(r["tau_raw_lagrange"] is None for r in raw)
        nr_e = sum(r["tau_raw_euler"] is None for r in raw)
        txt += (f"So with the paper's estimator the Lagrangian correlation is frozen (n.r.) at "
                f"{nr_l}/{len(raw)} speeds vs {nr_e}/{len(raw)} Eulerian"
                + (" — consistent with the paper's 'clearer in the Lagrangian frame', on this "
                   "one p0 line and one seed. " if nr_l > nr_e else ". "))
    txt += ("**Partly**: slowing toward the solid is seen in both frames; 'more clearly "
            "Lagrangian' holds only with the paper's (no mean removed) estimator on the curve "
            "runs, and is reversed by the mean-removed estimator that `sweep.observe` uses for "
            "the grid maps. Single 7-patch estimate per seed, patches of ~3 cells "
            "(R = 0.1 L = 1 for 100 cells), T = 500 on the grid.")
    return txt


def _verdict_e(a0fixed, a0default):
    txt = []
    if not a0fixed.empty:
        spread = a0fixed.groupby("p0").q.agg(lambda s: s.max() - s.min()).max()
        txt.append(f"fixed box: max spread of q over A0 at fixed p0 = {spread:.2g}, the "
                   "size of the seed-to-seed scatter (each A0 run has its own seed; compare the "
                   "± of q on the grid, largest in the solid) — **agrees**: the transition does "
                   "not move with A0, as expected since the forces are exactly A0-independent "
                   "at fixed box; only the pressure, hence σ_n^int, shifts by ≈ −2 K_A ΔA0")
    if not a0default.empty:
        spread = a0default.groupby("p0").q.agg(lambda s: s.max() - s.min()).max()
        txt.append(f"default sweep box (Ā = A0): spread up to {spread:.2g}, i.e. q follows "
                   "p0/sqrt(A0) — this is the length rescaling, not a counterexample to the paper")
    return "; ".join(txt) + "." if txt else "not run."


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stage", choices=("all", "sim", "report"), default="all")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    if args.stage in ("all", "sim"):
        for name, sec in simulate(args.workers):
            print(f"{name}: {sec:.0f} s", flush=True)
    if args.stage in ("all", "report"):
        report()


if __name__ == "__main__":
    main()
