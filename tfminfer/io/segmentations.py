"""Segmentations made by other tools, read as consecutive, confluent labels.

:func:`read_segmentation` returns a :class:`Segmentation` (labels plus the ids
they had in the file):

- instance label images (TIFF, PNG, ``.npy``/``.npz``: Cellpose ``_masks``,
  any 0-background labels), relabelled to ``1..n``
  (:func:`tfminfer.segment.relabel`);
- Cellpose ``_seg.npy`` files: a pickled dict with key ``"masks"``. Loading a
  pickle runs code from the file, so it needs ``trust=True``;
- 1-pixel skeletons (Tissue Analyzer ``handCorrection.tif``, ForSys-style RGB
  skeletons) and binary boundary masks of any width (hand-drawn borders):
  cells are the 4-connected components of the non-boundary pixels, then the
  boundary pixels go to the nearest cell
  (:func:`tfminfer.segment.labels_from_boundaries`);
- pyTFM masks (``kind="pytfm"``; the ``mask`` array of pyTFM's clickpoints
  database export, or the same values in ``.npy``, TIFF or PNG): ``1`` draws
  the outline of the traction-integration area, ``2`` the cell borders, the
  colony's own outline included. The cells are the regions the borders
  enclose, the borders split between the cells beside them, everything else
  is medium (0); ``Segmentation.area`` is the integration area (the outline
  with its inside), on the same pixel grid.

Label images follow the project's convention (``docs/conventions``): ``0`` is
no cell, ``1..n`` are cells.
"""

from __future__ import annotations

import os
import struct
import zipfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import tifffile
from scipy import ndimage

from tfminfer import _checks
from tfminfer.errors import InputError
from tfminfer.io._source import _check_declared, _check_npy
from tfminfer.io.images import open_stack
from tfminfer.io.tiff import _read_tiff_array
from tfminfer.segment import (
    _SPECK_AREA_FRACTION,
    _closed,
    _label_dtype,
    labels_from_boundaries,
    relabel,
)

__all__ = ["KINDS", "Segmentation", "read_segmentation"]

#: What ``read_segmentation(kind=...)`` can read a file as.
KINDS = ("auto", "labels", "cellpose", "skeleton", "boundaries", "pytfm")

# Default gap closing of "boundaries" masks [px]; a boundary image is a 1-px "skeleton"
# when an erosion by a 3x3 cross keeps less than this fraction of it.
_BOUNDARY_GAP_PX = 3
_SKELETON_ERODED_FRACTION = 0.05
# An auto-read image whose 4-neighbours differ more often than this is an intensity image.
_INTENSITY_CHANGES = 0.5
# pyTFM's values: the traction-integration area's outline and the cell borders.
_PYTFM_OUTLINE, _PYTFM_BORDER = 1, 2
# An auto-read {0, 1, 2} image is a pyTFM mask only if its 1-pixels are a line (at most this
# fraction of the area they enclose) around every 2-pixel; a label image of two cells is not.
_PYTFM_LINE_FRACTION = 0.5
_FOUR = ndimage.generate_binary_structure(2, 1)
_EIGHT = ndimage.generate_binary_structure(2, 2)


@dataclass(frozen=True, eq=False)
class Segmentation:
    """A segmentation read from a file.

    Attributes
    ----------
    labels : (ny, nx) or (n_frames, ny, nx) ndarray of uint16 or uint32
        0 = no cell, cells ``1..n`` (consecutive over the whole file, so in
        a stack a label is the same id in every frame).
    original_ids : (n,) ndarray of int64
        ``original_ids[k - 1]`` is the id that label ``k`` had in the file;
        for skeletons and boundary masks, which have no ids, ``1..n``.
    kind : str
        What the file was read as: ``"labels"``, ``"cellpose"``,
        ``"skeleton"``, ``"boundaries"`` or ``"pytfm"``.
    source : str
        The path read.
    area : (ny, nx) ndarray of bool, or None
        pyTFM masks: the traction-integration area (its outline and all
        inside it), on the pixel grid of ``labels``; it holds every cell.
        None for the other kinds, which have no such area.

    ``numpy.asarray(segmentation)`` is ``segmentation.labels``.
    """

    labels: np.ndarray
    original_ids: np.ndarray
    kind: str
    source: str
    area: np.ndarray | None = None

    @property
    def n_cells(self) -> int:
        """Number of labels ``n``."""
        return int(self.original_ids.size)

    def __array__(self, dtype=None, copy=None):
        if dtype is None and not copy:
            return self.labels
        return np.array(self.labels, dtype=dtype, copy=True)


