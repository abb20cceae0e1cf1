"""Readers and writers: every file tfminfer reads or writes goes through here.

Readers

- :func:`read_traction`, :func:`read_traction_series`: traction fields
  (:class:`~tfminfer.traction.TractionField`) from text tables (PIVlab, ImageJ,
  tfminfer CSV), ``.npy`` pairs and pyTFM folders, ``.npz``, MATLAB v5 and v7.3,
  and TIFF maps (:mod:`tfminfer.io.traction` with :mod:`~tfminfer.io.tables`,
  :mod:`~tfminfer.io.arrays`, :mod:`~tfminfer.io.matlab`, :mod:`~tfminfer.io.tiff`);
- :func:`read_displacements`, :func:`read_displacement_series`: substrate
  displacement fields (:class:`~tfminfer.displacement.DisplacementField`) for
  FTTC, from the same formats (PIVlab ``.mat``, ImageJ PIV tables, pyTFM
  ``.npy`` pairs, TIFF) (:mod:`tfminfer.io.displacements`);
- :func:`open_stack`: image stacks read one frame at a time (TIFF, OME-TIFF,
  folders and globs of frames, vendor files with the ``microscope`` extra) with
  their calibration; :func:`read_stack` reads one whole as ``(T, Y, X)``
  (:mod:`tfminfer.io.stacks`, :mod:`tfminfer.io.images`);
- :func:`read_segmentation`: other tools' segmentations (label images,
  Cellpose, skeletons, boundary masks) as consecutive, confluent labels
  (:mod:`tfminfer.io.segmentations`);
- :func:`read_surface_evolver`: 2-D Surface Evolver dumps as a
  :class:`~tfminfer.network.CellNetwork` with exact tensions and pressures
  (:mod:`tfminfer.io.evolver`).

Writers (all atomic, no timestamps: the same inputs give the same bytes)

- :func:`write_calibrated_tiff`: the one TIFF writer (ImageJ calibration in µm
  or simulation units); :func:`write_map_tiff`, :func:`write_label_tiff` and
  :func:`write_traction_tiff` use it (:mod:`tfminfer.io.tiff`);
- :func:`write_traction_csv`, :func:`write_csv`: traction and result tables
  (:mod:`tfminfer.io.tables`);
- :func:`write_metadata`, :func:`file_sha256`: ``metadata.json`` with the
  parameters, units and input hashes (:mod:`tfminfer.io.metadata`).
"""

from tfminfer.io.displacements import read_displacement_series, read_displacements
from tfminfer.io.evolver import EvolverTissue, read_surface_evolver
from tfminfer.io.images import ImageStack, open_stack, read_stack, resolve_calibration
from tfminfer.io.metadata import file_sha256, write_metadata
from tfminfer.io.segmentations import Segmentation, read_segmentation
from tfminfer.io.tables import write_csv, write_traction_csv
from tfminfer.io.tiff import (
    write_calibrated_tiff,
    write_label_tiff,
    write_map_tiff,
    write_traction_tiff,
)
from tfminfer.io.traction import read_traction, read_traction_series

__all__ = [
    "EvolverTissue",
    "ImageStack",
    "Segmentation",
    "file_sha256",
    "open_stack",
    "read_displacement_series",
    "read_displacements",
    "read_segmentation",
    "read_stack",
    "read_surface_evolver",
    "read_traction",
    "read_traction_series",
    "resolve_calibration",
    "write_calibrated_tiff",
    "write_csv",
    "write_label_tiff",
    "write_map_tiff",
    "write_metadata",
    "write_traction_csv",
    "write_traction_tiff",
]
