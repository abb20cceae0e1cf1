"""Units and the shared argument checks."""

import numpy as np
import pytest

from tfminfer import InputError, _checks
from tfminfer.units import PHYSICAL, QUANTITIES, SIMULATION, units_of


def test_every_quantity_has_a_label_and_a_column_suffix():
    for units in (PHYSICAL, SIMULATION):
        assert set(units.labels) == set(QUANTITIES) == set(units.suffixes)
        for q in QUANTITIES:
            assert " " not in units.column(q)  # column names stay one token
    assert PHYSICAL.column("sigma_n", "stress") == "sigma_n_nN_per_um"
    assert PHYSICAL.column("area") == "area_um2" and SIMULATION.column("area") == "area_sim2"
    assert units_of("um") is PHYSICAL and units_of(SIMULATION) is SIMULATION
    assert PHYSICAL.physical and not SIMULATION.physical
    assert PHYSICAL.metadata()["pressure"] == "nN/µm (= mN/m)"
    assert "simulation units" in SIMULATION.metadata()["length"]
    with pytest.raises(InputError, match="length_unit must be one of"):
        units_of("mm")
    rel = PHYSICAL.relative()
    assert rel.column("tension") == "tension_rel" and rel.column("area") == "area_um2"
    assert rel.column("sigma_n", "stress") == "sigma_n_rel_per_um" and rel.physical
    assert SIMULATION.relative().column("pressure") == "pressure_rel_per_sim"
    assert "nN" not in str(rel.metadata())


@pytest.mark.parametrize("value", [0, -1.0, np.inf, np.nan, True, "1", None])
def test_positive_float_refuses_everything_but_a_positive_number(value):
    with pytest.raises(InputError, match=r"pixel_size must be a positive finite number \[µm\]"):
        _checks.positive_float(value, "pixel_size", unit="µm")


def test_checks_return_canonical_values():
    assert _checks.positive_float(np.float32(0.5), "x") == 0.5
    assert _checks.nonnegative_float(0, "x") == 0.0
    assert _checks.positive_int(3.0, "n") == 3
    assert _checks.flag(np.True_, "f") is True
    assert _checks.choice("a", "c", ("a", "b")) == "a"
    assert _checks.finite_pair([1, 2], "o") == (1.0, 2.0)
    for bad, fn in ((2.5, _checks.positive_int), (True, _checks.positive_int),
                    (1, _checks.flag), ("z", lambda v, n: _checks.choice(v, n, ("a",))),
                    ((1, np.nan), _checks.finite_pair), (-1, _checks.nonnegative_float)):
        with pytest.raises(InputError):
            fn(bad, "arg")
