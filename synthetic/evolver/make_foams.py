"""Make the Surface Evolver foam benchmark: 2-D foams with exactly known mechanics.

Each configuration in :data:`CONFIGS` is an open colony of ``n_cells`` cells cut
from a random Voronoi tessellation (a disc or a square of cells, surrounded by the
outside, whose pressure is 0). It is written as a Surface Evolver datafile in the
2-D string model: every cell-cell (or cell-outside) interface gets one line tension
(edge ``density``, uniform in ``[1 - h, 1 + h]``: a hash of the pair of cells, see
:func:`interface_tension`) and every cell is a body with an area constraint
(``volume`` = its Voronoi area times a factor uniform in ``[1 - s, 1 + s]``).
Surface Evolver relaxes the foam (gradient steps, with T1 transitions where an
interface shrinks away), refines the edges twice, relaxes it to equilibrium and
dumps it; the dump's ``lagrange_multiplier`` of every body is its pressure. The
dump is then read back with :func:`tfminfer.io.read_surface_evolver` and checked
(:func:`check_dump`): force balance at the junctions and at every vertex, and
Young-Laplace's law across every interface. A draw whose relaxed foam does not
balance (:data:`MAX_RESIDUAL`) is replaced by the next one (``attempt``).

Surface Evolver (Debian package ``evolver-nox``, program ``evolver``) is needed only
here: the tests read the committed dumps.

Run from the repository root::

    python synthetic/evolver/make_foams.py --out tests/data/evolver_foams
    python synthetic/evolver/make_foams.py --out tests/data/evolver_foams --check-only

The first writes ``<name>.dmp`` for every configuration and ``manifest.json`` (the
configurations and the figures measured on each dump); ``--check-only`` re-measures
the dumps already there without running Surface Evolver. ``--only NAME`` restricts
to some configurations, ``--work DIR`` keeps the ``.fe`` datafiles, command scripts
and Surface Evolver logs in ``DIR`` (default: a temporary folder, deleted).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.linalg import eig
from scipy.spatial import Voronoi


@dataclass(frozen=True)
class Config:
    """One foam of the benchmark."""

    name: str
    n_cells: int
    shape: str  # "disc" or "square": the colony's outline
    heterogeneity: float  # h: tensions uniform in [1 - h, 1 + h]
    area_spread: float  # s: target areas = Voronoi area x uniform [1 - s, 1 + s]
    seed: int
    lloyd: int = 2  # Lloyd iterations on the seeds (more regular cells)
    piece: float = 0.45  # initial piece length (mean cell area 1) before the 2 refinements


#: "straight": target areas within 2 % of the Voronoi areas (small pressure
#: differences: nearly straight interfaces inside the colony; the outer edges bulge
#: all the same); "curved": within 20 %.
CONFIGS = [
    Config("disc13_straight_h0", 13, "disc", 0.0, 0.02, seed=101),
    Config("disc13_curved_h05", 13, "disc", 0.5, 0.2, seed=102),
    Config("square30_straight_h02", 30, "square", 0.2, 0.02, seed=201),
    Config("disc30_curved_h0", 30, "disc", 0.0, 0.2, seed=202),
    Config("disc60_curved_h02", 60, "disc", 0.2, 0.2, seed=301),
    Config("square60_curved_h05", 60, "square", 0.5, 0.2, seed=302),
    Config("disc60_straight_h05", 60, "disc", 0.5, 0.02, seed=303),
    Config("disc130_curved_h02", 130, "disc", 0.2, 0.2, seed=401),
    Config("square130_straight_h0", 130, "square", 0.0, 0.02, seed=402),
]

#: The tension hash: a prime below 2^26 (squares stay exact in double precision).
HASH_PRIME = 67108859
#: Surface Evolver wall-clock limit per run [s].
TIMEOUT = 300
#: Interfaces shorter than this (mean cell area 1) are deleted during the coarse
#: relaxation and the 4-fold vertex left is popped into two 3-fold ones (a T1). It is
#: below the length (0.01-0.02) of the edge a pop creates, so that a new edge can grow
#: before the next deletion.
T1_LENGTH = 0.008
#: Pieces shorter than this are deleted between the final blocks of steps (a piece of
#: a chain can shrink to nothing next to a junction where the tensions are unequal).
TINY_PIECE = 0.005
#: Gradient steps: plain, then conjugate-gradient blocks of 20 with T1s, after the
#: first refinement, after the second; then blocks of G_BLOCK steps until the energy
#: changes by less than ENERGY_TOL (relative) over a block, at most MAX_BLOCKS.
G_PLAIN, G_T1_BLOCKS, G_R1, G_R2 = 30, 100, 500, 1500
G_BLOCK, ENERGY_TOL, MAX_BLOCKS = 1000, 1e-11, 12
#: A dump is accepted when every vertex balances to this (relative to the mean
#: tension, pressure forces included); otherwise the next random draw is tried.
MAX_RESIDUAL = 1e-3
N_ATTEMPTS = 6


# --------------------------------------------------------------------------------------
# The Voronoi colony
# --------------------------------------------------------------------------------------


def _bounded_voronoi(seeds, side):
    """Voronoi of ``seeds`` in the square [0, side]^2 (mirror images close every cell)."""
    x, y = seeds[:, 0], seeds[:, 1]
    mirrors = [
        seeds,
        np.column_stack([-x, y]),
        np.column_stack([2 * side - x, y]),
        np.column_stack([x, -y]),
        np.column_stack([x, 2 * side - y]),
    ]
    return Voronoi(np.vstack(mirrors))


def _ccw_region(vor, k):
    """Vertex ids of seed ``k``'s Voronoi cell, counter-clockwise (cells are convex)."""
    region = np.array(vor.regions[vor.point_region[k]])
    if region.size == 0 or np.any(region < 0):
        raise RuntimeError(f"seed {k}: unbounded Voronoi cell")
    rel = vor.vertices[region] - vor.points[k]
    return region[np.argsort(np.arctan2(rel[:, 1], rel[:, 0]))]


