"""Image stacks read one frame at a time: TIFF, OME-TIFF, folders of files, microscope files.

A time-lapse of hundreds of 2 048² frames does not fit in memory, and a worker analysing
frame ``k`` needs frame ``k`` only. :func:`open_stack` reads what a path holds (shape,
dtype, calibration) without reading pixels and returns an :class:`ImageStack`: a small,
picklable sequence of ``(Y, X)`` frames that reads frame ``k`` when it is indexed. Its file
handles are opened on first use and never pickled, so a worker process (local or on a Dask
cluster sharing the file system) opens the file itself.

Sources

- one TIFF: a 2-D image, a ``(T, Y, X)`` stack, an ImageJ hyperstack or an OME-TIFF. An
  uncompressed, contiguous file is memory-mapped (a frame is one slice of the map); any other
  is read page by page through :mod:`tifffile`;
- a folder of single-frame TIFF or PNG files, or a glob pattern (``"movie/frame_*.png"``),
  in natural order (``frame_2`` before ``frame_10``);
- Nikon ``.nd2``, Zeiss ``.czi`` and Leica ``.lif`` files through ``bioio`` and its reader
  plugins, the optional extra ``pip install "tfminfer[microscope]"``.

Calibration comes from the file: the OME-XML ``PhysicalSizeX``/``PhysicalSizeY`` and
``TimeIncrement`` (or the steps of the planes' ``DeltaT``), ImageJ's ``unit``, resolution and
``finterval``, a plain TIFF's resolution in cm, mm or µm, or what ``bioio`` reports; units are
converted to µm and s. :func:`resolve_calibration` is the policy between a value a file states
and one a user gives: the user's wins, with a message when they disagree.

Every frame must have one shape and dtype and be a 2-D grey image: a stack that does not is
refused when it is opened, naming the file and the frame, before any work is done. The sizes
a file declares are checked against :data:`~tfminfer.io._source.MAX_ARRAY_BYTES` per frame
before anything is allocated.
"""

from __future__ import annotations

import glob
import math
import re
import struct
import xml.etree.ElementTree as ET
from datetime import timedelta
from pathlib import Path

import cv2
import numpy as np
import tifffile

from tfminfer import _checks
from tfminfer.errors import InputError
from tfminfer.io._source import _check_declared

__all__ = ["MICROSCOPE_EXTRA", "ImageStack", "open_stack", "resolve_calibration"]

#: The optional dependencies that read vendor microscope files (``pip install``).
MICROSCOPE_EXTRA = "tfminfer[microscope]"
# suffix -> the bioio reader plugin that reads it
_VENDOR_PLUGINS = {".nd2": "bioio-nd2", ".czi": "bioio-czi", ".lif": "bioio-lif"}
_TIFF_SUFFIXES = (".tif", ".tiff")
_FRAME_SUFFIXES = (".tif", ".tiff", ".png")

# Length units [µm per unit] and time units [s per unit] as OME, ImageJ and TIFF name them.
_UM_PER = {
    "m": 1e6, "cm": 1e4, "mm": 1e3, "um": 1.0, "µm": 1.0, "μm": 1.0, "micron": 1.0,
    "microns": 1.0, "micrometer": 1.0, "micrometre": 1.0, "nm": 1e-3, "pm": 1e-6,
    "å": 1e-4, "angstrom": 1e-4,
}  # fmt: skip
_S_PER = {
    "s": 1.0, "sec": 1.0, "second": 1.0, "seconds": 1.0, "ms": 1e-3, "msec": 1e-3,
    "us": 1e-6, "µs": 1e-6, "μs": 1e-6, "ns": 1e-9, "min": 60.0, "minute": 60.0,
    "minutes": 60.0, "h": 3600.0, "hr": 3600.0, "hour": 3600.0, "hours": 3600.0,
}  # fmt: skip
# TIFF ResolutionUnit -> µm per unit; 1 (none) and 2 (inch, the 72-dpi default of most
# writers) say nothing about the specimen.
_RESUNIT_UM = {3: 1e4, 4: 1e3, 5: 1.0}
# Pixel width and height that differ by more than this are not square.
_SQUARE_RTOL = 1e-4


class _FrameIndexError(InputError, IndexError):
    """A frame index outside the stack: an InputError for callers, an IndexError for
    Python's sequence protocol."""


