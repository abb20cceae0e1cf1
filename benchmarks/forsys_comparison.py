"""Shape-only force inference side by side: tfminfer and ForSys on Surface Evolver foams.

For every dump in ``tests/data/evolver_foams/`` (exact tensions: edge
``density``; exact pressures: body ``lagrange_multiplier``) and any other dump
given with ``--evolver PATH``, runs

* **tfminfer**: :func:`tfminfer.io.read_surface_evolver` (one edge per
  junction-to-junction chain, a circular arc fitted to each chain) and
  :func:`tfminfer.shape_inference.infer_from_shape`;
* **ForSys** (PyPI ``forsys``, optional, never a dependency of tfminfer): the
  recipe of its static in-silico example, ``SurfaceEvolver(path)`` ->
  ``Frame(..., gt=True)`` -> ``ForSys(frames)`` -> ``build_force_matrix`` ->
  ``solve_stress(allow_negatives=False)`` -> ``build_pressure_matrix`` ->
  ``solve_pressure(method="lagrange_pressure")`` (``RECIPE`` below);

times both (wall clock, best of ``--repeats``) and compares each with the truth
on the interfaces both infer (ForSys's interior "big edges", matched to
tfminfer's edges by the Surface Evolver vertices of their chains): Pearson r of
the tensions, median relative error after the best common scale, Pearson r of
the pressure differences across interior edges, and the pressure scale (slope
of inferred against true pressure differences, divided by the tension scale:
1 when pressures come out in the units of the tensions).

``--diagnose`` adds ForSys variants that isolate the causes of its errors
(a documented solver option, and two patches applied to ForSys in this process
only) and counts of what its equations contain. ``--write-doc`` writes
``docs/validation/shape_vs_forsys.md`` and its figure.

ForSys 1.1.6 pins ``numpy<2`` and ``scikit-image<=0.21``: install it in an
environment of its own (``benchmarks/README.md``). Without it the script
reports tfminfer alone.

    python benchmarks/forsys_comparison.py [--evolver step_0.dmp] [--repeats 3]
        [--diagnose] [--write-doc]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import platform
import re
import sys
import tempfile
import time
import traceback
import warnings
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402

import tfminfer  # noqa: E402
from tfminfer.io import read_surface_evolver  # noqa: E402
from tfminfer.shape_inference import infer_from_shape  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
LOAD = [0.0, 0.0, 0.0]  # os.getloadavg() at the start of the run
FOAMS = ROOT / "tests" / "data" / "evolver_foams"
DOC = ROOT / "docs" / "validation" / "shape_vs_forsys.md"
FIGURE = ROOT / "docs" / "validation" / "figures" / "shape_vs_forsys.png"

RECIPE = """\
import forsys as fs
se = fs.surface_evolver.SurfaceEvolver(path)
frames = {0: fs.frames.Frame(0, se.vertices, se.edges, se.cells, gt=True)}
forsys = fs.ForSys(frames)
forsys.build_force_matrix(when=0)
forsys.solve_stress(when=0, allow_negatives=False)
forsys.build_pressure_matrix(when=0)
forsys.solve_pressure(when=0, method="lagrange_pressure")
# tensions: frames[0].big_edges[i].tension for the big edges in frames[0].internal_big_edges
# pressures: frames[0].cells[face_id].pressure"""

# --diagnose: ForSys variants, each a (label, solve_stress options, patch name).
VARIANTS = [
    ("solver `method=\"lsq_linear\"`", {"method": "lsq_linear"}, None),
    ("coordinates not rounded", {}, "unrounded"),
    ("chord tangent on 2-vertex edges", {}, "chord"),
    ("both patches", {}, "both"),
]


# --------------------------------------------------------------------------------------
# Metrics
# --------------------------------------------------------------------------------------


