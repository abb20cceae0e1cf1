"""Shape-only force inference through images: tfminfer and ForSys on the same segmentations.

For every dump in ``tests/data/evolver_foams/`` (exact tensions) and any other
dump given with ``--evolver PATH``, with one seeded generator (2017, the seed
of ``synthetic/validate_shape_inference.py``, which draws the same images):

1. the foam is drawn as a membrane image at 20 px per cell diameter
   (``render_foam`` of ``synthetic/validate_shape_inference.py``) and segmented
   as its ``through_images`` does (``segment(detect_outside=True)``);
2. **tfminfer**: ``extract_network(fit_arcs=True, border="medium",
   subpixel=True, image=...)`` (junctions and arcs on the image's ridges) and
   ``infer_from_shape``, timed from the labels to the tensions;
3. **ForSys** (PyPI ``forsys``, optional, never a dependency of tfminfer): the
   same labels written in the input form of its image workflow, a skeleton
   TIFF of one-pixel membranes like its sample ``t_0.tif`` (``skeleton_image``),
   then the recipe of its static in-vivo example (``RECIPE`` below), timed
   from reading the TIFF to the pressures;
4. both tools' edges are matched to the true interfaces by the cells on their
   two sides (cells matched to the true ones by overlap, IoU >= 0.5); the
   metrics of both are on the interfaces both matched (ForSys infers interior
   interfaces only): Pearson r of the tensions, median relative error after the
   best common scale.

``--diagnose`` adds ForSys with the chord as the tangent of its two-vertex
edges (the diagnostic patch of ``benchmarks/forsys_comparison.py``, made in
this process only). ``--write-doc`` writes
``docs/validation/shape_vs_forsys_images.md`` and its figure.

ForSys 1.1.6 pins ``numpy<2`` and ``scikit-image<=0.21``: run this in an
environment of its own with tfminfer installed (``benchmarks/README.md``).
Without ForSys the script reports tfminfer alone.

    python benchmarks/forsys_images.py [--evolver step_0.dmp] [--repeats 3]
        [--diagnose] [--write-doc]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import platform
import sys
import tempfile
import time
import traceback
import warnings
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402
from scipy import ndimage as ndi  # noqa: E402
from skimage.morphology import thin  # noqa: E402
from skimage.segmentation import find_boundaries  # noqa: E402

import tfminfer  # noqa: E402
from tfminfer.extract import extract_network  # noqa: E402
from tfminfer.io import read_surface_evolver  # noqa: E402
from tfminfer.network import cell_areas, edge_tangents  # noqa: E402
from tfminfer.segment import segment  # noqa: E402
from tfminfer.shape_inference import infer_from_shape  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "synthetic"))
from forsys_comparison import (  # noqa: E402
    best_scale,
    forsys_patch,
    forsys_version,
    pearson,
    scaled_error,
)
from validate_shape_inference import (  # noqa: E402
    PX_PER_DIAMETER,
    RESOLUTION_FOAM,
    render_foam,
    true_cell_of,
    true_interfaces,
)

FOAMS = ROOT / "tests" / "data" / "evolver_foams"
DOC = ROOT / "docs" / "validation" / "shape_vs_forsys_images.md"
FIGURE = ROOT / "docs" / "validation" / "figures" / "shape_vs_forsys_images.png"
SEED = 2017
RESOLUTIONS = (20, 40, 80)  # px per cell diameter for RESOLUTION_FOAM
LOAD = [0.0, 0.0, 0.0]  # os.getloadavg() at the start of the run

RECIPE = """\
import forsys as fs
skeleton = fs.skeleton.Skeleton(tif_path, mirror_y=True)
vertices, edges, cells = skeleton.create_lattice()
vertices, edges, cells, _ = fs.virtual_edges.generate_mesh(vertices, edges, cells, ne=5)
frames = {0: fs.frames.Frame(0, vertices, edges, cells)}
forsys = fs.ForSys(frames)
forsys.build_force_matrix(when=0)
forsys.solve_stress(when=0, allow_negatives=False)
forsys.build_pressure_matrix(when=0)
forsys.solve_pressure(when=0, method="lagrange_pressure")
# tensions: big_edge.tension for the big edges in frames[0].internal_big_edges,
# their two cells: big_edge.own_cells"""


# --------------------------------------------------------------------------------------
# ForSys's input: a skeleton of one-pixel membranes
# --------------------------------------------------------------------------------------

# Neighbours of a pixel in the order of the bits of its neighbourhood code.
_RING = ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1))


def _simple_points():
    """Lookup over the 256 neighbourhoods: True where the centre pixel can go without
    changing the topology (one 8-connected group of line neighbours, one 4-connected
    group of background 4-neighbours)."""
    table = np.zeros(256, dtype=bool)
    for code in range(256):
        box = np.zeros((3, 3), dtype=bool)
        for k, (dy, dx) in enumerate(_RING):
            box[1 + dy, 1 + dx] = bool(code >> k & 1)
        _, n_lines = ndi.label(box, structure=np.ones((3, 3)))
        background = ~box
        background[1, 1] = False
        groups, _ = ndi.label(background)
        n_background = len({int(groups[1 + dy, 1 + dx]) for dy, dx in _RING[::2]} - {0})
        table[code] = n_lines == 1 and n_background == 1
    return table