class ImageStack:
    """A lazy sequence of 2-D frames: ``stack[k]`` reads frame ``k`` only.

    Made by :func:`open_stack`. Picklable: the pickle holds where the frames are, not open
    files or pixels, so a worker process opens the file itself on its first read.

    Attributes
    ----------
    path : pathlib.Path
        The file, folder or glob pattern opened.
    files : tuple of pathlib.Path
        The files the frames come from (one for a single file).
    source : str
        ``"tiff"``, ``"imagej"``, ``"ome-tiff"``, ``"files"`` or ``"bioio"``.
    shape : (int, int, int)
        ``(T, Y, X)``: frames, rows, columns.
    dtype : numpy.dtype
        Of every frame, in native byte order.
    frame_axis : str or None
        The file's axis the frames run along (``"T"``, ``"Z"``, ``"C"`` for a grey ImageJ
        stack stored as channels, tifffile's ``"Q"`` or ``"I"`` for plain pages, ``"page"`` for
        the pages of a TIFF written one page at a time, ``"file"`` for a folder or glob);
        None for a single image.
    pixel_size : float or None
        Side of one pixel [µm] the file states; None when it states none.
    interval : float or None
        Time between frames [s] the file states; None when it states none.
    pixel_size_source, interval_source : str or None
        Where each came from (``"OME-XML PhysicalSizeX"``, ``"ImageJ finterval"``, ...).
    memory_mapped : bool
        Frames are slices of a memory map of the file (uncompressed contiguous TIFF).
    """

    def __init__(self, *, path, files, source, shape, dtype, reader, frame_axis=None,
                 pixel_size=None, pixel_size_source=None, interval=None, interval_source=None):
        self.path = Path(path)
        self.frame_axis = frame_axis
        self.files = tuple(Path(f) for f in files)
        self.source = source
        self.shape = tuple(int(n) for n in shape)
        self.dtype = np.dtype(dtype)
        self.pixel_size = pixel_size
        self.pixel_size_source = pixel_size_source
        self.interval = interval
        self.interval_source = interval_source
        self._reader = reader

    @property
    def memory_mapped(self) -> bool:
        return isinstance(self._reader, _MemmapFrames)

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, k) -> np.ndarray:
        """Frame ``k`` as a ``(Y, X)`` ndarray in memory (negative ``k`` counts from the end)."""
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
            raise TypeError(f"{self.path}: a frame index must be an integer; got {k!r}")
        n = len(self)
        if not -n <= k < n:
            raise _FrameIndexError(f"{self.path}: frame {int(k)} is not in a stack of {n} "
                                   f"frame(s); frames are 0 to {n - 1}")
        k = int(k) % n
        frame = self._reader.read(k)
        if frame.shape != self.shape[1:] or frame.dtype != self.dtype:
            raise InputError(
                f"{self._reader.name(k)}: frame {k} is {frame.shape} {frame.dtype}, but the "
                f"stack was opened as {self.shape[1:]} {self.dtype}; the file changed since "
                "it was opened: open it again")
        return frame

    def __iter__(self):
        for k in range(len(self)):
            yield self[k]

    def close(self) -> None:
        """Close the open file handles (a later read opens them again)."""
        self._reader.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self) -> str:
        t, y, x = self.shape
        cal = (f", {self.pixel_size:g} µm/px" if self.pixel_size else "") + (
            f", {self.interval:g} s/frame" if self.interval else "")
        return f"<ImageStack {self.path}: {t} x {y} x {x} {self.dtype} ({self.source}{cal})>"


class _Reader:
    """Reads frame k of a stack; holds open handles that are dropped when pickled."""

    _handle_names: tuple[str, ...] = ()

    def __getstate__(self):
        state = self.__dict__.copy()
        for name in self._handle_names:
            state[name] = None
        return state

    def close(self):
        # dropping the last reference closes a memory map or a bioio reader
        for name in self._handle_names:
            setattr(self, name, None)

    def name(self, k):
        return self.path


class _MemmapFrames(_Reader):
    """Frames of an uncompressed contiguous TIFF series, sliced from a memory map."""

    _handle_names = ("_map",)

    def __init__(self, path, *, offset, shape, dtype, index):
        self.path = Path(path)
        self.offset, self.shape, self.dtype = offset, tuple(shape), np.dtype(dtype)
        self.index = index  # frame k -> index tuple into the series' leading axes
        self._map = None

    def read(self, k):
        if self._map is None:
            self._map = np.memmap(self.path, dtype=self.dtype, mode="r", offset=self.offset,
                                  shape=self.shape)
        return np.array(self._map[self.index(k)], dtype=self.dtype.newbyteorder("="))