def pearson(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.std(a[ok]) == 0 or np.std(b[ok]) == 0:
        return np.nan  # e.g. h = 0: every true tension is 1
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


def best_scale(found, truth):
    """The s minimising |found - s truth| (least squares, through 0)."""
    ok = np.isfinite(found) & np.isfinite(truth)
    return float(np.sum(found[ok] * truth[ok]) / np.sum(truth[ok] ** 2))


def scaled_error(found, truth):
    """Median |found / (s truth) - 1| after the best common scale s."""
    ok = np.isfinite(found) & np.isfinite(truth)
    s = best_scale(found, truth)
    return float(np.median(np.abs(found[ok] / (s * truth[ok]) - 1)))


def metrics(t_found, t_true, dp_found, dp_true):
    s = best_scale(t_found, t_true)
    return {"n_edges": int(np.isfinite(t_found).sum()),
            "r_tension": pearson(t_found, t_true),
            "err_tension": scaled_error(t_found, t_true),
            "tension_scale": s,
            "r_dp": pearson(dp_found, dp_true),
            "pressure_scale": best_scale(dp_found, dp_true) / s}


def _best_of(repeats, fn):
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


# --------------------------------------------------------------------------------------
# tfminfer
# --------------------------------------------------------------------------------------


def _edge_lines(lines):
    """``(line number, fields)`` of every record of a dump's edges section, in order."""
    inside = False
    for k, line in enumerate(lines):
        line = line.split("//")[0]
        if re.match(r"\s*edges\b", line, re.I):
            inside = True
            continue
        if inside and re.match(r"\s*(faces|facets|bodies|read)\b", line, re.I):
            return
        fields = line.split()
        if inside and fields and fields[0].isdigit():
            yield k, fields


def _edge_records(path):
    """The fields of every record of the dump's edges section, in order."""
    for _, fields in _edge_lines(Path(path).read_text().splitlines()):
        yield fields


def _evolver_edges(path):
    """Surface Evolver edge id -> (v1, v2), from the dump's edges section."""
    return {int(f[0]): (int(f[1]), int(f[2])) for f in _edge_records(path) if len(f) >= 3}


def run_tfminfer(path, repeats):
    # ForSys sets np.seterr(all="raise") process-wide; tfminfer runs with numpy's defaults.
    with np.errstate(divide="warn", over="warn", under="ignore", invalid="warn"):
        t_read, tissue = _best_of(repeats, lambda: read_surface_evolver(path))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t_infer, result = _best_of(repeats, lambda: infer_from_shape(tissue.network))
    ends = _evolver_edges(path)
    offsets = tissue.edge_piece_offsets
    chains = [frozenset(v for p in tissue.edge_pieces[offsets[e]:offsets[e + 1]]
                        for v in ends[abs(int(p))])
              for e in range(tissue.network.n_edges)]
    return {"tissue": tissue, "result": result, "chains": chains,
            "read_s": t_read, "infer_s": t_infer}


# --------------------------------------------------------------------------------------
# ForSys
# --------------------------------------------------------------------------------------


def forsys_version():
    try:
        from importlib.metadata import version
        return version("forsys")
    except Exception:  # noqa: BLE001 - not installed
        return None


@contextlib.contextmanager
def forsys_patch(name):
    """Diagnostic changes to ForSys, undone on exit.

    ``unrounded``: its reader keeps the dump's coordinates (it rounds them to
    3 decimals). ``chord``: a big edge of two vertices (one piece) gets the
    chord as its tangent (ForSys fits a circle through its two points, which
    does not determine one). ``both``: both.
    """
    import forsys.edge as fedge
    import forsys.surface_evolver as fse

    original = fedge.BigEdge.get_versor_from_vertex

    def chord_versor(self, vid, method="edge", cell=None, fit_method="dlite"):
        if len(self.vertices) == 2:
            a = self.get_vertex_object_by_id(vid)
            b = next(v for v in self.vertices if v.id != vid)
            d = np.array([b.x - a.x, b.y - a.y], dtype=float)
            return d / np.linalg.norm(d)
        return original(self, vid, method, cell, fit_method)

    try:
        if name in ("unrounded", "both"):
            fse.round = lambda x, digits=None: x  # the module's name lookup finds this first
        if name in ("chord", "both"):
            fedge.BigEdge.get_versor_from_vertex = chord_versor
        yield
    finally:
        fse.__dict__.pop("round", None)
        fedge.BigEdge.get_versor_from_vertex = original


def _forsys_once(path, stress_options):
    import forsys as fs

    out = io.StringIO()
    with contextlib.redirect_stdout(out), warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        t0 = time.perf_counter()
        se = fs.surface_evolver.SurfaceEvolver(str(path))
        frames = {0: fs.frames.Frame(0, se.vertices, se.edges, se.cells, gt=True)}
        solver = fs.ForSys(frames)
        t1 = time.perf_counter()
        solver.build_force_matrix(when=0)
        solver.solve_stress(when=0, allow_negatives=False, **stress_options)
        solver.build_pressure_matrix(when=0)
        solver.solve_pressure(when=0, method="lagrange_pressure")
        t2 = time.perf_counter()
    notes = {str(w.message) for w in caught} | {s for s in out.getvalue().splitlines()
                                               if s.strip()}
    return t1 - t0, t2 - t1, solver, sorted(notes)


def run_forsys(path, repeats, stress_options=None, patch=None):
    """ForSys on one dump: timings, tensions by chain, pressures by face, or the error."""
    saved = np.geterr()
    try:
        with forsys_patch(patch) if patch else contextlib.nullcontext():
            best_read, best_infer = np.inf, np.inf
            for _ in range(repeats):
                t_read, t_infer, solver, notes = _forsys_once(path, stress_options or {})
                best_read, best_infer = min(best_read, t_read), min(best_infer, t_infer)
    except Exception as err:  # noqa: BLE001 - reported, not hidden
        tb = traceback.extract_tb(err.__traceback__)[-1]
        where = f"{Path(tb.filename).name}:{tb.lineno}, in {tb.name}: {tb.line}"
        return {"error": f"{type(err).__name__}: {err}", "where": where}
    finally:
        np.seterr(**saved)  # ForSys sets np.seterr(all="raise") process-wide
    frame, fm = solver.frames[0], solver.force_matrices[0]
    internal = {id(b) for b in frame.internal_big_edges}
    tension = {frozenset(b.get_vertices_ids()): float(np.asarray(b.tension, float).ravel()[0])
               for b in frame.big_edges.values() if id(b) in internal}
    pressure = {int(cid): float(np.asarray(c.pressure, float).ravel()[0])
                for cid, c in frame.cells.items()}
    rows_at_outline = sum(
        any(frame.big_edges[b].external for b in frame.vertices[v].own_big_edges)
        for v in fm.map_vid_to_row)
    angles = []
    with forsys_patch(patch) if patch else contextlib.nullcontext():
        for b in frame.internal_big_edges:
            if len(b.vertices) == 2:
                a, c = b.vertices
                chord = np.array([c.x - a.x, c.y - a.y], dtype=float)
                cos = b.get_versor_from_vertex(a.id) @ chord / np.linalg.norm(chord)
                angles.append(float(np.degrees(np.arccos(np.clip(cos, -1, 1)))))
    structure = {
        "equations": int(fm.matrix.shape[0]), "unknowns": int(fm.matrix.shape[1]),
        "two_vertex_edges": len(angles), "two_vertex_angles": angles,
        "junctions_at_outline": int(rows_at_outline),
        "zero_tensions": int(sum(t <= 1e-12 for t in tension.values())),
    }
    return {"read_s": best_read, "infer_s": best_infer, "tension": tension,
            "pressure": pressure, "notes": notes, "structure": structure}


def with_default_density(path, folder):
    """A copy of the dump with ``density 1`` (Surface Evolver's default) on every edge
    that has none, and how many; (None, 0) when every edge has one."""
    lines, patched = Path(path).read_text().splitlines(), 0
    for k, fields in list(_edge_lines(lines)):
        if len(fields) >= 3 and "density" not in fields:
            lines[k] = " ".join(fields[:3] + ["density", "1"] + fields[3:])
            patched += 1
    if not patched:
        return None, 0
    copy = Path(folder) / Path(path).name
    copy.write_text("\n".join(lines) + "\n")
    return copy, patched


# --------------------------------------------------------------------------------------
# Comparison
# --------------------------------------------------------------------------------------


def _mixed_density_chains(path, tissue):
    """(chains whose pieces differ in density, how many of them lie on the outline)."""
    density = {}
    for fields in _edge_records(path):
        words = [w.lower() for w in fields]
        k = next((i for i, w in enumerate(words) if w in ("density", "tension")), None)
        density[int(fields[0])] = float(fields[k + 1]) if k is not None else 1.0
    net, offsets = tissue.network, tissue.edge_piece_offsets
    outline = (net.edge_cells < 0).any(axis=1)
    mixed = [e for e in range(net.n_edges)
             if np.ptp([density[abs(int(p))]
                        for p in tissue.edge_pieces[offsets[e]:offsets[e + 1]]]) > 1e-9]
    return len(mixed), int(outline[mixed].sum()) if mixed else 0


class Truth:
    """The dump's truth on tfminfer's edges, and the matching of ForSys's edges to them."""

    def __init__(self, tf):
        tissue = tf["tissue"]
        net = tissue.network
        self.tension = tissue.edge_tension
        inner = (net.edge_cells >= 0).all(axis=1)
        self.ec = net.edge_cells[inner]
        self.length = tissue.arc_length[inner]
        self.dp = self.differences(tissue.pressure)
        self.face = net.cell_ids
        self.index = {c: e for e, c in enumerate(tf["chains"])}

    def differences(self, pressure):
        return pressure[self.ec[:, 0]] - pressure[self.ec[:, 1]]

    def forsys(self, run):
        """Metrics of a ForSys run on the matched edges, and the arrays behind them."""
        matched = [(self.index[c], t) for c, t in run["tension"].items() if c in self.index]
        e = np.array([m[0] for m in matched], dtype=np.int64)
        t = np.array([m[1] for m in matched])
        p = np.array([run["pressure"].get(int(f), np.nan) for f in self.face])
        dp = self.differences(p)
        m = metrics(t, self.tension[e], dp, self.dp)
        m["unmatched"] = len(run["tension"]) - len(matched)
        return m, e, t, dp


def compare(path, repeats, use_forsys, diagnose):
    tf = run_tfminfer(path, repeats)
    truth = Truth(tf)
    res = tf["result"]
    dp_tf = truth.differences(res.pressure)
    net = tf["tissue"].network
    mixed = _mixed_density_chains(path, tf["tissue"])
    first = Path(path).read_text().lstrip().splitlines()[0]
    row = {"name": Path(path).name, "cells": net.n_cells, "edges": net.n_edges,
           "in_repository": Path(path).resolve().is_relative_to(ROOT),
           "header": first.lstrip("/ ").strip() if first.startswith("//") else "",
           "mean_length": float(truth.length.mean()), "mixed_chains": mixed,
           "tf_read_s": tf["read_s"], "tf_infer_s": tf["infer_s"],
           "tf_all": metrics(res.edge_tension, truth.tension, dp_tf, truth.dp),
           "forsys_file": "as is", "common": None, "variants": {}}
    if not use_forsys:
        row["forsys"] = {"error": "ForSys is not installed"}
        return row, None
    with tempfile.TemporaryDirectory() as tmp:
        used = path
        fs_run = run_forsys(path, repeats)
        if "error" in fs_run:
            row["forsys_error"] = fs_run
            copy, n = with_default_density(path, tmp)
            if copy is not None:
                used, fs_run = copy, run_forsys(copy, repeats)
                row["forsys_file"] = f"density 1 written on {n} edges"
        row["forsys"] = fs_run
        if "error" in fs_run:
            return row, None
        fs_metrics, e, t_fs, dp_fs = truth.forsys(fs_run)
        if diagnose:
            for label, options, patch in VARIANTS:
                run = run_forsys(used, 1, options, patch)
                row["variants"][label] = (run if "error" in run else
                                          {**truth.forsys(run)[0], **run["structure"]})
    row["common"] = {"tfminfer": metrics(res.edge_tension[e], truth.tension[e], dp_tf, truth.dp),
                     "forsys": fs_metrics}
    scatter = {"truth_t": truth.tension[e], "tf_t": res.edge_tension[e], "fs_t": t_fs,
               "dp_true": truth.dp, "dp_tf": dp_tf, "dp_fs": dp_fs}
    return row, scatter


# --------------------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------------------


def _f(x, digits=3):
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def _cells(m):
    return (f"{_f(m['r_tension'], 4)} | {_f(100 * m['err_tension'], 2)} % | "
            f"{_f(m['r_dp'], 4)} | {_f(m['pressure_scale'], 3)}")


def table(rows):
    lines = ["| foam | cells | common edges | method | tension r | error | ΔP r | "
             "pressure scale | read s | infer s | total s |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        common, fs_run = row["common"], row["forsys"]
        tf = common["tfminfer"] if common else row["tf_all"]
        n = common["forsys"]["n_edges"] if common else "all"
        lines.append(f"| {row['name']} | {row['cells']} | {n} | tfminfer | {_cells(tf)} | "
                     f"{_f(row['tf_read_s'])} | {_f(row['tf_infer_s'])} | "
                     f"{_f(row['tf_read_s'] + row['tf_infer_s'])} |")
        if common:
            label = "ForSys" if row["forsys_file"] == "as is" else "ForSys ¹"
            lines.append(f"| | | | {label} | {_cells(common['forsys'])} | "
                         f"{_f(fs_run['read_s'])} | {_f(fs_run['infer_s'])} | "
                         f"{_f(fs_run['read_s'] + fs_run['infer_s'])} |")
        else:
            lines.append(f"| | | | ForSys | failed: `{fs_run['error']}` | | | | | | |")
    return lines


def diagnostics_tables(rows):
    rows = [r for r in rows if r["common"]]
    lines = ["| foam | equations × unknowns | 2-vertex edges (tangent off the chord) | "
             "junction rows touching the outline | zero tensions | mean L | "
             "pressure scale / mean L |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        s, m = r["forsys"]["structure"], r["common"]["forsys"]
        angles = ", ".join(f"{a:.0f}°" for a in s["two_vertex_angles"])
        lines.append(f"| {r['name']} | {s['equations']} × {s['unknowns']} | "
                     f"{s['two_vertex_edges']}{f' ({angles})' if angles else ''} | "
                     f"{s['junctions_at_outline']} | "
                     f"{s['zero_tensions']} | {_f(r['mean_length'])} | "
                     f"{_f(m['pressure_scale'] / r['mean_length'])} |")
    if not any(r["variants"] for r in rows):
        return lines
    labels = [v[0] for v in VARIANTS]
    lines += ["", "| foam | ForSys variant | tension r | error | ΔP r | pressure scale | "
              "zero tensions |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['name']} | recipe (as above) | {_cells(r['common']['forsys'])} | "
                     f"{r['forsys']['structure']['zero_tensions']} |")
        for label in labels:
            v = r["variants"].get(label)
            if v is None:
                continue
            if "error" in v:
                lines.append(f"| | {label} | failed: `{v['error']}` | | | | |")
            else:
                lines.append(f"| | {label} | {_cells(v)} | {v['zero_tensions']} |")
    return lines


def figure(scatters):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13.5, 4.4))
    for name, sc in scatters:
        t = sc["truth_t"]
        axes[0].scatter(t / t.mean(), sc["tf_t"] / best_scale(sc["tf_t"], t) / t.mean(), s=5,
                        label=name)
        axes[1].scatter(t / t.mean(), sc["fs_t"] / best_scale(sc["fs_t"], t) / t.mean(), s=5,
                        label=name)
        rms = float(np.sqrt(np.mean(sc["dp_true"] ** 2)))
        for method, colour in (("fs", "C3"), ("tf", "C0")):
            dp = sc[f"dp_{method}"]
            axes[2].scatter(sc["dp_true"] / rms, dp / best_scale(dp, sc["dp_true"]) / rms,
                            s=4, c=colour)
    for ax, title in zip(axes[:2], ("tfminfer", f"ForSys {forsys_version()}"), strict=True):
        ax.plot([0, 2.2], [0, 2.2], "k--", lw=0.8)
        ax.set(xlabel="true tension / mean", ylabel="inferred tension (best scale) / mean",
               title=f"{title}: common edges", xlim=(0, 2.2), ylim=(-0.1, 3.0))
    axes[0].legend(fontsize=6)
    axes[2].plot([-4, 4], [-4, 4], "k--", lw=0.8)
    axes[2].set(xlabel="true ΔP across interior edges / its RMS",
                ylabel="inferred ΔP (best scale) / RMS of true ΔP", xlim=(-4, 4), ylim=(-4, 4),
                title="ΔP (best scale): tfminfer blue, ForSys red")
    fig.tight_layout()
    FIGURE.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURE, dpi=110)
    plt.close(fig)


