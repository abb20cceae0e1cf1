"""Reproduce the paper's rheology results (Figs 1B, 3, 4; SI int_swim, traction_corr, A0).

A design that fits about an hour on 2 cores (the report
``docs/validation/rheology.md`` says what is reduced against the paper):

- main grid: 10 ``v0`` x 10 ``p0`` with :func:`tfminfer.sweep.run_sweep`, 100
  cells, ``dr = 1``, 10^5 steps per point, three seeds (resumable tables; the
  first one's wall time is the speed figure of a 10 x 10 sweep);
- the same grid at 5 x 10^5 steps (T = 5000), one seed, for the correlation
  times of Fig 4 and the SI, and as a record-length check of the main grid;
- C_ss(tau) and C_tt(tau) curves at one ``p0`` for several ``v0`` over
  T = 10^4 (own loop that keeps the series);
- ``A0`` at ``v0 = 0.2`` (run_sweep, the box fixed at mean area 1);
- the normal stresses at the paper's ``D_r = 0.1``.

Usage::

    OPENBLAS_NUM_THREADS=1 python synthetic/reproduce_paper.py            # simulate + report
    python synthetic/reproduce_paper.py --stage report                     # report from cache

Cache (resumable tables, small series files): ``synthetic/.cache/rheology``
(``TFMINFER_RHEOLOGY_CACHE`` overrides it).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time
from pathlib import Path

import numpy as np

from tfminfer.workers import default_workers, run_tasks

ROOT = Path(__file__).resolve().parents[1]
CACHE = Path(os.environ.get("TFMINFER_RHEOLOGY_CACHE", ROOT / "synthetic" / ".cache" / "rheology"))
DOCS = ROOT / "docs" / "validation"
FIGS = DOCS / "figures"
Q_STAR = 3.813

# ---- the design ------------------------------------------------------------------------------
V0 = (0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.45, 0.6, 0.9, 1.2)
P0 = (3.4, 3.5, 3.6, 3.65, 3.7, 3.75, 3.8, 3.85, 3.9, 4.0)
MAIN = dict(v0=V0, p0=P0, dr=(1.0,), a0=(1.0,), n_cells=100, n_steps=100_000,
            relax_steps=5_000, sample_every=50, dt=0.01)
SEEDS = (0, 1, 2)
CURVE_P0 = 3.5
CURVE_V0 = (0.05, 0.2, 0.45, 0.9, 1.2)
CURVE_RUN = dict(n_cells=100, n_steps=1_000_000, relax_steps=5_000, sample_every=50, dt=0.01)
A0 = dict(v0=(0.2,), p0=(3.6, 3.7, 3.8, 3.9, 4.0), a0=(0.8, 1.0, 1.2))  # all seeds
DR01 = dict(v0=(0.2, 0.5, 1.0), p0=(3.4, 3.7, 4.0), dr=(0.1,))  # the paper's Fig 3 D_r
LONG = dict(n_steps=500_000)  # the main grid over a 5x longer record
T_MAIN = MAIN["n_steps"] * MAIN["dt"]  # record lengths, in time units
T_LONG = LONG["n_steps"] * MAIN["dt"]
T_CURVE = CURVE_RUN["n_steps"] * CURVE_RUN["dt"]


def _spec(seed, **over):
    from tfminfer.sweep import SweepSpec

    kw = dict(MAIN)
    kw.update(over)
    return SweepSpec(seed=seed, **kw)


# ---- own loop: one run keeping its series ---------------------------------------------------
def run_series(v0, p0, seed, run):
    """One SPV run reduced like ``sweep.run_point``, keeping its correlation curves."""
    from tfminfer import rheology, spv
    from tfminfer import stress as st
    from tfminfer.sweep import observe, point_seed, sample_run
    from tfminfer.traction_patches import traction_autocorrelation

    params = spv.Params(v0=v0, p0=p0, dr=1.0, a0=1.0, dt=run["dt"])
    rng = np.random.default_rng(point_seed({"v0": v0, "p0": p0, "dr": 1.0, "a0": 1.0,
                                            "seed": seed}))
    state = spv.init(run["n_cells"], params, rng=rng, box=float(np.sqrt(run["n_cells"])))
    state = spv.run(state, params, run["relax_steps"])
    arrays = sample_run(state, params, run["n_steps"], sample_every=run["sample_every"],
                        rng=rng)
    interval = run["sample_every"] * run["dt"]
    row = {"v0": v0, "p0": p0, "seed": seed}
    row.update(observe(arrays, params=params, interval=interval,
                       area=float(np.prod(state.box))))
    shear = st.stress_components(arrays["stress"])[2]
    half = shear.size // 2  # as sweep.observe: lags beyond half the record are not trusted
    series = {"lags": np.arange(half + 1) * interval,
              "c_ss": rheology.autocorrelation(shear, max_lag=half)}
    for frame in ("euler", "lagrange"):
        # the paper's C_tt (no mean removed), and the autocovariance for comparison
        series[f"c_{frame}"] = traction_autocorrelation(arrays[frame], max_lag=half)
        series[f"c_{frame}_cov"] = traction_autocorrelation(
            arrays[frame], subtract_mean=True, max_lag=half)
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
    return [(_curve_name(v0), dict(v0=v0, p0=CURVE_P0, seed=0, run=CURVE_RUN)) for v0 in CURVE_V0]


def _curve_name(v0):
    return f"curve_v{v0:g}_p{CURVE_P0:g}_T{CURVE_RUN['n_steps'] * CURVE_RUN['dt']:g}"


def _long_name(seed):
    return f"long_T{LONG['n_steps'] * MAIN['dt']:g}_seed{seed}.csv"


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
    log = []

    def stage(name, fn):
        t0 = time.time()
        fn()
        sec = time.time() - t0
        log.append((name, sec))
        print(f"{name}: {sec:.0f} s", flush=True)
        if sec >= 2:  # stages served from the cache take no time and are not logged
            with open(CACHE / "timing.txt", "a") as fh:
                fh.write(f"{name}\t{sec:.0f}\n")

    def series():
        for _ in run_tasks(_series_job, list(_series_jobs()), workers=workers):
            pass

    stage("main grid 10 x 10, 1e5 steps, seed 0",
          lambda: run_sweep(_spec(0), out=CACHE / "main_seed0.csv", workers=workers))
    stage("C_ss / C_tt curve runs, T = 1e4", series)
    for seed in SEEDS:
        stage(f"A0 at fixed mean area, seed {seed}",
              lambda seed=seed: run_sweep(_spec(seed, **A0), out=CACHE / f"a0_seed{seed}.csv",
                                          workers=workers))
    for seed in SEEDS:
        stage(f"normal stress at D_r = 0.1, seed {seed}",
              lambda seed=seed: run_sweep(_spec(seed, **DR01), out=CACHE / f"dr0.1_seed{seed}.csv",
                                          workers=workers))
    for seed in SEEDS[1:]:
        stage(f"main grid 10 x 10, 1e5 steps, seed {seed}",
              lambda seed=seed: run_sweep(_spec(seed), out=CACHE / f"main_seed{seed}.csv",
                                          workers=workers))
    stage("long grid 10 x 10, 5e5 steps, seed 0",
          lambda: run_sweep(_spec(0, **LONG), out=CACHE / _long_name(0), workers=workers))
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


def _error(sel, col):
    """Statistical error of the seed mean of ``col`` at one point.

    The seed-to-seed standard error ``std / sqrt(n)``, or the within-run block
    error / sqrt(n) when that is larger: a few seeds can agree by chance. NaN for
    one run without a block error.
    """
    vals = sel[col].to_numpy(float)
    spread = np.std(vals, ddof=1) / np.sqrt(len(vals)) if len(vals) > 1 else np.nan
    if f"{col}_err" in sel:
        block = float(np.sqrt(np.nanmean(sel[f"{col}_err"].to_numpy(float) ** 2) / len(vals)))
        return float(np.nanmax([spread, block]))
    return float(spread)


def _along_p0(table, col, p0s, **where):
    """``col`` at each p0 of ``p0s`` for the rows matching ``where``; NaN where missing."""
    sel = table
    for k, v in where.items():
        sel = sel[sel[k] == v]
    return sel.groupby("p0")[col].mean().reindex(p0s).to_numpy(float)


def _curves(table, col, key, values, p0s):
    """Curves for plot.curve: one per value of ``key``, aligned on ``p0s``."""
    return {f"{key}={v:g}": _along_p0(table, col, p0s, **{key: v}) for v in values}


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
            err = _error(sel, col)
            r.append(_fmt(sel[col].mean(), fmt)
                     + (f" ± {_fmt(err, '.2g')}" if np.isfinite(err) else ""))
        rows.append(r)
    return _md_table(["v0 \\ p0"] + [f"{p:g}" for p in sorted(table.p0.unique())], rows)


_REACHED = ("tau_m_reached", "tau_traction_euler_reached", "tau_traction_lagrange_reached")


def _seed_mean(table, keys=("v0", "p0")):
    """Mean over seeds per point; a time counts as reached only if every seed reached it."""
    keys = list(keys)
    mean = table.groupby(keys, as_index=False).mean(numeric_only=True)
    for c in _REACHED:
        mean[c] = table.groupby(keys)[c].apply(lambda s: bool(s.astype(bool).all())).values
    for col in ("q", "sigma_n_int", "sigma_n_swim", "sigma_n_total"):
        mean[f"{col}_se"] = [_error(g, col) for _, g in table.groupby(keys)]
    return mean


def _load(pattern):
    """The cached sweep tables matching ``pattern``, concatenated (empty if there are none)."""
    import pandas as pd

    parts = [pd.read_csv(p) for p in sorted(CACHE.glob(pattern))]
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


def _complete_long(long, small):
    """The long-record table and 0, or an empty table and its row count if it is incomplete."""
    if not long.empty and long.groupby(["v0", "p0"]).ngroups < small.groupby(["v0", "p0"]).ngroups:
        # a grid still running would mix record lengths point by point: leave it out
        print(f"the T = {T_LONG:g} grid is incomplete ({len(long)} points): reported without "
              "it; rerun --stage sim to finish it", file=sys.stderr)
        return long.iloc[0:0], len(long)
    return long, 0


def _curve_runs():
    """The cached curve runs at ``CURVE_P0``: their rows and their C_ss and C_tt curves.

    Each row gains the 2 % times of the traction autocovariance (``None`` if not reached).
    """
    from tfminfer import rheology

    curves = {}
    traction_curves = {}
    curve_rows = []
    for v0 in CURVE_V0:
        got = _load_series(_curve_name(v0))
        if got is None:
            continue
        row, ser = got
        lags = ser["lags"]  # up to half the record, as the sweep searches them
        curves[f"v0={v0:g} (q={row['q']:.3f})"] = (lags, ser["c_ss"])
        for key in ("euler", "lagrange", "euler_cov", "lagrange_cov"):
            traction_curves.setdefault(key, {})[f"v0={v0:g}"] = (lags, ser[f"c_{key}"])
        for key in ("euler_cov", "lagrange_cov"):
            ct = rheology.correlation_time(ser["lags"], ser[f"c_{key}"],
                                           threshold=rheology.TRACTION_THRESHOLD)
            row[f"tau_{key}"] = ct.value if ct.reached else None
        curve_rows.append(row)
    return curve_rows, curves, traction_curves


def _save(fig, name, figs):
    """Write ``fig`` as ``figures/rheology_<name>.png`` and record its file name in ``figs``."""
    import matplotlib.pyplot as plt

    path = FIGS / f"rheology_{name}.png"
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    figs[name] = path.name


def _fig_phase(small):
    """(a) The phase diagram: q and D_eff over (v0, p0)."""
    import matplotlib.pyplot as plt

    from tfminfer import plot

    fig, axs = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
    plot.phase_diagram(small, "q", ax=axs[0], cmap="viridis", label="shape index q")
    plot.phase_diagram(small, "d_eff", ax=axs[1], cmap="magma", log=True,
                       label=r"$D_\mathrm{eff}=D_s/D_0$")
    axs[0].set_title("shape index q (dashed: q = 3.813)")
    axs[1].set_title(r"$D_\mathrm{eff}$ (dashed: q = 3.813; hatched: fit $\leq 0$)")
    return fig


def _fig_normal_stress(small):
    """(b) The three normal stresses: maps over (v0, p0) and curves against p0."""
    import matplotlib.pyplot as plt

    from tfminfer import plot

    fig, axs = plt.subplots(2, 3, figsize=(15, 8), layout="constrained")
    for k, (col, title) in enumerate((("sigma_n_int", r"interaction $\sigma_n^{int}$"),
                                      ("sigma_n_swim", r"swim $\sigma_n^{swim}$"),
                                      ("sigma_n_total", r"total $\sigma_n$"))):
        m = float(np.nanmax(np.abs(small[col])))
        plot.phase_diagram(small, col, ax=axs[0, k], cmap="RdBu_r", vmin=-m, vmax=m,
                           label=col)
        axs[0, k].set_title(title + " (red contractile)")
        shown = sorted(small.v0.unique())[::2]
        p0s = sorted(small.p0.unique())
        plot.curve(p0s, _curves(small, col, "v0", shown, p0s), ax=axs[1, k], xlabel="p0",
                   ylabel=col, errors=_curves(small, f"{col}_se", "v0", shown, p0s))
        axs[1, k].axhline(0, color="k", lw=0.7)
    return fig


def _fig_viscosity(curves, slow, t_slow):
    """(c) C_ss curves of the curve runs, and the tau_m and eta_eff maps."""
    import matplotlib.pyplot as plt

    from tfminfer import plot

    fig, axs = plt.subplots(1, 3, figsize=(16, 4.2), layout="constrained")
    if curves:
        plot.correlation_curves(curves, ax=axs[0], logx=True)
        axs[0].axhline(0.01, color="grey", ls=":", lw=0.8)
        axs[0].set_title(rf"$C_{{ss}}(\tau)/C_{{ss}}(0)$ at p0 = {CURVE_P0:g}")
    plot.phase_diagram(slow, "tau_m", ax=axs[1], log=True, label=r"$\tau_m$")
    axs[1].set_title(rf"$\tau_m$, T = {t_slow:g} (hatched: not reached)")
    plot.phase_diagram(slow, "eta_eff", ax=axs[2], log=True, label=r"$\eta_\mathrm{eff}$")
    axs[2].set_title(rf"$\eta_\mathrm{{eff}}$, T = {t_slow:g} (hatched: not reached)")
    return fig


def _fig_traction_curves(traction_curves):
    """(d) C_tt curves of the curve runs per frame: the paper's and the autocovariance."""
    import matplotlib.pyplot as plt

    from tfminfer import plot

    fig, axs = plt.subplots(2, 2, figsize=(11, 8), layout="constrained")
    for k, frame in enumerate(("euler", "lagrange")):
        for j, (suffix, what) in enumerate((("", "paper's C_tt (sweep)"),
                                            ("_cov", "autocovariance (mean removed)"))):
            cur = traction_curves.get(frame + suffix, {})
            if cur:
                plot.correlation_curves(cur, ax=axs[j, k], logx=True)
                axs[j, k].axhline(0.02, color="grey", ls=":", lw=0.8)
            axs[j, k].set_title(f"{frame.capitalize()}, p0 = {CURVE_P0:g}: {what}",
                                fontsize="medium")
    return fig


