"""Exact tractions of a cell network with known pressures and tensions.

In a tissue of cells with pressures ``Pi`` and edge tensions ``T`` every
interaction force is either a tension pulling along an edge or a pressure jump
pushing across it. The traction that balances them:

- at a vertex (SI Eq. "decomposed"),
  ``t_a = sum_b T_ab l_ab / |l_ab| + sum_edges (1/2) (Pi_left - Pi_right) n_LR |l|``,
  with ``n_LR`` the unit normal from the left cell to the right one; this is
  ``-dE/dr_a`` of the vertex-model energy;
- on a grid element ``S``: the tension forces at the vertices inside ``S`` plus
  the pressure-jump line load ``(Pi_left - Pi_right) n_LR`` integrated over the
  length of every edge inside ``S``. This equals the interaction force through
  the element boundary exactly (tensions where edges cross ``dS`` plus the
  pressure on ``dS``), which is what traction-based inference inverts.

The outside (cell ``-1``) is the medium: pressure 0, no tension. Grid tractions
come as a :class:`~tfminfer.traction.TractionField` in the network's units.
Both are products of the force-balance operators of :mod:`tfminfer.forcebalance`
with the known ``[Pi; T]``, the same operators inference inverts.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from tfminfer import _checks
from tfminfer.errors import InputError
from tfminfer.forcebalance import grid_for, grid_operator, vertex_operator
from tfminfer.network import CellNetwork
from tfminfer.traction import TractionField

__all__ = ["blurred_grid_tractions", "grid_forces", "grid_tractions", "vertex_tractions"]


def _check(network, pressure, edge_tension):
    if not isinstance(network, CellNetwork):
        raise InputError(f"network must be a CellNetwork; got {type(network).__name__}")
    pressure = np.asarray(pressure, dtype=float)
    edge_tension = np.asarray(edge_tension, dtype=float)
    if pressure.shape != (network.n_cells,):
        raise InputError(f"pressure must have shape ({network.n_cells},); got {pressure.shape}")
    if edge_tension.shape != (network.n_edges,):
        raise InputError(
            f"edge_tension must have shape ({network.n_edges},); got {edge_tension.shape}"
        )
    if not (np.isfinite(pressure).all() and np.isfinite(edge_tension).all()):
        raise InputError("pressure and edge_tension must be finite (no NaN or inf)")
    return pressure, edge_tension


def vertex_tractions(network: CellNetwork, pressure, edge_tension) -> np.ndarray:
    """Traction at every vertex that balances tensions and lumped pressure jumps, ``(V, 2)``.

    Parameters
    ----------
    network : CellNetwork
    pressure : (C,) array_like
        Cell pressures [force / length].
    edge_tension : (E,) array_like
        Edge tensions [force].

    Returns
    -------
    (V, 2) ndarray
        ``t_a`` [force]; equals ``-dE/dr_a`` of the vertex-model energy when
        ``pressure`` and ``edge_tension`` are its shape-based values.
    """
    pressure, edge_tension = _check(network, pressure, edge_tension)
    return (vertex_operator(network) @ np.concatenate([pressure, edge_tension])).reshape(-1, 2)


def grid_forces(network: CellNetwork, pressure, edge_tension, *, element_size,
                origin=None, shape=None):
    """Force that the tissue in every grid element exerts on the substrate.

    Parameters
    ----------
    network : CellNetwork
    pressure : (C,) array_like
        Cell pressures.
    edge_tension : (E,) array_like
        Edge tensions.
    element_size : float
        Side ``h`` of the square elements [network length unit]; any value, it
        need not divide the box.
    origin : (2,) array_like, optional
        Corner of element (0, 0) for an open network (default: the lowest
        vertex coordinates). A periodic network's grid starts at (0, 0).
    shape : (ny, nx), optional
        Grid shape for an open network (default: enough to cover all vertices).

    Returns
    -------
    forces : (ny, nx, 2) ndarray
        Element forces [force]; element ``[iy, ix]`` covers
        ``[ox + ix h, ox + (ix + 1) h) x [oy + iy h, oy + (iy + 1) h)``.
    coverage : (ny, nx) ndarray
        Fraction of each element inside the domain (< 1 for the last row and
        column of a periodic box that ``h`` does not divide).
    origin : (2,) ndarray
    outside : (2,) ndarray
        Net force of tissue outside an open grid (zero when the grid covers it).
    """
    pressure, edge_tension = _check(network, pressure, edge_tension)
    grid = grid_for(network, element_size=element_size, origin=origin, shape=shape)
    operator, beyond = grid_operator(network, grid)
    x = np.concatenate([pressure, edge_tension])
    forces = (operator @ x).reshape(*grid.shape, 2)
    return forces, grid.coverage(), np.asarray(grid.origin), beyond @ x


def grid_tractions(network: CellNetwork, pressure, edge_tension, *, element_size,
                   origin=None, shape=None) -> TractionField:
    """Exact gridded tractions of a network as a :class:`~tfminfer.traction.TractionField`.

    Traction = element force / covered element area. Parameters as in
    :func:`grid_forces`. Units: a network in simulation units (``"sim"``)
    gives a field in simulation units; a network in µm with pressures in
    nN/µm and tensions in nN gives tractions in Pa.

    Raises
    ------
    InputError
        If part of an open tissue lies outside the requested grid (its force
        would be lost); enlarge ``shape`` or move ``origin``.
    """
    forces, coverage, origin, outside = grid_forces(
        network, pressure, edge_tension, element_size=element_size, origin=origin, shape=shape)
    scale = np.abs(forces).max(initial=0.0)
    if np.abs(outside).max() > 1e-12 * max(scale, 1e-300):
        raise InputError(
            f"part of the tissue lies outside the grid (net force {outside.tolist()} lost); "
            "enlarge shape or move origin so the grid covers every vertex"
        )
    return TractionField.from_forces(
        forces[..., 0], forces[..., 1], element_size=float(element_size),
        length_unit=network.length_unit, traction_unit=network.units.traction_key,
        origin=tuple(origin), coverage=coverage,
        metadata={"source": "tfminfer.synthetic.grid_tractions", "exact": True,
                  "partial_elements": int(np.count_nonzero(coverage < 1))},
    )


def blurred_grid_tractions(network: CellNetwork, pressure, edge_tension, *, element_size, psf,
                           oversample=16) -> TractionField:
    """Tractions seen through a Gaussian point spread of standard deviation ``psf``, as in TFM.

    Independent of the point-spread model of :func:`tfminfer.forcebalance.grid_operator`
    (which integrates the Gaussian analytically): the exact forces are computed on a grid
    ``oversample`` times finer, blurred there by a sampled Gaussian and summed back into the
    elements of side ``element_size``. The two agree to the discretisation of the fine grid.

    Parameters
    ----------
    network : CellNetwork
        A periodic network (the blur wraps around its box); the box must be a whole number
        of elements.
    pressure, edge_tension : array_like
        As in :func:`grid_tractions`.
    element_size : float
        Side of the observed elements [length].
    psf : float
        Standard deviation of the Gaussian point spread [length], >= 0.
    oversample : int
        Fine elements per observed element side.

    Returns
    -------
    TractionField
        Traction = blurred element force / element area; metadata record ``psf``.
    """
    if network.box is None:
        raise InputError("blurred_grid_tractions needs a periodic network (the blur wraps "
                         "around its box)")
    h = _checks.positive_float(element_size, "element_size", unit="length")
    n = np.asarray(network.box, dtype=float) / h
    if not np.allclose(n, np.round(n), rtol=0, atol=1e-9):
        raise InputError(f"the box {tuple(network.box)} is not a whole number of elements of "
                         f"side {h:g}; choose element_size = box side / integer")
    psf = _checks.nonnegative_float(psf, "psf", unit="length")
    o = _checks.positive_int(oversample, "oversample")
    fine, _, _, _ = grid_forces(network, pressure, edge_tension, element_size=h / o)
    sigma = psf / (h / o)
    blurred = np.stack([ndimage.gaussian_filter(fine[..., c], sigma, mode="wrap", truncate=6.0)
                        for c in (0, 1)], axis=-1) if psf > 0 else fine
    ny, nx = (int(round(v)) for v in n[::-1])
    forces = blurred.reshape(ny, o, nx, o, 2).sum(axis=(1, 3))
    return TractionField.from_forces(
        forces[..., 0], forces[..., 1], element_size=h, length_unit=network.length_unit,
        traction_unit=network.units.traction_key, origin=(0.0, 0.0),
        metadata={"source": "tfminfer.synthetic.blurred_grid_tractions", "exact": psf == 0,
                  "psf": float(psf), "oversample": o})