_SIMPLE = _simple_points()


def _minimal_lines(lines):
    """Remove simple points one at a time until none is left: lines whose pixels have two
    8-neighbours and junction pixels three, as in ForSys's sample skeleton (its polygons
    are traced through these pixels, and a redundant corner pixel would make a spurious
    junction); spurs go too."""
    a = np.pad(lines.astype(bool), 1)
    changed = True
    while changed:
        changed = False
        for y, x in zip(*np.nonzero(a), strict=True):
            code = sum(int(a[y + dy, x + dx]) << k for k, (dy, dx) in enumerate(_RING))
            if _SIMPLE[code]:
                a[y, x] = False
                changed = True
    return a[1:-1, 1:-1]


def skeleton_image(labels, *, minimal=True):
    """ForSys's skeleton input drawn from a label image.

    Parameters
    ----------
    labels : (ny, nx) ndarray of int
        Confluent labels, 0 = medium.
    minimal : bool
        Remove the simple points ``thin`` leaves (``_minimal_lines``); False only to show
        what ForSys does without it.

    Returns
    -------
    (ny, nx, 3) ndarray of uint8
        255 on one-pixel, 8-connected membranes (the label boundaries thinned) and on a
        one-pixel frame (ForSys's reader drops the outermost rows and columns), 0
        elsewhere: the form of ForSys's sample ``t_0.tif``.
    """
    lines = thin(find_boundaries(labels, mode="thick"))
    if minimal:
        lines = _minimal_lines(lines)
    lines[[0, -1], :] = True
    lines[:, [0, -1]] = True
    return np.repeat((lines * np.uint8(255))[..., None], 3, axis=2)


def _write_tif(rgb, path):
    from PIL import Image  # ForSys's own image reader; installed with it

    Image.fromarray(rgb).save(path)


# --------------------------------------------------------------------------------------
# Matching to the truth
# --------------------------------------------------------------------------------------


def _key(cells, cell_of):
    """The true interface between two cells (``None`` = medium), or None."""
    mapped = [-1 if c is None else cell_of.get(c, -2) for c in cells]
    return None if -2 in mapped else frozenset(mapped)


def true_ends(path, tissue):
    """End positions and tangents of every true interface in the image's frame [length].

    The offset is the one ``render_foam`` draws the foam with (its pieces' lower corner
    less two mean cell diameters)."""
    pieces = read_surface_evolver(path, chords=False).network
    diameter = float(np.sqrt(4 * np.mean(cell_areas(pieces)) / np.pi))
    lo = pieces.vertices.min(axis=0) - 2 * diameter
    net = tissue.network
    ends, tangents = net.vertices[net.edges] - lo, edge_tangents(net)
    return {frozenset((int(a), int(b))): (ends[e], tangents[e])
            for e, (a, b) in enumerate(net.edge_cells)}


def tangent_errors(found, truth):
    """Angles [degrees] between the found and the true tangents at the ends of the
    interfaces in ``found`` (key -> ((2, 2) end positions, (2, 2) unit tangents)); each
    found end is paired with the nearer true end."""
    angles = []
    for key, (q, u) in found.items():
        p, t = truth[key]
        if np.abs(p - q[::-1]).sum() < np.abs(p - q).sum():
            u = u[::-1]
        angles += np.degrees(np.arccos(np.clip(np.sum(t * u, axis=1), -1, 1))).tolist()
    return np.array(angles)


def tfminfer_tensions(net, report_labels, truth_labels, tension):
    """Inferred tension by true interface, for the edges of both cells matched, and their
    end positions and tangents."""
    cell_of = true_cell_of(truth_labels, report_labels)
    out, ends, seen = {}, {}, set()
    positions, tangents = net.vertices[net.edges], edge_tangents(net)
    for e, ((a, b), t) in enumerate(zip(map(tuple, net.edge_cells), tension, strict=True)):
        key = _key([int(a) + 1 if a >= 0 else None, int(b) + 1 if b >= 0 else None], cell_of)
        if key is None or not np.isfinite(t):
            continue
        if key in seen:
            out.pop(key, None)  # two extracted edges between the same cells: ambiguous
        else:
            out[key] = float(t)
            ends[key] = (positions[e], tangents[e])
        seen.add(key)
    return out, ends