def _polygon_area_centroid(xy):
    x, y = xy[:, 0], xy[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = 0.5 * cross.sum()
    cx = ((x + xn) * cross).sum() / (6 * area)
    cy = ((y + yn) * cross).sum() / (6 * area)
    return area, np.array([cx, cy])


def voronoi_colony(cfg: Config, rng):
    """Cells of a random Voronoi colony, mean cell area 1.

    ``3 n_cells + 60`` seeds, uniform in a square of that area, are Lloyd-relaxed
    ``cfg.lloyd`` times; the colony is the ``n_cells`` cells whose seeds are nearest
    to the centre (Euclidean distance for a disc, the larger coordinate for a square).

    Returns ``(xy, cells)``: vertex positions and each cell's vertex indices,
    counter-clockwise. Raises ``RuntimeError`` if the colony's outline is not one
    simple loop (a hole or a pinch).
    """
    m = 3 * cfg.n_cells + 60
    side = np.sqrt(m)
    seeds = rng.uniform(0, side, size=(m, 2))
    for _ in range(cfg.lloyd):
        vor = _bounded_voronoi(seeds, side)
        seeds = np.array([_polygon_area_centroid(vor.vertices[_ccw_region(vor, k)])[1]
                          for k in range(m)])
    vor = _bounded_voronoi(seeds, side)
    rel = seeds - side / 2
    dist = np.hypot(rel[:, 0], rel[:, 1]) if cfg.shape == "disc" else np.abs(rel).max(axis=1)
    kept = np.argsort(dist, kind="stable")[: cfg.n_cells]
    regions = [_ccw_region(vor, k) for k in kept]
    used = np.unique(np.concatenate(regions))
    new = {int(v): i for i, v in enumerate(used)}
    xy = vor.vertices[used] - side / 2
    cells = [[new[int(v)] for v in r] for r in regions]
    _check_outline(cells)
    return xy, cells


def _edge_sides(cells):
    """``{(a, b) with a < b: [cell on the left of a->b, cell on the right]}`` (-1 = none)."""
    sides = {}
    for c, loop in enumerate(cells):
        for a, b in zip(loop, loop[1:] + loop[:1], strict=True):
            key = (min(a, b), max(a, b))
            sides.setdefault(key, [-1, -1])[0 if a < b else 1] = c
    return sides


def _check_outline(cells):
    sides = _edge_sides(cells)
    outer = [k for k, s in sides.items() if -1 in s]
    degree = {}
    for a, b in outer:
        degree[a] = degree.get(a, 0) + 1
        degree[b] = degree.get(b, 0) + 1
    if any(d != 2 for d in degree.values()):
        raise RuntimeError("the colony's outline pinches (a vertex on two outer stretches)")
    # One loop: walk it.
    nbr = {}
    for a, b in outer:
        nbr.setdefault(a, []).append(b)
        nbr.setdefault(b, []).append(a)
    start = outer[0][0]
    prev, cur, n = start, nbr[start][0], 1
    while cur != start:
        prev, cur = cur, [v for v in nbr[cur] if v != prev][0]
        n += 1
    if n != len(outer):
        raise RuntimeError("the colony has a hole (its outline is more than one loop)")


def interfaces(cells):
    """Group the Voronoi edges into interfaces: one per pair of neighbouring cells
    (every cell pair shares one Voronoi edge) and one per stretch of a cell's outline
    facing the outside. Returns ``{edge key: interface id}`` and, per interface, the
    vertices where it ends (its junctions)."""
    sides = _edge_sides(cells)
    iface, ends = {}, []
    for key, (left, right) in sorted(sides.items()):
        if left != -1 and right != -1:
            iface[key] = len(ends)
            ends.append(list(key))
    # Outer stretches: walk each cell's loop, joining consecutive outer edges.
    for c, loop in enumerate(cells):
        n = len(loop)
        keys = [(min(loop[i], loop[(i + 1) % n]), max(loop[i], loop[(i + 1) % n]))
                for i in range(n)]
        outer = [-1 in sides[k] for k in keys]
        if all(outer):
            raise RuntimeError(f"cell {c} is isolated")
        start = next(i for i in range(n) if not outer[i])
        current = None
        for j in range(1, n + 1):
            i = (start + j) % n
            if outer[i]:
                if current is None:
                    current = len(ends)
                    ends.append([loop[i], None])
                iface[keys[i]] = current
                ends[current][1] = loop[(i + 1) % n]
            else:
                current = None
    return iface, ends


def interface_tension(lo, hi, salt, h):
    """Line tension of the interface between faces ``lo < hi`` (0 = the outside).

    A hash of the pair, uniform in [1 - h, 1 + h] and rounded to 1e-6: four rounds of
    ``x -> x^2 + 12345 mod p`` (p = :data:`HASH_PRIME`), in integers that stay exact in
    double precision, so that Surface Evolver computes the same value
    (:data:`SE_RETENSION`). The tension is thus a property of the pair of cells: an
    interface created by a T1 transition during the relaxation gets its own tension.
    """
    x = (1 + lo * 7919 + hi * 104729 + salt * 15485863) % HASH_PRIME
    for _ in range(4):
        x = (x * x + 12345) % HASH_PRIME
    return np.floor((1 + h * (2 * x / HASH_PRIME - 1)) * 1e6 + 0.5) / 1e6


#: Surface Evolver procedure: every edge's density from its faces by
#: :func:`interface_tension` (``{salt}`` and ``{h}`` filled in per configuration).
SE_RETENSION = (
    "retension := {{ foreach edge ee do {{ fa := ee.facet[1].id; fb := 0; "
    "if ee.valence > 1 then fb := ee.facet[2].id; lo := minimum(fa, fb); "
    "hi := maximum(fa, fb); hx := (1 + lo*7919 + hi*104729 + {salt}*15485863) % {p}; "
    "hx := (hx*hx + 12345) % {p}; hx := (hx*hx + 12345) % {p}; "
    "hx := (hx*hx + 12345) % {p}; hx := (hx*hx + 12345) % {p}; "
    "ee.density := floor((1 + {h}*(2*hx/{p} - 1))*1e6 + 0.5)/1e6 }} }}"
)


def salt_of(cfg: Config, attempt: int) -> int:
    return cfg.seed + 1000 * attempt


# --------------------------------------------------------------------------------------
# The Surface Evolver datafile and run
# --------------------------------------------------------------------------------------


def write_fe(cfg: Config, path: Path, attempt: int = 0):
    """Write the datafile of ``cfg``; returns a summary of the initial foam."""
    rng = np.random.default_rng(cfg.seed + 1_000_003 * attempt)
    xy, cells = voronoi_colony(cfg, rng)
    iface, ends = interfaces(cells)
    sides = _edge_sides(cells)
    salt = salt_of(cfg, attempt)
    areas = np.array([_polygon_area_centroid(xy[c])[0] for c in cells])
    factor = 1.0 + cfg.area_spread * rng.uniform(-1, 1, size=len(cells))
    target = np.round(areas * factor, 9)

    # Subdivide every Voronoi edge into pieces of about cfg.piece.
    verts = [tuple(p) for p in xy]
    edges = []  # (v1, v2, density), 1-based vertex ids
    chain = {}  # Voronoi edge key -> signed edge ids from the lower to the higher vertex
    for key in sorted(iface):
        a, b = key
        n_pieces = max(1, int(round(np.hypot(*(xy[b] - xy[a])) / cfg.piece)))
        ids = [a + 1]
        for k in range(1, n_pieces):
            verts.append(tuple(xy[a] + (xy[b] - xy[a]) * k / n_pieces))
            ids.append(len(verts))
        ids.append(b + 1)
        chain[key] = []
        for v1, v2 in zip(ids[:-1], ids[1:], strict=True):
            lo, hi = sorted(c + 1 for c in sides[key])  # face ids, 0 = outside
            edges.append((v1, v2, interface_tension(lo, hi, salt, cfg.heterogeneity)))
            chain[key].append(len(edges))
    faces = []
    for loop in cells:
        face = []
        for a, b in zip(loop, loop[1:] + loop[:1], strict=True):
            ids = chain[(min(a, b), max(a, b))]
            face += ids if a < b else [-e for e in reversed(ids)]
        faces.append(face)

    lines = [
        f"// {cfg.name}: {cfg.n_cells}-cell Voronoi colony ({cfg.shape}), made by",
        "// synthetic/evolver/make_foams.py (tfminfer); regenerate with that script.",
        f"// config: {json.dumps(asdict(cfg))}",
        f"// attempt {attempt}, tension salt {salt}",
        "// Edge density = line tension, a hash of the two faces it separates (0 = the",
        "// outside); body volume = target area; the outside has pressure 0.",
        "",
        "STRING",
        "SPACE_DIMENSION 2",
        "",
        "vertices",
    ]
    lines += [f"{i} {x:.12f} {y:.12f}" for i, (x, y) in enumerate(verts, 1)]
    lines += ["", "edges"]
    lines += [f"{i} {v1} {v2} density {d:.6f}" for i, (v1, v2, d) in enumerate(edges, 1)]
    lines += ["", "faces"]
    lines += [f"{i} " + " ".join(map(str, f)) for i, f in enumerate(faces, 1)]
    lines += ["", "bodies"]
    lines += [f"{i} {i} volume {v:.9f}" for i, v in enumerate(target, 1)]
    lines += ["", "read", ""]
    path.write_text("\n".join(lines))
    return {
        "attempt": attempt,
        "n_interfaces": len(ends),
        "n_voronoi_vertices": len(xy),
        "tension_salt": salt,
        "initial_pieces": len(edges),
    }


def command_script(cfg: Config, salt: int, dump_name: str) -> str:
    """The Surface Evolver commands of one run.

    Gradient steps on the coarse pieces; conjugate gradient (``U``) after the first
    few; blocks of 20 steps each followed by ``t`` (delete edges shorter than
    :data:`T1_LENGTH`), ``o`` (pop 4-fold vertices into two 3-fold ones: with ``t``, a
    T1 transition where the relaxation asks for one) and ``retension`` (densities
    from the face pairs, so that new interfaces get their own tension); a last ``t``
    without ``o``, so that a 4-fold vertex that pops back and forth (neither T1
    topology is stable) stays 4-fold; two refinements (``r``), each followed by
    gradient steps; then blocks of steps, each followed by ``t`` with
    :data:`TINY_PIECE` (a piece, or a whole interface, that shrinks to nothing is
    deleted: an interface that vanishes leaves a 4-fold vertex), until the energy
    settles; dump; quit. The energy is printed after each stage.
    """
    report = 'printf "STAGE %s energy %.17g\\n", "{}", total_energy'
    cmds = [
        SE_RETENSION.format(salt=salt, h=repr(float(cfg.heterogeneity)), p=HASH_PRIME),
        "retension",
        f"g {G_PLAIN}", "U", f"gogo := {{ g 20; t {T1_LENGTH}; o; retension }}",
        f"gogo {G_T1_BLOCKS}", f"t {T1_LENGTH}", report.format("coarse"),
        "r", f"g {G_R1}", report.format("r1"),
        "r", f"g {G_R2}", report.format("r2"),
        "olde := 0; nblk := 0",
        f"while (abs(olde - total_energy) > {ENERGY_TOL}*abs(total_energy) and "
        f"nblk < {MAX_BLOCKS}) do {{ olde := total_energy; g {G_BLOCK}; t {TINY_PIECE}; "
        "nblk += 1; "
        + report.format("block") + " }",
        'printf "BLOCKS %d %.6g\\n", nblk, abs(olde - total_energy)/abs(total_energy)',
        f'dump "{dump_name}"', "q", "",
    ]
    return "\n".join(cmds)


def run_evolver(cfg: Config, salt: int, fe: Path, dump_name: str):
    """Run Surface Evolver on ``fe`` in its folder (the dump is written there too);
    returns the run's figures. The log is kept beside ``fe``."""
    cmds = fe.with_suffix(".cmd")
    cmds.write_text(command_script(cfg, salt, dump_name))
    t0 = time.perf_counter()
    proc = subprocess.run(
        ["timeout", str(TIMEOUT), "evolver", "-f", cmds.name, fe.name],
        cwd=fe.parent, stdin=subprocess.DEVNULL, capture_output=True, text=True,
    )
    runtime = time.perf_counter() - t0
    log = fe.with_suffix(".log")
    log.write_text(proc.stdout + proc.stderr)
    if proc.returncode != 0 or not (fe.parent / dump_name).is_file():
        raise RuntimeError(f"{fe.name}: evolver failed (exit {proc.returncode}); see {log.name}")
    if "ERROR" in proc.stdout:
        raise RuntimeError(f"{fe.name}: evolver reported an error; see {log.name}")
    blocks = []
    n_deleted = n_popped = 0
    for line in proc.stdout.splitlines():
        if line.startswith("STAGE block"):
            blocks.append(float(line.split()[-1]))
        elif line.startswith("BLOCKS "):
            n_blocks, change = int(line.split()[1]), float(line.split()[2])
        elif line.startswith("Deleted edges:"):
            n_deleted += int(line.split(":")[1])
        elif line.strip().startswith("Vertices popped:"):
            n_popped += int(line.split(":")[1])
    return {
        "evolver_runtime_s": round(runtime, 2),
        "energy": blocks[-1],
        "energy_rel_change_last_block": change,
        "n_steps": G_PLAIN + 20 * G_T1_BLOCKS + G_R1 + G_R2 + G_BLOCK * n_blocks,
        "n_short_edges_deleted": n_deleted,
        "n_vertices_popped": n_popped,
    }


def make_foam(cfg: Config, out: Path, work: Path):
    """Datafile, run and check of one configuration, with the next random draw when the
    colony is not one simple loop or the relaxed foam does not balance (see
    :data:`MAX_RESIDUAL`). Copies the accepted dump to ``out``; returns its entry of
    the manifest."""
    failures = []
    for attempt in range(N_ATTEMPTS):
        fe = work / f"{cfg.name}.fe"
        try:
            datafile = write_fe(cfg, fe, attempt)
            run = run_evolver(cfg, salt_of(cfg, attempt), fe, f"{cfg.name}.dmp")
            check = check_dump(work / f"{cfg.name}.dmp", cfg.n_cells)
        except RuntimeError as err:
            failures.append(f"attempt {attempt}: {err}")
            print(f"  {cfg.name} {failures[-1]}", file=sys.stderr)
            continue
        if check["vertex_residual_max"] > MAX_RESIDUAL:
            res = check["vertex_residual_max"]
            failures.append(f"attempt {attempt}: vertex residual {res:.2g}")
            print(f"  {cfg.name} {failures[-1]}", file=sys.stderr)
            continue
        shutil.copyfile(work / f"{cfg.name}.dmp", out / f"{cfg.name}.dmp")
        return {"datafile": datafile, "run": run, "rejected_attempts": failures}
    raise RuntimeError(f"{cfg.name}: no attempt accepted: {failures}")


# --------------------------------------------------------------------------------------
# Checking a dump with tfminfer
# --------------------------------------------------------------------------------------


def _fit_curvature(pts):
    """Signed curvature of the least-squares circle through the chain ``pts`` (Pratt's
    algebraic fit: straight chains give 0); positive when the chain turns left, i.e.
    when the centre of curvature lies on the left of the chain's direction."""
    c = pts.mean(axis=0)
    scale = np.abs(pts - c).max()
    p = (pts - c) / scale
    m = np.column_stack([(p**2).sum(axis=1), p, np.ones(len(p))])
    # Minimise |m a|^2 subject to a' n a = B^2 + C^2 - 4 A D = 1.
    n = np.array([[0, 0, 0, -2], [0, 1, 0, 0], [0, 0, 1, 0], [-2, 0, 0, 0]], dtype=float)
    evals, evecs = eig(m.T @ m, n)
    best, a = np.inf, None
    for lam, vec in zip(evals, evecs.T, strict=True):
        if not np.isfinite(lam) or abs(lam.imag) > 1e-9 * (1 + abs(lam.real)):
            continue
        vec = vec.real
        norm = vec @ n @ vec
        if norm <= 0 or lam.real < -1e-12:
            continue
        if lam.real < best:
            best, a = lam.real, vec / np.sqrt(norm)
    kappa = 2 * abs(a[0]) / scale
    d = np.diff(pts, axis=0)
    turning = np.sum(d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0])
    return float(np.sign(turning) * kappa)