def read_segmentation(
    path,
    *,
    kind="auto",
    trust=False,
    key=None,
    boundary_value=None,
    outline_value=None,
    max_gap=None,
    max_area=None,
    border_outside=False,
    frame=None,
):
    """Read a segmentation made elsewhere as consecutive, confluent labels.

    Parameters
    ----------
    path : str or path-like
        A TIFF (``.tif``, ``.tiff``; one frame or a ``(n_frames, ny, nx)``
        stack), PNG, ``.npy`` or ``.npz`` file. RGB(A) images must be grey
        (R = G = B).
    kind : {"auto", "labels", "cellpose", "skeleton", "boundaries", "pytfm"}
        ``"labels"``: instance labels, 0 = background (Cellpose ``_masks``
        files, any tool's label image). ``"cellpose"``: a Cellpose
        ``_seg.npy`` (needs ``trust=True``). ``"skeleton"``: 1-px cell
        boundaries. ``"boundaries"``: boundary lines of any width, with small
        gaps. ``"pytfm"``: a pyTFM mask (see Notes). ``"auto"``: a pickled
        ``.npy`` is ``"cellpose"``; an image with ``outline_value`` given is
        ``"pytfm"``; an image with ``boundary_value`` given, or with exactly
        two values (0 and one other, on at most half the pixels) is
        ``"skeleton"`` when its lines are 1 px wide, else ``"boundaries"``;
        a 2-D image of the values 0, 1 and 2 whose 1-pixels form a closed
        line around all its 2-pixels is ``"pytfm"`` (a label image of two
        cells is never read so, unless cell 1 is a thin ring around cell 2);
        any other integer image is ``"labels"``, unless neighbouring pixels
        differ so often that it must be an intensity image (then
        InputError).
    trust : bool
        Allow unpickling (``numpy.load(allow_pickle=True)``), needed for
        ``_seg.npy`` files. Unpickling runs code stored in the file: pass
        True only for files you made yourself or got from someone you trust.
    key : str, optional
        Array to read from a ``.npz`` archive; default its only array, or
        the first of ``"mask"``, ``"masks"``, ``"labels"`` it holds.
    boundary_value : int or sequence of int, optional
        For skeletons and boundary masks, the pixel value(s) that are
        boundaries; default every nonzero pixel. For pyTFM masks the value
        of the cell borders (one int); default 2.
    outline_value : int, optional
        For pyTFM masks, the value of the traction-integration area's
        outline; default 1. Only for ``kind="pytfm"`` (or ``"auto"``, which
        it makes ``"pytfm"``).
    max_gap : int, optional
        Gaps in the lines [px] closed before labelling (see
        :func:`labels_from_boundaries`). Default 3 for ``"boundaries"``, 0
        for ``"skeleton"`` and ``"pytfm"`` (hand-drawn borders are closed;
        closing also fills cells narrower than about ``max_gap``). Not used
        for labels, which are kept as they are (only renumbered).
    max_area, border_outside
        What counts as outside for skeletons and boundary masks, as in
        :func:`labels_from_boundaries`. Not used for pyTFM masks, where the
        borders say what is a cell.
    frame : int, optional
        Read only this frame of a TIFF stack (one page is read from the file,
        so a long movie is never held whole); ``kind="auto"`` is then decided
        on that frame alone. Other files hold one frame: 0.

    Returns
    -------
    Segmentation
        ``labels`` renumbered ``1..n`` (0 = none), ``original_ids`` the
        file's ids, ``kind`` as read, ``source`` the path, ``area`` the
        traction-integration area of a pyTFM mask (else None). A stack of
        skeletons or boundary masks is labelled frame by frame, each frame
        ``1..n_k`` (``original_ids`` is then ``1..max n_k``).

    Raises
    ------
    InputError
        Missing or unreadable file, unknown format or kind, a pickled file
        without ``trust=True``, a file declaring an image larger than
        :data:`tfminfer.io._source.MAX_ARRAY_BYTES` (checked before reading), an
        image that is not 2-D or a 3-D stack (or their grey RGB), a float image
        with non-integer values or an integer intensity image (use
        :func:`tfminfer.segment.segment`), a ``_seg.npy`` without
        ``"masks"``, or an ambiguous binary image. For pyTFM masks: a stack,
        values other than 0, the outline and the borders, no outline, an
        outline that encloses nothing, borders outside the area, or borders
        that enclose no cell.

    Notes
    -----
    A pyTFM mask (Bauer et al., PLoS Comput Biol 2021; pyTFM's clickpoints
    add-on saves it as the ``mask`` array, uint8, on the bead image's pixel
    grid) holds 0, the outline of the traction-integration area
    (``outline_value``, 1) and the cell borders (``boundary_value``, 2;
    hand-drawn, often 10 px wide, the colony's outline among them). It is
    read as:

    - ``area``: the outline with its holes filled (where the borders are
      drawn over the outline and break it, the outline and the borders
      together; then only the regions the outline takes part in);
    - ``labels``: the 4-connected regions the borders enclose (holes of the
      border pixels smaller than 5 % of the median cell are specks of the
      lines), numbered in raster order; every border pixel of the colony
      (the borders with their holes filled) then goes to the nearest cell, so
      that neighbours touch, a line between two cells is split down its
      middle and the colony's outline line belongs to its cells (pyTFM's
      "area Cell Area"). Everything else, the band between the colony and
      the area's outline included, is 0 (medium).

    The pixel size is the bead image's (pyTFM's ``pixelsize``, e.g.
    0.201 µm); :func:`tfminfer.extract.extract_network` turns the labels into
    a network whose colony outline follows the cells.

    Examples
    --------
    >>> import tempfile, tifffile
    >>> path = Path(tempfile.mkdtemp()) / "masks.tif"
    >>> ids = np.array([[0, 5, 5], [9, 9, 5]], dtype=np.uint16)
    >>> tifffile.imwrite(path, np.kron(ids, np.ones((8, 8), dtype=np.uint16)))
    >>> seg = read_segmentation(path)
    >>> seg.kind, seg.labels[::8, ::8].tolist(), seg.original_ids.tolist()
    ('labels', [[0, 1, 1], [2, 2, 1]], [5, 9])
    """
    if not isinstance(path, (str, os.PathLike)):
        raise InputError(f"path must be a file path (str or os.PathLike); got "
                         f"{type(path).__name__}")
    p = Path(os.fspath(path))
    if kind not in KINDS:
        raise InputError(f"kind must be one of {KINDS}; got {kind!r}")
    if not isinstance(trust, (bool, np.bool_)):
        raise InputError(f"trust must be True or False; got {trust!r}")
    _checks.regular_file(p, "a segmentation: TIFF, PNG, .npy or .npz")
    if outline_value is not None and kind not in ("auto", "pytfm"):
        raise InputError(f"outline_value is the outline of a pyTFM mask's traction area; "
                         f"got it with kind={kind!r}: pass kind='pytfm' or leave it out")
    if frame is not None and (isinstance(frame, bool) or not isinstance(frame, (int, np.integer))
                              or frame < 0):
        raise InputError(f"frame must be a frame index >= 0; got {frame!r}")
    data, kind = _read_file(p, kind, bool(trust), key, frame)
    image = _grey(data, p)
    if kind == "auto":
        kind = "pytfm" if outline_value is not None else _guess_kind(image, boundary_value, p)
    if kind == "pytfm":
        labels, area = _read_pytfm(image, outline_value, boundary_value, max_gap, p)
        n = int(labels.max())
        return Segmentation(labels=labels, original_ids=np.arange(1, n + 1, dtype=np.int64),
                            kind=kind, source=str(p), area=area)
    if kind in ("labels", "cellpose"):
        try:
            labels, ids = relabel(image)
        except InputError as exc:
            raise InputError(f"{p}: {exc}") from None
        return Segmentation(labels=labels, original_ids=ids, kind=kind, source=str(p))
    if max_gap is None:
        max_gap = _BOUNDARY_GAP_PX if kind == "boundaries" else 0
    frames = [
        labels_from_boundaries(_boundary_pixels(page, boundary_value, p), max_gap=max_gap,
                               max_area=max_area, border_outside=border_outside)
        for page in image.reshape((-1, *image.shape[-2:]))
    ]
    n = max(int(f.max()) for f in frames)
    labels = np.stack([f.astype(_label_dtype(n)) for f in frames]).reshape(image.shape)
    return Segmentation(labels=labels, original_ids=np.arange(1, n + 1, dtype=np.int64),
                        kind=kind, source=str(p))


