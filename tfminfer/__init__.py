"""tfminfer: traction-based mechanical inference for epithelial monolayers.

The package turns cell-boundary images and traction-force-microscopy fields into
per-cell pressures, tensions and stress tensors, and ships a Self-Propelled
Voronoi (SPV) simulator whose tissues have exact answers to check against.

Modules, in the order data flows through them (``docs/architecture.md``):

- :mod:`tfminfer.grid`, :mod:`tfminfer.units`: the one grid convention and the
  two unit systems every other module uses;
- :mod:`tfminfer.segment`, :mod:`tfminfer.extract`: boundary images -> labels ->
  :class:`CellNetwork`; :mod:`tfminfer.spv`: simulated tissues;
- :mod:`tfminfer.raster`: the way back, cell polygons on pixel grids (exact label
  images, the pixel convention);
- :mod:`tfminfer.traction`: traction fields; :mod:`tfminfer.io`: every file format
  read or written (traction files, image and label stacks, other tools'
  segmentations, Surface Evolver meshes, calibrated TIFF, metadata);
- :mod:`tfminfer.forcebalance`, :mod:`tfminfer.inference`: force balance and its
  inversion; :mod:`tfminfer.stress`: cell, tissue and swim stresses;
- :mod:`tfminfer.synthetic`: synthetic experiments with ground truth;
- :mod:`tfminfer.tracking`, :mod:`tfminfer.pipeline`, :mod:`tfminfer.export`:
  whole experiments (:mod:`tfminfer.metrics`: agreement with the truth);
  :mod:`tfminfer.rheology`, :mod:`tfminfer.timeseries`,
  :mod:`tfminfer.traction_patches`, :mod:`tfminfer.sweep`: time series and
  parameter sweeps; :mod:`tfminfer.plot`: figures (the only module that uses
  matplotlib).

Importing the package has no side effects; submodules are imported on use.
"""

from tfminfer.errors import InputError
from tfminfer.network import CellNetwork

__version__ = "0.1.0"

__all__ = ["CellNetwork", "InputError", "__version__"]