def _cell_labels(frame, labels, max_y=None):
    """ForSys cell id -> the label under the centroid of its polygon. ForSys's skeleton
    coordinates are the image's (col, row) less the dropped first column and row, with y
    turned into ``max_y - y`` when it read the skeleton with ``mirror_y=True``."""
    out = {}
    for cid, cell in frame.cells.items():
        xy = np.array([[v.x, v.y] for v in cell.vertices], dtype=float)
        if max_y is not None:
            xy[:, 1] = max_y - xy[:, 1]
        x, y = xy[:, 0] + 1.0, xy[:, 1] + 1.0
        cross = x * np.roll(y, -1) - np.roll(x, -1) * y
        area = cross.sum() / 2
        if len(xy) < 3 or abs(area) < 1e-9:
            continue
        cx = np.sum((x + np.roll(x, -1)) * cross) / (6 * area)
        cy = np.sum((y + np.roll(y, -1)) * cross) / (6 * area)
        row, col = int(round(cy)), int(round(cx))
        if 0 <= row < labels.shape[0] and 0 <= col < labels.shape[1] and labels[row, col]:
            out[int(cid)] = int(labels[row, col])
    return out


# --------------------------------------------------------------------------------------
# The two tools
# --------------------------------------------------------------------------------------


def run_tfminfer(labels, image, h, repeats):
    """tfminfer's image path on one segmentation; times (best of ``repeats``) of the
    extraction and of the solve."""
    best = [np.inf, np.inf]
    for _ in range(repeats):
        t0 = time.perf_counter()
        net, report = extract_network(labels, pixel_size=h, fit_arcs=True, border="medium",
                                      subpixel=True, image=image)
        t1 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = infer_from_shape(net)
        t2 = time.perf_counter()
        best = [min(best[0], t1 - t0), min(best[1], t2 - t1)]
    return best, net, report, result


def _forsys_once(tif_path, mirror_y):
    import forsys as fs

    out = io.StringIO()
    with contextlib.redirect_stdout(out), warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        t0 = time.perf_counter()
        skeleton = fs.skeleton.Skeleton(str(tif_path), mirror_y=mirror_y)
        vertices, edges, cells = skeleton.create_lattice()
        vertices, edges, cells, _ = fs.virtual_edges.generate_mesh(vertices, edges, cells,
                                                                   ne=5)
        frames = {0: fs.frames.Frame(0, vertices, edges, cells)}
        solver = fs.ForSys(frames)
        t1 = time.perf_counter()
        solver.build_force_matrix(when=0)
        solver.solve_stress(when=0, allow_negatives=False)
        solver.build_pressure_matrix(when=0)
        solver.solve_pressure(when=0, method="lagrange_pressure")
        t2 = time.perf_counter()
    notes = {str(w.message) for w in caught} | {s.strip() for s in out.getvalue().splitlines()
                                               if s.strip()}
    max_y = skeleton.max_y if mirror_y else None
    return (t1 - t0, t2 - t1), solver.frames[0], max_y, sorted(notes)


def _forsys_ends(big_edge, max_y, h):
    """End positions [length] and unit tangents of a ForSys big edge in the image's
    frame (pixel centres at (col + 0.5) h, y down)."""
    flip = np.array([1.0, 1.0 if max_y is None else -1.0])
    ends = [big_edge.vertices[0], big_edge.vertices[-1]]
    xy = np.array([[v.x, v.y] for v in ends], dtype=float)
    if max_y is not None:
        xy[:, 1] = max_y - xy[:, 1]
    tangents = np.array([big_edge.get_versor_from_vertex(v.id) for v in ends], float) * flip
    return (xy + 1.5) * h, tangents


def run_forsys(tif_path, labels, truth_labels, repeats, h, *, mirror_y=True, patch=None):
    """ForSys on one skeleton: times (mesh, solve), tension by true interface, counts; or
    the error and where it was raised."""
    saved = np.geterr()
    try:
        with forsys_patch(patch) if patch else contextlib.nullcontext():
            best = [np.inf, np.inf]
            for _ in range(repeats):
                seconds, frame, max_y, notes = _forsys_once(tif_path, mirror_y)
                best = [min(b, s) for b, s in zip(best, seconds, strict=True)]
            ends = {id(b): _forsys_ends(b, max_y, h) for b in frame.internal_big_edges}
    except Exception as err:  # noqa: BLE001 - reported, not hidden
        tb = traceback.extract_tb(err.__traceback__)[-1]
        where = f"{Path(tb.filename).name}:{tb.lineno}, in {tb.name}: {tb.line}"
        return {"error": f"{type(err).__name__}: {err}", "where": where}
    finally:
        np.seterr(**saved)  # ForSys sets np.seterr(all="raise") process-wide
    label_of = _cell_labels(frame, labels, max_y)
    cell_of = true_cell_of(truth_labels, labels)
    tensions, found_ends, seen, unmatched = {}, {}, set(), 0
    zero = two_vertex = 0
    for b in frame.internal_big_edges:
        t = float(np.asarray(b.tension, float).ravel()[0])
        zero += t <= 1e-12
        two_vertex += len(b.vertices) == 2
        cells = sorted(set(b.own_cells))
        key = (_key([label_of.get(int(c), -2) for c in cells], cell_of)
               if len(cells) == 2 else None)
        if key is None:
            unmatched += 1
            continue
        if key in seen:
            tensions.pop(key, None)
        else:
            tensions[key] = t
            found_ends[key] = ends[id(b)]
        seen.add(key)
    return {"ends": found_ends, "mesh_s": best[0], "solve_s": best[1], "seconds": sum(best),
            "tension": tensions, "notes": notes, "cells": len(frame.cells),
            "labelled_cells": len(label_of), "edges": len(frame.internal_big_edges),
            "unmatched": unmatched, "zero_tensions": int(zero),
            "two_vertex_edges": int(two_vertex)}


