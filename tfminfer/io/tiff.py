"""TIFF: traction maps in, calibrated float and label images out.

Every TIFF tfminfer writes goes through :func:`write_calibrated_tiff`: an
ImageJ-compatible file whose X/YResolution is ``1 / pixel_size`` pixels per unit
and whose ``unit`` is ``micron`` (for ``"um"``) or ``sim``, so Fiji shows
physical lengths; no timestamps, written atomically, so the same data give the
same bytes. On top of it: :func:`write_map_tiff` (float32 per-cell maps),
:func:`write_label_tiff` (label images) and :func:`write_traction_tiff` (traction
fields, with the extra ``tfminfer_*`` keys :func:`~tfminfer.io.read_traction`
restores the grid from).

Reading: a two-channel TIFF (tx, ty; channel axis first or last; pages are
frames) or one ``*_tx.tif``/``*_ty.tif`` pair (:mod:`tfminfer.io.arrays`); the
calibration comes from tfminfer's own keys, else from ImageJ's ``unit``,
resolution and ``xorigin``/``yorigin``, else the grid is bare. Every TIFF read
(traction maps, and the images and labels of :mod:`tfminfer.io.images` and
:mod:`tfminfer.io.segmentations`) checks the shape and dtype its header declares
against :data:`~tfminfer.io._source.MAX_ARRAY_BYTES` per page and
:data:`~tfminfer.io._source.MAX_FILE_BYTES` per file before reading pixels.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import tifffile

from tfminfer._atomic import atomic_path, atomic_write_bytes
from tfminfer.errors import InputError
from tfminfer.io._source import (
    _LENGTH_ALIASES,
    _TRACTION_ALIASES,
    TRACTION,
    _check_declared,
    _check_field,
    _Frame,
    _guarded,
    _Quantity,
    _Source,
)
from tfminfer.traction import _SPACING_RTOL, TractionField

__all__ = ["tiff_pixel_size", "write_calibrated_tiff", "write_label_tiff", "write_map_tiff",
           "write_traction_tiff"]


def write_calibrated_tiff(path, data, *, pixel_size, unit, metadata=None, imagej=True,
                          photometric=None, shape=None, dtype=None) -> Path:
    """Write an array as a TIFF calibrated in ``unit`` per pixel, atomically.

    Parameters
    ----------
    path : str or path-like
        Output file; missing folders are created.
    data : (Y, X), (T, Y, X) or (C, Y, X) ndarray, or an iterable of (Y, X) frames
        Written with its own dtype (ImageJ files hold uint8, uint16 or float32). An
        iterable (with ``shape`` and ``dtype``) is written frame by frame, so a long
        stack is never held in memory whole.
    pixel_size : float
        Side of one pixel [``unit``]; the resolution is ``1 / pixel_size``.
    unit : {"um", "sim"}
        Length unit; ``"um"`` is written as ImageJ's ``micron``.
    metadata : dict, optional
        More ImageJ metadata (``axes``, ``Labels``, ``Info``, ...) after ``unit``.
    imagej : bool, optional
        Write an ImageJ hyperstack (default). False for dtypes ImageJ cannot
        hold (uint32 labels); the metadata then goes to a JSON description.
    photometric : str, optional
        Passed to :func:`tifffile.imwrite` (e.g. ``"minisblack"``).
    shape, dtype : optional
        Of the whole stack, when ``data`` is an iterable of frames.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    options = {} if photometric is None else {"photometric": photometric}
    if shape is not None:
        options.update(shape=tuple(shape), dtype=np.dtype(dtype))
    kwargs = {"imagej": imagej, "resolution": (1.0 / pixel_size, 1.0 / pixel_size),
              "metadata": {"unit": "micron" if unit == "um" else unit, **(metadata or {})},
              **options}
    if shape is None:
        buf = io.BytesIO()
        tifffile.imwrite(buf, data, **kwargs)
        return atomic_write_bytes(path, buf.getvalue())
    with atomic_path(path) as tmp:
        tifffile.imwrite(tmp, data, **kwargs)
    return Path(path)


def _stack_metadata(ndim, info, interval):
    """ImageJ metadata of a (T, Y, X) stack or a (Y, X) image: frames, not channels."""
    meta = {"axes": "TYX" if ndim == 3 else "YX", "Info": info}
    if interval is not None and ndim == 3:
        meta["finterval"] = float(interval)
    return meta


