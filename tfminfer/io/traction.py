"""Reading traction fields: the front end shared by every file format.

:func:`read_traction` returns one :class:`~tfminfer.traction.TractionField` (a
multi-frame file needs ``frame=``); :func:`read_traction_series` returns every
frame of one or several files. A loader per format turns a path into the
frames as the file has them (:mod:`tfminfer.io.tables`: text tables of ``x y
tx ty [|t|]``, PIVlab and ImageJ exports; :mod:`tfminfer.io.arrays`: ``.npy``
pairs, pyTFM folders and ``.npz``; :mod:`tfminfer.io.matlab`: MATLAB v5 and
v7.3; :mod:`tfminfer.io.tiff`: two-channel TIFF or ``*_tx.tif``/``*_ty.tif``
pairs); this module checks the options, picks the loader and converts units,
coordinates and sign once, in :func:`_build`, the same way for every format.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tfminfer import _checks
from tfminfer.errors import InputError
from tfminfer.grid import Grid
from tfminfer.io._source import (
    _LENGTH_ALIASES,
    _TRACTION_ALIASES,
    _frame_index,
    _guarded,
    _Options,
    _Source,
)
from tfminfer.io.arrays import _load_npz, _load_pair, _load_pair_folder, _pair_partner
from tfminfer.io.matlab import _load_mat
from tfminfer.io.tables import _load_table
from tfminfer.io.tiff import _load_tiff_channels
from tfminfer.traction import TractionField, TractionWarning

__all__ = [
    "COORDINATE_UNITS",
    "FORMATS",
    "TRACTION_UNITS",
    "read_traction",
    "read_traction_series",
]

#: Traction units accepted by the readers and their factor to Pa ("sim": none).
TRACTION_UNITS: dict[str, float] = {"Pa": 1.0, "kPa": 1e3, "nN/um2": 1e3, "sim": 1.0}
#: Units a file's coordinates can be in: pixels, micrometres, simulation units.
COORDINATE_UNITS: tuple[str, ...] = ("px", "um", "sim")
#: Format names for ``format=`` (``"auto"`` detects them by extension and content).
FORMATS: tuple[str, ...] = ("table", "npy", "npz", "mat", "tiff")

_PLAUSIBLE_PA = 1e6
_ROLES = ("x", "y", "tx", "ty", "magnitude")


def _canonical_unit(value, name, aliases, allowed, what):
    """``value`` as its canonical unit name (None stays None), or an error naming ``name``."""
    if value is None:
        return None
    canon = aliases.get(value.lower()) if isinstance(value, str) else None
    if canon is None:
        raise InputError(f"{name}: expected one of {', '.join(map(repr, allowed))} ({what}), "
                         f"got {value!r}.")
    return canon


def _check_options(
    *,
    format: str,
    units: str | None,
    pixel_size: float | None,
    coordinates: str | None,
    sign: float,
    variables: Mapping | None,
    grid_step: float | None,
    image_shape: Sequence[int] | None,
    image_pixel_size: float | None = None,
) -> _Options:
    if not isinstance(format, str) or format not in ("auto", *FORMATS):
        raise InputError(
            f"format: expected 'auto' or one of {', '.join(map(repr, FORMATS))}, got "
            f"{format!r}; leave format='auto' to detect it from the file."
        )
    units = _canonical_unit(units, "units", _TRACTION_ALIASES, TRACTION_UNITS,
                            "the unit of the tractions in the file")
    coordinates = _canonical_unit(coordinates, "coordinates", _LENGTH_ALIASES,
                                  COORDINATE_UNITS, "the unit of the file's coordinates")
    if pixel_size is not None:
        pixel_size = _checks.positive_float(pixel_size, "pixel_size", unit="µm per pixel")
    if image_pixel_size is not None:
        image_pixel_size = _checks.positive_float(image_pixel_size, "image_pixel_size",
                                                  unit="µm per pixel")
    if grid_step is not None:
        grid_step = _checks.positive_float(grid_step, "grid_step",
                                           unit="pixels between grid points")
    if image_shape is not None:
        ok = (
            isinstance(image_shape, Sequence)
            and len(image_shape) == 2
            and all(isinstance(n, (int, np.integer)) and n > 0 for n in image_shape)
        )
        if not ok:
            raise InputError(
                f"image_shape: expected (height, width) of the source image in pixels, got "
                f"{image_shape!r}; e.g. image_shape=(1984, 2026)."
            )
        if grid_step is not None:
            raise InputError(
                "grid_step and image_shape: got both; pass one (image_shape=(H, W) sets "
                "grid_step to mean(H / ny, W / nx), as pyTFM does)."
            )
        image_shape = (int(image_shape[0]), int(image_shape[1]))
    numeric = isinstance(sign, (int, float, np.integer, np.floating))
    if isinstance(sign, bool) or not numeric or sign not in (1, -1):
        raise InputError(
            f"sign: expected +1 (file stores the tissue's traction on the substrate) or -1 "
            f"(file stores the substrate's force on the cells), got {sign!r}."
        )
    if variables is not None:
        if not isinstance(variables, Mapping):
            raise InputError(
                f"variables: expected a dict such as {{'tx': 'Tx', 'ty': 'Ty'}}, got "
                f"{type(variables).__name__}."
            )
        bad = [k for k in variables if k not in _ROLES]
        if bad:
            raise InputError(
                f"variables: unknown keys {bad}; expected keys among {list(_ROLES)} mapping "
                "to names (or column numbers) in the file."
            )
        variables = dict(variables)
    return _Options(
        format=format,
        units=units,
        pixel_size=pixel_size,
        coordinates=coordinates,
        sign=float(sign),
        variables=variables,
        grid_step=grid_step,
        image_shape=image_shape,
        image_pixel_size=image_pixel_size,
    )



# --------------------------------------------------------------------------------------
# Public readers
# --------------------------------------------------------------------------------------


def read_traction(
    path: str | os.PathLike,
    *,
    format: str = "auto",
    units: str | None = None,
    pixel_size: float | None = None,
    coordinates: str | None = None,
    sign: int = 1,
    frame: int | None = None,
    variables: Mapping[str, str | int] | None = None,
    grid_step: float | None = None,
    image_shape: tuple[int, int] | None = None,
    image_pixel_size: float | None = None,
) -> TractionField:
    """Read one frame of a traction field from a file or a folder.

    Parameters
    ----------
    path : str or path-like
        A file, or a folder holding ``*tx.npy``/``*ty.npy`` (pyTFM) or
        ``*_tx.tif``/``*_ty.tif`` pairs. For a pair, either file may be given.
    format : {"auto", "table", "npy", "npz", "mat", "tiff"}, optional
        ``"auto"`` (default) detects the format from the extension, then the content.
    units : {"Pa", "kPa", "nN/um2", "sim"}, optional
        Unit of the tractions in the file. Default: the unit the file declares
        (unit-suffixed table headers such as ``tx_kPa``, the metadata of TIFFs
        written by :func:`tfminfer.io.write_traction_tiff`), else Pa. kPa and nN/µm² are
        multiplied by 1000; the result is stored in Pa. ``"sim"``: no conversion.
    pixel_size : float, optional
        Micrometres per pixel [µm/px] of the image the coordinates refer to.
        Pixel coordinates become ``x_um = x_px * pixel_size``.
    coordinates : {"px", "um", "sim"}, optional
        Unit of the file's coordinates (of ``grid_step`` for bare grids).
        Default: what the file declares, else ``"px"`` if ``pixel_size`` is
        given, else ``"sim"`` if ``units="sim"``; otherwise an error asks for one.
    sign : {+1, -1}, optional
        -1 flips the tractions, for files that store the substrate's force on
        the cells instead of the tissue's traction on the substrate.
    frame : int, optional
        0-based frame of a multi-frame file (MATLAB cell arrays, 3-D arrays,
        multi-page TIFFs, folders with several pairs). Required when the file
        holds more than one frame; use :func:`read_traction_series` for all.
    variables : dict, optional
        Names of the data in the file, keys among ``"tx"``, ``"ty"``, ``"x"``,
        ``"y"``, ``"magnitude"``: MATLAB variables (``"S.Tx"`` for a struct
        field), ``.npz`` keys, or table header names or 0-based column numbers.
        Default: detected from common names (see Notes).
    image_pixel_size : float, optional
        Pixel size of the image the tractions belong to [µm]; used as
        ``pixel_size`` when that is not given and the coordinates are in
        pixels or of unknown unit (a traction grid computed on images of the
        same camera), ignored for physical coordinates. The size used is in
        ``metadata["pixel_size_um"]``.
    grid_step : float, optional
        For bare grids with no coordinates (``.npy`` pairs, ``.npz`` without
        x/y, uncalibrated TIFF): distance between grid points in ``coordinates``
        units (pixels of the source image for ``"px"``; 1 if each array element
        is one pixel of size ``pixel_size``).
    image_shape : (int, int), optional
        For bare grids, ``(H, W)`` of the source image in pixels instead of
        ``grid_step``: the step is ``mean(H / ny, W / nx)``, the pyTFM rule.

    Returns
    -------
    TractionField
        In µm and Pa (or simulation units), ``metadata`` recording the source,
        format, frame, sign and conversions.

    Raises
    ------
    InputError
        Missing, unreadable or unrecognised file; a table that is not a regular
        grid; tx/ty of different shapes; no valid traction; missing or
        conflicting units; more than one frame and no ``frame``. A file whose
        used arrays declare more than :data:`tfminfer.io._source.MAX_ARRAY_BYTES`
        (2 GiB) each or :data:`~tfminfer.io._source.MAX_FILE_BYTES` (8 GiB) in all,
        checked before reading them; a MATLAB v7.3 file with external links,
        external storage, virtual datasets or link/reference cycles.

    Warns
    -----
    TractionWarning
        Tractions above 1e6 Pa after conversion (likely a unit mistake), or a
        table's magnitude column that disagrees with ``hypot(tx, ty)``.

    Notes
    -----
    Coordinates. Files with coordinates (tables, MATLAB/npz ``x``/``y`` as
    vectors or meshgrids, calibrated TIFF) give element centres directly;
    decreasing coordinates are reordered to increasing. Bare grids put element
    ``(iy, ix)`` at ``((ix + 0.5) * grid_step, (iy + 0.5) * grid_step)`` in the
    file's units; for pyTFM, grid point (i, j) of a (ny, nx) grid on an (H, W)
    bead image sits at pixel about ``(i H / ny, j W / nx)``, so pass
    ``image_shape=(H, W)`` and the bead-image ``pixel_size``. Table points may
    come in any order and may be missing (they become ``mask=False``).

    Names detected (case and underscores ignored): tx from ``tx, t_x, Tx,
    traction_x, TFM_x``; ty likewise; x from ``x, x_TFM, x_grid, x_pos``; y likewise.
    MATLAB 3-D arrays hold frames along the last axis (``ny x nx x nt``), NumPy
    3-D arrays along the first (``nt, ny, nx``).

    Examples
    --------
    An ImageJ FTTC table (``x y tx ty |t|``, coordinates in pixels of 0.5 µm):

    >>> import pathlib, tempfile
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "Traction_PIV1.txt"
    >>> _ = path.write_text("\\n".join(f"{x} {y} 10.0 0.0 10.0" for y in (8, 24) for x in (8, 24)))
    >>> t = read_traction(path, pixel_size=0.5)
    >>> t.shape, t.element_size, float(t.tx[0, 0]), t.length_unit, t.traction_unit
    ((2, 2), 8.0, 10.0, 'um', 'Pa')

    The same call reads ``traction_force.mat`` (``frame=0`` of a movie) or a
    pyTFM folder (``read_traction("KO_analyzed/05tx.npy", pixel_size=0.201,
    image_shape=(1984, 2026))``).
    """
    opts = _check_options(
        format=format, units=units, pixel_size=pixel_size, coordinates=coordinates,
        sign=sign, variables=variables, grid_step=grid_step, image_shape=image_shape,
        image_pixel_size=image_pixel_size,
    )  # fmt: skip
    src = _load(path, opts)
    k = _frame_index(src, frame, "read_traction_series")
    fld = _build(src, k, opts)
    _emit_warnings(src.notes, [fld], stacklevel=3)
    return fld


def read_traction_series(
    paths: str | os.PathLike | Sequence[str | os.PathLike],
    *,
    format: str = "auto",
    units: str | None = None,
    pixel_size: float | None = None,
    coordinates: str | None = None,
    sign: int = 1,
    variables: Mapping[str, str | int] | None = None,
    grid_step: float | None = None,
    image_shape: tuple[int, int] | None = None,
    image_pixel_size: float | None = None,
) -> list[TractionField]:
    """Read every frame of one multi-frame file, or of several files in order.

    Parameters
    ----------
    paths : path-like or sequence of path-like
        One path (all its frames, in file order) or a sequence of paths (their
        frames concatenated in the given order; sort file names yourself, e.g.
        ``Traction_PIV1.txt ... Traction_PIV15.txt`` numerically).
    format, units, pixel_size, coordinates, sign, variables, grid_step, image_shape
    image_pixel_size
        As in :func:`read_traction`, applied to every file.

    Returns
    -------
    list of TractionField
        One per frame; ``metadata["frame"]`` is the index within its file.
    """
    opts = _check_options(
        format=format, units=units, pixel_size=pixel_size, coordinates=coordinates,
        sign=sign, variables=variables, grid_step=grid_step, image_shape=image_shape,
        image_pixel_size=image_pixel_size,
    )  # fmt: skip
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    elif not isinstance(paths, Sequence) or len(paths) == 0:
        raise InputError(f"paths: expected a path or a non-empty sequence of paths, got {paths!r}.")
    fields: list[TractionField] = []
    notes: list[str] = []
    for p in paths:
        src = _load(p, opts)
        fields.extend(_build(src, k, opts) for k in range(len(src.frames)))
        notes.extend(src.notes)
    _emit_warnings(notes, fields, stacklevel=3)
    return fields


def _emit_warnings(notes: list[str], fields: list[TractionField], *, stacklevel: int) -> None:
    for note in dict.fromkeys(notes):
        warnings.warn(note, TractionWarning, stacklevel=stacklevel)
    for fld in fields:
        if fld.traction_unit != "Pa":
            continue
        peak = float(np.max(np.hypot(fld.tx, fld.ty)))
        if peak > _PLAUSIBLE_PA:
            given = fld.metadata.get("traction_unit_in_file", "Pa")
            warnings.warn(
                f"{fld.metadata.get('source')}: largest traction {peak:.3g} Pa after reading "
                f"the file as {given}; cell tractions are below ~1e4 Pa, so more than "
                f"{_PLAUSIBLE_PA:g} Pa usually means a unit mistake (a file in Pa read with "
                "units='kPa', or displacements read as tractions). Check units=.",
                TractionWarning,
                stacklevel=stacklevel,
            )
            return


# --------------------------------------------------------------------------------------
# From a raw frame to a TractionField: units, coordinates, sign, mask
# --------------------------------------------------------------------------------------


def _resolve_units(src: _Source, opts: _Options) -> tuple[str, str, float | None]:
    """Return (traction unit in file, coordinate unit in file, pixel size used [µm])."""
    where = src.path
    opts = _with_image_pixel_size(src, opts)
    for given, declared, arg in (
        (opts.units, src.traction_unit, "units"),
        (opts.coordinates, src.length_unit, "coordinates"),
    ):
        if given is not None and declared is not None and given != declared:
            raise InputError(
                f"{where}: {arg}={given!r} contradicts the file, which declares {declared!r}; "
                f"drop {arg}= to use the file's unit, or fix the file."
            )
    t_unit = opts.units or src.traction_unit
    c_unit = opts.coordinates or src.length_unit
    if t_unit is None:
        t_unit = "sim" if c_unit == "sim" else "Pa"
    if c_unit is None:
        if opts.pixel_size is not None:
            c_unit = "px"
        elif t_unit == "sim":
            c_unit = "sim"
        else:
            raise InputError(
                f"{where}: the unit of the coordinates is unknown; pass pixel_size=<µm per "
                "pixel> if they are pixels (coordinates='px'), or coordinates='um' if they "
                "are already micrometres (coordinates='sim' with units='sim' for simulations)."
            )
    if c_unit == "px" and opts.pixel_size is None:
        raise InputError(
            f"{where}: coordinates are in pixels but no pixel_size was given; pass "
            "pixel_size=<µm per pixel of the image the coordinates refer to>."
        )
    if c_unit != "px" and opts.pixel_size is not None:
        raise InputError(
            f"{where}: pixel_size={opts.pixel_size!r} was given but the coordinates are in "
            f"{c_unit!r}; drop pixel_size, or pass coordinates='px' if they are pixels."
        )
    if (c_unit == "sim") != (t_unit == "sim"):
        raise InputError(
            f"{where}: coordinates in {c_unit!r} with tractions in {t_unit!r}; simulation "
            "units must be used for both (coordinates='sim', units='sim') or for neither."
        )
    return t_unit, c_unit, opts.pixel_size


def _with_image_pixel_size(src: _Source, opts: _Options) -> _Options:
    """``opts`` with ``pixel_size`` from ``image_pixel_size`` where the coordinates need one."""
    if opts.pixel_size is not None or opts.image_pixel_size is None:
        return opts
    c_unit = opts.coordinates or src.length_unit
    t_unit = opts.units or src.traction_unit
    if c_unit == "px" or (c_unit is None and t_unit != "sim"):
        return dataclasses.replace(opts, pixel_size=opts.image_pixel_size)
    return opts


def _components(src: _Source, k: int, scale: float, names: tuple[str, str], quantity: str,
                *, read="variables="):
    """The two vector components of frame ``k`` times ``scale``, and where both are finite;
    InputError when their grids differ or no value is finite."""
    fr = src.frames[k]
    a = np.asarray(fr.tx, dtype=float) * scale
    b = np.asarray(fr.ty, dtype=float) * scale
    if a.shape != b.shape:
        raise InputError(
            f"{src.path}: {names[0]} has shape {a.shape} but {names[1]} has shape {b.shape}; "
            "both components must be on the same grid."
        )
    valid = np.isfinite(a) & np.isfinite(b)
    if not valid.any():
        raise InputError(
            f"{src.path}: frame {k} has no valid {quantity} (every value is NaN or missing); "
            f"check the variables/columns read ({read}), or pick another frame."
        )
    return a, b, valid


def _frame_metadata(src: _Source, k: int, entries: dict) -> dict[str, Any]:
    """A frame's metadata: where it was read, ``entries``, then the file's own."""
    fr = src.frames[k]
    meta: dict[str, Any] = {"source": str(src.path), "format": src.format, "frame": k,
                            "n_frames": len(src.frames), **entries}
    if fr.label is not None:
        meta["frame_label"] = fr.label
    if src.files:
        meta["files"] = list(src.files)
    meta.update(src.info)
    return meta


def _build(src: _Source, k: int, opts: _Options) -> TractionField:
    fr = src.frames[k]
    where = src.path
    t_unit, c_unit, pixel_size = _resolve_units(src, opts)
    factor = TRACTION_UNITS[t_unit] * opts.sign
    tx, ty, valid = _components(src, k, factor, ("tx", "ty"), "traction")
    meta = _frame_metadata(src, k, {
        "sign": int(opts.sign),
        "convention": "traction exerted by the tissue on the substrate",
        "traction_unit_in_file": t_unit,
        "traction_factor": TRACTION_UNITS[t_unit],
        "coordinates_in_file": c_unit,
        "pixel_size_um": pixel_size,
    })
    x, y, h = _frame_grid(src, fr, opts, c_unit, meta)
    scale = pixel_size if c_unit == "px" else 1.0
    length_unit = "sim" if c_unit == "sim" else "um"
    try:
        return TractionField(
            x=np.asarray(x, dtype=float) * scale,
            y=np.asarray(y, dtype=float) * scale,
            tx=tx,
            ty=ty,
            element_size=h * scale,
            length_unit=length_unit,
            traction_unit="sim" if t_unit == "sim" else "Pa",
            mask=valid,
            metadata=meta,
        )
    except InputError as err:
        raise InputError(f"{where}: {err}") from err


def _frame_grid(src: _Source, fr, opts: _Options, c_unit: str, meta: dict):
    """(x, y, h) of a frame's grid in the file's coordinate unit; bare grids get theirs
    from ``grid_step`` or ``image_shape`` (recorded in ``meta``)."""
    where = src.path
    ny, nx = np.shape(fr.tx)
    if fr.x is None:
        step = opts.grid_step
        if opts.image_shape is not None:
            step = float(np.mean(np.array(opts.image_shape) / np.array([ny, nx])))
        if step is None:
            raise InputError(
                f"{where}: the grid has no coordinates; pass grid_step=<{c_unit} between grid "
                "points> (1 if each array element is one pixel of size pixel_size), or "
                "image_shape=(H, W) of the source image for pyTFM-style grids."
            )
        x, y = Grid((0.0, 0.0), step, (ny, nx)).centres()
        meta["grid_step"] = step
        meta["grid_rule"] = "element (iy, ix) centred at ((ix+0.5)*grid_step, (iy+0.5)*grid_step)"
        return x, y, step
    if opts.grid_step is not None or opts.image_shape is not None:
        raise InputError(
            f"{where}: the file carries its own coordinates; drop grid_step/image_shape "
            "(they apply only to bare grids without coordinates)."
        )
    if fr.element_size is None:
        raise InputError(
            f"{where}: the grid has a single element, so its size cannot be inferred "
            "from the coordinates; such a field cannot be read."
        )
    return fr.x, fr.y, fr.element_size


# --------------------------------------------------------------------------------------
# Dispatch
# --------------------------------------------------------------------------------------

_EXTENSIONS = {
    ".csv": "table", ".txt": "table", ".tsv": "table", ".dat": "table", ".tab": "table",
    ".npy": "npy", ".npz": "npz", ".mat": "mat", ".tif": "tiff", ".tiff": "tiff",
}  # fmt: skip


def _load(path: str | os.PathLike, opts: _Options) -> _Source:
    if not isinstance(path, (str, os.PathLike)):
        raise InputError(f"path: expected a file or folder path, got {type(path).__name__}.")
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file or folder; check the path.")
    if not p.is_dir():
        _checks.regular_file(p, "a traction or displacement file")
    fmt = opts.format
    if p.is_dir():
        if fmt not in ("auto", "npy", "tiff"):
            raise InputError(
                f"{p}: is a folder; format={fmt!r} needs a file. Folders are read as "
                "pairs of component files (pyTFM's *tx.npy/*ty.npy, *u.npy/*v.npy; "
                "*_tx.tif/*_ty.tif)."
            )
        return _load_pair_folder(p, fmt, opts)
    if fmt == "auto":
        fmt = _EXTENSIONS.get(p.suffix.lower()) or _sniff(p, opts)
    if opts.variables is not None and fmt in ("npy", "tiff"):
        raise InputError(
            f"{p}: variables= does not apply to {fmt} files (they hold unnamed arrays); drop it."
        )
    if fmt == "table":
        return _load_table(p, opts)
    if fmt == "npz":
        return _load_npz(p, opts)
    if fmt == "mat":
        return _load_mat(p, opts)
    q = opts.quantity
    if fmt == "npy":
        return _load_pair(p, "npy", q=q)
    if _pair_partner(p, q) is not None:
        return _load_pair(p, "tiff", q=q)
    return _load_tiff_channels(p, q)


def _sniff(p: Path, opts: _Options) -> str:
    head = _guarded(p, "read", lambda: _read_head(p))
    what = opts.quantity.name
    if head.startswith(b"\x93NUMPY"):
        return "npy"
    if head.startswith(b"PK"):
        return "npz"
    if head.startswith(b"MATLAB") or head[512:520] == b"\x89HDF\r\n\x1a\n":
        return "mat"
    if head[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
        return "tiff"
    if b"\x00" not in head[:512]:
        return "table"
    raise InputError(
        f"{p}: unknown {what} file format (extension {p.suffix!r}); supported: text "
        "tables (.csv/.txt/.tsv/.dat), .npy pairs and pyTFM folders, .npz, MATLAB .mat "
        "(v5, v7.3), TIFF (.tif/.tiff). Pass format= one of "
        f"{', '.join(map(repr, FORMATS))} if the extension is misleading."
    )


def _read_head(p: Path) -> bytes:
    with open(p, "rb") as fh:
        return fh.read(520)