def _fig_traction_maps(slow, t_slow):
    """(d) The Eulerian and Lagrangian traction correlation times over (v0, p0)."""
    import matplotlib.pyplot as plt

    from tfminfer import plot

    fig, axs = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
    for k, frame in enumerate(("euler", "lagrange")):
        plot.phase_diagram(slow, f"tau_traction_{frame}", ax=axs[k], log=True,
                           label=r"$\tau_{tt}$")
        axs[k].set_title(f"{frame.capitalize()} traction correlation time (2 %), "
                         f"T = {t_slow:g}", fontsize="medium")
    return fig


def _fig_a0(a0):
    """(e) q and the interaction normal stress against p0, one curve per A0."""
    import matplotlib.pyplot as plt

    from tfminfer import plot

    fig, axs = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
    for ax, col in zip(axs, ("q", "sigma_n_int"), strict=True):
        p0s, a0s = sorted(a0.p0.unique()), sorted(a0.a0.unique())
        am = _seed_mean(a0, keys=("a0", "p0"))
        plot.curve(p0s, _curves(am, col, "a0", a0s, p0s), ax=ax, xlabel="p0", ylabel=col,
                   errors=_curves(am, f"{col}_se", "a0", a0s, p0s))
        if col == "q":
            ax.axhline(Q_STAR, color="k", ls="--", lw=0.8)
        ax.set_title(f"{col}, v0 = {A0['v0'][0]:g}, mean cell area 1")
    return fig