def versions():
    import scipy

    return (f"Python {platform.python_version()}, numpy {np.__version__}, scipy "
            f"{scipy.__version__}, tfminfer {tfminfer.__version__}, ForSys "
            f"{forsys_version() or 'not installed'}")


def _medians(rows):
    ok = [r for r in rows if r["common"]]
    lines = [f"Medians over the {len(ok)} files where both ran:", "",
             "| method | tension r | error | ΔP r | pressure scale | total s |",
             "|---|---|---|---|---|---|"]
    for method, label in (("tfminfer", "tfminfer"), ("forsys", "ForSys")):
        med = {k: float(np.nanmedian([r["common"][method][k] for r in ok]))
               for k in ("r_tension", "err_tension", "r_dp", "pressure_scale")}
        total = np.median([r["tf_read_s"] + r["tf_infer_s"] if method == "tfminfer" else
                           r["forsys"]["read_s"] + r["forsys"]["infer_s"] for r in ok])
        lines.append(f"| {label} | {_cells(med)} | {_f(total)} |")
    return lines


def write_doc(rows, scatters, repeats, argv):
    # Extra dumps are named by file only: the command is the same from any folder.
    command = "".join(f" {Path(a).name if a.endswith('.dmp') else a}" for a in argv)
    lines = [
        "# Shape-only inference: tfminfer and ForSys on Surface Evolver foams", "",
        f"Regenerated by `python benchmarks/forsys_comparison.py{command}` (with ForSys "
        "installed, see `benchmarks/README.md`).",
        f"Environment: {versions()}; 2-core machine, one process, wall clock, best of "
        f"{repeats}; 1-minute load average {LOAD[0]:.2f} when the run started ("
        f"{'another job was using a core' if LOAD[0] > 0.5 else 'otherwise idle'}).", "",
        "Both methods infer tensions from the shapes alone (force balance at the "
        "junctions along the interfaces' tangents, one tension per interface, a common "
        "scale left free) and pressures from Young–Laplace, here on the same Surface "
        "Evolver dumps: the nine foams of `tests/data/evolver_foams/` (exact tensions: "
        "edge `density`; exact pressures: body `lagrange_multiplier`; see "
        "`synthetic/evolver/README.md`) and the dumps given with `--evolver`. ForSys is "
        "an optional, validation-only package: tfminfer neither depends on it nor "
        "imports it, and its tests do not use it.", "",
        "## What is compared", "",
        "- **tfminfer**: `read_surface_evolver(path)` (one edge per junction-to-junction "
        "chain, a circular arc fitted to each chain), then `infer_from_shape(network)`, "
        "defaults.",
        "- **ForSys**: the recipe of its static in-silico example notebook (the Surface "
        "Evolver recipe it documents; its own tests use the same calls), default options:",
        "", "```python", RECIPE, "```", "",
        "- **Edges**: ForSys infers the interior interfaces only (its *big edges* with "
        "cells on both sides). Each is matched to the tfminfer edge whose chain has the "
        "same Surface Evolver vertices; the metrics of both methods are on these common "
        "edges. tfminfer's numbers on all its edges (outline included) are in "
        "`docs/validation/shape_inference.md`.",
        "- **Tension r**: Pearson r of inferred and true tensions (n/a for the h = 0 "
        "foams, where every true tension is 1). **Error**: median |T / (s T_true) − 1| "
        "after the best common scale s (least squares).",
        "- **ΔP r**: Pearson r of the pressure differences across every interior edge "
        "(each method fixes the pressures up to its own constant). **Pressure scale**: "
        "slope (through 0) of inferred against true ΔP, divided by the tension scale s: "
        "1 when the pressures come out in the units of the tensions, as Young–Laplace "
        "asks.",
        "- **Timings**: read = parse the dump and build the mesh (tfminfer: with the arc "
        "fits; ForSys: `SurfaceEvolver`, `Frame`, `ForSys`); infer = tensions and "
        "pressures.", "",
        "## Results", ""]
    lines += table(rows) + [""]
    extra = [r for r in rows if not r["in_repository"]]
    if extra:
        lines += ["Not in the repository (given with `--evolver`): " + "; ".join(
            f"`{r['name']}`" + (f" (its header: `{r['header']}`)" if r["header"] else "")
            for r in extra) + ".", ""]
    if any(r["forsys_file"] != "as is" for r in rows):
        lines += ["¹ ForSys's reader fails on the file as it is (see below); the row is its "
                  "run on a temporary copy with `density 1` written on the edges that "
                  "carry no `density` (1 is Surface Evolver's default, and the true tension "
                  "of those edges).", ""]
    if any(r["common"] for r in rows):
        lines += _medians(rows) + ["", "![inferred against true](figures/shape_vs_forsys.png)",
                                   ""]
    lines += ["## ForSys failures and messages", ""]
    failed = False
    for r in rows:
        err = r.get("forsys_error") or (r["forsys"] if "error" in r["forsys"] else None)
        if err:
            failed = True
            fix = ("; it runs on the copy with `density 1` written out"
                   if r["common"] else "")
            lines.append(f"- `{r['name']}`: `{err['error']}` at `{err.get('where', '')}`"
                         f"{fix}.")
    if not failed:
        lines.append("None: ForSys ran on every file as it is.")
    notes = sorted({n for r in rows if "notes" in r["forsys"] for n in r["forsys"]["notes"]})
    if notes:
        lines += ["", "Messages ForSys printed or warned while solving:", ""]
        lines += [f"- `{n}`" for n in notes]
    lines.append("")
    if any(r["common"] for r in rows):
        diagnosed = any(r["variants"] for r in rows)
        lines += ["## Why ForSys's numbers differ", "", *ANALYSIS, "",
                  "First table: the recipe's run. ForSys's tension system (equations × "
                  "unknowns), its two-vertex big edges and how far their tangent is off "
                  "the chord, its junction rows that touch the outline, the tensions its "
                  "NNLS set to 0; the mean interior interface length L and ForSys's "
                  "pressure scale divided by it.", "",
                  *diagnostics_tables(rows), ""]
        if diagnosed:
            lines += [VARIANTS_TEXT, "", *READING]
        else:
            lines += ["Reading it:", ""]
        lines += [*analysis_notes(rows), ""]
    DOC.write_text("\n".join(lines).rstrip() + "\n")
    if scatters:
        figure(scatters)


