"""The Self-Propelled Voronoi (SPV) simulator.

Cells are the Voronoi tiles of their centres in a periodic box; the energy is
``E = sum_i ka (A_i - a0)^2 + kp (P_i - p0)^2`` and the centres move as
``dr_i/dt = mu F_i + v0 n_i`` with ``F_i = -dE/dr_i`` exact and polarity angles
diffusing at rate ``dr`` (Bi et al., PRX 2016; Yang et al., PNAS 2017).

>>> import numpy as np
>>> from tfminfer import spv
>>> params = spv.Params(p0=3.8, v0=0.1)
>>> state = spv.init(64, params, rng=1)
>>> state = spv.run(state, params, 100)
>>> state.step
100
"""

from tfminfer.spv.dynamics import (
    State,
    energy,
    forces,
    from_positions,
    geometry,
    init,
    run,
    shape_index,
    step,
    to_network,
)
from tfminfer.spv.lattice import hexagonal_lattice
from tfminfer.spv.params import (
    BYTES_PER_CELL,
    Params,
    available_memory,
    check_n_cells,
    check_seed,
)
from tfminfer.spv.tessellation import MIN_CELLS
from tfminfer.spv.trajectory import Trajectory, read_trajectory, resume, simulate

__all__ = [
    "BYTES_PER_CELL",
    "MIN_CELLS",
    "Params",
    "State",
    "Trajectory",
    "available_memory",
    "check_n_cells",
    "check_seed",
    "energy",
    "forces",
    "from_positions",
    "geometry",
    "hexagonal_lattice",
    "init",
    "read_trajectory",
    "resume",
    "run",
    "shape_index",
    "simulate",
    "step",
    "to_network",
]