def _fig_normal_stress_dr01(dr01):
    """(b') The normal stresses at D_r = 0.1 against p0, one curve per v0."""
    import matplotlib.pyplot as plt

    from tfminfer import plot

    dmean = _seed_mean(dr01)
    fig, axs = plt.subplots(1, 3, figsize=(15, 3.9), layout="constrained")
    for ax, col in zip(axs, ("sigma_n_int", "sigma_n_swim", "sigma_n_total"), strict=True):
        p0s, v0s = sorted(dmean.p0.unique()), sorted(dmean.v0.unique())
        plot.curve(p0s, _curves(dmean, col, "v0", v0s, p0s), ax=ax, xlabel="p0",
                   ylabel=col, errors=_curves(dmean, f"{col}_se", "v0", v0s, p0s))
        ax.axhline(0, color="k", lw=0.7)
        ax.set_title(f"{col}, D_r = 0.1")
    return fig


def _write_sweep_csv(main, dr01, a0, long):
    """Write every sweep row to ``rheology_sweep.csv`` if under 200 KB; return whether it was."""
    import pandas as pd

    # run settings are in the report's design table; the rows keep parameters and observables
    drop = ["n_cells", "relax_steps", "sample_every", "dt", "area"]
    parts = [main.assign(table="main")]
    for name, tab in (("dr0.1", dr01), ("a0", a0), ("long", long)):
        if not tab.empty:
            parts.append(tab.assign(table=name))
    allrows = pd.concat(parts, ignore_index=True)
    csv_text = allrows.drop(columns=drop, errors="ignore").to_csv(index=False,
                                                                  float_format="%.5g")
    keep_csv = len(csv_text.encode()) < 200_000
    if keep_csv:
        (DOCS / "rheology_sweep.csv").write_text(csv_text)
    return keep_csv


def report():
    """Figures, ``rheology_sweep.csv`` and ``rheology.md`` from the cached runs."""
    import matplotlib

    matplotlib.use("Agg")

    FIGS.mkdir(parents=True, exist_ok=True)
    for old in FIGS.glob("rheology_*.png"):  # figures of an earlier design must not linger
        old.unlink()
    main = _load("main_seed*.csv")
    small = _seed_mean(main)
    long, partial_long = _complete_long(_load(_long_name("*")), small)
    # correlation times come from the longest records there are
    slow = _seed_mean(long) if not long.empty else small
    t_slow = T_LONG if not long.empty else T_MAIN
    figs = {}
    _save(_fig_phase(small), "phase", figs)
    _save(_fig_normal_stress(small), "normal_stress", figs)
    curve_rows, curves, traction_curves = _curve_runs()
    _save(_fig_viscosity(curves, slow, t_slow), "viscosity", figs)
    _save(_fig_traction_curves(traction_curves), "traction_curves", figs)
    _save(_fig_traction_maps(slow, t_slow), "traction_maps", figs)
    a0 = _load("a0_seed*.csv")  # A0 at fixed mean area
    if not a0.empty:
        _save(_fig_a0(a0), "a0", figs)
    dr01 = _load("dr0.1_seed*.csv")
    if not dr01.empty:
        _save(_fig_normal_stress_dr01(dr01), "normal_stress_dr01", figs)
    keep_csv = _write_sweep_csv(main, dr01, a0, long)
    _write_report(main, small, curve_rows, a0, figs, keep_csv, long, slow, dr01, partial_long)


def _main_q(table, small):
    """``table`` with q replaced by the seed-mean q of the main grid (one classification)."""
    if table is small:
        return table
    return table.drop(columns=["q"]).merge(small[["v0", "p0", "q"]], on=["v0", "p0"],
                                           how="left")


def _timing():
    path = CACHE / "timing.txt"
    if not path.exists():
        return {}
    out = {}
    for line in path.read_text().strip().splitlines():
        name, sec = line.split("\t")
        out[name] = out.get(name, 0.0) + float(sec)  # a resumed stage adds its runs
    return out


def _write_report(main, small, curve_rows, a0, figs, keep_csv, long, slow, dr01,
                  partial_long=0):
    """``rheology.md``: design, sections (a)-(e), files, and the summary of their verdicts."""
    lines = (_report_intro(main, small, partial_long)
             + _section_a(main, small, long, slow, figs)
             + _section_b(main, small, dr01, figs)
             + _section_c(main, small, curve_rows, long, slow, figs)
             + _section_d(main, small, curve_rows, long, slow, figs)
             + _section_e(a0, figs)
             + _section_files(figs, keep_csv))
    at = next(i for i, line in enumerate(lines) if line.startswith("## (a)"))
    lines[at:at] = _summary("\n".join(lines))
    (DOCS / "rheology.md").write_text("\n".join(lines) + "\n")