# Read from ForSys 1.1.6's source (forsys/surface_evolver.py, fmatrix.py, pmatrix.py,
# edge.py, virtual_edges.py); the tables after it are measured.
ANALYSIS = [
    "What ForSys 1.1.6 does, from its source, where it matters here:",
    "",
    "1. **Reader**: `SurfaceEvolver.get_edges` takes an edge's tension from the 5th "
    "field when the 4th is `density`, and 1 otherwise, but it reads the 4th field "
    "first: an edge line with no attribute (`158  26  440`; Surface Evolver writes no "
    "`density` when it is 1) raises `IndexError`. `get_vertices` rounds every "
    "coordinate to 3 decimals (`round(float(x), 3)`): 1e-3 of a cell diameter in these "
    "foams, whose pieces are about 0.1 long.",
    "2. **Tangents**: the tangent of a big edge at a junction is that of a circle "
    "fitted to all its vertices (`dlite`: `scipy.optimize.leastsq` started at their "
    "centroid). For a big edge of two vertices (an interface of one piece) every "
    "centre on the bisector fits: the fit returns the midpoint, whose tangent is "
    "perpendicular to the chord, and the sign correction then flips its components to "
    "the chord's signs. The result is off the chord by the angles in the first table.",
    "3. **Tension equations**: rows only at vertices with three or more cells, columns "
    "only for interior big edges: the junctions on the colony's outline are left out, "
    "and a junction that has three or more cells and also touches the outline (a "
    "four-fold vertex there) keeps its rows without the outline tensions. "
    "`solve_stress` appends the row Σ T = n (mean 1) and a column of ones on every "
    "junction row (one more unknown, the same offset on every force component), tries "
    "`inv` of this non-square matrix, which fails ('Singular matrix'), and then solves "
    "it with `scipy.optimize.nnls` (T ≥ 0).",
    "4. **Pressure equations**: one row per interior big edge, `P_i − P_j = T × ∫κ ds` "
    "(`calculate_total_curvature(normalized=False)`, κ from `numpy.gradient` of the "
    "coordinates): the right-hand side is the Young–Laplace jump T κ times the "
    "interface's length L. The pressures then carry a length: their scale is about "
    "the typical interface length in the file's units.",
]

