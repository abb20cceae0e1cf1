"""The vertex-model energy of a network and its relaxation at fixed topology.

``E = sum_i ka (A_i - a0)^2 + kp (P_i - p0)^2`` as a function of the vertex
positions (not of Voronoi centres, as in the SPV). Its gradient is minus the
vertex tractions of the shape-based pressures and tensions
(:mod:`tfminfer.forcebalance`), so :func:`relax_vertices` turns any network —
for instance an SPV snapshot, which is balanced at its cell centres but not at
its vertices — into one in force balance at every vertex: the test case of
equilibrium (traction-free) inference.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import minimize

from tfminfer import stress as st
from tfminfer.errors import InputError
from tfminfer.forcebalance import vertex_operator
from tfminfer.network import CellNetwork, cell_areas, cell_perimeters

__all__ = ["energy", "relax_vertices", "vertex_forces"]


def energy(network: CellNetwork, *, ka, kp, a0, p0) -> float:
    """Vertex-model energy of a network [ka a0^2]."""
    a, p = cell_areas(network), cell_perimeters(network)
    return float(np.sum(ka * (a - a0) ** 2 + kp * (p - p0) ** 2))


def vertex_forces(network: CellNetwork, *, ka, kp, a0, p0) -> np.ndarray:
    """``-dE/dr`` of every vertex, ``(V, 2)`` [ka a0^(3/2)]."""
    s = st.shape_stress(network, ka=ka, kp=kp, a0=a0, p0=p0)
    x = np.concatenate([s.pressure, s.edge_tension])
    return (vertex_operator(network) @ x).reshape(-1, 2)


def relax_vertices(network: CellNetwork, *, ka, kp, a0, p0, ftol=1e-8,
                   max_iterations=20000) -> CellNetwork:
    """Minimise the vertex-model energy over vertex positions at fixed topology.

    Parameters
    ----------
    network : CellNetwork
    ka, kp, a0, p0 : float
        Energy parameters.
    ftol : float
        Stop when the largest vertex force falls below ``ftol`` times the
        largest initial one.
    max_iterations : int
        L-BFGS iteration limit.

    Returns
    -------
    CellNetwork
        Same topology, relaxed vertices (wrapped into the box if periodic).

    Raises
    ------
    InputError
        If the relaxation does not converge or a cell turns inside out (pick
        parameters for which the tissue is stable).
    """
    params = {"ka": ka, "kp": kp, "a0": a0, "p0": p0}
    start = np.abs(vertex_forces(network, **params)).max()

    def fun(flat):
        net = _moved(network, flat)
        return energy(net, **params), -vertex_forces(net, **params).ravel()

    res = minimize(fun, network.vertices.ravel(), jac=True, method="L-BFGS-B",
                   options={"maxiter": max_iterations, "gtol": ftol * start, "ftol": 0.0,
                            "maxcor": 30})
    relaxed = _moved(network, res.x)
    left = np.abs(vertex_forces(relaxed, **params)).max()
    if left > 10 * ftol * start:
        raise InputError(f"vertex relaxation did not converge: largest force {left:.3g} "
                         f"(started at {start:.3g}); {res.message}")
    if network.box is not None:
        relaxed = dataclasses.replace(relaxed, vertices=np.mod(relaxed.vertices,
                                                                np.asarray(network.box)))
    return relaxed


def _moved(network, flat):
    try:
        return dataclasses.replace(network, vertices=flat.reshape(-1, 2))
    except InputError as exc:
        raise InputError(f"vertex relaxation turned a cell inside out ({exc}); the tissue is "
                         "unstable at these parameters") from None