def _report_intro(main, small, partial_long):
    """Title, the design against the paper's, the error convention and the wall times."""
    L = []
    w = L.append
    w("# Rheology of the SPV: tfminfer against the paper\n")
    w("Generated by `synthetic/reproduce_paper.py` (rerun `python synthetic/reproduce_paper.py "
      "--stage report` to rebuild from the cache). Every number below is computed by that "
      "script from the simulations; the verdicts state their criterion.\n")
    if partial_long:
        w(f"**Incomplete:** the T = {T_LONG:g} grid has only {partial_long} of its points, so "
          "it is left out: the correlation times below come from the main record. Rerun "
          "`python synthetic/reproduce_paper.py` to finish it.\n")
    w("## Design and what is reduced against the paper\n")
    w(_design_table(main, small))
    w("")
    w(f"Consequences: the records (T = {T_MAIN:g} and {T_LONG:g}) are up to 40x shorter than "
      f"the paper's Fig 4 and SI runs, so (i) a correlation time is reported only if C/C(0) "
      f"drops below its threshold within half the record (T/2; later lags average too few time "
      f"origins), else *not reached* (n.r.): 'diverged' here means 'longer than T/2'; (ii) D_eff "
      f"below ~1e-3 cannot be told from 0 (the caged MSD plateau dominates the fit); (iii) D_r"
      f" = 1 instead of 0.1 on the normal-stress maps lowers the swim stress (swim pressure ∝ "
      f"v0²/D_r for free particles), which is why D_r = 0.1 is run separately.\n")
    w("The T = " + f"{T_LONG:g} grid and the curve runs use the seed-0 points' seeds: they "
      "continue the seed-0 trajectories of the main grid (same initial state and noise), so "
      "they test the record length, and are not extra samples.\n")
    w("**Errors.** `a ± b`: mean over the seeds ± its standard error, taken as the larger of "
      "the seed-to-seed standard error and the within-run block error "
      "(`tfminfer.timeseries.block_mean`, 5 blocks) / sqrt(seeds). `x (k/n)`: only k of n "
      "seeds reached the correlation time; x is the mean over those k.\n")
    timing = _timing()
    if timing:
        w("Wall time of the simulations (2 worker processes on this 2-core machine):\n")
        w(_md_table(["stage", "seconds"], [[k, f"{v:.0f}"] for k, v in timing.items()]))
        total = sum(timing.values())
        grid = [v for k, v in timing.items() if k.startswith("main grid")]
        w(f"\nTotal ≈ {total / 60:.0f} min. A 10 x 10 sweep of 100-cell tissues over 10^5 steps "
          + (f"each takes {grid[0] / 60:.1f} min here (target: about an hour or less)."
             if grid else "was not timed.") + "\n")
    return L


def _design_table(main, small):
    """The runs here against the paper's, one row per figure, as a Markdown table."""
    v0s, p0s = sorted(small.v0.unique()), sorted(small.p0.unique())
    n_seeds = main.groupby(["v0", "p0"]).size()
    seeds = (f"{int(n_seeds.min())} seed(s) per point" if n_seeds.min() == n_seeds.max()
             else f"{int(n_seeds.min())}–{int(n_seeds.max())} seeds per point")
    T, T_long = T_MAIN, T_LONG
    return _md_table(["", "paper", "here"], [
        ["grid (Figs 1B, 3, 4; SI)", "≈ 10 x 10 (v0, p0)",
         f"{len(v0s)} v0 ({', '.join(f'{v:g}' for v in v0s)}) x {len(p0s)} p0 "
         f"({', '.join(f'{v:g}' for v in p0s)}), {seeds}"],
        ["Fig 1B / Fig 3 / SI int_swim", "400 cells, T = 1000, D_r = 0.1",
         f"{MAIN['n_cells']} cells, T = {T:g} recorded (after {MAIN['relax_steps'] * MAIN['dt']:g} "
         "relaxation), **D_r = 1**"],
        ["Fig 3 at the paper's D_r", "D_r = 0.1",
         f"D_r = 0.1 on v0 {DR01['v0']} x p0 {DR01['p0']}, {len(SEEDS)} seeds, T = {T:g}"],
        ["Fig 4 (C_ss, tau_m, eta)", "100 cells, T = 40000, D_r = 1",
         f"the grid at T = {T_long:g} (seed 0) and T = {T:g} (all seeds); curves at "
         f"p0 = {CURVE_P0:g}: T = {T_CURVE:g}"],
        ["SI traction_corr", "100 cells, T = 10000, D_r = 1",
         f"the grid at T = {T_long:g} (seed 0) and T = {T:g}"],
        ["SI A0", "400 cells, T = 1000, v0 = 0.2",
         f"100 cells, T = {T:g}, A0 {A0['a0']} x p0 {A0['p0']}, {len(SEEDS)} seeds"],
        ["record-length check", "–", f"T = {T:g} against T = {T_long:g} at every grid point, "
                                     "seed 0"],
        ["box, dt, sampling", "L = sqrt(N)", f"L = sqrt(N) (mean cell area 1) everywhere; "
                                             f"dt = {MAIN['dt']}, sampled every "
                                             f"{MAIN['sample_every']} steps "
                                             f"({MAIN['sample_every'] * MAIN['dt']:g} time units)"]
    ])


def _section_a(main, small, long, slow, figs):
    """(a) Phase boundary: where q crosses 3.813 against where D_eff vanishes."""
    L = []
    w = L.append
    w("## (a) Phase boundary: q = 3.813 versus D_eff (Fig 1B)\n")
    w("**Paper:** the boundary from q = 3.813 coincides with the vanishing of D_eff "
      "(Bi et al. 2016). Later work finds q* ≈ 3.813 to be a finite-activity crossover rather "
      "than a sharp transition, and resolving D_eff = "
      "1e-3 needs ≥ 1e5 steps.\n")
    # q from all seeds; D_eff from the longest record, where 1e-3 is best resolved
    rows, agree = [], []
    for v0 in sorted(small.v0.unique()):
        sel = small[small.v0 == v0].sort_values("p0")
        dsel = slow[slow.v0 == v0].sort_values("p0")
        pq = _crossing(sel.p0, sel.q, Q_STAR)
        pd3 = _crossing(dsel.p0, dsel.d_eff, 1e-3, logy=True)
        pd2 = _crossing(dsel.p0, dsel.d_eff, 1e-2, logy=True)
        rows.append([f"{v0:g}", _fmt_list(pq), _fmt_list(pd3), _fmt_list(pd2),
                     _fmt(dsel.d_eff.min(), ".2g"), _fmt(dsel.d_eff.max(), ".2g")])
        if pq and pd3:
            agree.append((v0, pq[-1], pd3[-1]))
    t_d = T_LONG if not long.empty else T_MAIN
    w(_md_table(["v0", f"p0 at q = 3.813 (T = {T_MAIN:g})", f"p0 at D_eff = 1e-3 (T = {t_d:g})",
                 "p0 at D_eff = 1e-2", "min D_eff", "max D_eff"], rows))
    w("\n(– : no crossing inside the p0 range; several numbers: the curve crosses several "
      "times, i.e. it is not monotonic in p0 within the noise.) q per point:\n")
    w(_grid_table(main, "q", ".4f"))
    w("\nD_eff per point (T = " + f"{T_MAIN:g}, ± seed standard error):\n")
    w(_grid_table(main, "d_eff", ".2g"))
    if not long.empty:
        w(f"\nD_eff per point (T = {T_LONG:g}, seed 0):\n")
        w(_grid_table(long, "d_eff", ".2g"))
    w(f"\n![phase]({'figures/' + figs['phase']})\n")
    w("**Verdict:** " + _verdict_a(small, slow, rows, agree) + "\n")
    return L