# --------------------------------------------------------------------------------------
# Comparison
# --------------------------------------------------------------------------------------


def _metrics(found, truth):
    found, truth = np.asarray(found, float), np.asarray(truth, float)
    if len(found) == 0:
        return {"n_edges": 0, "r_tension": np.nan, "err_tension": np.nan}
    return {"n_edges": len(found), "r_tension": pearson(found, truth),
            "err_tension": scaled_error(found, truth)}


def _on(run, keys, truth):
    """Metrics of a ForSys run on the given interfaces (those it matched)."""
    keys = [k for k in keys if k in run["tension"]]
    return {**_metrics([run["tension"][k] for k in keys], [truth[k] for k in keys]),
            "zero_tensions": run["zero_tensions"]}


def compare(path, rng, repeats, use_forsys, diagnose, folder, px_per_diameter=PX_PER_DIAMETER):
    tissue, truth_labels, image, h, diameter = render_foam(path, rng, px_per_diameter)
    labels = segment(image, pixel_size=h, cell_diameter=diameter, detect_outside=True)
    truth = true_interfaces(tissue)
    seconds, net, report, result = run_tfminfer(labels, image, h, repeats)
    tf, tf_ends = tfminfer_tensions(net, report.labels, truth_labels, result.edge_tension)
    tf = {k: t for k, t in tf.items() if k in truth}
    interior = [k for k in tf if -1 not in k]
    row = {"name": Path(path).name, "cells": tissue.network.n_cells, "shape": labels.shape,
           "segmented": int(len(np.unique(labels[labels > 0]))),
           "tf_extract_s": seconds[0], "tf_solve_s": seconds[1],
           "tf_seconds": sum(seconds),
           "tf_all": _metrics([tf[k] for k in tf], [truth[k] for k in tf]),
           "tf_interior": _metrics([tf[k] for k in interior], [truth[k] for k in interior]),
           "common": None, "variants": {}}
    if not use_forsys:
        row["forsys"] = {"error": "ForSys is not installed"}
        return row, None
    tif = Path(folder) / f"{Path(path).stem}_{px_per_diameter:.0f}px_skeleton.tif"
    t0 = time.perf_counter()
    _write_tif(skeleton_image(labels), tif)
    row["skeleton_s"] = time.perf_counter() - t0
    row["forsys"] = run_forsys(tif, labels, truth_labels, repeats, h)
    row["forsys_unmirrored"] = run_forsys(tif, labels, truth_labels, repeats, h,
                                           mirror_y=False)
    runs = [r for r in (row["forsys"], row["forsys_unmirrored"]) if "error" not in r]
    if not runs:
        return row, None
    for run in runs:
        run["tension"] = {k: t for k, t in run["tension"].items() if k in truth}
        run["all"] = _metrics(list(run["tension"].values()),
                              [truth[k] for k in run["tension"]])
    common = sorted(set(tf).intersection(*(r["tension"] for r in runs)), key=sorted)
    t_true = np.array([truth[k] for k in common])
    t_tf = np.array([tf[k] for k in common])
    row["common"] = {"n": len(common), "tfminfer": _metrics(t_tf, t_true)}
    ends = true_ends(path, tissue)
    row["tangent_deg"] = {"tfminfer": tangent_errors({k: tf_ends[k] for k in common}, ends)}
    for key in ("forsys", "forsys_unmirrored"):
        if "error" not in row[key]:
            row["tangent_deg"][key] = tangent_errors(
                {k: row[key]["ends"][k] for k in common}, ends)
    for key in ("forsys", "forsys_unmirrored"):
        if "error" not in row[key]:
            row["common"][key] = _on(row[key], common, truth)
    if diagnose:
        if "error" not in row["forsys"]:
            run = run_forsys(tif, labels, truth_labels, 1, h, patch="chord")
            row["variants"]["chord"] = run if "error" in run else _on(run, common, truth)
        thin_tif = Path(folder) / f"{Path(path).stem}_thin_skeleton.tif"
        _write_tif(skeleton_image(labels, minimal=False), thin_tif)
        run = run_forsys(thin_tif, labels, truth_labels, 1, h)
        row["variants"]["thin only"] = run if "error" in run else _on(run, common, truth)
        # The true labels instead of the segmentation: what the segmentation costs each tool.
        true_tif = Path(folder) / f"{Path(path).stem}_true_skeleton.tif"
        _write_tif(skeleton_image(truth_labels), true_tif)
        run = run_forsys(true_tif, truth_labels, truth_labels, 1, h)
        row["variants"]["true labels"] = run if "error" in run else _on(run, common, truth)
        _, net_t, report_t, result_t = run_tfminfer(truth_labels, image, h, 1)
        tf_t, _ = tfminfer_tensions(net_t, report_t.labels, truth_labels,
                                    result_t.edge_tension)
        keys = [k for k in common if k in tf_t]
        row["variants"]["tfminfer true labels"] = _metrics([tf_t[k] for k in keys],
                                                           [truth[k] for k in keys])
    scatter = {"truth": t_true, "tf": t_tf}
    if "error" not in row["forsys"]:
        scatter["fs"] = np.array([row["forsys"]["tension"][k] for k in common])
    return row, scatter


