"""Text tables: traction tables in, traction and result tables out.

A traction table has one row per grid element, ``x y tx ty [|t|]`` (PIVlab and
ImageJ exports, tfminfer's own CSV), a displacement table ``x y ux uy [|u|]``
(ImageJ PIV, the ImageJ FTTC plugin's input): comma-, semicolon-, tab- or
whitespace-separated, with or without a header, with or without units in the
column names (``tx_kPa``, ``x [px]``), decimal commas allowed, rows in any
order and missing elements as ``nan`` or absent rows. :func:`_load_table`
snaps the points onto their regular grid of square elements.

:func:`write_traction_csv` writes a field so that
:func:`~tfminfer.io.read_traction` gives it back; :func:`write_csv` writes any
result table (a DataFrame) at full float precision. Both write atomically.
"""

from __future__ import annotations

import io
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tfminfer._atomic import atomic_path, atomic_write_text
from tfminfer.errors import InputError
from tfminfer.io._source import (
    _LENGTH_ALIASES,
    _TRACTION_ALIASES,
    _check_field,
    _Frame,
    _guarded,
    _norm,
    _Options,
    _Quantity,
    _Source,
)
from tfminfer.traction import _SPACING_RTOL, TractionField

__all__ = ["write_csv", "write_traction_csv"]

_SNAP_RTOL = 1e-2  # a table point may sit this far (x spacing) off its grid node
_SQUARE_RTOL = 1e-3  # table x and y spacings must agree this well
_MAX_ELEMENTS = 10_000_000

_MISSING = {"", "nan", "-nan", "+nan", "na", "n/a", "null", "none"}
_UNIT_IN_BRACKETS = re.compile(r"^(?P<name>.*?)\s*[\[(]\s*(?P<unit>[^\])]*?)\s*[\])]$")


def _split_unit(token: str) -> tuple[str, str | None]:
    """``'tx [kPa]'`` / ``'tx_kPa'`` / ``'tx'`` -> (base name, unit or None)."""
    m = _UNIT_IN_BRACKETS.match(token)
    if m:
        return m["name"], m["unit"]
    if "_" in token:
        base, suffix = token.rsplit("_", 1)
        if suffix.lower() in _LENGTH_ALIASES or suffix.lower() in _TRACTION_ALIASES:
            return base, suffix
    return token, None


def _parse_float(tok: str, decimal_comma: bool) -> float:
    if tok.lower() in _MISSING:
        return math.nan
    if decimal_comma:
        tok = tok.replace(",", ".")
    return float(tok)


def _is_number(tok: str, decimal_comma: bool) -> bool:
    try:
        _parse_float(tok, decimal_comma)
    except ValueError:
        return False
    return True


def _load_table(p: Path, opts: _Options) -> _Source:
    raw = _guarded(p, "read", p.read_bytes)
    q = opts.quantity
    if b"\x00" in raw[:4096]:
        raise InputError(
            f"{p}: is a binary file, not a text table of {q.layout}; pass the right format= "
            "or the right file."
        )
    text = raw.decode("utf-8-sig", errors="replace")
    lines = [ln.strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith(("#", "%", "//"))]
    if not lines:
        raise InputError(f"{p}: the table is empty; expected rows of {q.layout} [magnitude].")
    sample = lines[-1]
    delim = next((d for d in (";", "\t", ",") if d in sample), None)
    decimal_comma = delim != "," and "," in sample

    def split(line: str) -> list[str]:
        if delim is None:
            return line.split()
        return [tok.strip() for tok in line.split(delim)]

    first = split(lines[0])
    has_header = not all(_is_number(tok, decimal_comma) for tok in first)
    header = _merge_bracket_tokens(first) if has_header else None
    rows = lines[1:] if has_header else lines
    ncol = len(split(rows[0])) if rows else len(header or [])
    if not rows:
        raise InputError(f"{p}: the table has a header but no data rows.")
    data = np.empty((len(rows), ncol))
    for i, line in enumerate(rows):
        toks = split(line)
        if len(toks) != ncol:
            raise InputError(
                f"{p}: data row {i + 1} has {len(toks)} columns, expected {ncol} like the first "
                "row; fix the row or remove it."
            )
        try:
            data[i] = [_parse_float(tok, decimal_comma) for tok in toks]
        except ValueError as err:
            raise InputError(
                f"{p}: data row {i + 1} ({line[:60]!r}) holds a value that is not a number; "
                f"expected numeric columns {q.layout} [magnitude]."
            ) from err
    if header is not None and len(header) != ncol:
        raise InputError(
            f"{p}: the header has {len(header)} names ({header}) but the rows have {ncol} "
            "columns; fix the header."
        )
    cols, length_unit, traction_unit = _table_columns(p, header, ncol, opts.variables, q)
    xs, ys = data[:, cols["x"]], data[:, cols["y"]]
    txs, tys = data[:, cols["tx"]], data[:, cols["ty"]]
    notes = []
    if "magnitude" in cols:
        mag = data[:, cols["magnitude"]]
        hyp = np.hypot(txs, tys)
        ok = np.isfinite(mag) & np.isfinite(hyp)
        scale = float(np.max(hyp[ok])) if ok.any() else 0.0
        if ok.any() and not np.allclose(mag[ok], hyp[ok], rtol=1e-3, atol=1e-6 * scale):
            notes.append(
                f"{p}: the magnitude column (column {cols['magnitude']}) differs from "
                f"hypot({', '.join(q.roles)}) by up to "
                f"{np.max(np.abs(mag[ok] - hyp[ok])):.3g}; the columns may not be {q.layout} "
                "magnitude - check them, or name them with variables=."
            )
    frame = _grid_from_points(p, xs, ys, txs, tys)
    info = {"columns": {k: (header[v] if header else v) for k, v in cols.items()}}
    return _Source(
        path=p, format="table", frames=[frame], length_unit=length_unit,
        traction_unit=traction_unit, files=[str(p)], info=info, notes=notes,
    )  # fmt: skip