VARIANTS_TEXT = (
    "Second table: ForSys again with its documented alternative solver "
    "(`solve_stress(method=\"lsq_linear\")`: normal equations, the mean-one row as a "
    "Lagrange multiplier, bounds T ≥ 0), with its reader keeping the coordinates "
    "unrounded, with the chord as the tangent of two-vertex big edges, and with both "
    "patches. The patches are made to ForSys in this process only, to locate the "
    "causes; ForSys's results are the recipe's rows above.")

READING = [
    "Reading them:",
    "",
    "- **h = 0 and 0.2**: ForSys's tensions are within about 1 % (median). With the "
    "coordinates unrounded most come to 0.01–0.3 %: the reader's rounding is the main "
    "error there. `lsq_linear` instead of the default solve helps the two 130-cell "
    "foams (0.4–0.5 %) and `disc60_straight_h05.dmp`.",
    "- **h = 0.5**: the relaxation left interfaces of one piece and four-fold junctions "
    "(`synthetic/evolver/README.md`). At the ends of the two-vertex edges the true "
    "tensions violate ForSys's rows, and NNLS sets some tensions to 0. The chord "
    "tangent brings `disc60_straight_h05.dmp` to about r 0.89 and 1 % error; "
    "`square60_curved_h05.dmp` keeps "
    "a junction row at a four-fold vertex on the outline without its outline tensions; "
    "`disc13_curved_h05.dmp` has fewer equations than unknowns (its outline junctions "
    "are not used), so its tensions are not determined, whatever the tangents.",
    "- tfminfer balances every junction, outline included, with the outline tensions "
    "as unknowns, and takes every tangent from the arc fitted through the chain's "
    "ends; a one-piece chain gets its chord (`docs/shape_inference.md`).",
]