def _section_b(main, small, dr01, figs):
    """(b) Normal stresses on the D_r = 1 grid and, if run, at the paper's D_r = 0.1."""
    L = []
    w = L.append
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
        dmean = _seed_mean(dr01)
        w(f"### The paper's D_r = 0.1 ({dr01.seed.nunique()} seeds, T = {T_MAIN:g}, 100 cells)\n")
        w("The swim stress uses a lag 10/D_r = 100, a tenth of the record: fewer independent "
          "windows, larger errors.\n")
        for col in ("q", "d_eff", "sigma_n_int", "sigma_n_swim", "sigma_n_total"):
            w(f"`{col}` (D_r = 0.1):\n")
            w(_grid_table(dr01, col, ".4g" if col == "q" else ".3g"))
            w("")
        w(f"![normal dr0.1]({'figures/' + figs['normal_stress_dr01']})\n")
        w("**Verdict (D_r = 0.1):** " + _verdict_b(dmean) + "\n")
    return L


def _section_c(main, small, curve_rows, long, slow, figs):
    """(c) Shear-stress correlations: tau_m and eta_eff, and the record-length check."""
    L = []
    w = L.append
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
        w(f"\n(curve runs: T = {T_CURVE:g}, one seed)\n")
    for tab, what in ((slow, f"T = {T_LONG:g}, seed 0"), (main, f"T = {T_MAIN:g}, all seeds")):
        if tab is slow and long.empty:
            continue
        src = long if tab is slow else main
        w(f"tau_m on the grid ({what}):\n")
        w(_grid_table(src, "tau_m", ".3g", reached="tau_m_reached"))
        w(f"\neta_eff on the grid ({what}):\n")
        w(_grid_table(src, "eta_eff", ".3g", reached="tau_m_reached"))
        w("")
    w(f"![viscosity]({'figures/' + figs['viscosity']})\n")
    w("**Verdict:** " + _verdict_c(_main_q(slow, small), curve_rows) + "\n")
    if not long.empty:
        L += _record_length_check(main, long)
    return L


def _record_length_check(main, long):
    """(c) The points whose correlation-time status changes from T_MAIN to T_LONG."""
    L = []
    w = L.append
    w(f"### Record-length check: T = {T_MAIN:g} versus T = {T_LONG:g} (seed 0, every point)\n")
    w("If 'not reached' were only the record length, the longer runs would reach it; "
      "where tau_m grows with T the 1 % level sits in the noise of C/C(0). Points whose "
      "status changes with the record:\n")
    rows = _long_check(main, long)
    w(_md_table(["v0", "p0", f"q ({T_MAIN:g} / {T_LONG:g})", "D_eff", "tau_m", "tau_tt Lagrange",
                 "tau_tt Euler"], rows) if rows else "(none)")
    w("")
    w("**Record length:** " + _verdict_long(main, long) + "\n")
    return L


def _curve_time(r, key, reached=None):
    """A curve run's correlation time ``key`` as text, "n.r." where it was not reached."""
    if reached is not None and not bool(r[reached]):
        return "n.r."
    v = r.get(key)
    return "n.r." if v is None or not np.isfinite(v) else f"{v:.3g}"


def _section_d(main, small, curve_rows, long, slow, figs):
    """(d) Traction autocorrelation times, Eulerian against Lagrangian."""
    L = []
    w = L.append
    w("## (d) Traction autocorrelation, Eulerian vs Lagrangian (SI traction_corr)\n")
    w("**Paper:** C_tt(tau) = <t_x(t0) t_x(t0+tau)> of patch-averaged x tractions (7 patches, "
      "R = 0.1 L, no mean removed); its 2 % time grows toward the solid and diverges deep in "
      "it, more clearly in the Lagrangian frame, where the Eulerian frame has a second time "
      "scale from cells crossing the patch. The sweep uses exactly this estimator "
      "(`tfminfer.traction_patches.traction_autocorrelation`).\n")
    src, what = ((long, f"T = {T_LONG:g}, seed 0") if not long.empty
                 else (main, f"T = {T_MAIN:g}"))
    for frame in ("euler", "lagrange"):
        w(f"`tau_traction_{frame}` ({what}):\n")
        w(_grid_table(src, f"tau_traction_{frame}", ".3g",
                      reached=f"tau_traction_{frame}_reached"))
        w("")
    if curve_rows:
        w(f"Curve runs at p0 = {CURVE_P0:g} (T = {T_CURVE:g}): 2 % time of the paper's C_tt "
          "and, for comparison, of the autocovariance (each patch series' mean removed):\n")
        g = _curve_time
        w(_md_table(["v0", "q", "Euler, paper", "Lagrange, paper", "Euler, mean removed",
                     "Lagrange, mean removed"],
                    [[f"{r['v0']:g}", f"{r['q']:.4f}",
                      g(r, "tau_traction_euler", "tau_traction_euler_reached"),
                      g(r, "tau_traction_lagrange", "tau_traction_lagrange_reached"),
                      g(r, "tau_euler_cov"), g(r, "tau_lagrange_cov")] for r in curve_rows]))
        w("")
    w(f"![traction curves]({'figures/' + figs['traction_curves']})\n")
    w(f"![traction maps]({'figures/' + figs['traction_maps']})\n")
    w("**Verdict:** " + _verdict_d(_main_q(slow, small)) + "\n")
    return L


def _section_e(a0, figs):
    """(e) q and the interaction normal stress at three A0 values."""
    L = []
    w = L.append
    w("## (e) A0 does not affect the transition (SI A0)\n")
    w("**Paper:** at v0 = 0.2 the q = 3.813 boundary in the (A0, P0) plane does not depend on "
      "A0, because A0 only offsets the pressure by 2 K_A A0 (SI).\n")
    w("At fixed box (mean area Ā = 1, as every sweep runs), Σ A_i = N is conserved, so "
      "Σ (A_i − A0)² = Σ (A_i − 1)² + const: forces and dynamics are exactly independent of A0 "
      "and only the pressure, hence σ_n^int, shifts by −2 K_A ΔA0. Each A0 has its own seeds "
      "(the A0 = 1 runs are the main grid's v0 = 0.2 points), so q differs between A0 values "
      "by sample-to-sample scatter only; the table gives seed means ± standard errors. The "
      "exact statement, forces and trajectories independent of A0 at fixed box for the same "
      "seed, is a unit test (`tests/test_spv_physics.py`).\n")
    if not a0.empty:
        w(_a0_table(a0))
        w(f"\n![a0]({'figures/' + figs['a0']})\n")
    w("**Verdict:** " + _verdict_e(a0) + "\n")
    return L