class _TiffFrames(_Reader):
    """Frames of a TIFF read page by page (compressed, tiled or scattered pages).

    Where each frame's page is (its file, the offset of its IFD) is found when the stack is
    opened, so reading frame k parses that one page, whatever k and the number of pages
    (0.9 ms for a 64² zlib frame of a 500-page file; parsing the series again took 26 ms). The
    file is opened for each frame: no handle outlives the read, and threads sharing a
    stack do not share a file position.
    """

    def __init__(self, *, paths, pages):
        self.paths = tuple(Path(f) for f in paths)
        self.pages = tuple(pages)  # frame k -> (file number in paths, IFD offset, page index)
        self.path = self.paths[0]

    def read(self, k):
        file, offset, index = self.pages[k]
        try:
            with tifffile.TiffFile(self.paths[file]) as tif:
                tif.filehandle.seek(offset)
                data = tifffile.TiffPage(tif, index=index).asarray()
        except Exception as exc:  # tifffile raises many types for corrupt pages
            raise InputError(f"{self.paths[file]}: frame {k} is not readable "
                             f"({type(exc).__name__}: {exc}); the file is damaged or "
                             "truncated") from None
        return np.asarray(data).reshape(data.shape[-2:])


def _page_locations(p, pages, what):
    """(paths, (file number, IFD offset, page index) per page) of tifffile pages."""
    paths, locations = [], []
    for k, pg in enumerate(pages):
        if pg is None:
            raise InputError(f"{p}: frame {k} has no page in the files found ({what}); a file "
                             "of this multi-file OME-TIFF is missing: put it beside the others")
        path = Path(pg.parent.filehandle.path)
        if path not in paths:
            paths.append(path)
        locations.append((paths.index(path), int(pg.offset), int(pg.index)))
    return paths, locations


class _FileFrames(_Reader):
    """One frame per file (a folder or a glob of single-frame TIFF or PNG files)."""

    def __init__(self, files, *, shape, dtype):
        self.files = [Path(f) for f in files]
        self.shape, self.dtype = tuple(shape), np.dtype(dtype)

    def name(self, k):
        return self.files[k]

    def read(self, k):
        f = self.files[k]
        if f.suffix.lower() == ".png":
            return _read_png(f, k, self.shape)
        return _read_tiff_frame(f, k, self.shape, self.dtype)


class _BioioFrames(_Reader):
    """Frames of a vendor microscope file through bioio (T or Z frames of one channel)."""

    _handle_names = ("_image",)

    def __init__(self, path, *, scene, axis, channel):
        self.path = Path(path)
        self.scene, self.axis, self.channel = scene, axis, channel
        self._image = None

    def read(self, k):
        if self._image is None:
            self._image = _bioio_image(self.path, self.scene)
        planes = {"T": 0, "C": self.channel or 0, "Z": 0}
        if self.axis is not None:
            planes[self.axis] = k
        try:
            return np.asarray(self._image.get_image_dask_data("YX", **planes).compute())
        except Exception as exc:  # each bioio plugin raises its own types
            raise InputError(f"{self.path}: frame {k} is not readable through bioio "
                             f"({type(exc).__name__}: {exc})") from None


# ------------------------------------------------------------------------------ opening


def open_stack(path, *, what, series=None, channel=None) -> ImageStack:
    """Open an image stack without reading its pixels.

    Parameters
    ----------
    path : str or path-like
        A TIFF (2-D image, ``(T, Y, X)`` stack, ImageJ hyperstack, OME-TIFF), a PNG, a
        folder of single-frame TIFF or PNG files, a glob pattern of such files, or an
        ``.nd2``, ``.czi`` or ``.lif`` file (needs :data:`MICROSCOPE_EXTRA`).
    what : str
        What the frames are for (``"boundary images"``, ``"labels"``), named in messages.
    series : int, optional
        The image series (OME-TIFF image, bioio scene: a position) to read, for a file
        holding several; a file holding one needs none.
    channel : int, optional
        The channel to read, for a file with a channel axis of more than one channel.

    Returns
    -------
    ImageStack
        ``stack[k]`` is frame ``k`` as a ``(Y, X)`` ndarray. One non-singleton axis beside
        Y and X (T, Z or a plain page axis) is the frame axis; a 2-D image is one frame.

    Raises
    ------
    InputError
        A missing or unreadable path; frames that are not 2-D grey images (RGB pages, two
        axes of more than one plane besides the chosen channel, several series or channels
        and none chosen); files of a folder that differ in shape or dtype (naming the file
        and the frame); a page declaring more than
        :data:`~tfminfer.io._source.MAX_ARRAY_BYTES`; a truncated uncompressed TIFF;
        non-square pixels; a vendor file without the ``bioio`` extra.
    """
    p = Path(path)
    for name, value in (("series", series), ("channel", channel)):
        if value is not None and (isinstance(value, bool) or not isinstance(
                value, (int, np.integer)) or value < 0):
            raise InputError(f"{name} must be an index >= 0 or None; got {value!r}")
    if p.is_dir() or (not p.exists() and glob.has_magic(str(p))):
        if series is not None or channel is not None:
            raise InputError(f"{p}: series= and channel= select within one file; a folder or "
                             "glob of single-frame files has neither")
        return _open_files(p, what)
    p = _checks.regular_file(p, what)
    if p.suffix.lower() in _VENDOR_PLUGINS:
        return _open_bioio(p, what, series, channel)
    if p.suffix.lower() == ".png":
        if series is not None or channel is not None:
            raise InputError(f"{p}: a PNG holds one grey frame; series= and channel= do not "
                             "apply")
        return _open_files(p, what, files=[p])
    return _open_tiff(p, what, series, channel)