def _span(values, digits):
    values = [v for v in values if np.isfinite(v)]
    lo, hi = f"{min(values):.{digits}f}", f"{max(values):.{digits}f}"
    return lo if lo == hi else f"{lo}–{hi}"


def analysis_notes(rows):
    """Sentences built from the measurements."""
    ok = [r for r in rows if r["common"]]
    ratio = [r["common"]["forsys"]["pressure_scale"] / r["mean_length"] for r in ok]
    good = [r for r in ok if r["common"]["forsys"]["err_tension"] < 0.02] or ok
    lines = [f"- **Pressures**: ForSys's pressure scale is {min(ratio):.2f}–{max(ratio):.2f} "
             "times the mean interior interface length L on every file (first table), "
             f"whether L is {min(r['mean_length'] for r in ok):.2f} or "
             f"{max(r['mean_length'] for r in ok):.2f}: its pressures are in units of "
             "tension, not of tension per length, as its rows say (4 above). Where its "
             "tensions are within 2 %, its ΔP r is "
             f"{_span([r['common']['forsys']['r_dp'] for r in good], 3)}. tfminfer's "
             "jumps are T κ with κ the curvature of each fitted arc: pressure scale "
             f"{_span([r['common']['tfminfer']['pressure_scale'] for r in ok], 3)}, ΔP r "
             f"{_span([r['common']['tfminfer']['r_dp'] for r in ok], 3)}."]
    for r in ok:
        n, outline = r["mixed_chains"]
        if n:
            tf, fs = r["common"]["tfminfer"], r["common"]["forsys"]
            lines.append(
                f"- **`{r['name']}`**: {n} chains are made of pieces of different "
                f"densities ({outline} of them on the outline): the tension changes "
                "along the chain, and one tension per chain cannot balance both of its "
                "end junctions. tfminfer balances the outline junctions and takes in that "
                f"error (tension r {_f(tf['r_tension'], 4)}, error "
                f"{_f(100 * tf['err_tension'], 2)} % on the common edges); ForSys leaves "
                f"the outline junctions out (r {_f(fs['r_tension'], 4)}, error "
                f"{_f(100 * fs['err_tension'], 2)} %) and is the more accurate here.")
    return lines


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--evolver", type=Path, action="append", default=[],
                        help="another Surface Evolver dump to include (e.g. step_0.dmp)")
    parser.add_argument("--repeats", type=int, default=3, help="timing repeats (best of)")
    parser.add_argument("--diagnose", action="store_true",
                        help="also run ForSys variants that isolate the causes of its errors")
    parser.add_argument("--write-doc", action="store_true",
                        help=f"write {DOC.relative_to(ROOT)} and its figure")
    args = parser.parse_args(argv)
    dumps = sorted(FOAMS.glob("*.dmp")) + args.evolver
    LOAD[:] = os.getloadavg()
    use_forsys = forsys_version() is not None
    if not use_forsys:
        print("ForSys is not installed (pip install forsys==1.1.6 in an environment of its "
              "own, see benchmarks/README.md): tfminfer only", file=sys.stderr)
    print(versions())
    rows, scatters = [], []
    for path in dumps:
        row, scatter = compare(path, args.repeats, use_forsys, args.diagnose)
        rows.append(row)
        if scatter:
            scatters.append((row["name"], scatter))
        note = ""
        if "forsys_error" in row:
            note = f"; ForSys on the file as is: {row['forsys_error']['error']}"
        if row["common"]:
            note += f"; unmatched ForSys edges: {row['common']['forsys']['unmatched']}"
        print(f"{row['name']}: done{note}", flush=True)
    print()
    print("\n".join(table(rows)))
    if args.diagnose and use_forsys:
        print()
        print("\n".join(diagnostics_tables(rows)))
    if args.write_doc:
        write_doc(rows, scatters, args.repeats,
                  list(argv if argv is not None else sys.argv[1:]))
        print(f"\nwrote {DOC.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
