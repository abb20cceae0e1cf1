"""Fixtures shared by the image tests: one relaxed SPV tissue."""

import pytest

from tfminfer import spv


@pytest.fixture(scope="module")
def spv_state():
    """400 relaxed SPV cells in a 20 x 20 periodic box (unit mean area)."""
    return spv.run(spv.init(400, spv.Params(), rng=1), spv.Params(v0=0), 300)


@pytest.fixture(scope="module")
def spv_tissue(spv_state):
    return spv.to_network(spv_state)