def _merge_bracket_tokens(tokens: list[str]) -> list[str]:
    """Rejoin ``['x', '[px]']`` (a whitespace-split header) into ``['x [px]']``."""
    out: list[str] = []
    for tok in tokens:
        if out and tok[:1] in "[(" and tok[-1:] in "])":
            out[-1] = f"{out[-1]} {tok}"
        else:
            out.append(tok)
    return out


def _table_columns(
    p: Path, header: list[str] | None, ncol: int, variables: dict | None, q: _Quantity
) -> tuple[dict[str, int], str | None, str | None]:
    names = {"tx": q.roles[0], "ty": q.roles[1]}  # internal role -> the user's name
    cols: dict[str, int] = {}
    units: dict[str, str | None] = {}
    for role, ref in (variables or {}).items():
        if isinstance(ref, (int, np.integer)) and not isinstance(ref, bool):
            if not 0 <= ref < ncol:
                raise InputError(
                    f"{p}: variables[{names.get(role, role)!r}]={ref} is not a column number; "
                    "the table has "
                    f"{ncol} columns (0..{ncol - 1})."
                )
            cols[role] = int(ref)
            units[role] = _split_unit(header[ref])[1] if header else None
        elif isinstance(ref, str) and header is not None:
            hits = [i for i, h in enumerate(header) if h == ref]
            hits = hits or [i for i, h in enumerate(header) if h.lower() == ref.lower()]
            if len(hits) != 1:
                raise InputError(
                    f"{p}: variables[{names.get(role, role)!r}]={ref!r} does not name one "
                    "column of the header "
                    f"{header}; use a header name or a 0-based column number."
                )
            cols[role] = hits[0]
            units[role] = _split_unit(header[hits[0]])[1]
        else:
            raise InputError(
                f"{p}: variables[{names.get(role, role)!r}]={ref!r}: expected a 0-based column "
                "number"
                + (" or a header name" if header is not None else " (the table has no header)")
                + "."
            )
    if header is not None:
        for i, name in enumerate(header):
            if i in cols.values():
                continue
            base, unit = _split_unit(name)
            role = next((r for r, al in q.aliases.items() if _norm(base) in al), None)
            if role is None or role in cols:
                if role is not None and role != "magnitude":
                    user = names.get(role, role)
                    raise InputError(
                        f"{p}: columns {header[cols[role]]!r} and {name!r} both look like "
                        f"{user}; name the right one with variables={{{user!r}: ...}}."
                    )
                continue
            cols[role] = i
            units[role] = unit
    elif not variables:
        if ncol not in (4, 5):
            a, b = q.roles
            raise InputError(
                f"{p}: a table without header must have 4 or 5 columns ({q.layout} "
                f"[magnitude]), got {ncol}; add a header or pass "
                f"variables={{'x': 0, 'y': 1, '{a}': 2, '{b}': 3}}."
            )
        cols = {"x": 0, "y": 1, "tx": 2, "ty": 3}
        if ncol == 5:
            cols["magnitude"] = 4
    missing = [names.get(r, r) for r in ("x", "y", "tx", "ty") if r not in cols]
    if missing:
        a, b = q.roles
        raise InputError(
            f"{p}: found no column for {missing} in the header {header}; expected names like "
            f"x, y, {a}, {b} (optionally with units, e.g. x_um, {a} [{_example_unit(q)}]) or "
            "pass variables= with the column names or numbers."
        )
    length_unit = _agreed_unit(p, units, ("x", "y"), _LENGTH_ALIASES, "coordinate", names)
    traction_unit = _agreed_unit(p, units, ("tx", "ty"), q.unit_aliases, q.name, names)
    return cols, length_unit, traction_unit


