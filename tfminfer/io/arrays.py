"""Arrays in files: named arrays (``.npz``, and the trees MATLAB files decode to) and
pairs of component files (``*tx.npy``/``*ty.npy`` as pyTFM writes them,
``*_tx.tif``/``*_ty.tif``).

Named arrays are found by their names (``tx``, ``Tx``, ``traction_x``,
``TFM_x``...; displacements ``u``/``v``, ``ux``/``uy``, PIVlab's ``u_original``
and ``u_filtered``...; ``x``/``y`` as vectors or meshgrids) or by ``variables=``;
a 3-D array holds frames along its first axis (NumPy) or last axis (MATLAB). A
pair is found from either file's name (``05tx.npy``/``05ty.npy``; displacements
``05u.npy``/``05v.npy``, ``*_ux``/``*_uy``, ``*_dx``/``*_dy``), a folder of pairs
is read in natural name order, one frame per pair (or per page of a stacked pair).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tfminfer.errors import InputError
from tfminfer.io._source import (
    TRACTION,
    _check_declared,
    _check_npy,
    _Frame,
    _guarded,
    _norm,
    _npy_header,
    _Options,
    _Quantity,
    _Source,
)
from tfminfer.io.tiff import _calibrated_frame, _read_tiff
from tfminfer.traction import _SPACING_RTOL

_PAIR_EXTENSIONS = {"npy": (".npy",), "tiff": (".tif", ".tiff")}


@dataclass(frozen=True)
class _LazyArray:
    """A numeric array a file declares, read (``read()``) only when a frame uses it."""

    shape: tuple
    dtype: np.dtype
    read: Callable[[], np.ndarray]

    @property
    def ndim(self) -> int:
        return len(self.shape)


@dataclass(frozen=True)
class _Opaque:
    """A value a file holds that is never a traction (strings, sparse matrices, ...)."""

    kind: str
    shape: tuple | None


def _load_npz(p: Path, opts: _Options) -> _Source:
    def read() -> tuple[list[_Frame], dict]:
        with open(p, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            tree = {k: _npz_member(z, k) for k in z.files}
            return _frames_from_tree(p, tree, opts.variables, frames_last=False,
                                     quantity=opts.quantity, variant=opts.variant)

    frames, info = _guarded(p, "read the .npz archive", read)
    return _Source(path=p, format="npz", frames=frames, files=[str(p)], info=info)


def _npz_member(z: Any, key: str) -> Any:
    """The array ``key`` of an open archive as declared by its header, read on use."""
    member = f"{key}.npy"
    if member not in z.zip.namelist():
        return _Opaque("not a .npy member", None)
    with z.zip.open(member) as fh:
        shape, dtype = _npy_header(fh)
    return _LazyArray(tuple(shape), dtype, lambda: np.asarray(z[key]))


def _flatten_tree(tree: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in tree.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten_tree(v, f"{name}."))
        else:
            out[name] = v
    return out


def _is_numeric(v: Any) -> bool:
    return isinstance(v, np.ndarray | _LazyArray) and v.dtype.kind in "biuf"


def _declared_bytes(p: Path, name: str, v: Any) -> int:
    """Bytes the arrays of ``v`` declare, each checked against the per-array limit."""
    if isinstance(v, list):
        return sum(_declared_bytes(p, f"{name}{{{k + 1}}}", e) for k, e in enumerate(v))
    if isinstance(v, _LazyArray):
        return _check_declared(p, f"variable {name!r}", v.shape, v.dtype.itemsize)
    return 0


def _materialise(v: Any) -> Any:
    if isinstance(v, list):
        return [_materialise(e) for e in v]
    return v.read() if isinstance(v, _LazyArray) else v


def _frames_from_tree(
    p: Path, tree: dict, variables: dict | None, *, frames_last: bool,
    quantity: _Quantity = TRACTION, variant: str | None = None,
) -> tuple[list[_Frame], dict]:
    q = quantity
    user = {"tx": q.roles[0], "ty": q.roles[1], "x": "x", "y": "y"}
    leaves = _flatten_tree(tree)
    usable = {k: v for k, v in leaves.items() if _is_numeric(v) or isinstance(v, list)}
    if variables and "magnitude" in variables:
        raise InputError(f"{p}: variables['magnitude'] applies only to text tables; drop it.")
    names: dict[str, str | None] = {}
    for role in ("tx", "ty", "x", "y"):
        ref = (variables or {}).get(role)
        if ref is not None:
            if not isinstance(ref, str) or ref not in leaves:
                raise InputError(
                    f"{p}: variables[{user[role]!r}]={ref!r} is not a variable of the file; it "
                    f"holds {sorted(usable)}."
                )
            names[role] = ref
            continue
        hits = [k for k in usable if _norm(k.rsplit(".", 1)[-1]) in q.array_aliases[role]]
        if len(hits) > 1 or (variant is not None and role in ("tx", "ty") and hits):
            hits = _pick_variant(p, hits, variant, user[role])
        if len(hits) > 1:
            raise InputError(
                f"{p}: several variables could be {user[role]}: {hits}; name the right one "
                f"with variables={{{user[role]!r}: ...}}."
            )
        names[role] = hits[0] if hits else None
    if names["tx"] is None or names["ty"] is None:
        if q.name == "traction":
            hint = ""
            if any(k.startswith(("u_original", "u_filtered")) for k in leaves):
                hint = (" (this looks like PIVlab output, which holds displacements, not "
                        "tractions: read it with read_displacements)")
            looked = "tx/ty, Tx/Ty, t_x/t_y, traction_x/_y, TFM_x/_y"
        else:
            hint = ""
            looked = "u/v, ux/uy, dx/dy, u_original/v_original, u_filtered/v_filtered"
        a, b = q.roles
        raise InputError(
            f"{p}: found no {q.name} variables{hint}; looked for {looked} among "
            f"{sorted(usable)}. Name them with variables={{'{a}': ..., '{b}': ...}}."
        )
    if (names["x"] is None) != (names["y"] is None):
        raise InputError(
            f"{p}: found coordinates {names['x'] or names['y']!r} but not the other one; pass "
            "both with variables={'x': ..., 'y': ...}, or neither (bare grid + grid_step)."
        )
    used = sorted({n for n in names.values() if n is not None})
    declared = sum(_declared_bytes(p, n, leaves[n]) for n in used)
    _check_declared(p, f"the variables {used}", (declared,), 1, total=True)
    leaves = {**leaves, **{n: _materialise(leaves[n]) for n in used}}
    txs = _frame_arrays(p, names["tx"], leaves[names["tx"]], frames_last)
    tys = _frame_arrays(p, names["ty"], leaves[names["ty"]], frames_last)
    if len(txs) != len(tys):
        raise InputError(
            f"{p}: {names['tx']!r} holds {len(txs)} frames but {names['ty']!r} holds "
            f"{len(tys)}; both must have the same frames."
        )
    n = len(txs)
    xs = ys = [None] * n
    if names["x"] is not None:
        xs = _coordinate_frames(p, names["x"], leaves[names["x"]], n)
        ys = _coordinate_frames(p, names["y"], leaves[names["y"]], n)
    frames = []
    for k in range(n):
        tx, ty = txs[k], tys[k]
        if tx.shape != ty.shape:
            raise InputError(
                f"{p}: frame {k}: {names['tx']!r} has shape {tx.shape} but {names['ty']!r} has "
                f"shape {ty.shape}; both components must be on the same grid."
            )
        if xs[k] is None:
            frames.append(_Frame(tx, ty))
        else:
            frames.append(_frame_with_axes(p, tx, ty, xs[k], ys[k], names))
    return frames, {"variables": {k: v for k, v in names.items() if v is not None}}


def _pick_variant(p: Path, hits: list[str], variant: str | None, role: str) -> list[str]:
    """The candidates whose name holds ``variant`` (default: "filtered" if any does)."""
    def holds(name: str, fragment: str) -> bool:
        return fragment in _norm(name.rsplit(".", 1)[-1])

    if variant is None:
        chosen = [h for h in hits if holds(h, "filtered")]
        return chosen or hits
    chosen = [h for h in hits if holds(h, _norm(variant))]
    if not chosen:
        raise InputError(
            f"{p}: variant={variant!r} matches none of the variables that could be {role}: "
            f"{hits}; pass one of their suffixes (e.g. 'filtered', 'original'), or name the "
            f"variable with variables={{{role!r}: ...}}."
        )
    return chosen


def _frame_arrays(p: Path, name: str, node: Any, frames_last: bool) -> list[np.ndarray]:
    if isinstance(node, list):
        items = node
    elif _is_numeric(node) and node.ndim == 2:
        items = [node]
    elif _is_numeric(node) and node.ndim == 3:
        items = list(np.moveaxis(node, -1, 0) if frames_last else node)
    else:
        shape = getattr(node, "shape", None)
        raise InputError(
            f"{p}: {name!r} must be a 2-D array, a 3-D stack of frames or a cell array of 2-D "
            f"arrays; got {type(node).__name__} with shape {shape}."
        )
    out = []
    for k, a in enumerate(items):
        if not (_is_numeric(a) and a.ndim == 2 and a.size > 0):
            raise InputError(
                f"{p}: frame {k} of {name!r} is not a non-empty 2-D numeric array (got "
                f"{type(a).__name__} with shape {getattr(a, 'shape', None)}); check variables=."
            )
        out.append(np.asarray(a, dtype=float))
    if not out:
        raise InputError(f"{p}: {name!r} holds no frames.")
    return out


def _coordinate_frames(p: Path, name: str, node: Any, n: int) -> list[np.ndarray]:
    if isinstance(node, list):
        if len(node) not in (1, n) or not all(_is_numeric(a) for a in node):
            raise InputError(
                f"{p}: {name!r} is a cell array of {len(node)} items; expected 1 or {n} numeric "
                "arrays, one per traction frame."
            )
        return (
            [np.asarray(a, dtype=float) for a in node]
            if len(node) == n
            else [np.asarray(node[0], dtype=float)] * n
        )
    if not _is_numeric(node):
        raise InputError(
            f"{p}: {name!r} holds {getattr(node, 'kind', type(node).__name__)}, not numeric "
            "coordinates; name the coordinate variables with variables={'x': ..., 'y': ...}."
        )
    return [np.asarray(node, dtype=float)] * n


def _coordinate_vector(p: Path, c: np.ndarray, name: str, shape: tuple, axis: int) -> np.ndarray:
    n = shape[axis]
    if c.ndim == 2 and c.shape == shape and n != c.size:
        vec = c[0, :] if axis == 1 else c[:, 0]
        rebuilt = np.broadcast_to(vec[None, :] if axis == 1 else vec[:, None], shape)
        tol = 1e-9 * max(1.0, float(np.nanmax(np.abs(c))))
        if not np.all(np.abs(c - rebuilt) <= tol):
            raise InputError(
                f"{p}: {name!r} is a {shape} grid but not a meshgrid varying only along "
                f"{'columns' if axis == 1 else 'rows'}; x must vary along columns and y along "
                "rows, as for MATLAB meshgrid. Check the variables, or transpose them."
            )
    elif c.size == n and (c.ndim <= 1 or (c.ndim == 2 and 1 in c.shape)):
        vec = c.ravel()
    else:
        raise InputError(
            f"{p}: {name!r} has shape {c.shape}; expected a vector of {n} values or a {shape} "
            "meshgrid matching the traction arrays."
        )
    if not np.all(np.isfinite(vec)):
        raise InputError(f"{p}: {name!r} holds non-finite coordinates; coordinates must be finite.")
    return vec.astype(float)


def _uniform_axis(p: Path, v: np.ndarray, name: str) -> tuple[np.ndarray, bool, float | None]:
    if v.size == 1:
        return v, False, None
    d = np.diff(v)
    flip = bool(np.all(d < 0))
    if flip:
        v, d = v[::-1], -d[::-1]
    elif not np.all(d > 0):
        raise InputError(f"{p}: {name!r} coordinates are not monotonic; expected a regular grid.")
    h = float((v[-1] - v[0]) / (v.size - 1))
    if np.max(np.abs(d - h)) > _SPACING_RTOL * h:
        raise InputError(
            f"{p}: {name!r} coordinates are not uniformly spaced (spacings {d.min():.6g} to "
            f"{d.max():.6g}); traction grids must be regular - resample first."
        )
    return v, flip, h


def _frame_with_axes(
    p: Path, tx: np.ndarray, ty: np.ndarray, x: np.ndarray, y: np.ndarray, names: dict
) -> _Frame:
    xv = _coordinate_vector(p, x, names["x"], tx.shape, axis=1)
    yv = _coordinate_vector(p, y, names["y"], tx.shape, axis=0)
    xv, fx, hx = _uniform_axis(p, xv, names["x"])
    yv, fy, hy = _uniform_axis(p, yv, names["y"])
    if fx:
        tx, ty = tx[:, ::-1], ty[:, ::-1]
    if fy:
        tx, ty = tx[::-1, :], ty[::-1, :]
    if hx is not None and hy is not None and abs(hx - hy) > _SPACING_RTOL * max(hx, hy):
        raise InputError(
            f"{p}: grid spacing {hx:.6g} in x but {hy:.6g} in y; traction grids must have "
            "square elements."
        )
    return _Frame(tx, ty, xv, yv, hx if hx is not None else hy)


# --------------------------------------------------------------------------------------
# Pairs of component files: *tx.npy/*ty.npy (pyTFM) and *_tx.tif/*_ty.tif
# --------------------------------------------------------------------------------------

def _marker(stem: str, q: _Quantity) -> tuple[int, int, int, str] | None:
    """(start, end, component 0/1, partner marker) of the component marker in ``stem``.

    A traction marker (``tx``/``ty``) is the last one anywhere in the name; a
    displacement marker (``ux``/``uy``, ``dx``/``dy``, ``u``/``v``) ends the name.
    The partner keeps the marker's case.
    """
    low = stem.lower()
    best = None
    for pair in q.markers:
        for comp, mark in enumerate(pair):
            if q.markers_anywhere:
                start = low.rfind(mark)
            else:
                start = len(low) - len(mark) if low.endswith(mark) else -1
            if start >= 0 and (best is None or start > best[0]):
                best = (start, start + len(mark), comp, pair[1 - comp])
    if best is None:
        return None
    start, end, comp, other = best
    if stem[start:end].isupper():
        other = other.upper()
    elif stem[start:end][:1].isupper():
        other = other[:1].upper() + other[1:]
    return start, end, comp, other


def _pair_partner(p: Path, q: _Quantity = TRACTION) -> tuple[Path, Path] | None:
    """(first, second component file) if the name has a component marker and the partner
    exists."""
    stem = p.name[: len(p.name) - len(p.suffix)]
    m = _marker(stem, q)
    if m is None:
        return None
    start, end, comp, other = m
    partner = p.with_name(stem[:start] + other + stem[end:] + p.suffix)
    if not partner.is_file() or partner == p:
        return None
    return (p, partner) if comp == 0 else (partner, p)


def _natural_key(s: str) -> list:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", s)]


def _load_pair_folder(d: Path, fmt: str, opts: _Options) -> _Source:
    q = opts.quantity
    families = ("npy", "tiff") if fmt == "auto" else (fmt,)
    found: dict[str, list[tuple[Path, Path]]] = {}
    for fam in families:
        pairs = []
        for f in sorted(d.iterdir(), key=lambda q: _natural_key(q.name)):
            stem = f.name[: len(f.name) - len(f.suffix)]
            m = _marker(stem, q)
            first = m is not None and m[2] == 0 and (not q.markers_anywhere or m[1] == len(stem))
            if f.suffix.lower() in _PAIR_EXTENSIONS[fam] and first:
                pair = _pair_partner(f, q)
                if pair is not None:
                    pairs.append(pair)
        if pairs:
            found[fam] = pairs
    if not found:
        a, b = q.markers[0]
        pyt = "" if q.name == "traction" else ", *u.npy/*v.npy"
        raise InputError(
            f"{d}: the folder holds no *{a}.npy/*{b}.npy (pyTFM{pyt}) or *_{a}.tif/*_{b}.tif "
            "pairs; pass a file instead, or check the folder."
        )
    if len(found) > 1:
        raise InputError(
            f"{d}: the folder holds both .npy and .tif component pairs; pass format='npy' or "
            f"format='tiff', or the {q.roles[0]} file itself."
        )
    if opts.variables is not None:
        raise InputError(f"{d}: variables= does not apply to component pairs; drop it.")
    fam, pairs = next(iter(found.items()))
    sources = [_load_pair(tx, fam, pair=(tx, ty), q=q) for tx, ty in pairs]
    frames = [fr for s in sources for fr in s.frames]
    units = {(s.length_unit, s.traction_unit) for s in sources}
    if len(units) > 1:
        raise InputError(
            f"{d}: the pairs in the folder declare different units {sorted(map(str, units))}; "
            "read them one by one."
        )
    lu, tu = units.pop()
    files = [f for s in sources for f in s.files]
    return _Source(path=d, format=fam, frames=frames, length_unit=lu, traction_unit=tu, files=files)


def _load_pair(
    p: Path, fam: str, pair: tuple[Path, Path] | None = None, q: _Quantity = TRACTION
) -> _Source:
    pair = pair or _pair_partner(p, q)
    if pair is None:
        if q.name == "traction":
            names = "05tx.npy + 05ty.npy or map_tx.tif + map_ty.tif"
            rule = "the name must contain tx or ty"
        else:
            names = "05u.npy + 05v.npy or map_ux.tif + map_uy.tif"
            rule = "the name must end with u/v, ux/uy or dx/dy"
        raise InputError(
            f"{p}: a single component file; expected a pair such as {names} next to each "
            f"other ({rule})"
            + (", or one two-channel TIFF" if fam == "tiff" else "")
            + "."
        )
    txp, typ = pair
    stem = txp.name[: len(txp.name) - len(txp.suffix)]
    label = stem[: _marker(stem, q)[0]].rstrip("_-. ")
    if fam == "npy":
        tx = _guarded(txp, "read the .npy file", lambda: _read_npy(txp))
        ty = _guarded(typ, "read the .npy file", lambda: _read_npy(typ))
        txs, tys = _stack_frames(txp, tx), _stack_frames(typ, ty)
        cal: dict = {}
    else:
        tx, cal = _guarded(txp, "read the TIFF file", lambda: _read_tiff(txp))
        ty, _ = _guarded(typ, "read the TIFF file", lambda: _read_tiff(typ))
        txs, tys = _stack_frames(txp, tx), _stack_frames(typ, ty)
    if len(txs) != len(tys) or txs[0].shape != tys[0].shape:
        raise InputError(
            f"{txp}: tx holds {len(txs)} frame(s) of shape {txs[0].shape} but {typ.name} holds "
            f"{len(tys)} of shape {tys[0].shape}; both components must be on the same grid."
        )
    n = len(txs)
    frames = []
    for k in range(n):
        lab = label if n == 1 else f"{label}[{k}]"
        frames.append(_calibrated_frame(txs[k], tys[k], cal, lab))
    return _Source(
        path=txp, format=fam, frames=frames, length_unit=cal.get("length_unit"),
        traction_unit=cal.get("traction_unit"), files=[str(txp), str(typ)],
    )  # fmt: skip


def _read_npy(p: Path) -> np.ndarray:
    with open(p, "rb") as fh:
        _check_npy(p, "the .npy array", fh)
        return np.load(fh, allow_pickle=False)


def _stack_frames(p: Path, a: np.ndarray) -> list[np.ndarray]:
    a = np.asarray(a)
    if a.dtype.kind not in "biuf" or a.ndim < 2 or a.size == 0:
        raise InputError(
            f"{p}: expected a numeric 2-D array (or a stack of 2-D frames), got dtype {a.dtype} "
            f"and shape {a.shape}."
        )
    a = a.astype(float)
    return [a] if a.ndim == 2 else list(a.reshape(-1, *a.shape[-2:]))