def _read_file(p, kind, trust, key, frame=None):
    """The array a file holds (one frame of it, with ``frame``) and the kind it must be read
    as (a pickle is Cellpose's)."""
    suffix = p.suffix.lower()
    pickled = False
    if suffix in (".tif", ".tiff") and frame is not None and tiff_frames(p) > 1:
        return open_stack(p, what="labels")[frame], kind
    if suffix in (".tif", ".tiff"):
        data = _read_tiff(p)
    elif suffix == ".png":
        data = _read_png(p)
    elif suffix == ".npy":
        data, pickled = _read_npy(p, trust=trust)
    elif suffix == ".npz":
        data = _read_npz(p, key)
    else:
        raise InputError(f"{p}: unknown file type {p.suffix!r}; read_segmentation reads TIFF "
                         "(.tif, .tiff), PNG (.png), .npy and .npz files")
    if frame not in (None, 0):
        raise InputError(f"{p}: holds one frame; frame={frame} is not in it")
    if pickled:
        if kind not in ("auto", "cellpose"):
            raise InputError(f"{p}: holds a pickled object (a Cellpose _seg.npy?), not an "
                             f"array; read it with kind='cellpose' or 'auto', not {kind!r}")
        data = _cellpose_masks(data, p)
        kind = "cellpose"
    elif kind == "cellpose":
        raise InputError(f"{p}: kind='cellpose' expects a Cellpose _seg.npy (a pickled dict "
                         "with 'masks'); this file holds a plain array: use kind='labels'")
    return data, kind