def _example_unit(q: _Quantity) -> str:
    return "Pa" if q.name == "traction" else "px"


def _agreed_unit(
    p: Path, units: dict[str, str | None], roles: tuple[str, str], aliases: dict, what: str,
    names: dict,
) -> str | None:
    found = {}
    for role in roles:
        u = units.get(role)
        if u is None:
            continue
        canon = aliases.get(u.lower())
        if canon is None:
            raise InputError(
                f"{p}: the {names.get(role, role)} column declares unit {u!r}, which is not a "
                f"known {what} unit "
                f"({', '.join(sorted(set(aliases.values())))}); fix the header or pass variables= "
                "with column numbers and units= / coordinates= explicitly."
            )
        found[role] = canon
    if len(set(found.values())) > 1:
        named = {names.get(r, r): u for r, u in found.items()}
        raise InputError(
            f"{p}: the {names.get(roles[0], roles[0])} and {names.get(roles[1], roles[1])} "
            f"columns declare different units {named}; fix the header."
        )
    return next(iter(found.values()), None)


@dataclass
class _Axis:
    coords: np.ndarray  # node coordinates, increasing
    index: np.ndarray  # node index of each point
    step: float | None
    exact: bool  # the file's values are uniform and complete: kept as they are
    intercept: float


def _axis_from_points(p: Path, values: np.ndarray, name: str) -> _Axis:
    u, inverse = np.unique(values, return_inverse=True)
    scale = max(float(np.max(np.abs(u))), float(u[-1] - u[0]))
    starts = np.concatenate([[True], np.diff(u) > 1e-9 * scale])
    groups = np.split(u, np.flatnonzero(starts)[1:])
    centres = np.array([np.median(g) for g in groups])
    label = np.cumsum(starts) - 1
    if centres.size == 1:
        return _Axis(centres, np.zeros(values.size, dtype=int), None, True, float(centres[0]))
    k = np.rint((centres - centres[0]) / np.min(np.diff(centres)))
    for _ in range(2):  # refine spacing by least squares, then re-snap
        design = np.stack([np.ones_like(k), k], axis=1)
        (a, b), *_ = np.linalg.lstsq(design, centres, rcond=None)
        k = np.rint((centres - centres[0]) / b)
    design = np.stack([np.ones_like(k), k], axis=1)
    (a, b), *_ = np.linalg.lstsq(design, centres, rcond=None)
    dev = float(np.max(np.abs(centres - (a + b * k))))
    n = int(k[-1]) + 1
    if dev > _SNAP_RTOL * b or np.any(np.diff(k) <= 0) or n > _MAX_ELEMENTS:
        raise InputError(
            f"{p}: the {name} coordinates ({centres.size} distinct values from {centres[0]:g} "
            f"to {centres[-1]:g}) do not lie on a regular grid (a point sits {dev:.3g} off a "
            f"spacing of {b:.6g}); tables must sample a regular grid of square elements - "
            "resample the data onto one first."
        )
    d = np.diff(centres)
    exact = n == centres.size and float(np.max(np.abs(d - b))) <= _SPACING_RTOL * b
    if exact:
        b = (centres[-1] - centres[0]) / (n - 1)
    coords = centres if exact else a + b * np.arange(n)
    return _Axis(coords, k.astype(int)[label[inverse]], float(b), exact, float(a))