def _rotate(v, angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.column_stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]])


def _chains(t, full):
    """The vertex positions along every chord edge of ``t``, from its srce to its trgt."""
    xy = full.network.vertices
    at = dict(zip(full.vertex_ids.tolist(), range(len(xy)), strict=True))
    ends = {}  # Surface Evolver edge id -> (v1, v2) as vertex indices of ``full``
    for e in range(full.network.n_edges):
        s = int(full.edge_pieces[e])
        a, b = full.network.edges[e]
        ends[abs(s)] = (a, b) if s > 0 else (b, a)
    chains = []
    for e in range(t.network.n_edges):
        idx = [at[int(t.vertex_ids[t.network.edges[e, 0]])]]
        for s in t.edge_pieces[t.edge_piece_offsets[e]:t.edge_piece_offsets[e + 1]]:
            v1, v2 = ends[abs(int(s))]
            idx.append(v2 if s > 0 else v1)
        chains.append(xy[idx])
    return chains


def _piece_forces(full):
    """Per vertex of the piece network: the tension sum (density x unit vector along
    each piece, away from the vertex) and the pressure term ``sum_c p_c dA_c/dx``."""
    net = full.network
    xy = net.vertices
    d = xy[net.edges[:, 1]] - xy[net.edges[:, 0]]
    u = full.edge_tension[:, None] * d / np.linalg.norm(d, axis=1)[:, None]
    f_tension = np.zeros_like(xy)
    np.add.at(f_tension, net.edges[:, 0], u)
    np.add.at(f_tension, net.edges[:, 1], -u)
    f_press = np.zeros_like(xy)
    off, cv = net.cell_offsets, net.cell_vertices
    for c in range(net.n_cells):
        loop = cv[off[c]:off[c + 1]]
        chord = xy[np.roll(loop, -1)] - xy[np.roll(loop, 1)]
        grad = np.column_stack([chord[:, 1], -chord[:, 0]]) / 2  # dA/dx, CCW polygon
        np.add.at(f_press, loop, full.pressure[c] * grad)
    return f_tension, f_press


