"""r_squared against hand-computed cases."""

import numpy as np
import pytest

from tfminfer import InputError
from tfminfer.metrics import r_squared


def test_r_squared_is_agreement_about_y_equals_x():
    truth = np.array([1.0, 2.0, 3.0, 4.0])
    assert r_squared(truth, truth) == 1.0
    assert r_squared(np.full(4, truth.mean()), truth) == 0.0
    # Perfectly correlated but twice too large: SS_res = 30, SS_tot = 5.
    assert r_squared(2 * truth, truth) == pytest.approx(1 - 30 / 5)
    # Non-finite pairs are left out.
    assert r_squared([1.0, np.nan, 3.0, 4.0], [1.0, 2.0, 3.0, 4.0]) == 1.0


def test_r_squared_is_nan_when_undefined_and_refuses_unpaired_input():
    assert np.isnan(r_squared([1.0], [1.0]))
    assert np.isnan(r_squared([1.0, 2.0], [3.0, 3.0]))
    with pytest.raises(InputError, match="pair up"):
        r_squared([1.0, 2.0], [1.0, 2.0, 3.0])