def tiff_frames(path) -> int:
    """Frames of a TIFF's first series from its header: 1 for one grey or RGB(A) image (the
    axes other than Y, X and samples count as frames)."""
    _checks.regular_file(path, "labels")
    try:
        with tifffile.TiffFile(path) as tif:
            series = tif.series[0]
            return int(np.prod([n for n, a in zip(series.shape, series.axes, strict=True)
                                if a not in "YXS"], dtype=np.int64))
    except (tifffile.TiffFileError, OSError, ValueError, IndexError):
        return 1  # reading the file says what is wrong with it


def _read_tiff(p):
    try:
        return _read_tiff_array(p)
    except InputError:
        raise
    except (tifffile.TiffFileError, ValueError, OSError, KeyError, IndexError) as exc:
        raise InputError(f"{p}: not a readable TIFF file ({exc}); check that the file is "
                         "complete and really a TIFF") from None


# PNG colour type -> samples per pixel as cv2 decodes it (a palette becomes BGR)
_PNG_SAMPLES = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}


def _read_png(p):
    raw = np.fromfile(p, dtype=np.uint8)
    header = raw[:26].tobytes()
    # cv2 decodes whatever format the bytes hold; only a PNG's size is checked here first
    if len(header) < 26 or header[:8] != b"\x89PNG\r\n\x1a\n" or header[12:16] != b"IHDR":
        raise InputError(f"{p}: not a readable PNG file (no PNG signature and header); check "
                         "that the file is complete and really a PNG")
    width, height, depth, colour = struct.unpack(">IIBB", header[16:26])
    _check_declared(p, "the PNG image", (height, width, _PNG_SAMPLES.get(colour, 4)),
                    2 if depth == 16 else 1)
    try:
        image = cv2.imdecode(raw, cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise InputError(f"{p}: not a readable PNG file ({exc.err}); check that the file is "
                         "complete and really a PNG") from None
    if image is None:
        raise InputError(f"{p}: not a readable PNG file; check that the file is complete and "
                         "really a PNG")
    return image  # colour comes as BGR(A); only grey colour images are accepted


def _read_npy(p, *, trust):
    with open(p, "rb") as fh:
        magic = fh.read(6)
    if magic != b"\x93NUMPY":
        raise InputError(f"{p}: not a readable .npy file (no NumPy header); check that the "
                         "file is complete and was written by numpy.save")
    try:
        with open(p, "rb") as fh:
            _check_npy(p, "the .npy array", fh)
            return np.load(fh, allow_pickle=False), False
    except InputError:
        raise
    except ValueError as exc:
        if "allow_pickle" not in str(exc):
            raise InputError(f"{p}: not a readable .npy file ({exc}); check that the file is "
                             "complete and was written by numpy.save") from None
    except (OSError, EOFError) as exc:
        raise InputError(f"{p}: not a readable .npy file ({exc}); check that the file is "
                         "complete and was written by numpy.save") from None
    if not trust:
        raise InputError(
            f"{p}: holds a pickled Python object (a Cellpose _seg.npy is one). Loading it "
            "(numpy.load with allow_pickle=True) runs code stored in the file, so a file from "
            "someone else could do anything your account can. Pass trust=True (command line: "
            "--trust-pickle) only for files you made yourself or fully trust; otherwise export "
            "the masks from Cellpose as a TIFF or PNG (the _masks file) and read that"
        )
    try:
        return np.load(p, allow_pickle=True), True
    except Exception as exc:  # unpickling can raise anything
        raise InputError(f"{p}: could not unpickle ({type(exc).__name__}: {exc})") from None


def _read_npz(p, key):
    if not zipfile.is_zipfile(p):
        raise InputError(f"{p}: not a readable .npz archive (not a zip file); check that the "
                         "file is complete and was written by numpy.savez")
    try:
        with np.load(p, allow_pickle=False) as z:
            names = list(z.files)
            if key is None:
                common = [k for k in ("mask", "masks", "labels") if k in names]
                if len(names) == 1:
                    key = names[0]
                elif common:
                    key = common[0]
                else:
                    raise InputError(f"{p}: holds arrays {names}; pass key= to choose one")
            if key not in names:
                raise InputError(f"{p}: has no array {key!r}; it holds {names}")
            if f"{key}.npy" in z.zip.namelist():
                with z.zip.open(f"{key}.npy") as fh:
                    _check_npy(p, f"array {key!r}", fh)
            return z[key]
    except InputError:
        raise
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise InputError(f"{p}: not a readable .npz archive ({exc}); check that the file is "
                         "complete and was written by numpy.savez") from None
    except ValueError as exc:
        raise InputError(f"{p}: array {key!r} cannot be read without unpickling ({exc}); "
                         "save it as a plain numeric array") from None


def _cellpose_masks(obj, p):
    item = obj
    if isinstance(obj, np.ndarray) and obj.dtype == object and obj.ndim == 0:
        item = obj.item()
    if not isinstance(item, dict) or "masks" not in item:
        what = f"keys {sorted(map(str, item))}" if isinstance(item, dict) else \
            type(item).__name__
        raise InputError(f"{p}: a Cellpose _seg.npy is a dict with key 'masks'; this file "
                         f"holds {what}")
    return np.asarray(item["masks"])


def _grey(data, p):
    """The image as (ny, nx) or (n_frames, ny, nx) integer or float array."""
    arr = np.asarray(data)
    if arr.ndim in (3, 4) and arr.shape[-1] in (3, 4) and arr.shape[-2] > 4:
        rgb = arr[..., :3]
        if not ((rgb[..., 0] == rgb[..., 1]).all() and (rgb[..., 0] == rgb[..., 2]).all()):
            raise InputError(f"{p}: a colour image (R, G, B differ), shape {arr.shape}; "
                             "read_segmentation reads grey label or boundary images: convert "
                             "it to one channel first")
        arr = rgb[..., 0]
    if arr.ndim not in (2, 3) or arr.size == 0:
        raise InputError(f"{p}: expected a 2-D (ny, nx) image or a (n_frames, ny, nx) stack "
                         f"(or their grey RGB); got shape {arr.shape}; save one channel, "
                         "or one z-plane, per frame")
    if arr.dtype == bool:
        return arr.astype(np.uint8)
    if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise InputError(f"{p}: expected an integer image; got dtype {arr.dtype}")
    return arr


def _boundary_pixels(image, boundary_value, p):
    if boundary_value is None:
        return image != 0
    values = np.atleast_1d(np.asarray(boundary_value))
    if values.size == 0 or not np.issubdtype(values.dtype, np.integer):
        raise InputError(f"boundary_value must be an integer or a sequence of integers; got "
                         f"{boundary_value!r}")
    mask = np.isin(image, values)
    if not mask.any():
        raise InputError(f"{p}: no pixel has boundary_value {boundary_value!r}; the image "
                         f"holds values {np.unique(image)[:10].tolist()}")
    return mask


def _pytfm_values(outline_value, boundary_value):
    """The outline and border values of a pyTFM mask (defaults 1 and 2), checked."""
    out = []
    for value, name, default in ((outline_value, "outline_value", _PYTFM_OUTLINE),
                                 (boundary_value, "boundary_value", _PYTFM_BORDER)):
        if value is None:
            value = default
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise InputError(f"{name} of a pyTFM mask must be one integer pixel value (default "
                             f"{default}); got {value!r}")
        out.append(int(value))
    if out[0] == out[1] or 0 in out:
        raise InputError(f"a pyTFM mask needs distinct nonzero values for the outline and the "
                         f"borders; got outline_value={out[0]}, boundary_value={out[1]}")
    return out


def _read_pytfm(image, outline_value, boundary_value, max_gap, p):
    """Cell labels and traction-integration area of a pyTFM mask (see read_segmentation)."""
    one, two = _pytfm_values(outline_value, boundary_value)
    if image.ndim != 2:
        raise InputError(f"{p}: a pyTFM mask is one (ny, nx) image; got shape {image.shape}; "
                         "read one frame at a time")
    values = np.unique(image)
    extra = values[~np.isin(values, (0, one, two))]
    if extra.size:
        raise InputError(
            f"{p}: a pyTFM mask holds 0, the outline ({one}) and the cell borders ({two}); "
            f"this image also holds {extra[:10].tolist()}; pass outline_value= and "
            "boundary_value= if the mask uses other values, or another kind= (a label image "
            "is kind='labels')")
    outline, borders = image == one, image == two
    if not outline.any():
        raise InputError(
            f"{p}: no pixel has the outline value {one}, so there is no traction-integration "
            f"area (the image holds {values.tolist()}); draw the area's outline (pyTFM: "
            "'Traction Area'), or pass outline_value= if it has another value")
    if not borders.any():
        raise InputError(
            f"{p}: no pixel has the cell border value {two}, so there are no cells (the image "
            f"holds {values.tolist()}); draw the cell borders (pyTFM: 'Cell Boundary'), or "
            "pass boundary_value= if they have another value")
    # Work on the drawing's bounding box (with a margin of outside): the masks are
    # bead-image sized and the drawing often a small part of them.
    rows, cols = np.nonzero(outline | borders)
    box = (slice(max(rows.min() - 1, 0), rows.max() + 2),
           slice(max(cols.min() - 1, 0), cols.max() + 2))
    labels, area = _pytfm_cells(outline[box], borders[box], one, two, max_gap, p)
    full_labels = np.zeros(image.shape, dtype=labels.dtype)
    full_labels[box] = labels
    full_area = np.zeros(image.shape, dtype=bool)
    full_area[box] = area
    return full_labels, full_area


def _pytfm_cells(outline, borders, one, two, max_gap, p):
    """Labels and area of the outline and border pixels of a pyTFM mask (see above)."""
    area = _enclosed_area(outline, borders)
    if not (area & ~outline & ~borders).any():
        raise InputError(
            f"{p}: the outline ({one}) encloses no area: it is not a closed line (a gap in it "
            "joins its inside to the outside); close the outline of the traction area")
    stray = borders & ~area
    if stray.any():
        raise InputError(
            f"{p}: {int(stray.sum())} cell border pixels ({two}) lie outside the traction "
            f"area; draw the area's outline ({one}) around all cells, or erase the stray "
            "borders")
    if max_gap is None:
        max_gap = 0
    if not isinstance(max_gap, (int, np.integer)) or isinstance(max_gap, bool) or max_gap < 0:
        raise InputError(f"max_gap must be an integer >= 0 [px]; got {max_gap!r}")
    if max_gap > 0:
        borders = _closed(borders, int(np.ceil(max_gap / 2.0))) & area
    colony = ndimage.binary_fill_holes(borders)
    holes, n = ndimage.label(colony & ~borders, structure=_FOUR)
    if n == 0:
        raise InputError(
            f"{p}: the cell borders ({two}) enclose no cell: every region they bound is open "
            "to the outside; close the colony's outline and the borders between its cells "
            "(or pass max_gap= to close small gaps)")
    sizes = np.bincount(holes.reshape(-1), minlength=n + 1)
    speck = sizes < _SPECK_AREA_FRACTION * float(np.median(sizes[1:]))
    speck[0] = True
    holes[speck[holes]] = 0
    # Every border pixel of the colony goes to its nearest cell.
    _, (rows, cols) = ndimage.distance_transform_edt(holes == 0, return_indices=True)
    cells = np.where(colony, holes[rows, cols], 0)
    labels, _ = relabel(cells)
    return labels, area


def _enclosed_area(outline, borders):
    """The outline's filled area; where the borders break it, with the borders."""
    area = ndimage.binary_fill_holes(outline)
    if (area & ~outline).any():
        return area
    # Borders drawn over the outline leave gaps in it that they close themselves.
    both = ndimage.binary_fill_holes(outline | borders)
    parts, n = ndimage.label(both, structure=_EIGHT)
    keep = np.zeros(n + 1, dtype=bool)
    keep[parts[outline]] = True
    keep[0] = False
    return keep[parts]


def _looks_pytfm(image, values):
    """Whether a 2-D {0, 1, 2} image is unambiguously a pyTFM mask (read_segmentation)."""
    if image.ndim != 2 or values.tolist() != [0, _PYTFM_OUTLINE, _PYTFM_BORDER]:
        return False
    outline = image == _PYTFM_OUTLINE
    area = ndimage.binary_fill_holes(outline)
    inside = area & ~outline
    return bool(inside.any() and outline.sum() <= _PYTFM_LINE_FRACTION * area.sum()
                and not (image[~area] == _PYTFM_BORDER).any()
                and (image[inside] == 0).any())


def _guess_kind(image, boundary_value, p):
    """The kind of an image read with ``kind="auto"``."""
    if boundary_value is None:
        values = np.unique(image)
        if _looks_pytfm(image, values):
            return "pytfm"
        if values.size > 2 or (values.size == 2 and values[0] != 0):
            changes = _neighbour_changes(image)
            if changes > _INTENSITY_CHANGES:
                raise InputError(
                    f"{p}: {100 * changes:.0f} % of neighbouring pixels differ, so this looks "
                    "like an intensity image, not labels (in a label image most neighbours "
                    "share a cell); segment it with tfminfer.segment.segment, or pass "
                    "kind='labels' if it really holds instance labels"
                )
            return "labels"
        lines = image != 0
        if lines.mean() > 0.5:
            raise InputError(
                f"{p}: a binary image with {100 * lines.mean():.0f} % nonzero pixels: is it a "
                "foreground mask (cells nonzero) or a boundary image? Pass kind='skeleton' or "
                "'boundaries' with boundary_value=0 if the zero pixels are the boundaries, or "
                "kind='labels' if the nonzero pixels are one cell"
            )
    else:
        lines = _boundary_pixels(image, boundary_value, p)
    if not lines.any():
        return "labels"
    return "skeleton" if _is_thin(lines) else "boundaries"


def _neighbour_changes(image):
    """Fraction of 4-neighbour pixel pairs (within a frame) whose values differ."""
    dx = image[..., :, 1:] != image[..., :, :-1]
    dy = image[..., 1:, :] != image[..., :-1, :]
    return float(dx.sum() + dy.sum()) / max(1, dx.size + dy.size)


def _is_thin(lines):
    """Whether boundary pixels form 1-px lines: a 3x3 cross erosion leaves (almost) nothing."""
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    kept = 0
    for frame in lines.reshape((-1, *lines.shape[-2:])):
        kept += int(cv2.erode(frame.astype(np.uint8), cross,
                              borderType=cv2.BORDER_REPLICATE).sum())
    return kept < _SKELETON_ERODED_FRACTION * int(lines.sum())
