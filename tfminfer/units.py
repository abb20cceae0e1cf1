"""The two unit systems of tfminfer and the names they give to every quantity.

Units enter once, at the boundary (a reader's ``pixel_size``, a traction file's
unit, the SPV's simulation units), and from then on every network and traction
field carries one of two systems:

- :data:`PHYSICAL`: lengths in µm, tractions in Pa, forces and tensions in nN,
  2-D pressures and stresses in nN/µm (= mN/m), time in s;
- :data:`SIMULATION`: the SPV's units (length ``sqrt(a0)``, time
  ``1/(mu ka a0)``, energy ``ka a0²``).

A :class:`Units` gives each quantity's label (for plots and metadata) and its
column-name suffix (``area_um2``, ``tension_nN``, ``sigma_n_nN_per_um``;
``_sim`` in simulation units, ``_sim2`` for areas), so no other module spells units.
Objects that store a unit keep its short key (``"um"`` or ``"sim"``, the
``length_unit`` of a :class:`~tfminfer.network.CellNetwork`); :func:`units_of`
turns a key into the system.

>>> units_of("um").column("tension")
'tension_nN'
>>> SIMULATION.column("area")
'area_sim2'
"""

from __future__ import annotations

from dataclasses import dataclass

from tfminfer.errors import InputError

__all__ = ["PHYSICAL", "QUANTITIES", "SIMULATION", "Units", "units_of"]

#: Quantities every unit system names.
QUANTITIES = ("length", "area", "curvature", "traction", "force", "tension", "pressure", "stress",
              "time")


@dataclass(frozen=True)
class Units:
    """A unit system: a key and, per quantity, a label and a column suffix.

    Attributes
    ----------
    key : str
        ``"um"`` or ``"sim"``: what a network's or traction field's
        ``length_unit`` holds.
    traction_key : str
        What a traction field's ``traction_unit`` holds (``"Pa"`` or ``"sim"``).
    labels : dict of str -> str
        Human-readable unit of each quantity in :data:`QUANTITIES`.
    suffixes : dict of str -> str
        Column-name suffix of each quantity (ASCII, no spaces).
    dimensions : dict of str -> str
        What the unit of each quantity is, for metadata files (for the
        simulation: in terms of ``a0``, ``ka`` and ``mu``).
    description : str
        One line for metadata files.
    """

    key: str
    traction_key: str
    labels: dict
    suffixes: dict
    dimensions: dict
    description: str

    @property
    def physical(self) -> bool:
        return self.key == PHYSICAL.key

    def label(self, quantity) -> str:
        """Unit of ``quantity`` for axes and metadata, e.g. ``"nN/µm"``."""
        return self.labels[quantity]

    def column(self, name, quantity=None) -> str:
        """Column name ``name`` with the unit suffix of ``quantity`` (default: ``name``)."""
        return f"{name}_{self.suffixes[quantity or name]}"

    def metadata(self) -> dict:
        """The unit of every quantity, as written to ``metadata.json``."""
        return {q: self.dimensions[q] for q in QUANTITIES} | {"system": self.description}

    def relative(self) -> Units:
        """The same lengths, times and areas, with forces in a relative scale.

        Shape alone fixes tensions and pressures only up to one factor
        (:mod:`tfminfer.shape_inference` reports them with mean interior edge tension 1):
        tension columns end in ``_rel``, pressure and stress columns in
        ``_rel_per_um`` (``_rel_per_sim``), and nothing claims nN.
        """
        per = f"rel_per_{self.suffixes['length']}"
        length = self.labels["length"]
        forces = {"traction": ("none", "none", "none (shape only)"),
                  "force": ("rel", "relative", "relative: mean interior edge tension 1"),
                  "tension": ("rel", "relative", "relative: mean interior edge tension 1"),
                  "pressure": (per, f"relative/{length}", f"relative tension per {length}"),
                  "stress": (per, f"relative/{length}", f"relative tension per {length}")}
        return Units(
            key=self.key, traction_key=self.traction_key,
            labels=self.labels | {q: v[1] for q, v in forces.items()},
            suffixes=self.suffixes | {q: v[0] for q, v in forces.items()},
            dimensions=self.dimensions | {q: v[2] for q, v in forces.items()},
            description=(f"lengths in {length}, times in {self.labels['time']}; tensions, "
                         "pressures and stresses relative (shape-only inference: mean edge "
                         "tension 1)"),
        )


PHYSICAL = Units(
    key="um",
    traction_key="Pa",
    labels={"length": "µm", "area": "µm²", "curvature": "1/µm", "traction": "Pa", "force": "nN",
            "tension": "nN", "pressure": "nN/µm", "stress": "nN/µm", "time": "s"},
    suffixes={"length": "um", "area": "um2", "curvature": "per_um", "traction": "Pa",
              "force": "nN", "tension": "nN", "pressure": "nN_per_um", "stress": "nN_per_um",
              "time": "s"},
    dimensions={"length": "µm", "area": "µm²", "curvature": "1/µm", "traction": "Pa",
                "force": "nN", "tension": "nN", "pressure": "nN/µm (= mN/m)",
                "stress": "nN/µm (= mN/m)", "time": "s"},
    description="physical (µm, Pa, nN; 2-D pressure and stress in nN/µm = mN/m; s)",
)

SIMULATION = Units(
    key="sim",
    traction_key="sim",
    labels=dict.fromkeys(QUANTITIES, "sim"),
    suffixes=dict.fromkeys(QUANTITIES, "sim") | {"area": "sim2"},
    dimensions={"length": "sqrt(a0) (simulation units)", "area": "a0", "curvature": "a0^(-1/2)",
                "traction": "ka a0^(1/2) (force per area, simulation units)",
                "force": "ka a0^(3/2)", "tension": "ka a0^(3/2)", "pressure": "ka a0",
                "stress": "ka a0", "time": "1/(mu ka a0)"},
    description="simulation (length sqrt(a0), time 1/(mu ka a0), energy ka a0^2)",
)

_SYSTEMS = {PHYSICAL.key: PHYSICAL, SIMULATION.key: SIMULATION}


def units_of(key) -> Units:
    """The unit system of a ``length_unit`` key (``"um"`` or ``"sim"``), or ``key`` itself."""
    if isinstance(key, Units):
        return key
    if key not in _SYSTEMS:
        raise InputError(f"length_unit must be one of {sorted(_SYSTEMS)} (µm for physical data, "
                         f"simulation units for SPV tissues); got {key!r}")
    return _SYSTEMS[key]