def _open_tiff(p, what, series, channel):
    try:
        tif = tifffile.TiffFile(p)
    except Exception as exc:  # tifffile raises many types for corrupt files
        raise InputError(f"{p}: not a readable TIFF ({what}): {exc}") from None
    with tif:
        try:
            return _tiff_stack(p, tif, what, series, channel)
        except InputError:
            raise
        except Exception as exc:  # a damaged header or OME-XML, found while reading it
            raise InputError(f"{p}: not a readable TIFF ({what}): {exc}") from None


def _tiff_stack(p, tif, what, series, channel):
    found = tif.series
    if not found:
        raise InputError(f"{p}: holds no image ({what})")
    if series is None and len(found) > 1:
        if not (tif.is_ome or tif.is_imagej):
            return _pages_stack(p, tif, what)
        raise InputError(f"{p}: holds {len(found)} image series (positions) for {what}; pass "
                         f"series=0 to {len(found) - 1} to choose one")
    index = series or 0
    if index >= len(found):
        raise InputError(f"{p}: series {index} is not in the file, which holds "
                         f"{len(found)} (0 to {len(found) - 1})")
    s = found[index]
    page = s.keyframe
    itemsize = np.dtype(s.dtype).itemsize
    _check_declared(p, "a TIFF page", page.shape, itemsize)
    lead_shape = tuple(s.shape[:len(s.shape) - len(page.shape)])
    lead_axes = s.axes[:len(lead_shape)]
    fixed = {}
    if channel is not None:
        if "C" not in lead_axes:
            raise InputError(f"{p}: has no channel axis (axes {s.axes!r}); channel={channel} "
                             "applies to multi-channel files only")
        c = lead_axes.index("C")
        if channel >= lead_shape[c]:
            raise InputError(f"{p}: channel {channel} is not in the file, which has "
                             f"{lead_shape[c]} (0 to {lead_shape[c] - 1})")
        fixed[c] = channel
    free = [i for i, n in enumerate(lead_shape) if n > 1 and i not in fixed]
    two_d = len(page.shape) == 2
    channels = bool(free) and lead_axes[free[0]] == "C"
    if channels and tif.is_imagej and (tif.imagej_metadata or {}).get("mode") == "grayscale":
        # tifffile (this project's files before frames were labelled TYX) writes a 3-D
        # ImageJ stack without axes as grey "channels"; Fiji keeps real channels in
        # composite or colour mode
        channels = False
    if len(free) > 1 or (free and (channels or not two_d)):
        hint = (" convert the frames to grey (Fiji: Image > Type)" if not two_d else
                " pass channel= to choose one channel" if "C" in lead_axes and channel is None
                else " give one plane per time point (Fiji: Image > Stacks > Z Project)")
        raise InputError(f"{p}: expected a 2-D image or a (T, Y, X) stack for {what}; got "
                         f"shape {tuple(s.shape)} (axes {s.axes!r});{hint}")
    if not two_d:
        raise InputError(
            f"{p}: frame 0 (page 0) has shape {page.shape} (axes {page.axes!r}), not a 2-D "
            f"grey image ({what}); convert it to 8- or 16-bit grey (Fiji: Image > Type) or "
            "split its channels and give the one to use")
    axis = free[0] if free else None
    n_frames = lead_shape[axis] if free else 1
    index_of = _LeadIndex(lead_shape, fixed, axis)
    cal = _tiff_calibration(p, tif, index, channel or 0)
    dtype = np.dtype(s.dtype)
    source = "ome-tiff" if tif.is_ome else "imagej" if tif.is_imagej else "tiff"
    common = dict(path=p, files=[p], source=source, shape=(n_frames, *page.shape),
                  dtype=dtype.newbyteorder("="), frame_axis=lead_axes[axis] if free else None,
                  **cal)
    offset = s.dataoffset
    if offset is not None and dtype.kind in "uif" and page.bitspersample == 8 * itemsize:
        nbytes = math.prod(s.shape) * itemsize
        size = p.stat().st_size
        if offset + nbytes > size:
            raise InputError(f"{p}: the file is truncated: its pixels need {offset + nbytes} "
                             f"bytes, it holds {size} ({what}); copy the file again")
        reader = _MemmapFrames(p, offset=offset, shape=s.shape,
                               dtype=dtype.newbyteorder(tif.byteorder), index=index_of)
    else:
        # pages follow the leading axes in C order
        numbers = [int(np.ravel_multi_index(index_of(k), lead_shape)) if lead_shape else 0
                   for k in range(n_frames)]
        paths, pages = _page_locations(p, [s.pages[n] for n in numbers], what)
        reader = _TiffFrames(paths=paths, pages=pages)
        common["files"] = paths
    return ImageStack(reader=reader, **common)