def _grid_from_points(
    p: Path, xs: np.ndarray, ys: np.ndarray, txs: np.ndarray, tys: np.ndarray
) -> _Frame:
    bad = ~(np.isfinite(xs) & np.isfinite(ys))
    if bad.any():
        raise InputError(
            f"{p}: {int(bad.sum())} rows have missing or non-finite x/y coordinates (first at "
            f"data row {int(np.flatnonzero(bad)[0]) + 1}); every row needs a position - drop "
            "those rows."
        )
    ax = _axis_from_points(p, xs, "x")
    ay = _axis_from_points(p, ys, "y")
    hx, hy = ax.step, ay.step
    if hx is None and hy is None:
        raise InputError(
            f"{p}: all points share one position, so the grid spacing is unknown; a table "
            "needs at least two distinct x or y values."
        )
    h = hx if hy is None else hy if hx is None else 0.5 * (hx + hy)
    if hx is not None and hy is not None:
        if abs(hx - hy) > _SQUARE_RTOL * h:
            raise InputError(
                f"{p}: the grid spacing is {hx:.6g} in x but {hy:.6g} in y; traction grids "
                "must have square elements - resample onto a square grid."
            )
    for axis in (ax, ay):  # keep the file's values only if they already fit spacing h
        if axis.coords.size > 1 and np.max(np.abs(np.diff(axis.coords) - h)) > 0.1 * (
            _SPACING_RTOL * h
        ):
            axis.coords = axis.intercept + h * np.arange(axis.coords.size)
    nx, ny = ax.coords.size, ay.coords.size
    if nx * ny > _MAX_ELEMENTS:
        raise InputError(
            f"{p}: the points span a {ny} x {nx} grid, far more than the {xs.size} rows; this "
            "is not a regular grid - resample the data onto one first."
        )
    flat = ay.index * nx + ax.index
    if np.unique(flat).size != flat.size:
        raise InputError(
            f"{p}: some grid positions appear in more than one row; each (x, y) must appear "
            "once - remove the duplicates."
        )
    tx = np.full(ny * nx, np.nan)
    ty = np.full(ny * nx, np.nan)
    tx[flat] = txs
    ty[flat] = tys
    return _Frame(tx.reshape(ny, nx), ty.reshape(ny, nx), ax.coords, ay.coords, h)


# --------------------------------------------------------------------------------------
# Writers
# --------------------------------------------------------------------------------------


def write_traction_csv(field: TractionField, path: str | os.PathLike) -> Path:
    """Write a field as a comma-separated table, one row per element.

    Columns ``x_<lu>, y_<lu>, tx_<tu>, ty_<tu>`` (e.g. ``x_um,y_um,tx_Pa,ty_Pa``),
    x varying fastest, values as ``%.17g`` so that :func:`~tfminfer.io.read_traction` gives
    the same field back. Masked elements are written with ``tx = ty = nan``.
    The write is atomic (temporary file in the same folder, then ``os.replace``).

    Parameters
    ----------
    field : TractionField
    path : str or path-like
        Output file; missing folders are created.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    fld = _check_field(field, "write_traction_csv field")
    path = Path(path)
    yy, xx = np.meshgrid(fld.y, fld.x, indexing="ij")
    table = np.column_stack(
        [
            xx.ravel(),
            yy.ravel(),
            np.where(fld.mask, fld.tx, np.nan).ravel(),
            np.where(fld.mask, fld.ty, np.nan).ravel(),
        ]
    )
    lu, tu = fld.length_unit, fld.traction_unit
    header = f"x_{lu},y_{lu},tx_{tu},ty_{tu}"

    buf = io.StringIO()
    np.savetxt(buf, table, fmt="%.17g", delimiter=",", header=header, comments="")
    return atomic_write_text(path, buf.getvalue())


def write_csv(path, table):
    """Write a DataFrame, or a sequence of them, as CSV, atomically, floats at full
    precision (``%.17g``).

    Parameters
    ----------
    path : str or path-like
        Output file; missing folders are created.
    table : pandas.DataFrame or iterable of pandas.DataFrame
        Written without its index; units belong in the column names. An iterable is
        written piece by piece under one header (each piece with the columns of the
        first, in any order), so a movie's table is never held whole; the file is that
        of the pieces concatenated.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    if hasattr(table, "to_csv"):  # one DataFrame
        return atomic_write_text(path, table.to_csv(index=False, float_format="%.17g"))
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as fh:
        columns = None
        for piece in table:
            if columns is None:
                columns = list(piece.columns)
            elif set(piece.columns) != set(columns):
                raise ValueError(f"{path}: a piece of the table has columns "
                                 f"{sorted(piece.columns)}, the first had {sorted(columns)}")
            piece[columns].to_csv(fh, index=False, header=fh.tell() == 0,
                                  float_format="%.17g")
        if columns is None:
            raise ValueError(f"{path}: no table to write (no pieces given)")
    return Path(path)