def _a0_table(a0):
    """Seed means ± standard errors of q and σ_n^int per p0, one column per A0."""
    a0s = sorted(a0.a0.unique())
    means = {a: _seed_mean(a0[a0.a0 == a]).set_index("p0") for a in a0s}

    def cell(a, p0, col, fmt):
        m = means[a]
        if p0 not in m.index:
            return ""
        return f"{_fmt(m.loc[p0, col], fmt)} ± {_fmt(m.loc[p0, col + '_se'], '.2g')}"

    return _md_table(["p0"] + [f"q, A0={a:g}" for a in a0s]
                     + [f"σ_n^int, A0={a:g}" for a in a0s],
                     [[f"{p0:g}"] + [cell(a, p0, "q", ".4f") for a in a0s]
                      + [cell(a, p0, "sigma_n_int", ".4g") for a in a0s]
                      for p0 in sorted(a0.p0.unique())])


def _section_files(figs, keep_csv):
    """The figures, the table and the cache the report refers to."""
    return ["## Files\n",
            f"- figures: {', '.join('`figures/' + f + '`' for f in figs.values())}",
            "- table: " + ("`docs/validation/rheology_sweep.csv` (every sweep row; column "
                           "`table`: main, dr0.1, a0, long; `seed` is the sweep seed)"
                           if keep_csv else "not kept (> 200 KB); see the cache"),
            "- cache (resumable sweep tables, series): `synthetic/.cache/rheology/` (not in git)"]


def _summary(text):
    """The summary table of the report ``text``: each section's verdict, read off its text."""
    verdicts = {m.group(1): m.group(2) for m in re.finditer(
        r"^## \((\w)\)[^\n]*\n(?:(?!^## ).*\n)*?\*\*Verdict[^*]*\*\*.*?\*\*([^*]+)\*\*",
        text, re.M)}
    names = {"a": "(a) q = 3.813 boundary = D_eff boundary",
             "b": "(b) normal-stress signs (D_r = 1)",
             "c": "(c) C_ss frozen / tau_m, eta_eff diverge",
             "d": "(d) traction correlations, clearer Lagrangian",
             "e": "(e) A0 does not move the transition"}
    summary = ["## Summary\n", _md_table(["claim", "verdict"],
                                         [[n, verdicts.get(k, "–")] for k, n in names.items()])]
    m01 = re.search(r"\*\*Verdict \(D_r = 0\.1\):\*\*.*?\*\*([^*]+)\*\*", text)
    if m01:
        summary[1] += f"\n| (b') normal-stress signs at the paper's D_r = 0.1 | {m01.group(1)} |"
    summary.append("\nSee each section for the numbers and caveats.\n")
    return summary


# ---- verdicts: computed from the numbers, with the criterion stated ---------------------------
def _verdict_a(small, slow, rows, agree):
    n_q = sum(r[1] != "–" for r in rows)
    small = small.merge(slow[["v0", "p0", "tau_m_reached", "d_eff"]], on=["v0", "p0"],
                        how="left", suffixes=("_short", ""))
    small["tau_m_reached"] = small["tau_m_reached"].fillna(small["tau_m_reached_short"])
    arrested = small[~small.tau_m_reached.astype(bool)]
    flowing = small[small.tau_m_reached.astype(bool)]
    txt = f"q = 3.813 is crossed inside the p0 range at {n_q}/{len(rows)} speeds. "
    if len(arrested) and len(flowing):
        txt += (f"At the {len(arrested)} arrested points (tau_m not reached) q = "
                f"{arrested.q.min():.3f}–{arrested.q.max():.3f} and D_eff = "
                f"{arrested.d_eff.min():.2g}–{arrested.d_eff.max():.2g}; at the "
                f"{len(flowing)} flowing points q = {flowing.q.min():.3f}–{flowing.q.max():.3f}, "
                f"D_eff = {flowing.d_eff.min():.2g}–{flowing.d_eff.max():.2g}. ")
    solid = small[small.q < Q_STAR]
    if len(solid):
        txt += (f"Below q = 3.813 ({len(solid)} points) D_eff ≤ {solid.d_eff.max():.2g} "
                f"(median {solid.d_eff.median():.2g}); ")
    liquid = small[small.q > Q_STAR + 0.02]
    if len(liquid):
        txt += (f"above q = 3.833 ({len(liquid)} points) D_eff ≥ {liquid.d_eff.min():.2g} "
                f"(median {liquid.d_eff.median():.2g}). ")
    spacing = np.diff(sorted(small.p0.unique())).min() if small.p0.nunique() > 1 else np.nan
    if agree:
        d = [abs(a - b) for _, a, b in agree]
        txt += (f"Where both are crossed ({len(agree)} speeds), the last crossing of "
                f"D_eff = 1e-3 lies within {max(d):.2f} in p0 of the last crossing of q = 3.813 "
                f"(median {np.median(d):.2f}; finest grid spacing {spacing:.2f}). ")
    # point by point: does "q < 3.813" say the same as "D_eff below a threshold"? Balanced:
    # the mean of the two recalls, so a threshold never crossed scores 0.5, not the share of
    # liquid points
    ok = small.d_eff.notna()
    q_solid = small.q[ok] < Q_STAR
    match = {}
    for level in (1e-3, 1e-2):
        d_solid = small.d_eff[ok] < level
        if not q_solid.any() or q_solid.all():
            match[level] = np.nan  # one class only: no boundary to compare
            continue
        recall_s = (q_solid & d_solid).sum() / int(q_solid.sum())
        recall_l = (~q_solid & ~d_solid).sum() / int((~q_solid).sum())
        match[level] = float((recall_s + recall_l) / 2)
    if not np.isfinite(list(match.values())).any():
        return txt + "q does not cross 3.813 on the grid: no boundary to compare. **–**"
    best = max(match, key=lambda k: -1.0 if np.isnan(match[k]) else match[k])
    txt += ("Point by point, the balanced agreement (mean of the fractions of q-solid points "
            "that D_eff calls solid and of q-liquid points it calls liquid) of q < 3.813 with "
            f"D_eff < 1e-3 is {match[1e-3]:.1%}, with D_eff < 1e-2 {match[1e-2]:.1%}. "
            "Criterion: Agrees at ≥ 90 % for either threshold, Partly at ≥ 70 %. ")
    straddle = len(arrested) and arrested.q.min() < Q_STAR < arrested.q.max()
    if match[best] >= 0.9:
        txt += ("**Agrees**: the structural (q) and dynamical (D_eff) boundaries coincide "
                "within the grid.")
    elif match[best] >= 0.7:
        txt += ("**Partly**: the two criteria agree on most points"
                + (f", but the arrested points have q = {arrested.q.min():.3f}–"
                   f"{arrested.q.max():.3f}, on both sides of 3.813, so the q line does not "
                   "separate them from the flowing ones" if straddle else "")
                + "; q* is a finite-activity crossover, not a sharp line.")
    else:
        txt += ("**Not reproduced** at this record length: q and D_eff classify the points "
                "differently.")
    if len(arrested):
        below = int((arrested.q < Q_STAR).sum())
        near = int((np.abs(arrested.q - Q_STAR) < 2 * arrested.q_se).sum())
        txt += (f" Of the {len(arrested)} arrested points, {below} have q < 3.813 and "
                f"{len(arrested) - below} q > 3.813 ({near} within 2 standard errors of it): "
                "q does not drop below 3.813 across the arrested region; their D_eff has median "
                f"{arrested.d_eff.median():.2g}, below 1e-3 at "
                f"{int((arrested.d_eff < 1e-3).sum())} of them.")
    return txt