class _LeadIndex:
    """Frame k -> index tuple into the leading (non-YX) axes of a TIFF series."""

    def __init__(self, lead_shape, fixed, axis):
        self.lead_shape, self.fixed, self.axis = tuple(lead_shape), dict(fixed), axis

    def __call__(self, k):
        idx = [self.fixed.get(i, 0) for i in range(len(self.lead_shape))]
        if self.axis is not None:
            idx[self.axis] = k
        return tuple(idx)


def _pages_stack(p, tif, what):
    """The pages of a plain TIFF that tifffile splits into several series as frames.

    A file written one page at a time (each page its own shaped series) or by another tool
    is a stack of its full-resolution pages, if they all have one shape and dtype.
    """
    pages = [pg for pg in tif.pages if not pg.is_reduced]
    first = pages[0]
    _check_declared(p, "a TIFF page", first.shape, first.dtype.itemsize)
    for k, pg in enumerate(pages[1:], start=1):
        if pg.shape != first.shape or pg.dtype != first.dtype:
            raise InputError(
                f"{p}: frame {k} (page {pg.index}) is {pg.shape} {pg.dtype}, but frame 0 is "
                f"{first.shape} {first.dtype} ({what}); every frame of a stack must have one "
                "shape and dtype: crop, pad or convert the frames to one size and type")
    if len(first.shape) != 2:
        raise InputError(
            f"{p}: frame 0 (page {first.index}) has shape {first.shape} (axes "
            f"{first.axes!r}), not a 2-D grey image ({what}); convert it to 8- or 16-bit grey "
            "(Fiji: Image > Type)")
    paths, locations = _page_locations(p, pages, what)
    return ImageStack(path=p, files=paths, source="tiff", shape=(len(pages), *first.shape),
                      dtype=np.dtype(first.dtype).newbyteorder("="), frame_axis="page",
                      reader=_TiffFrames(paths=paths, pages=locations),
                      **_tiff_calibration(p, tif, 0, 0))


# ------------------------------------------------------------------------ TIFF calibration


def _tiff_calibration(p, tif, series, channel):
    if tif.is_ome:
        return _ome_calibration(p, tif.ome_metadata, series, channel)
    page = tif.pages.first
    res = [page.tags[k].value if k in page.tags else None
           for k in ("XResolution", "YResolution")]
    if tif.is_imagej:
        ij = tif.imagej_metadata or {}
        pixel = _unit_pixel(p, res, ij.get("unit"), "ImageJ unit and resolution")
        interval, interval_source = None, None
        finterval = _positive(ij.get("finterval"))
        tunit = _S_PER.get(str(ij.get("tunit", "sec")).lower())
        if finterval is not None and tunit is not None:
            interval, interval_source = finterval * tunit, "ImageJ finterval"
        return {**pixel, "interval": interval, "interval_source": interval_source}
    if tif.is_shaped and tif.shaped_metadata and "unit" in tif.shaped_metadata[0]:
        # write_calibrated_tiff(imagej=False) keeps the ImageJ unit in its JSON description
        return _unit_pixel(p, res, tif.shaped_metadata[0]["unit"], "unit and resolution")
    unit = page.tags["ResolutionUnit"].value if "ResolutionUnit" in page.tags else None
    um = _RESUNIT_UM.get(int(unit)) if unit is not None else None
    if um is None:
        return {}
    name = {1e4: "cm", 1e3: "mm", 1.0: "µm"}[um]
    return _resolution_pixel(p, res, um, f"TIFF resolution (pixels per {name})")


def _unit_pixel(p, res, unit, source):
    unit = str(unit or "").strip().lower().replace("\\u00b5", "µ")
    um = _UM_PER.get(unit)
    return {} if um is None else _resolution_pixel(p, res, um, source)


def _resolution_pixel(p, res, um_per_unit, source):
    """Pixel size [µm] from X/YResolution [pixels per unit]; {} when uncalibrated (0)."""
    if res[0] is None or res[1] is None:
        return {}
    px_per = [r[0] / r[1] if r[1] else 0.0 for r in res]
    if min(px_per) <= 0:
        return {}  # a resolution of 0 (or 0/0) is "uncalibrated", not a pixel size
    width, height = (um_per_unit / r for r in px_per)
    return {"pixel_size": _square(p, width, height, source), "pixel_size_source": source}


