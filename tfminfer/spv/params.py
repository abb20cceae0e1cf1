"""Parameters of the Self-Propelled Voronoi model.

The energy is ``E = sum_i ka (A_i - a0)^2 + kp (P_i - p0)^2`` (no factor 1/2)
and the overdamped dynamics ``dr_i/dt = mu F_i + v0 n_i``,
``dtheta_i/dt = sqrt(2 dr) eta_i``, integrated by Euler-Maruyama with step
``dt``. Simulation units: length sqrt(a0), time 1/(mu ka a0).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from tfminfer.errors import InputError

__all__ = ["Params"]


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
        Integration time step (> 0).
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
        rules = {
            "ka": (0.0, False),
            "kp": (0.0, False),
            "a0": (0.0, True),
            "p0": (0.0, False),
            "v0": (0.0, False),
            "dr": (0.0, False),
            "mu": (0.0, True),
            "dt": (0.0, True),
        }
        for name, (low, strict) in rules.items():
            value = getattr(self, name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise InputError(f"Params.{name} must be a number; got {value!r}") from None
            ok = math.isfinite(value) and (value > low if strict else value >= low)
            if not ok:
                bound = f"> {low:g}" if strict else f">= {low:g}"
                raise InputError(f"Params.{name} must be finite and {bound}; got {value!r}")
            object.__setattr__(self, name, value)

    def to_dict(self) -> dict:
        """The parameters as a plain dict (for metadata and checkpoints)."""
        return asdict(self)
