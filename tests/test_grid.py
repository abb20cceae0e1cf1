"""Grid: the element-centre convention, conversions, coverage; against the pixel convention."""

import numpy as np
import pytest

from tfminfer import InputError, raster
from tfminfer.grid import Grid


def test_centres_and_conversions_follow_the_image_convention():
    g = Grid((-1.0, 2.0), 0.5, (3, 4))
    x, y = g.centres()
    np.testing.assert_allclose(x, -1.0 + (np.arange(4) + 0.5) * 0.5)
    np.testing.assert_allclose(y, 2.0 + (np.arange(3) + 0.5) * 0.5)
    rows, cols = np.meshgrid(np.arange(3), np.arange(4), indexing="ij")
    px, py = g.to_physical(rows, cols)
    np.testing.assert_allclose(px[0], x)
    np.testing.assert_allclose(py[:, 0], y)
    # The same as the rasteriser's pixel convention, and an exact round trip.
    rx, ry = raster.pixel_to_physical(rows, cols, pixel_size=0.5, origin=(-1.0, 2.0))
    np.testing.assert_array_equal(px, rx)
    np.testing.assert_array_equal(py, ry)
    back = g.to_index(px, py)
    np.testing.assert_allclose(back[0], rows, atol=1e-12)
    np.testing.assert_allclose(back[1], cols, atol=1e-12)
    # A point on an element's lower-left corner belongs to that element (half-open).
    assert g.element_of([[-1.0 + 0.5 * 2, 2.0 + 0.5]]).tolist() == [[1, 2]]


def test_from_centres_recovers_the_grid():
    g = Grid((3.0, -2.0), 0.25, (5, 7))
    again = Grid.from_centres(*g.centres(), 0.25)
    assert again == g
    assert g.extent == (3.0, 3.0 + 7 * 0.25, -2.0, -2.0 + 5 * 0.25)
    assert g.element_area == 0.0625 and g.n_elements == 35
    coarse = g.coarsened(2)
    assert coarse.shape == (2, 3) and coarse.spacing == 0.5 and coarse.origin == g.origin


def test_coverage_of_a_periodic_box_that_is_not_a_whole_number_of_elements():
    g = Grid((0.0, 0.0), 1.0, (3, 3), period=(2.5, 3.0))
    cov = g.coverage()
    np.testing.assert_allclose(cov[:, :2], 1.0)
    np.testing.assert_allclose(cov[:, 2], 0.5)
    # The covered area is the box.
    assert cov.sum() * g.element_area == pytest.approx(2.5 * 3.0)


@pytest.mark.parametrize("kwargs, match", [
    ({"spacing": 0.0}, "grid spacing must be a positive"),
    ({"spacing": True}, "grid spacing must be a positive"),
    ({"origin": (0.0, np.nan)}, "grid origin must be two finite"),
    ({"shape": (2, -1)}, "grid shape must be"),
    ({"shape": (2.5, 3)}, "grid shape must be"),
    ({"shape": 3}, "grid shape must be two integers"),
    ({"period": (-1.0, 2.0)}, "grid period must be two positive"),
    ({"period": "ab"}, "grid period must be two finite"),
])
def test_bad_grids_are_refused(kwargs, match):
    args = {"origin": (0.0, 0.0), "spacing": 1.0, "shape": (2, 2)} | kwargs
    with pytest.raises(InputError, match=match):
        Grid(**args)


def test_bad_centres_and_factors_are_refused():
    with pytest.raises(InputError, match="non-empty 1-D"):
        Grid.from_centres([], [], 1.0)
    with pytest.raises(InputError, match="factor must be a positive integer"):
        Grid((0.0, 0.0), 1.0, (4, 4)).coarsened(0)
