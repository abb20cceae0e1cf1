"""Substrate displacement fields on a regular grid: the data model.

Particle image velocimetry (PIV) of the beads in a gel gives the substrate's
displacement, sampled on a regular grid. :class:`DisplacementField` holds one
frame of it in the conventions of :class:`tfminfer.traction.TractionField`, so
that :func:`tfminfer.fttc.traction_from_displacements` turns it into tractions
on the same grid without asking which program wrote the file.

Conventions (as for traction fields):

* **Grid.** Element ``(iy, ix)`` is a square of side ``h = element_size``
  centred at ``(x[ix], y[iy])``; arrays are indexed ``[iy, ix]`` (row = y), y
  grows downward (image convention), so ``uy > 0`` points down the image.
* **Units.** Lengths and displacements in µm (``length_unit="um"``), or both in
  simulation units (``"sim"``). Files usually hold displacements in pixels of
  the bead image; the readers (:func:`tfminfer.io.read_displacements`) convert
  them once, with an explicit pixel size, and record the conversion in
  ``metadata``.
* **Mask.** ``mask`` is True where the displacement is valid. NaN values become
  ``mask=False`` and are stored as 0.0 in ``ux``/``uy``.

Examples
--------
>>> import numpy as np
>>> u = DisplacementField.from_grid(np.full((2, 3), 0.1), np.zeros((2, 3)),
...                                 element_size=2.0, length_unit="um")
>>> u.x, u.y, u.shape
(array([1., 3., 5.]), array([1., 3.]), (2, 3))
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tfminfer._vector_grid import OnGrid, checked_fields, freeze, grid_centres
from tfminfer.errors import InputError

__all__ = ["DisplacementField"]

_LENGTH_UNITS = ("um", "sim")


@dataclass(frozen=True, eq=False, kw_only=True)
class DisplacementField(OnGrid):
    """One frame of substrate displacement on a regular grid of square elements.

    Parameters
    ----------
    x : (nx,) array_like of float
        Element-centre x coordinates [``length_unit``], strictly increasing with
        uniform spacing ``element_size`` (to 1e-6 relative).
    y : (ny,) array_like of float
        Element-centre y coordinates [``length_unit``], same rules; y grows downward.
    ux, uy : (ny, nx) array_like of float
        Displacement of the substrate surface [``length_unit``], indexed ``[iy, ix]``.
    element_size : float
        Grid spacing h [``length_unit``].
    length_unit : {"um", "sim"}
        Unit of the coordinates and of the displacements.
    mask : (ny, nx) bool array_like, optional
        True where the displacement is valid. Default: all True. Elements where
        ``ux`` or ``uy`` is not finite are set to False.
    metadata : dict, optional
        Provenance: source file, format, frame and the conversions applied.

    Notes
    -----
    On construction the arrays are copied to float64 (``mask`` to bool) and made
    read-only; ``ux`` and ``uy`` are 0.0 wherever ``mask`` is False. Bad input
    raises :class:`~tfminfer.errors.InputError`. Instances compare by identity.
    """

    x: np.ndarray
    y: np.ndarray
    ux: np.ndarray
    uy: np.ndarray
    element_size: float
    length_unit: str
    mask: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.length_unit not in _LENGTH_UNITS:
            raise InputError(
                f"DisplacementField: length_unit={self.length_unit!r} is not supported; "
                "expected 'um' (physical data) or 'sim' (simulations). Convert pixels when "
                "reading (read_displacements(units='px', pixel_size=...))."
            )
        freeze(self, checked_fields(self, "DisplacementField", ("ux", "uy")))

    @classmethod
    def from_grid(
        cls,
        ux: np.ndarray,
        uy: np.ndarray,
        *,
        element_size: float,
        length_unit: str,
        origin: tuple[float, float] = (0.0, 0.0),
        mask: np.ndarray | None = None,
        metadata: dict | None = None,
    ) -> DisplacementField:
        """Build a field from (ny, nx) arrays on a grid anchored at ``origin``.

        Element ``(iy, ix)`` is centred at ``(ox + (ix + 0.5) h, oy + (iy + 0.5) h)``.

        Parameters
        ----------
        ux, uy : (ny, nx) array_like of float
            Displacement [``length_unit``]; NaN marks invalid elements.
        element_size : float
            Grid spacing h [``length_unit``].
        length_unit : {"um", "sim"}
        origin : (float, float), optional
            Top-left corner of element (0, 0) [``length_unit``].
        mask, metadata : optional
            As in :class:`DisplacementField`.

        Returns
        -------
        DisplacementField
        """
        h, x, y = grid_centres(ux, element_size, origin, "ux")
        return cls(x=x, y=y, ux=ux, uy=uy, element_size=h, length_unit=length_unit,
                   mask=mask, metadata={} if metadata is None else metadata)