def _arc_forces(t, kappa):
    """Per vertex of the chord network: sum of tension x unit tangent of each edge's
    circular arc (the chord, bent by the chain's fitted curvature), away from the
    vertex."""
    net = t.network
    xy = net.vertices
    d = xy[net.edges[:, 1]] - xy[net.edges[:, 0]]
    u = d / np.linalg.norm(d, axis=1)[:, None]
    half = kappa * t.arc_length / 2  # half the arc's turning angle
    g = t.edge_tension[:, None]
    f = np.zeros_like(xy)
    np.add.at(f, net.edges[:, 0], g * _rotate(u, -half))
    np.add.at(f, net.edges[:, 1], g * _rotate(-u, half))
    return f


def check_dump(path: Path, n_bodies: int):
    """Read a dump with tfminfer and measure how well its truth balances.

    Junction balance (relative to the mean tension) at the junctions (degree >= 3)
    inside the colony and, separately, on its outline: ``chord``: density x unit
    vector along the first piece of each chain (the straight pieces of the dump);
    ``arc``: along the tangent of each chain's fitted circle at the junction;
    ``discrete``: the chord sum plus the pressure forces on the junction (the exact
    equilibrium condition of the discretised foam). ``vertex_residual``: the discrete
    condition at every vertex. Young-Laplace on every chord edge:
    ``P_left - P_right`` against tension x fitted curvature of its chain (outer edges
    against the outside's 0), relative error over the edges with
    ``|P_left - P_right| >= 0.01 pressure_unit`` (mean tension / sqrt(mean area))
    and at least 3 pieces (chains of 1 or 2 pieces, left where an interface shrank,
    say nothing about curvature; they are counted).
    """
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    from tfminfer.io import read_surface_evolver

    t = read_surface_evolver(path)
    full = read_surface_evolver(path, chords=False)
    net, fnet = t.network, full.network
    if net.n_cells != n_bodies:
        raise RuntimeError(f"{path}: {net.n_cells} cells, expected {n_bodies} bodies")
    if np.isnan(t.pressure).any() or t.metadata["n_mixed_density_edges"]:
        raise RuntimeError(f"{path}: missing pressures or interfaces of mixed density")
    gamma_mean = float(t.edge_tension.mean())
    p_unit = gamma_mean / float(np.sqrt(np.nanmean(np.abs(t.target_area))))

    def junctions(network):
        """Degree of every vertex; junctions inside the colony; junctions on its outline."""
        deg = np.bincount(network.edges.ravel(), minlength=network.n_vertices)
        outline = np.zeros(network.n_vertices, dtype=bool)
        outline[network.edges[(network.edge_cells == -1).any(axis=1)].ravel()] = True
        return deg, (deg >= 3) & ~outline, (deg >= 3) & outline

    def worst(f, mask):
        return float(np.linalg.norm(f[mask], axis=1).max() / gamma_mean) if mask.any() else 0.0

    f_chord, f_press = _piece_forces(full)
    p_deg, p_inner, p_outline = junctions(fnet)

    chains = _chains(t, full)
    kappa = np.array([_fit_curvature(c) for c in chains])
    f_arc = _arc_forces(t, kappa)
    _, c_inner, c_outline = junctions(net)

    p_of = np.append(t.pressure, 0.0)  # index -1 = outside
    dp = p_of[net.edge_cells[:, 0]] - p_of[net.edge_cells[:, 1]]
    err = np.abs(dp - t.edge_tension * kappa)
    n_pieces = np.diff(t.edge_piece_offsets)
    inside = (net.edge_cells >= 0).all(axis=1)
    sig = (np.abs(dp) >= 0.01 * p_unit) & (n_pieces >= 3)
    rel = err[sig] / np.abs(dp[sig])
    return {
        "n_cells": int(net.n_cells),
        "n_vertices_chords": int(net.n_vertices),
        "n_edges_chords": int(net.n_edges),
        "n_pieces": int(fnet.n_edges),
        "pieces_per_edge_min": int(n_pieces.min()),
        "pieces_per_edge_median": float(np.median(n_pieces)),
        "n_kept_subdivision_vertices": int(t.metadata["n_kept_subdivision_vertices"]),
        "n_interior_junctions": int(p_inner.sum()),
        "n_outline_junctions": int(p_outline.sum()),
        "n_fourfold_interior_junctions": int((p_inner & (p_deg >= 4)).sum()),
        "n_fourfold_outline_junctions": int((p_outline & (p_deg >= 4)).sum()),
        "max_junction_degree": int(p_deg.max()),
        "tension_mean": gamma_mean,
        "tension_min": float(t.edge_tension.min()),
        "tension_max": float(t.edge_tension.max()),
        "pressure_min": float(t.pressure.min()),
        "pressure_max": float(t.pressure.max()),
        "pressure_unit": p_unit,
        "arc_chord_ratio_max": float(t.arc_chord_ratio.max()),
        "arc_chord_ratio_interior_median": float(np.median(t.arc_chord_ratio[inside])),
        "arc_chord_ratio_interior_max": float(t.arc_chord_ratio[inside].max()),
        "junction_imbalance_chord_max": worst(f_chord, p_inner),
        "junction_imbalance_arc_max": worst(f_arc, c_inner),
        "junction_imbalance_discrete_max": worst(f_chord + f_press, p_inner),
        "outline_junction_imbalance_chord_max": worst(f_chord, p_outline),
        "outline_junction_imbalance_arc_max": worst(f_arc, c_outline),
        "outline_junction_imbalance_discrete_max": worst(f_chord + f_press, p_outline),
        "vertex_residual_max": worst(f_chord + f_press, np.ones(fnet.n_vertices, bool)),
        "young_laplace_n_edges": int(sig.sum()),
        "young_laplace_rel_error_median": float(np.median(rel)) if rel.size else 0.0,
        "young_laplace_rel_error_max": float(rel.max()) if rel.size else 0.0,
        "young_laplace_abs_error_max": float(err[n_pieces >= 3].max() / p_unit),
        "young_laplace_n_short_chains": int((n_pieces < 3).sum()),
    }