def _square(p, width, height, source):
    if abs(width - height) > _SQUARE_RTOL * max(width, height):
        raise InputError(
            f"{p}: {source} states pixels {width:.6g} µm wide and {height:.6g} µm high; "
            "segmentation and inference need square pixels: resample the images to square "
            "pixels (Fiji: Image > Scale)")
    return float(width)


def _positive(value):
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) and v > 0 else None


def _ome_calibration(p, xml, series, channel):
    """Pixel size [µm] and frame interval [s] of OME image ``series`` from its OME-XML."""
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise InputError(f"{p}: its OME-XML is not readable ({exc}); the file is damaged or "
                         "was written by a faulty converter") from None
    images = [el for el in root if el.tag.rsplit("}", 1)[-1] == "Image"]
    if series >= len(images):
        return {}
    pixels = next((el for el in images[series] if el.tag.rsplit("}", 1)[-1] == "Pixels"), None)
    if pixels is None:
        return {}
    cal = {}
    sizes = [_positive(pixels.get(f"PhysicalSize{ax}")) for ax in "XY"]
    units = [_UM_PER.get(pixels.get(f"PhysicalSize{ax}Unit", "µm").lower()) for ax in "XY"]
    if sizes[0] is not None and units[0] is not None:
        width = sizes[0] * units[0]
        height = width if sizes[1] is None or units[1] is None else sizes[1] * units[1]
        cal["pixel_size"] = _square(p, width, height, "OME-XML PhysicalSizeX/Y")
        cal["pixel_size_source"] = "OME-XML PhysicalSizeX"
    step = _positive(pixels.get("TimeIncrement"))
    unit = _S_PER.get(pixels.get("TimeIncrementUnit", "s").lower())
    if step is not None and unit is not None:
        cal["interval"], cal["interval_source"] = step * unit, "OME-XML TimeIncrement"
        return cal
    times = {}
    for plane in pixels:
        if plane.tag.rsplit("}", 1)[-1] != "Plane" or plane.get("DeltaT") is None:
            continue
        if int(plane.get("TheZ", 0)) or int(plane.get("TheC", 0)) != channel:
            continue  # one plane per time point: those of the channel read
        unit = _S_PER.get(plane.get("DeltaTUnit", "s").lower())
        if unit is not None:
            times[int(plane.get("TheT", 0))] = float(plane.get("DeltaT")) * unit
    if len(times) > 1:
        steps = np.diff([times[t] for t in sorted(times)])
        median = float(np.median(steps))
        if median > 0:
            spread = (f" (median of steps {steps.min():.6g} to {steps.max():.6g} s)"
                      if steps.max() - steps.min() > 1e-3 * median else "")
            cal["interval"] = median
            cal["interval_source"] = f"OME-XML Plane DeltaT{spread}"
    return cal


# ------------------------------------------------------------------- folders and globs


def _natural_key(path):
    """Sort key putting frame_2 before frame_10: runs of digits compare as numbers."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


def _open_files(p, what, files=None):
    if files is None:
        if p.is_dir():
            files = [f for f in p.iterdir() if f.is_file() and not f.name.startswith(".")
                     and f.suffix.lower() in _FRAME_SUFFIXES]
            wanted = "TIFF or PNG files (.tif, .tiff, .png)"
        else:
            files = [Path(f) for f in glob.glob(str(p)) if Path(f).is_file()]
            wanted = "files"
        if not files:
            raise InputError(f"{p}: holds no {wanted} ({what}); give a folder of single-frame "
                             "TIFF or PNG files, a glob pattern matching them, or a stack file")
        files = sorted(files, key=_natural_key)
    heads = [_frame_header(f, k, what) for k, f in enumerate(files)]
    shape, dtype = heads[0][:2]
    for k, (f, (s, d, _)) in enumerate(zip(files, heads, strict=True)):
        if s != shape or d != dtype:
            raise InputError(
                f"{f}: frame {k} is {s} {d}, but frame 0 ({files[0].name}) is {shape} {dtype} "
                f"({what}); every frame of a stack must have one shape and dtype: crop, pad "
                "or convert the files to one size and type")
    return ImageStack(path=p, files=files, source="files", shape=(len(files), *shape),
                      dtype=dtype, frame_axis="file",
                      reader=_FileFrames(files, shape=shape, dtype=dtype), **heads[0][2])


def _frame_header(f, k, what):
    """(shape, dtype, calibration) of a single-frame file, from its header alone."""
    suffix = f.suffix.lower()
    if suffix == ".png":
        width, height, depth, colour = _png_header(f)
        if colour != 0 or depth not in (8, 16):
            raise InputError(
                f"{f}: frame {k} is a {depth}-bit PNG of colour type {colour}, not an 8- or "
                f"16-bit grey image ({what}); save the frames as grey PNG or TIFF")
        shape, dtype = (height, width), np.dtype(np.uint16 if depth == 16 else np.uint8)
        _check_declared(f, "the PNG image", shape, dtype.itemsize)
        return shape, dtype, {}
    if suffix not in _TIFF_SUFFIXES:
        raise InputError(f"{f}: frame {k} is not a TIFF or PNG file ({what}); a folder or "
                         "glob stack takes single-frame .tif, .tiff or .png files")
    stack = _open_tiff(f, what, None, None)
    if len(stack) != 1:
        raise InputError(f"{f}: frame {k} holds {len(stack)} frames ({what}); a folder or glob "
                         "stack takes one frame per file: give the stack file itself instead")
    cal = {key: getattr(stack, key) for key in ("pixel_size", "pixel_size_source", "interval",
                                                "interval_source")}
    return stack.shape[1:], stack.dtype, cal


def _png_header(f):
    """(width, height, bit depth, colour type) from a PNG's IHDR chunk."""
    with open(f, "rb") as fh:
        header = fh.read(26)
    if len(header) < 26 or header[:8] != b"\x89PNG\r\n\x1a\n" or header[12:16] != b"IHDR":
        raise InputError(f"{f}: not a readable PNG file (no PNG signature and header); check "
                         "that the file is complete and really a PNG")
    return struct.unpack(">IIBB", header[16:26])