# --------------------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------------------


def _f(x, digits=3):
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def _cells(m):
    return f"{_f(m['r_tension'])} | {_f(100 * m['err_tension'], 1)} %"


METHODS = (("tfminfer", "tfminfer"), ("forsys", "ForSys (recipe)"),
           ("forsys_unmirrored", "ForSys, `mirror_y=False`"))


def _seconds(row, method):
    return row["tf_seconds"] if method == "tfminfer" else row[method]["seconds"]


def table(rows):
    lines = ["| foam | cells (true / segmented) | interfaces: common (tfminfer / ForSys) | "
             "method | tension r | error | time [s] |", "|---|---|---|---|---|---|---|"]
    for row in rows:
        common = row["common"]
        first = f"| {row['name']} | {row['cells']} / {row['segmented']} |"
        if not common:
            lines.append(f"{first} - ({row['tf_interior']['n_edges']} / -) | tfminfer, "
                         f"interior | {_cells(row['tf_interior'])} | "
                         f"{_f(row['tf_seconds'], 2)} |")
            lines.append(f"| | | | ForSys | failed: `{row['forsys']['error']}` | | |")
            continue
        n = (f"{common['n']} ({row['tf_interior']['n_edges']} / "
             f"{row['forsys'].get('all', {}).get('n_edges', '-')})")
        for k, (method, label) in enumerate(METHODS):
            lead = f"{first} {n} |" if k == 0 else "| | | |"
            if method in common:
                lines.append(f"{lead} {label} | {_cells(common[method])} | "
                             f"{_f(_seconds(row, method), 2)} |")
            else:
                lines.append(f"{lead} {label} | failed: `{row[method]['error']}` | | |")
    return lines


def medians(rows):
    ok = [r for r in rows if r["common"]]
    if not ok:
        return []
    lines = [f"Medians over the {len(ok)} foams where ForSys ran (tension r over the foams "
             "with unequal tensions; error and time over all):", "",
             "| method | tension r | error | time [s] |", "|---|---|---|---|"]
    for method, label in METHODS:
        done = [x for x in ok if method in x["common"]]
        r = np.nanmedian([x["common"][method]["r_tension"] for x in done])
        err = np.nanmedian([x["common"][method]["err_tension"] for x in done])
        seconds = np.median([_seconds(x, method) for x in done])
        lines.append(f"| {label} | {_f(r)} | {_f(100 * err, 1)} % | {_f(seconds, 2)} |")
    return lines


def _angles(row):
    found = row.get("tangent_deg", {})
    return " / ".join(f"{np.median(found[m]):.1f} ({np.percentile(found[m], 90):.1f})"
                      if m in found and len(found[m]) else "-" for m, _ in METHODS)


