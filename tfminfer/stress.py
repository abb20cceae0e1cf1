"""Cell and tissue stresses: shape-based ground truth, the general cell stress, swim stress.

The mechanical state of cell ``i`` (paper Eq. 4) is the interaction stress

    sigma^(i) = -Pi_i I + (1 / 2 A_i) sum_{edges of i} T_ab  l_ab (x) l_ab / |l_ab|

from its pressure ``Pi_i`` and the tensions ``T_ab`` of its edges; positive is
contractile. For the vertex/SPV energy ``E = sum ka (A - a0)^2 + kp (P - p0)^2``
the *shape-based* values are ``Pi_i = -2 ka (A_i - a0)``, cortical tension
``T_i = 2 kp (P_i - p0)`` and edge tension ``T_ab = T_j + T_k`` (the outside
contributes no tension). :func:`cell_stress` takes any pressures and edge
tensions (inference supplies them), :func:`shape_stress` the shape-based ones.

An edge on the outside (a free colony edge) has no second cell to share its
tension with and counts in full. The tissue stress is the area-weighted mean
of the cell stresses; for a free colony it equals minus the first moment of its
tractions over its area, and in a periodic tissue its normal part equals the
virial form ``(1/A_T) sum [2 ka A (A - a0) + kp P (P - p0)]``
exactly. In a motile tissue the total stress adds the swim stress
``-(v0 / mu A_T) sum_i n_i (x) r_i`` (:func:`swim_stress`), which TFM cannot see.

In the SPV the cell shapes are Voronoi tiles of the centres, so the stress on
the box boundary, ``(1/A_T) dE/dG`` under an affine strain ``G`` of the
centres (:func:`boundary_stress`), is not the tissue stress above: the normal
parts agree exactly, the shear parts do not, because an affine strain of the
centres moves the Voronoi vertices non-affinely (SI, "Effect of Voronoi
constraint").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Voronoi

from tfminfer.errors import InputError
from tfminfer.network import CellNetwork, cell_areas, cell_perimeters, edge_vectors

__all__ = [
    "ShapeStress",
    "TissueStress",
    "boundary_stress",
    "cell_stress",
    "edge_tensions_from_cells",
    "shape_stress",
    "stress_components",
    "swim_stress",
    "tissue_stress",
    "virial_normal_stress",
]


@dataclass(frozen=True, eq=False)
class ShapeStress:
    """Shape-based mechanics of a network.

    Attributes
    ----------
    pressure : (C,) ndarray
        ``Pi_i = -2 ka (A_i - a0)`` [energy / length²].
    tension : (C,) ndarray
        Cortical tension ``T_i = 2 kp (P_i - p0)`` [energy / length].
    edge_tension : (E,) ndarray
        ``T_ab = T_j + T_k``; an edge on the outside carries its one cell's tension.
    stress : (C, 2, 2) ndarray
        Cell interaction stress tensors [energy / length²].
    areas, perimeters : (C,) ndarray
    """

    pressure: np.ndarray
    tension: np.ndarray
    edge_tension: np.ndarray
    stress: np.ndarray
    areas: np.ndarray
    perimeters: np.ndarray


@dataclass(frozen=True)
class TissueStress:
    """Area-weighted mean stress of a tissue and its components (paper Eq. 11).

    Attributes
    ----------
    tensor : (2, 2) ndarray
    normal : float
        ``sigma_n = (sigma_xx + sigma_yy) / 2``.
    difference : float
        ``sigma_d = (sigma_xx - sigma_yy) / 2``.
    shear : float
        ``sigma_s = (sigma_xy + sigma_yx) / 2``.
    area : float
        ``A_T``, the total area the mean is taken over.
    """

    tensor: np.ndarray
    normal: float
    difference: float
    shear: float
    area: float


def stress_components(tensor):
    """Normal, difference and shear components of stress tensors ``(..., 2, 2)``.

    Returns
    -------
    normal, difference, shear : ndarray of shape ``(...)``
        ``(sxx + syy) / 2``, ``(sxx - syy) / 2``, ``(sxy + syx) / 2``.
    """
    t = np.asarray(tensor, dtype=float)
    if t.shape[-2:] != (2, 2):
        raise InputError(f"stress tensors must have shape (..., 2, 2); got {t.shape}")
    return (
        0.5 * (t[..., 0, 0] + t[..., 1, 1]),
        0.5 * (t[..., 0, 0] - t[..., 1, 1]),
        0.5 * (t[..., 0, 1] + t[..., 1, 0]),
    )


def edge_tensions_from_cells(network: CellNetwork, tension) -> np.ndarray:
    """Edge tensions ``T_ab = T_j + T_k`` from cortical tensions ``(C,)``; outside adds 0.

    Returns
    -------
    (E,) ndarray
    """
    tension = _per_cell(network, tension, "tension")
    padded = np.append(tension, 0.0)  # index -1 -> 0: the outside has no tension
    return padded[network.edge_cells[:, 0]] + padded[network.edge_cells[:, 1]]


def _per_cell(network, values, name):
    values = np.asarray(values, dtype=float)
    if values.shape != (network.n_cells,):
        raise InputError(f"{name} must have shape ({network.n_cells},), one per cell; "
                         f"got {values.shape}")
    return values


def _tangent_dyads(network):
    """The integral of ``t (x) t`` along every edge, ``(E, 2, 2)`` [length].

    For an arc of radius ``R`` and half-angle ``theta`` about the chord
    direction ``u`` (normal ``n``): ``R ((theta + sin cos) u u + (theta - sin cos) n n)``;
    ``|l| u u`` for a straight edge.
    """
    vec = edge_vectors(network)
    length = np.hypot(vec[:, 0], vec[:, 1])
    u = vec / np.where(length > 0, length, 1.0)[:, None]
    n = np.column_stack([u[:, 1], -u[:, 0]])
    kappa = np.abs(network.edge_curvatures)
    theta = np.arcsin(np.clip(0.5 * kappa * length, 0.0, 1.0))
    curved = kappa > 0
    sc = np.sin(theta) * np.cos(theta)
    radius = np.where(curved, 1.0 / np.where(curved, kappa, 1.0), 0.0)
    along = np.where(curved, radius * (theta + sc), length)
    across = np.where(curved, radius * (theta - sc), 0.0)
    return (along[:, None, None] * u[:, :, None] * u[:, None, :]
            + across[:, None, None] * n[:, :, None] * n[:, None, :])


def cell_stress(network: CellNetwork, pressure, edge_tension) -> np.ndarray:
    """Cell interaction stress tensors from pressures and edge tensions.

    Parameters
    ----------
    network : CellNetwork
    pressure : (C,) array_like
        Cell pressures ``Pi_i`` [force / length in 2D].
    edge_tension : (E,) array_like
        Edge tensions ``T_ab`` [force].

    Returns
    -------
    (C, 2, 2) ndarray
        ``sigma^(i) = -Pi_i I + (1/2A_i) sum_edges T_ab l (x) l / |l|``; an
        edge on the outside (``-1``), having no second cell to share it,
        counts in full (factor ``1/A_i``); edges of zero length contribute
        nothing. A curved edge contributes ``T_ab`` times the integral of
        ``t (x) t`` along its arc (``t`` the unit tangent), which is
        ``l (x) l / |l|`` for a straight one; areas include the arcs.
    """
    pressure = _per_cell(network, pressure, "pressure")
    edge_tension = np.asarray(edge_tension, dtype=float)
    if edge_tension.shape != (network.n_edges,):
        raise InputError(f"edge_tension must have shape ({network.n_edges},), one per edge; "
                         f"got {edge_tension.shape}")
    # An edge shared by two cells gives each half of its tension; an edge on the
    # outside has one cell to give it to (this keeps sum_i A_i sigma_i equal to
    # minus the first moment of the tractions for a free colony).
    share = np.where((network.edge_cells >= 0).all(axis=1), 0.5, 1.0)
    dyad = (2.0 * share * edge_tension)[:, None, None] * _tangent_dyads(network)
    owner = network.cell_of_corner
    per_corner = dyad[network.cell_edges].reshape(-1, 4)
    sums = np.stack(
        [np.bincount(owner, weights=per_corner[:, k], minlength=network.n_cells)
         for k in range(4)],
        axis=1,
    ).reshape(-1, 2, 2)
    areas = cell_areas(network)
    stress = sums / (2.0 * areas)[:, None, None]
    stress[:, 0, 0] -= pressure
    stress[:, 1, 1] -= pressure
    return stress


def shape_stress(network: CellNetwork, *, ka, kp, a0, p0) -> ShapeStress:
    """Shape-based pressures, tensions and cell stresses of the vertex/SPV energy.

    Parameters
    ----------
    network : CellNetwork
    ka, kp, a0, p0 : float
        Energy parameters (``E = sum ka (A - a0)^2 + kp (P - p0)^2``).

    Returns
    -------
    ShapeStress
    """
    areas = cell_areas(network)
    perimeters = cell_perimeters(network)
    pressure = -2.0 * ka * (areas - a0)
    tension = 2.0 * kp * (perimeters - p0)
    edge_tension = edge_tensions_from_cells(network, tension)
    return ShapeStress(pressure, tension, edge_tension,
                       cell_stress(network, pressure, edge_tension), areas, perimeters)


def tissue_stress(network: CellNetwork, stress, *, total_area=None) -> TissueStress:
    """Area-weighted mean ``(1/A_T) sum_i A_i sigma^(i)`` of cell stresses.

    Parameters
    ----------
    network : CellNetwork
    stress : (C, 2, 2) array_like
    total_area : float, optional
        ``A_T``; default the sum of the cell areas (the box area for a
        periodic tissue).
    """
    stress = np.asarray(stress, dtype=float)
    if stress.shape != (network.n_cells, 2, 2):
        raise InputError(f"stress must have shape ({network.n_cells}, 2, 2); got {stress.shape}")
    areas = cell_areas(network)
    area = float(areas.sum()) if total_area is None else float(total_area)
    tensor = np.einsum("i,ijk->jk", areas, stress) / area
    n, d, s = stress_components(tensor)
    return TissueStress(tensor, float(n), float(d), float(s), area)


def virial_normal_stress(areas, perimeters, *, ka, kp, a0, p0, total_area=None) -> float:
    """Tissue normal stress from shapes alone (paper Eq. 12, SI Eq. tissue_normal).

    ``sigma_n = (1/A_T) sum_i [2 ka A_i (A_i - a0) + kp P_i (P_i - p0)]``.
    """
    areas = np.asarray(areas, dtype=float)
    perimeters = np.asarray(perimeters, dtype=float)
    if areas.shape != perimeters.shape or areas.ndim != 1:
        raise InputError("areas and perimeters must be 1-D arrays of one length")
    area = areas.sum() if total_area is None else float(total_area)
    return float(np.sum(2 * ka * areas * (areas - a0) + kp * perimeters * (perimeters - p0))
                 / area)


def swim_stress(polarity, displacements, *, v0, mu, total_area, lag):
    """Swim stress time series from a trajectory, ``-(v0 / mu A_T) sum_i n_i (x) dr_i``.

    The virial ``sum_i n_i (x) r_i`` needs positions that are not wrapped: in a
    periodic box wrapping adds a jump of ``L`` whenever a cell crosses the
    border and makes the sum meaningless. What the virial measures is the
    correlation between a cell's polarity now and how far it has moved, so
    ``r_i`` is replaced by the unwrapped displacement over the previous
    ``lag`` frames, ``dr_i(t) = d_i(t) - d_i(t - lag)``, which converges once
    the lag is long against the persistence time ``1/dr`` (for free particles
    ``<n . dr> = v0 (1 - exp(-dr tau)) / dr``).

    Parameters
    ----------
    polarity : (F, N, 2) array_like
        Unit polarity vectors per frame.
    displacements : (F, N, 2) array_like
        Unwrapped displacements since a common origin [length].
    v0, mu : float
        Self-propulsion speed and mobility.
    total_area : float
        ``A_T`` [length²].
    lag : int
        Frames back for ``dr``; choose ``lag * interval`` (the time between frames)
        several times ``1/dr``.

    Returns
    -------
    (F - lag, 2, 2) ndarray
        ``sigma^swim(t)`` for frames ``lag .. F-1``; its normal part is negative
        (extensile) for motile cells.
    """
    n = np.asarray(polarity, dtype=float)
    d = np.asarray(displacements, dtype=float)
    if n.shape != d.shape or n.ndim != 3 or n.shape[2] != 2:
        raise InputError(f"polarity and displacements must both be (F, N, 2); got {n.shape} "
                         f"and {d.shape}")
    if not isinstance(lag, (int, np.integer)) or not 1 <= lag < len(n):
        raise InputError(f"lag must be an integer in 1..{len(n) - 1} frames; got {lag!r}")
    if not total_area > 0 or not mu > 0:
        raise InputError("total_area and mu must be > 0")
    dr = d[lag:] - d[:-lag]
    return -(v0 / (mu * total_area)) * np.einsum("fia,fib->fab", n[lag:], dr)


def _lattice_energy(positions, cell_a, cell_b, ka, kp, a0, p0):
    """Voronoi energy of points in the periodic cell spanned by lattice vectors ``a``, ``b``."""
    images = [i * cell_a + j * cell_b for i in (-1, 0, 1) for j in (-1, 0, 1)]
    pts = np.concatenate([positions + o for o in images])
    start = 4 * len(positions)  # the (0, 0) image
    vor = Voronoi(pts)
    energy = 0.0
    for k in range(len(positions)):
        poly = vor.vertices[vor.regions[vor.point_region[start + k]]]
        c = pts[start + k]
        poly = poly[np.argsort(np.arctan2(poly[:, 1] - c[1], poly[:, 0] - c[0]))]
        q = np.roll(poly, -1, axis=0)
        area = 0.5 * np.sum(poly[:, 0] * q[:, 1] - poly[:, 1] * q[:, 0])
        perim = np.sum(np.hypot(*(q - poly).T))
        energy += ka * (area - a0) ** 2 + kp * (perim - p0) ** 2
    return energy


def boundary_stress(positions, box, params, *, strain=1e-6) -> np.ndarray:
    """Voronoi-constrained stress on the box boundary, ``(1/A_T) dE/dG`` (SI Eq. SPV_stress_ENG).

    Each component is a central difference of the energy under a small
    affine strain of the cell centres *and* the periodic box, re-tessellated
    after the strain: expansion ``x -> x (1 + eps)`` (and likewise y) for the
    normal components, simple shear ``x -> x + eps y`` and ``y -> y + eps x``
    for the off-diagonal ones.

    Parameters
    ----------
    positions : (N, 2) array_like
        SPV cell centres.
    box : (2,) array_like
        Box sides.
    params : tfminfer.spv.Params
        Uses ``ka, kp, a0, p0``.
    strain : float
        Strain step ``eps``; the difference error is ``O(eps^2)``.

    Returns
    -------
    (2, 2) ndarray
        ``[[s_xx, s_xy], [s_yx, s_yy]]``; ``s_xy`` from ``x -> x + eps y``.

    Notes
    -----
    The normal part equals the virial normal stress of the shape-based cell
    stresses exactly. The shear part differs from the shape-based tissue
    shear stress: the Voronoi construction moves vertices non-affinely under
    an affine strain of the centres.
    """
    positions = np.asarray(positions, dtype=float)
    box = np.asarray(box, dtype=float)
    if positions.ndim != 2 or positions.shape[1] != 2:
        raise InputError(f"positions must have shape (N, 2); got {positions.shape}")
    if not 0 < strain < 1e-2:
        raise InputError(f"strain must be a small positive number (< 1e-2); got {strain!r}")
    positions = np.mod(positions, box)
    area = float(np.prod(box))
    out = np.empty((2, 2))
    for a in range(2):
        for b in range(2):
            energies = []
            for sign in (1.0, -1.0):
                g = np.eye(2)
                g[a, b] += sign * strain
                energies.append(_lattice_energy(positions @ g.T, g @ [box[0], 0.0],
                                                g @ [0.0, box[1]], params.ka, params.kp,
                                                params.a0, params.p0))
            out[a, b] = (energies[0] - energies[1]) / (2 * strain * area)
    return out
