"""tfminfer: traction-based mechanical inference for epithelial monolayers.

The package turns cell-boundary images and traction-force-microscopy fields into
per-cell pressures, tensions and stress tensors, and ships a Self-Propelled
Voronoi (SPV) simulator whose tissues have exact answers to check against.

Importing the package has no side effects; submodules are imported on use.
"""

from tfminfer.errors import InputError
from tfminfer.network import CellNetwork

__version__ = "0.1.0"

__all__ = ["CellNetwork", "InputError", "__version__"]