def write_map_tiff(path, stack, *, pixel_size, unit, quantity, interval=None,
                   shape=None) -> Path:
    """Write a per-cell map (one page per frame) as a float32 calibrated TIFF.

    Parameters
    ----------
    path : str or path-like
    stack : (Y, X) or (T, Y, X) array_like of float, or an iterable of (Y, X) frames
        NaN outside cells; an iterable (with ``shape``) is written frame by frame.
    pixel_size : float
        [``unit``] per pixel.
    unit : {"um", "sim"}
    quantity : str
        What the map holds, with its unit (``"pressure [nN/µm]"``), written to ``Info``.
    interval : float, optional
        Time between frames [s], stored as ImageJ's ``finterval``.
    shape : (T, Y, X), optional
        Of the stack, when ``stack`` is an iterable; ``T = 1`` is written as one image.

    Returns
    -------
    pathlib.Path
    """
    info = f"tfminfer per-cell map: {quantity}"
    if shape is not None:
        frames = (np.asarray(f, dtype=np.float32) for f in stack)
        shape = tuple(shape) if shape[0] > 1 else tuple(shape[1:])
        return write_calibrated_tiff(path, frames, pixel_size=pixel_size, unit=unit,
                                     metadata=_stack_metadata(len(shape), info, interval),
                                     shape=shape, dtype=np.float32)
    stack = np.asarray(stack, dtype=np.float32)
    return write_calibrated_tiff(path, stack, pixel_size=pixel_size, unit=unit,
                                 metadata=_stack_metadata(stack.ndim, info, interval))


def write_label_tiff(path, labels, *, pixel_size, unit, interval=None, shape=None,
                     max_label=None) -> Path:
    """Write label images (label = cell index + 1, 0 = no cell) as a calibrated TIFF.

    Parameters
    ----------
    path : str or path-like
    labels : (Y, X) or (T, Y, X) array_like of int, or an iterable of (Y, X) frames
        Written as uint16 (an ImageJ file), or as uint32 (plain TIFF) above
        65 535 labels. An iterable (with ``shape`` and ``max_label``) is written frame
        by frame.
    pixel_size : float
        [``unit``] per pixel.
    unit : {"um", "sim"}
    interval : float, optional
        Time between frames [s], stored as ImageJ's ``finterval``.
    shape : (T, Y, X), optional
        Of the stack, when ``labels`` is an iterable; ``T = 1`` is written as one image.
    max_label : int, optional
        The largest label of an iterable (it sets the dtype).

    Returns
    -------
    pathlib.Path
        A stack is written as frames (Fiji's T axis), not channels.
    """
    info = "tfminfer labels: label = cell + 1, 0 = no cell"
    if shape is None:
        labels = np.asarray(labels).squeeze()
        max_label = labels.max(initial=0)
    dtype = np.uint16 if max_label <= np.iinfo(np.uint16).max else np.uint32
    common = {"pixel_size": pixel_size, "unit": unit, "imagej": dtype == np.uint16,
              "photometric": "minisblack"}
    if shape is None:
        return write_calibrated_tiff(path, labels.astype(dtype),
                                     metadata=_stack_metadata(labels.ndim, info, interval),
                                     **common)
    shape = tuple(shape) if shape[0] > 1 else tuple(shape[1:])
    return write_calibrated_tiff(path, (np.asarray(f).astype(dtype) for f in labels),
                                 metadata=_stack_metadata(len(shape), info, interval),
                                 shape=shape, dtype=dtype, **common)