# --------------------------------------------------------------------------------------


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, required=True, help="folder of the .dmp files")
    ap.add_argument("--only", nargs="*", help="names of the configurations to make")
    ap.add_argument("--work", type=Path, help="keep the .fe, .cmd and logs in this folder")
    ap.add_argument("--check-only", action="store_true",
                    help="re-measure the dumps in --out without running Surface Evolver")
    args = ap.parse_args(argv)
    configs = [c for c in CONFIGS if not args.only or c.name in args.only]
    args.out.mkdir(parents=True, exist_ok=True)
    manifest_path = args.out / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.is_file() else {}
    if not args.check_only and shutil.which("evolver") is None:
        sys.exit("evolver not found: apt-get install evolver-nox")
    work = args.work or Path(tempfile.mkdtemp(prefix="evolver_foams_"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        for cfg in configs:
            entry = manifest.get(cfg.name, {})
            entry["config"] = asdict(cfg)
            if not args.check_only:
                entry.update(make_foam(cfg, args.out, work))
            entry["check"] = check_dump(args.out / f"{cfg.name}.dmp", cfg.n_cells)
            manifest[cfg.name] = entry
            c, r = entry["check"], entry.get("run", {})
            print(f"{cfg.name}: {c['n_cells']} cells, {c['n_pieces']} pieces, "
                  f"junction imbalance (chord / arc / discrete) "
                  f"{c['junction_imbalance_chord_max']:.1e} / "
                  f"{c['junction_imbalance_arc_max']:.1e} / "
                  f"{c['junction_imbalance_discrete_max']:.1e}, vertex residual "
                  f"{c['vertex_residual_max']:.1e}, Young-Laplace median "
                  f"{c['young_laplace_rel_error_median']:.1e}, "
                  f"evolver {r.get('evolver_runtime_s', float('nan')):.1f} s", flush=True)
    finally:
        if args.work is None:
            shutil.rmtree(work, ignore_errors=True)
    ordered = {c.name: manifest[c.name] for c in CONFIGS if c.name in manifest}
    manifest_path.write_text(json.dumps(ordered, indent=1) + "\n")


if __name__ == "__main__":
    main()