def structure_table(rows):
    ok = [r for r in rows if "error" not in r.get("forsys", {"error": 1})]
    lines = ["| foam | image [px] | tfminfer extract + solve [s] | skeleton [s] | ForSys "
             "mesh + solve [s] | ForSys cells (labelled) | ForSys interior edges "
             "(unmatched) | zero tensions | two-vertex edges | tangent error at the ends, "
             "median (90th percentile) [°]: tfminfer / ForSys / ForSys `mirror_y=False` | "
             "tfminfer, all matched interfaces: n, r, error |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in ok:
        s = r["forsys"]
        lines.append(f"| {r['name']} | {r['shape'][1]} × {r['shape'][0]} | "
                     f"{_f(r['tf_extract_s'], 2)} + {_f(r['tf_solve_s'], 3)} | "
                     f"{_f(r['skeleton_s'], 2)} | {_f(s['mesh_s'], 2)} + "
                     f"{_f(s['solve_s'], 2)} | {s['cells']} ({s['labelled_cells']}) | "
                     f"{s['edges']} ({s['unmatched']}) | {s['zero_tensions']} | "
                     f"{s['two_vertex_edges']} | {_angles(r)} | {r['tf_all']['n_edges']}, "
                     f"{_f(r['tf_all']['r_tension'])}, "
                     f"{_f(100 * r['tf_all']['err_tension'], 1)} % |")
    return lines


def resolution_table(resolution):
    lines = ["| px per cell diameter | common interfaces | tfminfer r | tfminfer error | "
             "tfminfer [s] | ForSys r | ForSys error | ForSys [s] |",
             "|---|---|---|---|---|---|---|---|"]
    for px, row in resolution:
        tf = row["common"]["tfminfer"] if row["common"] else row["tf_interior"]
        fs_run = row["forsys"]
        if "error" in fs_run or not row["common"]:
            fs_cells = f"failed: `{fs_run['error']}` | | "
        else:
            fs_cells = f"{_cells(row['common']['forsys'])} | {_f(fs_run['seconds'], 2)}"
        n = row["common"]["n"] if row["common"] else "-"
        lines.append(f"| {px} | {n} | {_cells(tf)} | {_f(row['tf_seconds'], 2)} | "
                     f"{fs_cells} |")
    return lines


VARIANT_LABELS = (("chord", "ForSys, chord tangent on two-vertex edges (patch)"),
                  ("thin only", "ForSys on the skeleton without removing simple points"),
                  ("true labels", "ForSys on the skeleton of the true labels"),
                  ("tfminfer true labels", "tfminfer on the true labels"))


def variants_table(rows):
    ok = [r for r in rows if r["variants"]]
    if not ok:
        return []
    lines = ["| foam | run | tension r | error | zero tensions |", "|---|---|---|---|---|"]
    for r in ok:
        lines.append(f"| {r['name']} | ForSys (recipe, as above) | "
                     f"{_cells(r['common']['forsys'])} | {r['forsys']['zero_tensions']} |")
        for key, label in VARIANT_LABELS:
            v = r["variants"].get(key)
            if v is None:
                continue
            if "error" in v:
                lines.append(f"| | {label} | failed: `{v['error']}` at `{v['where']}` | | |")
            else:
                lines.append(f"| | {label} | {_cells(v)} | {v.get('zero_tensions', '')} |")
    return lines


def figure(scatters):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9.5, 4.6), sharey=True)
    for name, sc in scatters:
        t = sc["truth"]
        for ax, key in zip(axes, ("tf", "fs"), strict=True):
            if key in sc:
                ax.scatter(t / t.mean(), sc[key] / best_scale(sc[key], t) / t.mean(), s=5,
                           label=name)
    for ax, title in zip(axes, ("tfminfer", f"ForSys {forsys_version()} (recipe)"),
                         strict=True):
        ax.plot([0, 2.2], [0, 2.2], "k--", lw=0.8)
        ax.set(xlabel="true tension / mean", title=f"{title}: common interfaces",
               xlim=(0, 2.2), ylim=(-0.1, 3.0))
    axes[0].set_ylabel("inferred tension (best scale) / mean")
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    FIGURE.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURE, dpi=110)
    plt.close(fig)


def versions():
    import subprocess

    import scipy
    import skimage

    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip()
    return (f"Python {platform.python_version()}, numpy {np.__version__}, scipy "
            f"{scipy.__version__}, scikit-image {skimage.__version__}, tfminfer "
            f"{tfminfer.__version__} (commit {commit or 'unknown'}), ForSys "
            f"{forsys_version() or 'not installed'}")


def reading(rows, resolution):
    """Sentences built from the measurements."""
    ok = [r for r in rows if r["common"] and "forsys" in r["common"]]
    if not ok:
        return []

    def span(values, digits=1):
        return f"{min(values):.{digits}f}–{max(values):.{digits}f}"

    angle = {m: [float(np.median(r["tangent_deg"][m])) for r in ok if m in r["tangent_deg"]]
             for m, _ in METHODS}
    p90 = [float(np.percentile(r["tangent_deg"]["forsys"], 90)) for r in ok]
    both = [r for r in ok if "forsys_unmirrored" in r["common"]]
    moved = [abs(r["common"]["forsys"]["err_tension"]
                 - r["common"]["forsys_unmirrored"]["err_tension"]) for r in both]
    lines = [
        "## Reading it", "",
        "What ForSys 1.1.6 does with a skeleton, from its source (`skeleton.py`, "
        "`virtual_edges.py`, `edge.py`), where it matters here:", "",
        "1. **Vertices on pixels**: every membrane pixel of a cell's traced contour becomes "
        "a vertex at its integer coordinates (junction triangles are merged into their "
        "mean); `generate_mesh(ne=5)` keeps 6 of the pixels of each interface (all of a "
        "shorter one).",
        "2. **Tangents**: at a junction, the tangent of an interface is that of the circle "
        "fitted (`dlite`, least squares from the centroid) through these pixels; its "
        "components' signs are then set to those of the first pixel step from the junction "
        "(`get_versor_sign`, a zero step counted as +). On a pixel staircase the fitted "
        "circle follows the steps, and a step along a row or a column forces the other "
        "component positive, which reflects a tangent that points the other way.",
        "3. **Equations**: as from the dumps (`docs/validation/shape_vs_forsys.md`): "
        "junctions of three or more cells only, interior interfaces only, NNLS.", "",
        f"Measured: ForSys's junction tangents are off the true ones by a median of "
        f"{span(angle['forsys'])}° per foam (90th percentiles {span(p90, 0)}°), tfminfer's "
        f"by {span(angle['tfminfer'])}° (second table); with three tensions per junction, "
        "errors of this size give the tension errors of the first table. Reading the same "
        "skeleton mirrored (`mirror_y`, the notebook's choice, against the default) "
        "changes ForSys's median error by "
        f"{span([100 * m for m in moved])} points on these foams: a mirror leaves the "
        "circle fit as it is, but not the sign rule of 2, which counts a zero step as +."]
    if resolution:
        by_px = {px: r for px, r in resolution if r["common"] and "forsys" in r["common"]}
        if by_px:
            text = "; ".join(
                f"{px} px: tfminfer r {_f(r['common']['tfminfer']['r_tension'])}, "
                f"ForSys r {_f(r['common']['forsys']['r_tension'])} "
                f"({_f(100 * r['common']['forsys']['err_tension'], 1)} %)"
                for px, r in by_px.items())
            lines += ["", f"ForSys needs more pixels per cell ({RESOLUTION_FOAM}: {text}). "
                      "The cells of its own in-vivo sample `t_0.tif` are about 75 px "
                      "across (48 cells, mean sqrt(4A/π) of the labels `read_segmentation` "
                      f"makes of it), against {PX_PER_DIAMETER:.0f} px here."]
    variants = [r["variants"] for r in ok if r["variants"]]
    if variants:
        failed = sum("error" in v.get("thin only", {}) for v in variants)
        true = [v["true labels"] for v in variants if "error" not in v["true labels"]]
        chord = [100 * (r["variants"]["chord"]["err_tension"]
                        - r["common"]["forsys"]["err_tension"])
                 for r in ok if "error" not in r["variants"].get("chord", {"error": 1})]
        lines += ["", "Diagnostics (last table): the skeleton as `skimage.morphology.thin` "
                  f"leaves it makes ForSys fail on {failed} of {len(variants)} foams "
                  "(its lines keep redundant corner pixels); hence the "
                  "removal of simple points, which gives the form of ForSys's sample. "
                  "The skeleton of the true labels (no segmentation error) leaves ForSys's "
                  "median error at "
                  f"{_f(100 * np.nanmedian([t['err_tension'] for t in true]), 1)} %: the "
                  "pixel geometry, not the segmentation, limits it. The chord patch on its "
                  "two-vertex interfaces (at most "
                  f"{max(r['forsys']['two_vertex_edges'] for r in ok)} per foam) changes its "
                  f"median error by {min(chord):+.1f} to {max(chord):+.1f} points."]
    return lines


