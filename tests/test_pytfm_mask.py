"""pyTFM masks (1 = traction-area outline, 2 = cell borders) read as labels and an area.

The masks are drawn here from known cells: a round colony of four quadrant cells whose
borders (its outline and the two lines between the quadrants) are 4 px wide, inside a
3 px wide ring that outlines the traction area. Reading must give back the cells exactly
off the borders, and on them the nearest cell, which is the true one except near the five
junctions (where two cells are equally near); the area is the ring's disk exactly.
"""

import cv2
import numpy as np
import pytest
import tifffile
from scipy import ndimage

from tfminfer.errors import InputError
from tfminfer.extract import extract_network
from tfminfer.io import read_segmentation
from tfminfer.network import cell_areas

SHAPE = (90, 100)
CENTRE = (50.3, 44.6)  # (x, y) [px]
R_COLONY, R_AREA = 28.0, 38.0
WIDTH = 4  # border lines [px]


def geometry(centre=CENTRE):
    yy, xx = np.mgrid[0:SHAPE[0], 0:SHAPE[1]] + 0.5  # pixel centres
    dx, dy = xx - centre[0], yy - centre[1]
    return dx, dy, np.hypot(dx, dy)


def colony_mask(centre=CENTRE, *, outline=1, border=2):
    """The mask, the true cells (1..4, 0 outside the colony) and the true area; the
    colony centred at ``centre``, the area at ``CENTRE``."""
    dx, dy, d = geometry(centre)
    colony = d < R_COLONY
    truth = np.where(colony, 1 + (dx > 0) + 2 * (dy > 0), 0)
    lines = colony & ((d >= R_COLONY - WIDTH) | (np.abs(dx) < WIDTH / 2)
                      | (np.abs(dy) < WIDTH / 2))
    mask = np.zeros(SHAPE, dtype=np.uint8)
    ring = geometry()[2]
    mask[(ring >= R_AREA - 3) & (ring < R_AREA)] = outline
    mask[lines] = border
    return mask, truth, ring < R_AREA


def near_junctions(centre=CENTRE):
    """Pixels within two line widths of a junction (the centre and four rim points)."""
    dx, dy, _ = geometry(centre)
    points = [(0, 0), (R_COLONY, 0), (-R_COLONY, 0), (0, R_COLONY), (0, -R_COLONY)]
    return np.any([np.hypot(dx - px, dy - py) < 2 * WIDTH for px, py in points], axis=0)


def write(path, mask):
    if path.suffix == ".npz":
        np.savez(path, mask=mask)
    elif path.suffix == ".npy":
        np.save(path, mask)
    elif path.suffix == ".tif":
        tifffile.imwrite(path, mask)
    else:
        cv2.imwrite(str(path), mask)
    return path


def same_cells(labels, truth, where):
    """Whether ``labels`` equal ``truth`` on ``where`` up to a one-to-one renumbering."""
    pairs = np.unique(np.stack([labels[where], truth[where]]), axis=1)
    return (np.unique(pairs[0]).size == np.unique(pairs[1]).size == pairs.shape[1]
            and np.array_equal(labels[where] > 0, truth[where] > 0))


@pytest.mark.parametrize("suffix", [".npz", ".npy", ".tif", ".png"])
def test_round_trip(tmp_path, suffix):
    mask, truth, area = colony_mask()
    path = write(tmp_path / f"mask{suffix}", mask)
    seg = read_segmentation(path, kind="pytfm")
    assert seg.kind == "pytfm" and seg.source == str(path)
    assert seg.n_cells == 4 and seg.original_ids.tolist() == [1, 2, 3, 4]
    assert seg.labels.dtype == np.uint16 and seg.labels.shape == SHAPE
    assert seg.area.dtype == bool and np.array_equal(seg.area, area)
    # The colony is the borders with their holes: its outline line belongs to its cells.
    assert np.array_equal(seg.labels > 0, truth > 0)
    assert same_cells(seg.labels, truth, mask != 2)
    assert same_cells(seg.labels, truth, ~near_junctions())


def test_numbering_is_raster_order(tmp_path):
    mask, truth, _ = colony_mask()
    seg = read_segmentation(write(tmp_path / "m.npz", mask), kind="pytfm")
    # Top-left, top-right, bottom-left, bottom-right: the order the cells' first pixels
    # are met scanning rows.
    assert np.array_equal(seg.labels[mask == 0], truth[mask == 0])


def test_auto_reads_a_pytfm_mask_but_not_a_three_value_label_image(tmp_path):
    mask, _, _ = colony_mask()
    path = write(tmp_path / "m.npz", mask)
    auto = read_segmentation(path)
    assert auto.kind == "pytfm"
    assert np.array_equal(auto.labels, read_segmentation(path, kind="pytfm").labels)
    two_cells = np.zeros((20, 30), dtype=np.uint8)
    two_cells[5:15, 5:15], two_cells[5:15, 15:25] = 1, 2
    assert read_segmentation(write(tmp_path / "two.npy", two_cells)).kind == "labels"
    # Cell 1 around cell 2, but a filled region, not a line: labels too.
    ring = np.zeros((30, 30), dtype=np.uint8)
    ring[3:27, 3:27] = 1
    ring[10:20, 10:20] = 0
    ring[12:18, 12:18] = 2
    assert read_segmentation(write(tmp_path / "ring.npy", ring)).kind == "labels"