def write_traction_tiff(
    field: TractionField, path: str | os.PathLike, *, paired: bool = False
) -> tuple[Path, ...]:
    """Write a field as float32 ImageJ TIFF, one two-channel file or a pair.

    Pixel (iy, ix) of the image is element (iy, ix) of the field; masked
    elements are NaN. The calibration is written so that ImageJ shows
    physical coordinates (X/YResolution = 1 / element_size pixels per unit,
    ``unit=micron`` or ``unit=sim``, ``xorigin``/``yorigin`` in pixels) and so
    that :func:`~tfminfer.io.read_traction` restores the field exactly up to float32
    rounding of the tractions (element size, first centre and units are also
    stored as ``tfminfer_*`` keys of the ImageJ description). Writes are atomic.
    Both maps of a pair are written independently, each atomically.

    Parameters
    ----------
    field : TractionField
    path : str or path-like
        Output file, e.g. ``"traction.tif"``; missing folders are created.
    paired : bool, optional
        False (default): one file with two channels, axes ``CYX`` (tx, ty).
        True: two single-channel files ``<stem>_tx<suffix>`` and ``<stem>_ty<suffix>``.

    Returns
    -------
    tuple of pathlib.Path
        The file(s) written.
    """
    fld = _check_field(field, "write_traction_tiff field")
    path = Path(path)
    h = fld.element_size
    x0, y0 = float(fld.x[0]), float(fld.y[0])
    meta = {
        "xorigin": 0.5 - x0 / h,
        "yorigin": 0.5 - y0 / h,
        "tfminfer_element_size": repr(h),
        "tfminfer_x0": repr(x0),
        "tfminfer_y0": repr(y0),
        "tfminfer_length_unit": fld.length_unit,
        "tfminfer_traction_unit": fld.traction_unit,
    }
    tx = np.where(fld.mask, fld.tx, np.nan).astype(np.float32)
    ty = np.where(fld.mask, fld.ty, np.nan).astype(np.float32)
    tu = fld.traction_unit

    def write(target: Path, data: np.ndarray, axes: str, labels: list[str]) -> Path:
        return write_calibrated_tiff(target, data, pixel_size=h, unit=fld.length_unit,
                                     metadata={"axes": axes, "Labels": labels, **meta})

    if not paired:
        return (write(path, np.stack([tx, ty]), "CYX", [f"tx [{tu}]", f"ty [{tu}]"]),)
    out = []
    for comp, data in (("tx", tx), ("ty", ty)):
        target = path.with_name(f"{path.stem}_{comp}{path.suffix or '.tif'}")
        out.append(write(target, data, "YX", [f"{comp} [{tu}]"]))
    return tuple(out)


# --------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------


def _checked_series(p: Path, tif: tifffile.TiffFile) -> list:
    """The series of ``tif`` that make its image or stack, once their declared size is known
    to be within the limits: one series, or several of one shape and dtype (a file written
    a page at a time, read as their stack); pages of different shapes are an InputError,
    not silently the first one's."""
    series = list(tif.series)
    first = series[0]
    if any(s.shape != first.shape or s.dtype != first.dtype for s in series[1:]):
        shapes = ", ".join(str(tuple(s.shape)) for s in series[:4])
        raise InputError(
            f"{p}: holds {len(series)} image series of shapes {shapes}"
            f"{' ...' if len(series) > 4 else ''} (pages of different sizes, or several "
            "positions): give one stack whose frames all have one shape, or one file per "
            "series")
    if first.dtype is not None:
        itemsize = np.dtype(first.dtype).itemsize
        _check_declared(p, "a TIFF page", first.keyframe.shape, itemsize)
        _check_declared(p, "the TIFF image series", (len(series), *first.shape), itemsize,
                        total=True)
    return series


def _read_tiff_array(p) -> np.ndarray:
    """What ``tifffile.imread(p)`` returns (the first series), or the stack of a file's
    series of one shape, with its size checked first."""
    with tifffile.TiffFile(p) as tif:
        series = _checked_series(Path(p), tif)
        if len(series) == 1:
            return series[0].asarray()
        return np.stack([s.asarray() for s in series])


def _read_tiff(p: Path) -> tuple[np.ndarray, dict]:
    """Array, axes and calibration of the first series of a TIFF."""
    with tifffile.TiffFile(p) as tif:
        series = _checked_series(p, tif)
        data = (series[0].asarray() if len(series) == 1
                else np.stack([s.asarray() for s in series]))
        axes = series[0].axes if len(series) == 1 else "I" + series[0].axes
        ij = tif.imagej_metadata or {}
        page = tif.pages.first
        xres = page.tags.get("XResolution")
        yres = page.tags.get("YResolution")
        res = (xres.value if xres else None, yres.value if yres else None)
    return data, {"axes": axes, **_tiff_calibration(p, ij, res)}


