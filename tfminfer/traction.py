"""Traction fields on a regular grid: the data model.

Traction force microscopy (TFM), or a simulation, gives the force per area
that a tissue exerts on its substrate, sampled on a regular grid of square
elements. :class:`TractionField` holds one frame of such data as plain arrays
in one fixed set of conventions, so that everything downstream (force balance,
the mean stress of a free colony, per-cell inference) never has to ask which
program wrote the file.

Conventions (see also the project's conventions page):

* **Grid.** Element ``(iy, ix)`` is a square of side ``h = element_size``
  centred at ``(x[ix], y[iy])``; arrays are indexed ``[iy, ix]`` (row = y).
  :attr:`TractionField.grid` is that element grid as a
  :class:`tfminfer.grid.Grid`, the convention every grid in tfminfer shares.
  ``y`` grows downward (image convention, row 0 at the top), so ``ty > 0``
  points down the image.
* **Sign.** ``(tx, ty)`` is the traction the tissue exerts ON the substrate;
  contractile tractions point toward the colony centre. Readers take
  ``sign=-1`` for files that store the substrate's force on the cells.
* **Units.** Physical fields are stored with lengths in µm
  (``length_unit="um"``) and tractions in Pa (``traction_unit="Pa"``);
  simulation fields use simulation units for both (``"sim"``). Units are
  converted once, in the readers, and the conversion is recorded in
  ``metadata``. Forces and moments come out in nN and nN·µm
  (1 Pa x 1 µm² = 1e-3 nN).
* **Mask.** ``mask`` is True where the traction is valid. Missing points and
  NaN values become ``mask=False`` and are stored as 0.0 in ``tx``/``ty``, so
  sums over the arrays never meet a NaN.

The readers and writers of traction files live in :mod:`tfminfer.io`
(:func:`~tfminfer.io.read_traction`, :func:`~tfminfer.io.read_traction_series`,
:func:`~tfminfer.io.write_traction_csv`, :func:`~tfminfer.io.write_traction_tiff`);
this module is the data model only, so that the mechanics and the figures import
it without the parsers.

Examples
--------
>>> import numpy as np
>>> t = TractionField.from_grid(np.ones((2, 3)), np.zeros((2, 3)),
...                             element_size=2.0, length_unit="um",
...                             traction_unit="Pa")
>>> t.x, t.y
(array([1., 3., 5.]), array([1., 3.]))
>>> t.net_force()  # 6 elements x 1 Pa x 4 um^2 = 24e-3 nN
array([0.024, 0.   ])
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tfminfer import _checks
from tfminfer._vector_grid import SPACING_RTOL, OnGrid, checked_fields, freeze, grid_centres
from tfminfer.errors import InputError
from tfminfer.units import PHYSICAL, SIMULATION

__all__ = ["TractionField", "TractionWarning"]

_SPACING_RTOL = SPACING_RTOL  # the readers check grids from files with it too
_NN_PER_PA_UM2 = 1e-3  # 1 Pa * 1 um^2 = 1e-12 N = 1e-3 nN
# The (length_unit, traction_unit) pair of each unit system, and the unit of forces.
_UNIT_PAIRS = {(u.key, u.traction_key): u.label("force") for u in (PHYSICAL, SIMULATION)}


class TractionWarning(UserWarning):
    """A traction file read but suspicious: implausible magnitudes (likely a
    unit mistake) or a magnitude column that disagrees with ``hypot(tx, ty)``."""


# --------------------------------------------------------------------------------------
# The data model
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False, kw_only=True)
class TractionField(OnGrid):
    """One frame of traction on a regular grid of square, cell-centred elements.

    Parameters
    ----------
    x : (nx,) array_like of float
        Element-centre x coordinates [``length_unit``], strictly increasing with
        uniform spacing ``element_size`` (to 1e-6 relative).
    y : (ny,) array_like of float
        Element-centre y coordinates [``length_unit``], same rules; y grows
        downward (row 0 at the top).
    tx, ty : (ny, nx) array_like of float
        Traction components [``traction_unit``] the tissue exerts ON the
        substrate, indexed ``[iy, ix]``.
    element_size : float
        Side h of the square element [``length_unit``], equal to the grid spacing.
    length_unit : {"um", "sim"}
        Unit of ``x``, ``y`` and ``element_size``.
    traction_unit : {"Pa", "sim"}
        Unit of ``tx`` and ``ty``; must be ``"Pa"`` with ``"um"`` and ``"sim"``
        with ``"sim"``.
    mask : (ny, nx) bool array_like, optional
        True where the traction is valid. Default: all True. Elements where
        ``tx`` or ``ty`` is not finite are set to False.
    metadata : dict, optional
        Provenance: source file, format, frame, sign and conversions applied.
    coverage : (ny, nx) float array_like, optional
        Fraction of each element's area that lies inside the measured domain,
        in (0, 1]. Default: all 1. Partial elements (< 1) occur where the
        domain is not a whole number of elements, e.g. a periodic box of side
        L with L / h not an integer; their traction is force / covered area.

    Notes
    -----
    On construction the arrays are copied to float64 (``mask`` to bool) and
    made read-only; ``tx`` and ``ty`` are set to 0.0 wherever ``mask`` is
    False, so they never hold NaN. Bad input raises
    :class:`~tfminfer.errors.InputError`. Instances compare by identity.
    """

    x: np.ndarray
    y: np.ndarray
    tx: np.ndarray
    ty: np.ndarray
    element_size: float
    length_unit: str
    traction_unit: str
    mask: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)
    coverage: np.ndarray | None = None

    def __post_init__(self) -> None:
        if (self.length_unit, self.traction_unit) not in _UNIT_PAIRS:
            raise InputError(
                f"TractionField: length_unit={self.length_unit!r} with "
                f"traction_unit={self.traction_unit!r} is not supported; expected "
                "('um', 'Pa') for physical data or ('sim', 'sim') for simulations. "
                "Convert other units when reading (read_traction(units=..., pixel_size=...))."
            )
        checked = checked_fields(self, "TractionField", ("tx", "ty"))
        shape = checked["mask"].shape
        if self.coverage is None:
            coverage = np.ones(shape)
        else:
            coverage = np.array(self.coverage, dtype=float)
            if coverage.shape != shape or not np.all((coverage > 0) & (coverage <= 1)):
                raise InputError(
                    f"TractionField coverage: expected fractions in (0, 1] of shape {shape} "
                    f"(ny, nx), got shape {coverage.shape}; leave it out for whole elements."
                )
        freeze(self, checked | {"coverage": coverage})

    @classmethod
    def from_grid(
        cls,
        tx: np.ndarray,
        ty: np.ndarray,
        *,
        element_size: float,
        length_unit: str,
        traction_unit: str,
        origin: tuple[float, float] = (0.0, 0.0),
        mask: np.ndarray | None = None,
        metadata: dict | None = None,
        coverage: np.ndarray | None = None,
    ) -> TractionField:
        """Build a field from (ny, nx) traction arrays on a grid anchored at ``origin``.

        Element ``(iy, ix)`` covers ``[ox + ix h, ox + (ix+1) h) x [oy + iy h,
        oy + (iy+1) h)``, so its centre is ``(ox + (ix + 0.5) h, oy + (iy + 0.5) h)``.

        Parameters
        ----------
        tx, ty : (ny, nx) array_like of float
            Traction [``traction_unit``]; NaN marks invalid elements.
        element_size : float
            Element side h [``length_unit``].
        length_unit, traction_unit : str
            ``"um"`` and ``"Pa"``, or ``"sim"`` and ``"sim"``.
        origin : (float, float), optional
            ``(ox, oy)``, the top-left corner of element (0, 0) [``length_unit``].
        mask, metadata, coverage : optional
            As in :class:`TractionField`.

        Returns
        -------
        TractionField
        """
        h, x, y = grid_centres(tx, element_size, origin, "tx")
        return cls(
            x=x,
            y=y,
            tx=tx,
            ty=ty,
            element_size=h,
            length_unit=length_unit,
            traction_unit=traction_unit,
            mask=mask,
            metadata={} if metadata is None else metadata,
            coverage=coverage,
        )

    @classmethod
    def from_forces(
        cls,
        fx: np.ndarray,
        fy: np.ndarray,
        *,
        element_size: float,
        length_unit: str,
        traction_unit: str,
        origin: tuple[float, float] = (0.0, 0.0),
        mask: np.ndarray | None = None,
        metadata: dict | None = None,
        coverage: np.ndarray | None = None,
    ) -> TractionField:
        """Build a field from forces per element, the inverse of :meth:`forces`.

        Parameters
        ----------
        fx, fy : (ny, nx) array_like of float
            Force on the substrate in each element [nN for ``("um", "Pa")``,
            simulation units for ``("sim", "sim")``]; NaN marks invalid elements.
        element_size, length_unit, traction_unit, origin, mask, metadata, coverage
            As in :meth:`from_grid`.

        Returns
        -------
        TractionField
            Traction ``t = f / (h^2 coverage)`` converted to ``traction_unit``.
        """
        h = _checks.positive_float(element_size, "from_forces element_size",
                                   unit="length_unit")
        factor = _NN_PER_PA_UM2 if traction_unit == "Pa" else 1.0
        fx = np.asarray(fx, dtype=float)
        fy = np.asarray(fy, dtype=float)
        cover = 1.0 if coverage is None else np.asarray(coverage, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = 1.0 / (h * h * factor * cover)
        return cls.from_grid(
            fx * scale,
            fy * scale,
            element_size=h,
            length_unit=length_unit,
            traction_unit=traction_unit,
            origin=origin,
            mask=mask,
            metadata=metadata,
            coverage=coverage,
        )

    @property
    def element_area(self) -> float:
        """Area h² of one element [``length_unit``²]."""
        return self.element_size * self.element_size

    @property
    def valid_area(self) -> float:
        """Total area of the valid (``mask``) elements [``length_unit``²]."""
        return float(np.sum(self.coverage[self.mask])) * self.element_area

    @property
    def force_unit(self) -> str:
        """Unit of :meth:`forces` and :meth:`net_force`: ``"nN"`` or ``"sim"``."""
        return _UNIT_PAIRS[(self.length_unit, self.traction_unit)]

    def forces(self) -> np.ndarray:
        """Force each element exerts on the substrate, traction x element area.

        Returns
        -------
        (ny, nx, 2) ndarray of float
            ``[..., 0]`` is fx and ``[..., 1]`` is fy [:attr:`force_unit`: nN for
            physical data, i.e. Pa x µm² x 1e-3], traction x covered area; 0.0
            where ``mask`` is False.
        """
        factor = _NN_PER_PA_UM2 if self.traction_unit == "Pa" else 1.0
        area = self.element_area * factor * self.coverage
        return np.stack([self.tx * area, self.ty * area], axis=-1)

    def net_force(self) -> np.ndarray:
        """Net force on the substrate over the valid elements, ``∫ t dA``.

        Returns
        -------
        (2,) ndarray of float
            ``(Fx, Fy)`` [:attr:`force_unit`].
        """
        return self.forces().sum(axis=(0, 1))

    def first_moment(self, *, origin: tuple[float, float] | None = None) -> np.ndarray:
        """First moment of the traction, ``M = ∫ (r - origin) ⊗ t dA``, over valid elements.

        For a free colony in force balance the mean stress over its area A is
        ``σ̄ = -M / A`` (M is then independent of ``origin``); in general
        ``M(o') = M(o) - (o' - o) ⊗ F`` with F the :meth:`net_force`. The
        integral is the midpoint rule over the elements.

        Parameters
        ----------
        origin : (float, float), optional
            Reference point [``length_unit``]. Default: the grid centre
            ``((x[0] + x[-1]) / 2, (y[0] + y[-1]) / 2)``.

        Returns
        -------
        (2, 2) ndarray of float
            ``M[i, j] = Σ (r_i - o_i) f_j`` with i, j in (x, y)
            [:attr:`force_unit` x ``length_unit``: nN·µm for physical data].
        """
        if origin is None:
            ox = 0.5 * (self.x[0] + self.x[-1])
            oy = 0.5 * (self.y[0] + self.y[-1])
        else:
            ox, oy = _checks.finite_pair(origin, "first_moment origin", unit="length_unit")
        f = self.forces()
        rx = (self.x - ox)[None, :]
        ry = (self.y - oy)[:, None]
        return np.array(
            [
                [np.sum(rx * f[..., 0]), np.sum(rx * f[..., 1])],
                [np.sum(ry * f[..., 0]), np.sum(ry * f[..., 1])],
            ]
        )


