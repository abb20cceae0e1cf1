"""The frames of an experiment, read one at a time.

A movie of hundreds of 2 048² frames does not fit in memory, and a worker process
analysing frame ``k`` needs frame ``k`` only. The sequences here hold where the data
are and read a frame when it is indexed; they are small and picklable, so that a
worker (a local process or a Dask worker on a shared file system) reads its own
frame:

- :class:`LabelFrames`: label images of any kind :func:`tfminfer.io.read_segmentation`
  reads, one page of a TIFF stack at a time, with the file's own ids;
- :class:`SegmentedFrames`: boundary images segmented frame by frame;
- :class:`TractionFrames`: one traction field per frame, aligned with the image
  (offset) and coarsened (grid) when it is read: a file per frame is read when its
  frame is, the frames of one multi-frame file are read once, up front (traction
  grids are small beside the images); from displacement files, each frame's
  tractions are computed by FTTC (:mod:`tfminfer.fttc`) when it is read.

Frame numbers in file names: traction files named with a number (``t_0001.csv``,
``Traction_PIV12.txt``) are put in the order of those numbers, and a gap in them is a
missing frame, an error unless the caller allows it (then that frame is skipped and
recorded).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from tfminfer.displacement import DisplacementField
from tfminfer.errors import InputError
from tfminfer.io import (
    read_displacement_series,
    read_displacements,
    read_segmentation,
    read_traction,
    read_traction_series,
)
from tfminfer.io._source import DISPLACEMENT, TRACTION
from tfminfer.io.arrays import _pair_partner
from tfminfer.io.images import open_stack
from tfminfer.io.segmentations import tiff_frames
from tfminfer.segment import segment
from tfminfer.traction import TractionField

__all__ = ["LabelFrames", "RepeatedFrame", "SegmentedFrames", "TractionFrames", "coarsen",
           "frame_numbers"]

_TIFF = (".tif", ".tiff")


class LabelFrames(Sequence):
    """Label images read from a file one frame at a time, with the file's own ids.

    Parameters
    ----------
    path : path
        Any file :func:`tfminfer.io.read_segmentation` reads; TIFF stacks are read
        page by page.
    kind : str
        What the file holds (``read_segmentation``'s kinds); ``"auto"`` is decided on
        the first frame and then used for every frame.
    trust : bool
        Allow Cellpose ``_seg.npy`` pickles.
    boundary_value, outline_value, max_gap : int, optional
        Pixel values of the boundaries and of a pyTFM mask's outline, and the gaps to
        close [px] (``read_segmentation``'s).

    Attributes
    ----------
    kind : str
        The kind the frames are read as.
    area : (Y, X) ndarray of bool or None
        The traction integration area of a pyTFM mask.
    shape : (T, Y, X)
    """

    def __init__(self, path, *, kind="auto", trust=False, boundary_value=None,
                 outline_value=None, max_gap=None):
        self.path = Path(path)
        self._read = {"trust": bool(trust), "boundary_value": boundary_value,
                      "outline_value": outline_value, "max_gap": max_gap}
        # A TIFF stack is read page by page; one image (grey or RGB) whole, as before.
        paged = self.path.suffix.lower() in _TIFF and tiff_frames(self.path) > 1
        first = read_segmentation(self.path, kind=kind, frame=0 if paged else None,
                                  **self._read)
        self.kind = first.kind
        self.area = first.area
        n = len(open_stack(self.path, what="labels")) if paged else (
            first.labels.shape[0] if first.labels.ndim == 3 else 1)
        # A file that is not read page by page is read once and kept.
        self._whole = None if paged else _file_ids(first)
        self.shape = (n, *first.labels.shape[-2:])

    def __len__(self):
        return self.shape[0]

    def __getitem__(self, k):
        k = _index(k, len(self), f"{self.path} (labels)")
        if self._whole is not None:
            return self._whole[k] if self._whole.ndim == 3 else self._whole
        seg = read_segmentation(self.path, kind=self.kind, frame=k, **self._read)
        return _file_ids(seg)


def _file_ids(seg):
    """The labels with the file's own ids (cells.csv's cell_id is the input label)."""
    ids = np.concatenate([[0], seg.original_ids])
    if ids.max() > np.iinfo(np.uint32).max or ids.min() < 0:
        return seg.labels
    return ids[seg.labels].astype(np.uint32)


class RepeatedFrame(Sequence):
    """One frame standing for every frame of a movie: a single label image (or boundary
    image) analysed with each frame of a traction series, when only some are chosen."""

    def __init__(self, frames, n):
        self.frames = frames
        self.shape = (n, *frames.shape[1:])

    def __len__(self):
        return self.shape[0]

    def __getitem__(self, k):
        _index(k, len(self), "the frames")
        return self.frames[0]


class SegmentedFrames(Sequence):
    """Boundary images segmented one frame at a time (:func:`tfminfer.segment.segment`).

    Parameters
    ----------
    images : ImageStack
        The boundary images (:func:`tfminfer.io.images.open_stack`).
    pixel_size, cell_diameter : float
        [µm], as :func:`~tfminfer.segment.segment` takes them.
    """

    def __init__(self, images, *, pixel_size, cell_diameter):
        self.images = images
        self.pixel_size = pixel_size
        self.cell_diameter = cell_diameter
        self.shape = tuple(images.shape)

    def __len__(self):
        return len(self.images)

    def __getitem__(self, k):
        k = _index(k, len(self), "the boundary images")
        return segment(self.images[k], pixel_size=self.pixel_size,
                       cell_diameter=self.cell_diameter)


def frame_numbers(paths) -> list[int] | None:
    """The frame number in each file name (the last run of digits in its stem), or None
    when some name has none or two names share one."""
    numbers = []
    for p in paths:
        found = re.findall(r"\d+", Path(p).stem)
        if not found:
            return None
        numbers.append(int(found[-1]))
    return numbers if len(set(numbers)) == len(numbers) else None


class TractionFrames(Sequence):
    """One traction field per frame, read, aligned and coarsened when indexed.

    Parameters
    ----------
    traction : path or sequence of paths
        One multi-frame file (read whole, now), or one file per frame (each read when
        its frame is). Files whose names carry frame numbers are ordered by them; a
        number missing between the first and the last is a missing frame.
    n_frames : int or None
        Frames of the image stack the fields go with (None: as many as the files hold).
    read : dict
        Keyword arguments of :func:`tfminfer.io.read_traction`.
    offset : (float, float) or None
        Shift [µm] added to the coordinates.
    grid : float or None
        Coarsen to elements of this size [µm].
    skip_missing : bool
        Frames missing from a numbered series are skipped (``None`` in the sequence,
        listed in :attr:`missing`) instead of an error.
    fttc : tfminfer.fttc.FttcOptions, optional
        The files hold substrate displacements (read with
        :func:`tfminfer.io.read_displacements` and ``read``): each frame's tractions
        are computed by FTTC with these settings when it is read.

    Attributes
    ----------
    missing : list of int
        Frames without a traction field.
    """

    def __init__(self, traction, *, n_frames, read, offset=None, grid=None,
                 skip_missing=False, fttc=None):
        self.read = dict(read)
        self.fttc = fttc
        self.offset = offset
        self.grid = grid
        single = isinstance(traction, (str, Path))
        paths = [Path(traction)] if single else _one_per_pair(
            [Path(p) for p in traction], DISPLACEMENT if fttc is not None else TRACTION)
        if not paths:
            raise InputError("traction: got an empty list of files; give one file per frame")
        self.inputs = paths
        self.missing = []
        if single:
            series = read_displacement_series if fttc is not None else read_traction_series
            self._refs = list(series(paths[0], **self.read))
        else:
            numbers = frame_numbers(paths)
            if numbers is None:
                self._refs = list(paths)
            else:
                order = np.argsort(numbers, kind="stable")
                first = numbers[order[0]]
                by_frame = {numbers[i] - first: paths[i] for i in order}
                span = numbers[order[-1]] - first + 1
                self.missing = [k for k in range(span) if k not in by_frame]
                if self.missing and not skip_missing:
                    said = ", ".join(str(first + k) for k in self.missing[:10])
                    raise InputError(
                        f"the traction files are numbered {first}..{first + span - 1} but "
                        f"number(s) {said}{' ...' if len(self.missing) > 10 else ''} are "
                        f"missing ({len(self.missing)} frame(s)); supply them, or skip those "
                        "frames explicitly (skip_missing / --skip-missing-frames)")
                self._refs = [by_frame.get(k) for k in range(span)]
        if n_frames is not None and len(self._refs) != n_frames:
            raise InputError(
                f"the image stack has {n_frames} frame(s) but the traction input has "
                f"{len(self._refs)}; give one traction field per frame (or analyse chosen "
                "frames with frames= / --frames, a single label image going with each)")

    def __len__(self):
        return len(self._refs)

    def only(self, k):
        """A copy that holds frame ``k``'s source alone (the others read as None): what a
        worker analysing frame ``k`` is sent, instead of every field of a multi-frame
        file."""
        k = _index(k, len(self), "the traction fields")
        copy = object.__new__(TractionFrames)
        copy.__dict__.update(self.__dict__)
        copy._refs = [ref if i == k else None for i, ref in enumerate(self._refs)]
        return copy

    def __getitem__(self, k):
        k = _index(k, len(self), "the traction fields")
        ref = self._refs[k]
        if ref is None:
            return None
        if isinstance(ref, (TractionField, DisplacementField)):
            field = ref
        else:
            field = (read_displacements if self.fttc is not None else read_traction)(
                ref, **self.read)
        if self.fttc is not None:
            field = self.fttc.apply(field)
        factor = coarsening_factor(field, self.grid, source=f"frame {k}")
        return coarsen(_shifted(field, self.offset), factor or 1)


def _one_per_pair(paths, quantity):
    """``paths`` without the second file of a component pair whose first is there too
    (``05u.npy 05v.npy``, ``t_tx.tif t_ty.tif``: each names the whole pair, one frame)."""
    kept, pairs = [], set()
    for p in paths:
        pair = _pair_partner(p, quantity)
        if pair is not None:
            key = tuple(q.resolve() for q in pair)
            if key in pairs:
                continue
            pairs.add(key)
        kept.append(p)
    return kept


def _index(k, n, what):
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
        raise TypeError(f"frame index must be an integer; got {type(k).__name__}")
    if not -n <= k < n:
        raise IndexError(f"frame {k} is not in {what} ({n} frame(s))")
    return int(k) % n


def coarsening_factor(field, grid, *, source):
    """Elements of ``field`` per element of the coarse ``grid`` [µm] along each axis
    (None without a grid); an error unless it is a whole number."""
    if grid is None:
        return None
    ratio = grid / field.element_size
    factor = int(round(ratio))
    if factor < 1 or abs(ratio - factor) > 1e-6 * ratio:
        raise InputError(f"{source}: grid {grid:g} µm is not a whole multiple of the traction "
                         f"spacing {field.element_size:g} µm")
    return factor


def coarsen(field: TractionField, factor: int) -> TractionField:
    """Sum the forces of ``factor x factor`` blocks of elements into one element.

    Elements of an incomplete block at the far edges are dropped; a block with
    any masked element is masked.
    """
    if not isinstance(factor, (int, np.integer)) or factor < 1:
        raise InputError(f"the coarsening factor must be a positive integer; got {factor!r}")
    if factor == 1:
        return field
    coarse = field.grid.coarsened(factor)
    ny, nx = coarse.shape
    if ny == 0 or nx == 0:
        raise InputError(f"a grid of {field.element_size * factor:g} {field.length_unit} is "
                         f"larger than the traction field ({field.shape[1]} x "
                         f"{field.shape[0]} elements of {field.element_size:g})")
    f = field.forces()[: ny * factor, : nx * factor].reshape(ny, factor, nx, factor, 2)
    m = field.mask[: ny * factor, : nx * factor].reshape(ny, factor, nx, factor)
    forces = f.sum(axis=(1, 3))
    return TractionField.from_forces(
        forces[..., 0], forces[..., 1], element_size=coarse.spacing,
        length_unit=field.length_unit, traction_unit=field.traction_unit, origin=coarse.origin,
        mask=m.all(axis=(1, 3)), metadata={**field.metadata, "coarsened_by": int(factor)})


def _shifted(field, offset):
    if offset is None or (offset[0] == 0 and offset[1] == 0):
        return field
    return TractionField(x=field.x + offset[0], y=field.y + offset[1], tx=field.tx, ty=field.ty,
                         element_size=field.element_size, length_unit=field.length_unit,
                         traction_unit=field.traction_unit, mask=field.mask,
                         metadata={**field.metadata, "offset": list(map(float, offset))},
                         coverage=field.coverage)