def _tiff_calibration(p: Path, ij: dict, res: tuple) -> dict:
    if "tfminfer_element_size" in ij:
        try:
            cal = {
                "element_size": float(ij["tfminfer_element_size"]),
                "x0": float(ij["tfminfer_x0"]),
                "y0": float(ij["tfminfer_y0"]),
                "length_unit": _LENGTH_ALIASES[str(ij["tfminfer_length_unit"]).lower()],
                "traction_unit": _TRACTION_ALIASES[str(ij["tfminfer_traction_unit"]).lower()],
            }
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(
                f"{p}: incomplete or invalid tfminfer calibration in the ImageJ metadata "
                f"({type(err).__name__}: {err}); rewrite the file with write_traction_tiff()."
            ) from err
        return cal
    unit = _LENGTH_ALIASES.get(str(ij.get("unit", "")).lower())
    if unit not in ("um", "sim") or res[0] is None or res[1] is None:
        return {}
    if any(float(r[0]) <= 0 or float(r[1]) <= 0 for r in res):
        return {}  # a resolution of 0 (or 0/0) is ImageJ's "uncalibrated", not a pixel size
    hx, hy = (float(r[1]) / float(r[0]) for r in res)
    if abs(hx - hy) > _SPACING_RTOL * max(hx, hy):
        raise InputError(
            f"{p}: ImageJ calibration has pixel width {hx:.6g} but height {hy:.6g}; traction "
            "grids must have square elements."
        )
    return {
        "element_size": hx,
        "x0": (0.5 - float(ij.get("xorigin", 0.0))) * hx,
        "y0": (0.5 - float(ij.get("yorigin", 0.0))) * hx,
        "length_unit": unit,
    }


def _calibrated_frame(tx: np.ndarray, ty: np.ndarray, cal: dict, label: str | None) -> _Frame:
    if "element_size" not in cal:
        return _Frame(tx, ty, label=label)
    h = cal["element_size"]
    ny, nx = tx.shape
    return _Frame(tx, ty, cal["x0"] + h * np.arange(nx), cal["y0"] + h * np.arange(ny), h, label)


def _load_tiff_channels(p: Path, q: _Quantity = TRACTION) -> _Source:
    data, cal = _guarded(p, "read the TIFF file", lambda: _read_tiff(p))
    a = np.asarray(data)
    axes = cal.pop("axes")
    if a.dtype.kind not in "biuf":
        raise InputError(f"{p}: TIFF data of type {a.dtype} is not numeric.")
    ch = next((i for i, c in enumerate(axes) if c in "CS" and a.shape[i] == 2), None)
    if ch is None and a.ndim == 3:
        ch = 0 if a.shape[0] == 2 else 2 if a.shape[2] == 2 else None
    if ch is None and a.ndim == 4:
        ch = 1 if a.shape[1] == 2 else 3 if a.shape[3] == 2 else None
    if ch is None:
        c1, c2 = q.roles
        raise InputError(
            f"{p}: expected a two-channel TIFF ({c1}, {c2}) with the channel axis first or "
            f"last, got shape {a.shape} (axes {axes!r}); for one map per component name the "
            f"files *_{c1}.tif and *_{c2}.tif."
        )
    a = np.moveaxis(a.astype(float), ch, 0)
    ny, nx = a.shape[-2:]
    a = a.reshape(2, -1, ny, nx)
    n = a.shape[1]
    frames = [
        _calibrated_frame(a[0, k], a[1, k], cal, None if n == 1 else str(k)) for k in range(n)
    ]
    return _Source(
        path=p, format="tiff", frames=frames, length_unit=cal.get("length_unit"),
        traction_unit=cal.get("traction_unit"), files=[str(p)],
    )  # fmt: skip


def tiff_pixel_size(path):
    """The pixel size a TIFF's ImageJ calibration states, or None.

    Returns
    -------
    (float, str) or None
        ``(pixel size, length unit key)`` (``"um"`` or ``"sim"``) from the first
        page's resolution and the ImageJ unit; None when the file states none
        (no ImageJ unit, no resolution, or a resolution of 0).
    """
    p = Path(path)
    try:
        with tifffile.TiffFile(p) as tif:
            ij = tif.imagej_metadata or {}
            page = tif.pages.first
            res = tuple(page.tags[k].value if k in page.tags else None
                        for k in ("XResolution", "YResolution"))
    except (OSError, ValueError, tifffile.TiffFileError):
        return None
    cal = _tiff_calibration(p, {k: v for k, v in ij.items() if not k.startswith("tfminfer_")},
                            res)
    return (cal["element_size"], cal["length_unit"]) if cal else None