def _read_png(f, k, shape):
    width, height, depth, colour = _png_header(f)
    if (height, width) != tuple(shape):
        raise InputError(f"{f}: frame {k} is now {(height, width)}, but the stack was opened "
                         f"as {tuple(shape)}; the file changed since it was opened")
    image = cv2.imdecode(np.fromfile(f, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputError(f"{f}: frame {k} is not a readable PNG file; check that the file is "
                         "complete")
    return image


def _read_tiff_frame(f, k, shape, dtype):
    try:
        with tifffile.TiffFile(f) as tif:
            s = tif.series[0]
            if tuple(s.shape) != tuple(shape) or np.dtype(s.dtype).newbyteorder("=") != dtype:
                raise InputError(f"{f}: frame {k} is now {tuple(s.shape)} {s.dtype}, but the "
                                 f"stack was opened as {tuple(shape)} {dtype}; the file changed "
                                 "since it was opened")
            return s.asarray().astype(dtype, copy=False)
    except InputError:
        raise
    except Exception as exc:  # tifffile raises many types for corrupt files
        raise InputError(f"{f}: frame {k} is not a readable TIFF ({exc})") from None


# ------------------------------------------------------------------------------- bioio


def _bioio_module(p):
    try:
        import bioio
    except ImportError:
        raise InputError(
            f"{p}: reading {p.suffix} files needs bioio and its {_VENDOR_PLUGINS[p.suffix.lower()]}"
            f" reader plugin, the optional extra {MICROSCOPE_EXTRA}: pip install "
            f"\"{MICROSCOPE_EXTRA}\" (or export the movie as OME-TIFF, e.g. with Fiji's "
            "Bio-Formats Exporter)") from None
    return bioio


def _bioio_image(p, scene):
    bioio = _bioio_module(p)
    plugin = _VENDOR_PLUGINS[p.suffix.lower()]
    try:
        image = bioio.BioImage(p)
        if scene is not None:
            image.set_scene(scene)
    except Exception as exc:  # each bioio plugin raises its own types
        raise InputError(f"{p}: bioio could not open the file ({type(exc).__name__}: {exc}); "
                         f"check that its reader plugin is installed (pip install {plugin}, "
                         f"part of {MICROSCOPE_EXTRA}) and that the file is complete") from None
    return image


def _open_bioio(p, what, series, channel):
    image = _bioio_image(p, None)
    try:
        scenes = tuple(image.scenes)
        if series is None and len(scenes) > 1:
            raise InputError(f"{p}: holds {len(scenes)} scenes (positions) {list(scenes)} for "
                             f"{what}; pass series=0 to {len(scenes) - 1} to choose one")
        if series is not None:
            if series >= len(scenes):
                raise InputError(f"{p}: series {series} is not in the file, which holds "
                                 f"{len(scenes)} scene(s) (0 to {len(scenes) - 1})")
            image.set_scene(series)
        dims = image.dims
        sizes = {ax: int(getattr(dims, ax)) for ax in dims.order}
        dtype = np.dtype(image.dtype)
        pixel_sizes = image.physical_pixel_sizes
        ti = image.time_interval
    except InputError:
        raise
    except Exception as exc:  # each bioio plugin raises its own types
        raise InputError(f"{p}: bioio could not read the file's dimensions "
                         f"({type(exc).__name__}: {exc})") from None
    if sizes.get("S", 1) > 1 or set(sizes) - set("TCZYXS"):
        raise InputError(f"{p}: has dimensions {sizes}, not 2-D grey frames ({what}); "
                         "export the channel to use as a grey OME-TIFF")
    n_channels = sizes.get("C", 1)
    if channel is None and n_channels > 1:
        names = [str(n) for n in getattr(image, "channel_names", None) or []]
        raise InputError(f"{p}: has {n_channels} channels {names} ({what}); pass channel=0 to "
                         f"{n_channels - 1} to choose the one to use")
    if channel is not None and channel >= n_channels:
        raise InputError(f"{p}: channel {channel} is not in the file, which has {n_channels} "
                         f"(0 to {n_channels - 1})")
    free = [ax for ax in "TZ" if sizes.get(ax, 1) > 1]
    if len(free) > 1:
        raise InputError(f"{p}: expected a 2-D image or a (T, Y, X) stack for {what}; got "
                         f"dimensions {sizes}; give one plane per time point (project or "
                         "choose the Z plane)")
    axis = free[0] if free else None
    shape = (sizes[axis] if axis else 1, sizes["Y"], sizes["X"])
    _check_declared(p, "a frame", shape[1:], dtype.itemsize)
    cal = {}
    width, height = (_positive(getattr(pixel_sizes, ax, None)) for ax in "XY")
    if width is not None:
        source = "bioio physical_pixel_sizes"
        cal["pixel_size"] = _square(p, width, height or width, source)
        cal["pixel_size_source"] = source
    if isinstance(ti, timedelta) and ti.total_seconds() > 0:
        cal["interval"], cal["interval_source"] = ti.total_seconds(), "bioio time_interval"
    return ImageStack(path=p, files=[p], source="bioio", shape=shape, dtype=dtype, frame_axis=axis,
                      reader=_BioioFrames(p, scene=series, axis=axis, channel=channel), **cal)


# ------------------------------------------------------------------------ calibration


def resolve_calibration(stated, given, *, name, unit, rtol=1e-3, source=None, required=True):
    """The calibration value to use: the user's if given, else the file's; a note on conflict.

    The policy of tfminfer for pixel sizes and frame intervals: what a file states is used
    unless the user gives a value, which then wins; when both are known and differ by more
    than ``rtol``, a message says so (the caller warns with it, once).

    Parameters
    ----------
    stated : float or None
        What the file states (e.g. :attr:`ImageStack.pixel_size` [µm],
        :attr:`ImageStack.interval` [s]); None (or not a positive number) when it states
        nothing.
    given : float or None
        What the user gave; None when nothing was given.
    name : str
        The option as the user gives it (``"--pixel-size"``, ``"pixel_size"``), named in
        messages.
    unit : str
        Unit of both values (``"µm"``, ``"s"``), named in messages.
    rtol : float, optional
        Relative difference below which the two agree (default 1e-3: calibrations are
        written with 4 to 7 significant digits).
    source : str, optional
        Where ``stated`` comes from (``"cells.ome.tif (OME-XML PhysicalSizeX)"``).
    required : bool, optional
        Raise when neither is known (default); with False, ``(None, None)`` is returned.

    Returns
    -------
    value : float or None
        ``given`` if given, else ``stated``.
    message : str or None
        Set when both are known and disagree: the value used and the one overridden.

    Raises
    ------
    InputError
        ``given`` that is not a positive finite number, or neither value known while
        ``required``.

    Examples
    --------
    >>> resolve_calibration(0.65, None, name="--pixel-size", unit="µm")
    (0.65, None)
    >>> value, message = resolve_calibration(0.65, 0.5, name="--pixel-size", unit="µm",
    ...                                      source="a.ome.tif")
    >>> value
    0.5
    >>> print(message)
    --pixel-size 0.5 µm overrides the 0.65 µm that a.ome.tif states
    """
    where = source or "the input"
    if given is not None:
        g = _positive(given)
        if g is None or isinstance(given, bool):
            raise InputError(f"{name} must be a positive number [{unit}]; got {given!r}")
    else:
        g = None
    s = _positive(stated)
    if g is None:
        if s is None and required:
            quantity = name.lstrip("-").replace("-", " ").replace("_", " ")
            raise InputError(f"{where} states no {quantity} and none was given: pass {name} "
                             f"[{unit}]")
        return s, None
    if s is not None and abs(g - s) > rtol * s:
        return g, f"{name} {g:.6g} {unit} overrides the {s:.6g} {unit} that {where} states"
    return g, None