def test_other_values(tmp_path):
    mask, truth, area = colony_mask(outline=5, border=9)
    path = write(tmp_path / "m.npy", mask)
    seg = read_segmentation(path, kind="pytfm", outline_value=5, boundary_value=9)
    assert np.array_equal(seg.area, area) and same_cells(seg.labels, truth, mask == 0)
    auto = read_segmentation(path, outline_value=5, boundary_value=9)
    assert auto.kind == "pytfm" and np.array_equal(auto.labels, seg.labels)


def test_borders_drawn_over_the_outline_close_it(tmp_path):
    """A colony reaching the outline: its borders, drawn last, cut the ring, and the
    outline and the borders together enclose the area."""
    centre = (CENTRE[0] + 12.0, CENTRE[1])  # the colony's right rim crosses the ring
    mask, truth, _ = colony_mask(centre)
    mask[(truth > 0) & (mask == 1)] = 0  # the ring stops at the colony
    _, _, d = geometry()
    assert (truth[d >= R_AREA] > 0).any()  # the colony reaches beyond the ring ...
    assert not (ndimage.binary_fill_holes(mask == 1) & (mask == 0)).any()  # ... opens it
    seg = read_segmentation(write(tmp_path / "m.npz", mask), kind="pytfm")
    assert np.array_equal(seg.area, (d < R_AREA) | (truth > 0))
    assert seg.n_cells == 4 and same_cells(seg.labels, truth, mask == 0)


def test_specks_in_the_lines_are_not_cells(tmp_path):
    mask, truth, _ = colony_mask()
    rows, cols = np.nonzero((mask == 2) & ~near_junctions())
    interior = [k for k in range(rows.size)
                if (mask[rows[k] - 1:rows[k] + 2, cols[k] - 1:cols[k] + 2] == 2).all()]
    k = interior[len(interior) // 2]
    mask[rows[k], cols[k]] = 0  # a one-pixel hole in a line (hand-drawn lines have some)
    seg = read_segmentation(write(tmp_path / "m.npz", mask), kind="pytfm")
    assert seg.n_cells == 4 and seg.labels[rows[k], cols[k]] > 0


def test_cells_through_extraction_keep_their_areas(tmp_path):
    """The cells on the colony's round outline keep their pixel areas in the network (the
    outline is followed within 1 px: tests/test_colony_outline.py)."""
    mask, _, _ = colony_mask()
    seg = read_segmentation(write(tmp_path / "m.npz", mask), kind="pytfm")
    net, report = extract_network(seg.labels, pixel_size=0.2)
    assert net.n_cells == 4 and net.medium_edges.any()
    # 1 px per rim crack and 0.5 px per straight-edge crack bound about 6 % for these
    # cells of ~615 px (~44 rim and ~56 inner cracks); allow 5 %.
    assert np.allclose(cell_areas(net), report.pixel_areas * 0.2**2, rtol=0.05)


def error(tmp_path, mask, match, **options):
    path = write(tmp_path / "bad.npz", mask)
    with pytest.raises(InputError, match=match) as info:
        read_segmentation(path, **{"kind": "pytfm", **options})
    assert "bad.npz" in str(info.value)


def test_errors(tmp_path):
    mask, _, _ = colony_mask()
    error(tmp_path, np.where(mask == 1, 0, mask), "no pixel has the outline value 1")
    error(tmp_path, np.where(mask == 2, 0, mask), "no pixel has the cell border value 2")
    _, dy, _ = geometry()
    gap = mask.copy()
    gap[(gap == 1) & (np.abs(dy) < 2) & (geometry()[0] > 0)] = 0  # cut the ring open
    error(tmp_path, gap, "encloses no area")
    stray = mask.copy()
    stray[2:4, 2:20] = 2
    error(tmp_path, stray, "36 cell border pixels .* outside the traction area")
    dx, _, d = geometry()
    open_lines = np.where((d >= R_AREA - 3) & (d < R_AREA), 1, 0).astype(np.uint8)
    open_lines[(np.abs(dx) < 2) & (d < R_COLONY)] = 2  # one line, enclosing nothing
    error(tmp_path, open_lines, "enclose no cell")
    extra = mask.copy()
    extra[40, 50] = 7
    error(tmp_path, extra, r"also holds \[7\]")
    path = write(tmp_path / "m.npz", mask)
    with pytest.raises(InputError, match="distinct nonzero values .* outline_value=2"):
        read_segmentation(path, kind="pytfm", outline_value=2)
    with pytest.raises(InputError, match="boundary_value .* one integer"):
        read_segmentation(path, kind="pytfm", boundary_value=[2, 3])
    stack = tmp_path / "stack.tif"
    tifffile.imwrite(stack, np.stack([mask, mask]))
    with pytest.raises(InputError, match="stack.tif: a pyTFM mask is one"):
        read_segmentation(stack, kind="pytfm")
    with pytest.raises(InputError, match="outline_value .* kind='labels'"):
        read_segmentation(path, kind="labels", outline_value=1)