def _verdict_b(small):
    si, ss, st = small.sigma_n_int, small.sigma_n_swim, small.sigma_n_total
    arrested = ~small.tau_m_reached.astype(bool)
    parts = [f"interaction σ_n > 0 at {int((si > 0).sum())}/{len(si)} points "
             + (f"(mean {si[arrested].mean():.3g} where tau_m is n.r. vs "
                f"{si[~arrested].mean():.3g} where it is reached)" if arrested.any()
                and (~arrested).any() else ""),
             f"swim σ_n < 0 at {int((ss < 0).sum())}/{int(ss.notna().sum())} points, "
             + (f"|mean| {ss[arrested].abs().mean():.2g} (arrested) vs "
                f"{ss[~arrested].abs().mean():.2g} (flowing), " if arrested.any()
                and (~arrested).any() else "")
             + f"largest {ss.min():.3g} at v0 = {small.v0[ss.idxmin()]:g}"]
    se = small.sigma_n_total_se  # every table here comes from _seed_mean
    neg = small[st + 2 * se < 0]
    if len(neg):
        parts.append("total σ_n < 0 (extensile) by more than 2 standard errors at " + ", ".join(
            f"(v0={a:g}, p0={b:g}: {c:.2g})" for a, b, c in
            zip(neg.v0, neg.p0, neg.sigma_n_total, strict=True)))
    else:
        parts.append(f"total σ_n never below 0 by more than 2 standard errors (smallest "
                     f"{st.min():.3g} at v0 = {small.v0[st.idxmin()]:g}, p0 = "
                     f"{small.p0[st.idxmin()]:g})")
    si_se = small.sigma_n_int_se
    ok_int = bool((si + 2 * si_se > 0).all())
    ok_swim = bool((ss.dropna() < 0).all())
    small_in_solid = (not arrested.any() or not (~arrested).any()
                      or ss[arrested].abs().mean() < ss[~arrested].abs().mean())
    deep = neg[neg.q >= 3.85]
    txt = ("; ".join(parts) + ". Criterion: signs beyond 2 standard errors; 'deep in the "
           "liquid' = q ≥ 3.85. ")
    if ok_int and ok_swim and small_in_solid and len(neg) and len(deep) == len(neg):
        txt += ("**Agrees**: interaction contractile, swim extensile and small in the solid, "
                "total extensile only deep in the liquid.")
    elif ok_int and ok_swim and small_in_solid:
        txt += ("**Partly**: interaction contractile and swim extensile, smaller in the solid, "
                "as in the paper; " + ("but the total does not turn extensile in this range."
                                       if not len(neg) else
                                       "but the total turns extensile also at q < 3.85."))
    else:
        txt += "**Not reproduced** (see the signs above)."
    return txt


def _verdict_c(small, curve_rows):
    arrested = small[~small.tau_m_reached.astype(bool)]
    if len(arrested) > 8:
        per_row = arrested.groupby("v0").size()
        txt = (f"tau_m not reached within T/2 at {len(arrested)}/{len(small)} points (per v0 "
               "row: "
               + ", ".join(f"{v:g}: {n}" for v, n in per_row.items())
               + f"), q there {arrested.q.min():.3f}–{arrested.q.max():.3f}. ")
    elif len(arrested):
        txt = ("tau_m not reached within T/2 at " + ", ".join(
            f"(v0={a:g}, p0={b:g})" for a, b in zip(arrested.v0, arrested.p0, strict=True))
            + f" — q there {arrested.q.min():.3f}–{arrested.q.max():.3f}. ")
    else:
        txt = "tau_m reached everywhere. "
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
                f"rises as p0 decreases (corr(p0, log eta) < −0.8) in {mono}/{rows} v0 rows "
                "with at least 3 reached points. ")
    solid_nr = int((~small[small.q < Q_STAR].tau_m_reached.astype(bool)).sum())
    n_solid = int((small.q < Q_STAR).sum())
    liquid = small[small.q > Q_STAR + 0.02]
    liquid_r = int(liquid.tau_m_reached.astype(bool).sum())
    txt += (f"Below q = 3.813 (q: seed mean at the main record), tau_m is n.r. at "
            f"{solid_nr}/{n_solid} points; above q = 3.833 "
            f"it is reached at {liquid_r}/{len(liquid)}. ")
    if curve_rows:
        txt += (f"C_ss curves at p0 = {CURVE_P0:g}: " + ", ".join(
            f"v0={r['v0']:g}: " + (f"tau_m={r['tau_m']:.3g}" if r['tau_m_reached'] else "n.r.")
            for r in curve_rows) + ". ")
    good = (n_solid == 0 or solid_nr / n_solid >= 0.7) and (not len(liquid)
                                                             or liquid_r / len(liquid) >= 0.9)
    txt += (("**Agrees qualitatively**" if good and mono >= rows / 2 else "**Partly**")
            + ": criterion — n.r. at ≥ 70 % of the points with q < 3.813, reached at ≥ 90 % "
            "with q > 3.833, and eta_eff rising toward the solid in at least half the rows. "
            "'Diverged' here means 'not within this record' (see the record-length check).")
    return txt


def _long_check(main, long):
    short = main[main.seed == 0]
    rows = []

    def tau(r, col):
        return _fmt(r[col]) if bool(r[f"{col}_reached"]) else "n.r."

    for _, lr in long.sort_values(["v0", "p0"]).iterrows():
        sr = short[(short.v0 == lr.v0) & (short.p0 == lr.p0)]
        if sr.empty:
            continue
        sr = sr.iloc[0]
        if all(bool(sr[f"{c}_reached"]) == bool(lr[f"{c}_reached"])
               for c in ("tau_m", "tau_traction_lagrange", "tau_traction_euler")):
            continue
        rows.append([f"{lr.v0:g}", f"{lr.p0:g}", f"{sr.q:.4f} / {lr.q:.4f}",
                     f"{_fmt(sr.d_eff, '.2g')} / {_fmt(lr.d_eff, '.2g')}",
                     f"{tau(sr, 'tau_m')} / {tau(lr, 'tau_m')}",
                     f"{tau(sr, 'tau_traction_lagrange')} / {tau(lr, 'tau_traction_lagrange')}",
                     f"{tau(sr, 'tau_traction_euler')} / {tau(lr, 'tau_traction_euler')}"])
    return rows