def write_doc(rows, scatters, resolution, repeats, argv, elapsed):
    command = "".join(f" {Path(a).name if a.endswith('.dmp') else a}" for a in argv)
    lines = [
        "# Shape-only inference through images: tfminfer and ForSys", "",
        f"Regenerated by `python benchmarks/forsys_images.py{command}` (with ForSys "
        "installed, see `benchmarks/README.md`; the run took "
        f"{elapsed / 60:.1f} min). Environment: {versions()}; 2-core machine, one process, "
        f"wall clock, best of {repeats}; 1-minute load average {LOAD[0]:.2f} when the run "
        "started.", "",
        "The same comparison as `docs/validation/shape_vs_forsys.md`, but from images "
        "instead of the dumps: both tools get the same segmentation of the same membrane "
        "image, each in the input form its image workflow takes.", "",
        "## Method", "",
        f"- **Images**: each foam's pieces drawn at {PX_PER_DIAMETER:.0f} px per mean cell "
        "diameter from their exact positions (`render_foam` of "
        "`synthetic/validate_shape_inference.py`: optical blur, camera noise; one "
        f"generator seeded {SEED}, the foams in the order of the table, the same images as "
        "that script's *through images* section), segmented with "
        "`segment(image, pixel_size=h, cell_diameter=d, detect_outside=True)`.",
        "- **tfminfer**: `extract_network(labels, pixel_size=h, fit_arcs=True, "
        "border=\"medium\", subpixel=True, image=image)` (junctions and arcs fitted to the "
        "membrane image's ridges) and `infer_from_shape(network)`. Time: extraction and "
        "solve.",
        "- **ForSys**: the labels written as a skeleton TIFF like ForSys's sample "
        "`t_0.tif` (RGB, 255 on the membranes, 0 elsewhere, a one-pixel frame that its "
        "reader drops): the label boundaries (`find_boundaries(mode=\"thick\")`) thinned "
        "(`skimage.morphology.thin`), then every remaining simple point removed, so that "
        "line pixels have two 8-neighbours and junction pixels three, as in `t_0.tif`. "
        "Then the recipe of ForSys's static in-vivo example notebook, with its tension and "
        "pressure calls as in `benchmarks/forsys_comparison.py`:", "",
        "```python", RECIPE, "```", "",
        "  Time: from reading the TIFF to the pressures (writing the skeleton is not "
        "counted; its time is in the second table). The notebook passes `mirror_y=True` "
        "(ForSys warns that it is a legacy option, soon deprecated): the recipe keeps it, "
        "and ForSys with the default `mirror_y=False` is reported beside it, since its "
        "results differ between the two (*Reading it*). The matching turns ForSys's "
        "mirrored coordinates back into the image's.",
        "- **Matching**: segmented cells are matched to the true ones by overlap (IoU ≥ "
        "0.5); an edge is matched to the true interface between the true cells on its two "
        "sides (the medium counts as a side; pairs of cells that share two interfaces are "
        "left out). tfminfer's cells are its extraction's labels; a ForSys cell is the "
        "label under the centroid of its polygon. ForSys infers interior interfaces only: "
        "both tools' metrics are on the interfaces both matched (*common*).",
        "- **Tension r**: Pearson r of inferred and true tensions (n/a for the h = 0 "
        "foams, whose true tensions are all 1). **Error**: median |T / (s T_true) − 1| "
        "after the best common scale s (least squares).", "",
        "## Results", ""]
    lines += table(rows) + [""]
    extra = [r["name"] for r in rows if r["name"] not in {p.name for p in FOAMS.glob("*.dmp")}]
    if extra:
        lines += ["Not in the repository (given with `--evolver`): "
                  + ", ".join(f"`{n}`" for n in extra) + ".", ""]
    lines += medians(rows)
    if scatters:
        lines += ["", "![inferred against true](figures/shape_vs_forsys_images.png)"]
    lines += ["", "Per foam: the image, the time to write the skeleton, ForSys's cells (and "
              "how many of them the centroid put on a label), its interior big edges (and "
              "how many did not match a true interior interface), the tensions its NNLS set "
              "to 0 and its big edges of two vertices; tfminfer on all its matched "
              "interfaces, outline included (as in `docs/validation/shape_inference.md`).",
              "", *structure_table(rows), ""]
    if resolution:
        lines += [f"The same foam ({RESOLUTION_FOAM}) drawn at {len(resolution)} "
                  "resolutions (one run each, the generator continuing):", "",
                  *resolution_table(resolution), ""]
    lines += reading(rows, resolution) + [""]
    variants = variants_table(rows)
    if variants:
        lines += ["Diagnostics (`--diagnose`, one run each, on the common interfaces): "
                  "ForSys with the chord as the tangent of its two-vertex big edges (the "
                  "diagnostic patch of `benchmarks/forsys_comparison.py`, applied in this "
                  "process only; the recipe's rows above are ForSys's results), ForSys on "
                  "the skeleton without the removal of simple points, and both tools on "
                  "the true labels instead of the segmentation (ForSys on their skeleton, "
                  "tfminfer with the membrane image).", "", *variants, ""]
    lines += ["## ForSys failures and messages", ""]
    failed = [r for r in rows if "error" in r["forsys"]]
    for r in failed:
        lines.append(f"- `{r['name']}`: `{r['forsys']['error']}` at "
                     f"`{r['forsys'].get('where', '')}`.")
    if not failed:
        lines.append("None: ForSys ran on every skeleton.")
    notes = sorted({n for r in rows for n in r["forsys"].get("notes", [])})
    if notes:
        lines += ["", "Messages ForSys printed or warned:", "", *[f"- `{n}`" for n in notes]]
    DOC.write_text("\n".join(lines).rstrip() + "\n")
    if scatters:
        figure(scatters)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--evolver", type=Path, action="append", default=[],
                        help="another Surface Evolver dump to include (e.g. step_0.dmp)")
    parser.add_argument("--repeats", type=int, default=3, help="timing repeats (best of)")
    parser.add_argument("--diagnose", action="store_true",
                        help="also run ForSys with the chord tangent on two-vertex edges")
    parser.add_argument("--write-doc", action="store_true",
                        help=f"write {DOC.relative_to(ROOT)} and its figure")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    LOAD[:] = os.getloadavg()
    use_forsys = forsys_version() is not None
    if not use_forsys:
        print("ForSys is not installed (pip install forsys==1.1.6 in an environment of its "
              "own, see benchmarks/README.md): tfminfer only", file=sys.stderr)
    print(versions())
    rng = np.random.default_rng(SEED)
    rows, scatters = [], []
    with tempfile.TemporaryDirectory() as folder:
        for path in sorted(FOAMS.glob("*.dmp")) + args.evolver:
            row, scatter = compare(path, rng, args.repeats, use_forsys, args.diagnose, folder)
            rows.append(row)
            if scatter:
                scatters.append((row["name"], scatter))
            error = row["forsys"].get("error")
            print(f"{row['name']}: done{f'; ForSys: {error}' if error else ''}", flush=True)
        resolution = []
        for px in RESOLUTIONS:
            row, _ = compare(FOAMS / RESOLUTION_FOAM, rng, 1, use_forsys, False, folder, px)
            resolution.append((px, row))
            print(f"{RESOLUTION_FOAM} at {px} px per cell: done", flush=True)
    print()
    print("\n".join(table(rows) + [""] + medians(rows) + [""]
                    + resolution_table(resolution)))
    if use_forsys:
        print()
        print("\n".join(structure_table(rows) + [""] + variants_table(rows)))
    elapsed = time.perf_counter() - started
    print(f"\n{elapsed:.0f} s")
    if args.write_doc:
        write_doc(rows, scatters, resolution, args.repeats,
                  list(argv if argv is not None else sys.argv[1:]), elapsed)
        print(f"wrote {DOC.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
