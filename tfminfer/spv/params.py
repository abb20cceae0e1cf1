"""Parameters of the Self-Propelled Voronoi model: the one definition of their defaults and checks.

The energy is ``E = sum_i ka (A_i - a0)^2 + kp (P_i - p0)^2`` (no factor 1/2)
and the overdamped dynamics ``dr_i/dt = mu F_i + v0 n_i``,
``dtheta_i/dt = sqrt(2 dr) eta_i``, integrated by Euler-Maruyama with step
``dt``. Simulation units: length sqrt(a0), time 1/(mu ka a0).

Everything that sets up SPV runs — the synthetic cases, parameter sweeps, the
command line — takes its model defaults from :class:`Params` and checks its
run settings with :func:`check_n_cells` and :func:`check_seed`, so a default or
a bound is stated once. :func:`check_n_cells` also refuses a tissue whose
arrays would not fit in the memory available (:data:`BYTES_PER_CELL`), so an
absurd cell count is a clear error before anything is allocated.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, fields

import numpy as np

from tfminfer._checks import nonnegative_float, positive_float, positive_int
from tfminfer.errors import InputError
from tfminfer.spv.tessellation import MIN_CELLS

__all__ = ["BYTES_PER_CELL", "Params", "available_memory", "check_n_cells", "check_seed"]

BYTES_PER_CELL = 2048
"""Peak memory of a simulation per cell [bytes], the bound :func:`check_n_cells` applies.

Measured as the growth of the peak resident size over an ``init`` plus a
short :func:`~tfminfer.spv.simulate` with saves: 1959, 1913 and 1835 bytes per
cell for 20 000, 100 000 and 400 000 cells (the periodic Delaunay build of
``init`` alone 1270-1330). The engine's own arrays are about 300 bytes per
cell (positions, displacements, polarities and 2 triangles of 15 indices);
the rest is the triangulation's construction and the frames being saved.
"""

# Parameters that must be strictly positive: a0 and mu scale the units, dt is a step.
_POSITIVE = frozenset({"a0", "mu", "dt"})


@dataclass(frozen=True)
class Params:
    """SPV model parameters [simulation units].

    Parameters
    ----------
    ka : float
        Area stiffness K_A (>= 0).
    kp : float
        Perimeter stiffness K_P (>= 0).
    a0 : float
        Preferred area A_0 (> 0).
    p0 : float
        Preferred perimeter P_0 (>= 0); the target shape index is p0 / sqrt(a0).
    v0 : float
        Self-propulsion speed (>= 0).
    dr : float
        Rotational diffusion rate D_r (>= 0); persistence time 1/dr.
    mu : float
        Mobility (> 0).
    dt : float
        Integration time step (> 0). Not the sampling interval of a recorded
        series, which is ``dt`` times the steps between samples.
    """

    ka: float = 1.0
    kp: float = 1.0
    a0: float = 1.0
    p0: float = 3.8
    v0: float = 0.1
    dr: float = 1.0
    mu: float = 1.0
    dt: float = 0.01

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            name = f"Params.{f.name}"
            if f.name in _POSITIVE:
                value = positive_float(value, name, fix=f"pass {f.name} > 0")
            else:
                value = nonnegative_float(value, name, fix=f"pass {f.name} >= 0")
            object.__setattr__(self, f.name, value)

    def to_dict(self) -> dict:
        """The parameters as a plain dict (for metadata and checkpoints)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, values, *, source="params") -> Params:
        """Parameters from a mapping of field names (a case file, a checkpoint's metadata).

        Raises
        ------
        InputError
            A key that is not a parameter (the message lists the valid ones, so a
            misspelt ``P0`` is not silently replaced by the default), or a value
            out of range.
        """
        known = sorted(f.name for f in fields(cls))
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise InputError(f"{source}: unknown params {unknown}; valid are {known}")
        return cls(**values)


def available_memory() -> int | None:
    """Bytes of memory this process can still use, or None when the system does not say.

    ``MemAvailable`` of ``/proc/meminfo`` (Linux), else the physical memory
    (``os.sysconf``).
    """
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, OSError, ValueError):
        return None


def check_n_cells(value, name="n_cells") -> int:
    """``value`` as a number of cells the SPV engine can tessellate and hold in memory.

    Raises
    ------
    InputError
        Fewer than ``MIN_CELLS`` cells, not an integer, or more cells than
        :func:`available_memory` holds at :data:`BYTES_PER_CELL` each (the
        message says how much the tissue would need).
    """
    n = positive_int(value, name, minimum=MIN_CELLS, fix="use a larger tissue")
    free = available_memory()
    need = n * BYTES_PER_CELL
    if free is not None and need > free:
        raise InputError(
            f"{name} {n} would need about {need / 2**30:.3g} GiB of memory "
            f"({BYTES_PER_CELL} bytes per cell) and {free / 2**30:.3g} GiB are available; "
            f"use at most {free // BYTES_PER_CELL} cells here, or a machine with more memory")
    return n


def check_seed(value, name="seed") -> int:
    """``value`` as a seed: an integer in ``0 .. 2**64 - 1`` (not a bool, not a float).

    The bound is that of the noise key of :class:`~tfminfer.spv.State`, an
    unsigned 64-bit integer.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or not 0 <= int(value) < 2**64:
        raise InputError(f"{name} must be an integer in 0 .. 2**64 - 1; got {value!r}")
    return int(value)