def _verdict_long(main, long):
    short = main[main.seed == 0].set_index(["v0", "p0"])
    lg = long.set_index(["v0", "p0"])
    both = short.index.intersection(lg.index)
    s_nr = ~short.loc[both, "tau_m_reached"].astype(bool)
    l_nr = ~lg.loc[both, "tau_m_reached"].astype(bool)
    became = int((s_nr & ~l_nr).sum())
    lost = int((~s_nr & l_nr).sum())
    ok = both[(~s_nr & ~l_nr).values]
    ratio = (lg.loc[ok, "tau_m"] / short.loc[ok, "tau_m"]).median() if len(ok) else np.nan
    dq = (lg.loc[both, "q"] - short.loc[both, "q"]).abs().max()
    T = MAIN["n_steps"] * MAIN["dt"]
    T_long = LONG["n_steps"] * MAIN["dt"]
    return (f"of {len(both)} points, tau_m is n.r. at {int(s_nr.sum())} with T = {T:g} and at "
            f"{int(l_nr.sum())} with T = {T_long:g}; {became} n.r. points become reached with "
            f"the longer record and {lost} reached points become n.r.; where both reach, the "
            f"median ratio tau_m({T_long:g}) / tau_m({T:g}) = {_fmt(ratio, '.2g')}; q changes by "
            f"at most {dq:.2g}. The 1 % level lies near the statistical noise of C/C(0) for a "
            "record of a few hundred correlation times (≈ sqrt(2 tau_c / T)), so a reached "
            "tau_m can be the first noise dip below 1 %; values that grow with T mean exactly "
            "that.")


def _verdict_d(small):
    out = []
    solid = small.q < Q_STAR
    nr, corr = {}, {}
    for frame in ("euler", "lagrange"):
        col = f"tau_traction_{frame}"
        ok = small[f"{col}_reached"].astype(bool)
        reached = small[ok]
        r = np.corrcoef(reached.q, np.log(reached[col]))[0, 1] if len(reached) > 3 else np.nan
        corr[frame] = r
        nr[frame] = int((~ok & solid).sum())
        out.append(f"{frame}: reached at {int(ok.sum())}/{len(small)} points, n.r. at "
                   f"{nr[frame]}/{int(solid.sum())} points with q < 3.813; median tau where "
                   f"reached {reached[col].median():.3g}; corr(q, log tau) over reached points "
                   f"= {r:.2f}")
    txt = "; ".join(out) + ". "
    # which frame decorrelates more slowly, point by point, near and in the solid
    near = small[small.q < 3.85]
    e_ok = near.tau_traction_euler_reached.astype(bool)
    l_ok = near.tau_traction_lagrange_reached.astype(bool)
    both = e_ok & l_ok
    l_slower = int((~l_ok & e_ok).sum() + (both & (near.tau_traction_lagrange
                                                   > near.tau_traction_euler)).sum())
    e_slower = int((~e_ok & l_ok).sum() + (both & (near.tau_traction_euler
                                                   > near.tau_traction_lagrange)).sum())
    txt += (f"Of the {len(near)} points with q < 3.85, the Lagrangian correlation is the slower "
            f"one (n.r. where the Eulerian is reached, or a longer time) at {l_slower}, the "
            f"Eulerian at {e_slower}. Criterion: slowing = corr(q, log tau) < −0.5 in both "
            "frames; Agrees if, in addition, the Lagrangian frame is the slower one at twice as "
            "many points or more. ")
    slows = all(np.isfinite(c) and c < -0.5 for c in corr.values())
    if l_slower >= 2 * max(e_slower, 1) and slows:
        txt += ("**Agrees**: the traction correlation slows toward the solid in both frames, "
                "more clearly in the Lagrangian one: cells crossing a fixed patch keep "
                "decorrelating the Eulerian traction.")
    elif slows:
        txt += ("**Partly**: the correlation slows toward the solid in both frames, but the "
                "Lagrangian frame is not clearly the slower one here.")
    else:
        txt += "**Not reproduced**: the traction correlation does not slow toward the solid."
    return txt


def _verdict_e(a0):
    from scipy import stats

    if a0.empty:
        return "not run."
    means = _seed_mean(a0, keys=("a0", "p0"))
    n_seeds = int(a0.groupby(["a0", "p0"]).size().min())
    ref = means[means.a0 == 1.0].set_index("p0")
    tests = []
    for _, r in means[means.a0 != 1.0].iterrows():
        if r.p0 in ref.index:
            t = abs(r.q - ref.loc[r.p0, "q"]) / np.hypot(r.q_se, ref.loc[r.p0, "q_se"])
            tests.append((float(t), r.a0, r.p0))
    df = max(2 * (n_seeds - 1), 1)  # two means of n seeds each
    worst = max(tests) if tests else None
    # two-sided p of the largest difference, Bonferroni-corrected for the comparisons made
    p_adj = min(1.0, len(tests) * 2 * stats.t.sf(worst[0], df)) if worst else np.nan
    shift = means.groupby("a0").sigma_n_int.mean()
    slope = (shift.iloc[-1] - shift.iloc[0]) / (shift.index[-1] - shift.index[0])
    crossing = {a: _crossing(g.sort_values("p0").p0, g.sort_values("p0").q, Q_STAR)
                for a, g in means.groupby("a0")}
    txt = ("p0 at q = 3.813 (seed means): " + "; ".join(
        f"A0={a:g}: {_fmt_list(c)}" for a, c in crossing.items()) + ". ")
    if worst:
        txt += (f"The largest difference of q from its A0 = 1 value is {worst[0]:.2g} standard "
                f"errors (A0 = {worst[1]:g}, p0 = {worst[2]:g}); with {n_seeds} seeds per mean "
                f"(t with {df} degrees of freedom) and {len(tests)} comparisons, the "
                f"Bonferroni-corrected p = {p_adj:.2g}. ")
    if tests:
        t_crit = float(stats.t.isf(0.05 / (2 * len(tests)), df))
        txt += (f"With {n_seeds} seeds the test is weak: it would accept differences up to "
                f"{t_crit:.2g} standard errors (and the larger of seed and block errors used "
                "here makes it more lenient still). ")
    txt += (f"σ_n^int changes with A0 at a rate {slope:.3g} per unit A0 (expected −2 K_A = −2 "
            "from the pressure offset: σ_n^int = (1/A_T) Σ 2 K_A A_i (A_i − A0) + ...). "
            "Criterion: no q differs from its A0 = 1 value at corrected p < 0.05. ")
    txt += ("**Agrees**: the transition does not move with A0; only the pressure shifts."
            if worst is None or p_adj >= 0.05 else
            "**Partly**: q differs significantly between A0 values at some p0.")
    return txt


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stage", choices=("all", "sim", "report"), default="all")
    ap.add_argument("--workers", type=int, default=default_workers(),
                    help="local processes (default: the cores, %(default)s)")
    args = ap.parse_args()
    if args.stage in ("all", "sim"):
        simulate(args.workers)
    if args.stage in ("all", "report"):
        report()


if __name__ == "__main__":
    main()
