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
"""

from __future__ import annotations

import numpy as np
from numba import njit

from tfminfer.errors import InputError
from tfminfer.network import CellNetwork, edge_vectors
from tfminfer.traction import TractionField

__all__ = ["edge_line_loads", "grid_forces", "grid_tractions", "vertex_tractions"]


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


def edge_line_loads(network: CellNetwork, pressure) -> np.ndarray:
    """Pressure-jump load per unit length on every edge, ``(Pi_L - Pi_R) n_LR``, ``(E, 2)``.

    ``n_LR`` is the unit normal pointing from the left cell to the right cell,
    ``(d_y, -d_x) / |d|`` for the edge vector ``d = trgt - srce``; zero-length
    edges carry no load.
    """
    pressure = np.asarray(pressure, dtype=float)
    padded = np.append(pressure, 0.0)  # the outside: pressure 0
    jump = padded[network.edge_cells[:, 0]] - padded[network.edge_cells[:, 1]]
    vec = edge_vectors(network)
    length = np.hypot(vec[:, 0], vec[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        normal = np.where(length[:, None] > 0, np.column_stack([vec[:, 1], -vec[:, 0]])
                          / length[:, None], 0.0)
    return jump[:, None] * normal


def _tension_point_forces(network, edge_tension):
    """Force of every edge's tension on its srce vertex, ``T d / |d|`` (trgt gets minus), (E, 2)."""
    vec = edge_vectors(network)
    length = np.hypot(vec[:, 0], vec[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(length[:, None] > 0, edge_tension[:, None] * vec / length[:, None], 0.0)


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
    pull = _tension_point_forces(network, edge_tension)
    half_load = 0.5 * edge_line_loads(network, pressure) * np.hypot(
        *edge_vectors(network).T)[:, None]
    srce, trgt = network.edges[:, 0], network.edges[:, 1]
    out = np.zeros((network.n_vertices, 2))
    for k in range(2):
        out[:, k] = (np.bincount(srce, weights=pull[:, k] + half_load[:, k],
                                 minlength=network.n_vertices)
                     + np.bincount(trgt, weights=-pull[:, k] + half_load[:, k],
                                   minlength=network.n_vertices))
    return out


@njit(cache=True)
def _clip_edges(starts, vecs, loads, h, origin, period, nx, ny, out):
    """Add each edge's line load, integrated piecewise, to the grid elements it passes.

    Edge ``e`` runs from ``starts[e]`` along ``vecs[e]``. Break points are
    where it crosses a grid line ``origin + k h`` or, in a periodic domain, a
    box side ``m * period`` (beyond which element indices wrap). Each piece
    adds ``loads[e] * length`` to the element holding its midpoint; pieces
    outside an open grid are dropped (and returned as a total).
    """
    lost = np.zeros(2)
    ts = np.empty(64)
    for e in range(starts.shape[0]):
        length = np.sqrt(vecs[e, 0] ** 2 + vecs[e, 1] ** 2)
        if length == 0.0:
            continue
        need = int((abs(vecs[e, 0]) + abs(vecs[e, 1])) / h) + 16
        if need > ts.shape[0]:
            ts = np.empty(2 * need)
        m = 0
        ts[m] = 0.0
        m += 1
        for ax in range(2):
            a = starts[e, ax]
            d = vecs[e, ax]
            if d == 0.0:
                continue
            lo = min(a, a + d)
            hi = max(a, a + d)
            # grid lines origin + k h (in the unwrapped coordinate, every period)
            if period[ax] > 0.0:
                m0 = int(np.floor((lo - origin[ax]) / period[ax]))
                m1 = int(np.floor((hi - origin[ax]) / period[ax]))
                k_last = int(np.floor(period[ax] / h))
                for mm in range(m0, m1 + 1):
                    # Lines of this period: base + k h for 0 <= k h <= L, and the box side.
                    base = origin[ax] + mm * period[ax]
                    k0 = max(int(np.ceil((lo - base) / h)), 0)
                    k1 = min(int(np.floor((hi - base) / h)), k_last)
                    for k in range(k0, k1 + 1):
                        t = (base + k * h - a) / d
                        if 0.0 < t < 1.0:
                            ts[m] = t
                            m += 1
                    t = (base + period[ax] - a) / d
                    if 0.0 < t < 1.0:
                        ts[m] = t
                        m += 1
            else:
                for k in range(int(np.ceil((lo - origin[ax]) / h)),
                               int(np.floor((hi - origin[ax]) / h)) + 1):
                    t = (origin[ax] + k * h - a) / d
                    if 0.0 < t < 1.0:
                        ts[m] = t
                        m += 1
        ts[m] = 1.0
        m += 1
        piece_ts = np.sort(ts[:m])
        for p in range(m - 1):
            t0 = piece_ts[p]
            t1 = piece_ts[p + 1]
            if t1 <= t0:
                continue
            mx = starts[e, 0] + 0.5 * (t0 + t1) * vecs[e, 0]
            my = starts[e, 1] + 0.5 * (t0 + t1) * vecs[e, 1]
            if period[0] > 0.0:
                mx = origin[0] + (mx - origin[0]) % period[0]
            if period[1] > 0.0:
                my = origin[1] + (my - origin[1]) % period[1]
            ix = int(np.floor((mx - origin[0]) / h))
            iy = int(np.floor((my - origin[1]) / h))
            w = (t1 - t0) * length
            if 0 <= ix < nx and 0 <= iy < ny:
                out[iy, ix, 0] += loads[e, 0] * w
                out[iy, ix, 1] += loads[e, 1] * w
            else:
                lost[0] += loads[e, 0] * w
                lost[1] += loads[e, 1] * w
    return lost


def _grid_layout(network, element_size, origin, shape):
    h = float(element_size)
    if not np.isfinite(h) or h <= 0:
        raise InputError(f"element_size must be a positive length; got {element_size!r}")
    if network.box is not None:
        box = np.asarray(network.box)
        if origin is not None or shape is not None:
            raise InputError("a periodic network's grid covers its box from (0, 0); "
                             "leave origin and shape unset")
        n = np.ceil(box / h - 1e-9).astype(int)
        origin = np.zeros(2)
        period = box
    else:
        v = network.vertices
        origin = v.min(axis=0) if origin is None else np.asarray(origin, dtype=float)
        if shape is None:
            n = np.floor((v.max(axis=0) - origin) / h).astype(int) + 1
        else:
            n = np.asarray(shape[::-1], dtype=int)  # shape is (ny, nx)
        period = np.zeros(2)
    if np.prod(n) > 2**26:
        raise InputError(f"element_size {h:g} gives a grid of {n[1]} x {n[0]} elements; "
                         "use a larger element_size")
    return h, origin, n, period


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
    h, origin, n, period = _grid_layout(network, element_size, origin, shape)
    nx, ny = int(n[0]), int(n[1])
    out = np.zeros((ny, nx, 2))
    # Tension point forces at vertices.
    pull = _tension_point_forces(network, edge_tension)
    per_vertex = np.zeros((network.n_vertices, 2))
    np.add.at(per_vertex, network.edges[:, 0], pull)
    np.add.at(per_vertex, network.edges[:, 1], -pull)
    pos = network.vertices - origin
    if network.box is not None:
        pos = np.mod(pos, period)
    idx = np.floor(pos / h).astype(np.int64)
    inside = (idx[:, 0] >= 0) & (idx[:, 0] < nx) & (idx[:, 1] >= 0) & (idx[:, 1] < ny)
    np.add.at(out, (idx[inside, 1], idx[inside, 0]), per_vertex[inside])
    outside = per_vertex[~inside].sum(axis=0)
    # Pressure-jump line loads, integrated over the edge length in each element.
    starts = network.vertices[network.edges[:, 0]].astype(float)
    lost = _clip_edges(np.ascontiguousarray(starts), np.ascontiguousarray(edge_vectors(network)),
                       np.ascontiguousarray(edge_line_loads(network, pressure)), h,
                       np.asarray(origin, dtype=float), np.asarray(period, dtype=float),
                       nx, ny, out)
    coverage = np.ones((ny, nx))
    if network.box is not None:
        fx = np.clip((period[0] - np.arange(nx) * h) / h, 0, 1)
        fy = np.clip((period[1] - np.arange(ny) * h) / h, 0, 1)
        coverage = fy[:, None] * fx[None, :]
    return out, coverage, np.asarray(origin, dtype=float), outside + lost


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
    length_unit = network.length_unit
    if length_unit == "sim":
        traction_unit = "sim"
    elif length_unit == "um":
        traction_unit = "Pa"
    else:
        raise InputError(f"network length_unit must be 'sim' or 'um'; got {length_unit!r}")
    return TractionField.from_forces(
        forces[..., 0], forces[..., 1], element_size=float(element_size),
        length_unit=length_unit, traction_unit=traction_unit, origin=tuple(origin),
        coverage=coverage,
        metadata={"source": "tfminfer.synthetic.grid_tractions", "exact": True,
                  "partial_elements": int(np.count_nonzero(coverage < 1))},
    )
