"""Segmentation: recovery of exact synthetic labels from membrane images, invariance to the
intensity scale, stacks, outside detection, imports of other tools' files, input checks."""

import doctest
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile
from scipy import ndimage
from skimage import measure
from skimage.morphology import h_minima
from skimage.segmentation import watershed

from tfminfer import InputError
from tfminfer import segment as seg
from tfminfer.io import read_segmentation
from tfminfer.segment import labels_from_boundaries, relabel, segment
from tfminfer.synthetic import experiment as ex
from tfminfer.synthetic import images

DATA = Path(__file__).parent / "data" / "segment"
# The project's requirement: >= 98 % of cells recovered with IoU > 0.9.
MIN_IOU = 0.9
MIN_RECOVERED = 0.98
# A piece of a true cell smaller than this fraction of the mean cell area (a sliver cut
# by the image border) is not well defined and is not scored.
MIN_PIECE = 0.25


# ----------------------------------------------------------------------------- helpers
def best_match_iou(truth, labels):
    """IoU of every true label with the predicted label it overlaps most, in label order."""
    t = np.asarray(truth, dtype=np.int64).reshape(-1)
    p = np.asarray(labels, dtype=np.int64).reshape(-1)
    n_p = int(p.max()) + 1
    pairs, overlap = np.unique(t * n_p + p, return_counts=True)
    ti, pi = pairs // n_p, pairs % n_p
    ok = (ti > 0) & (pi > 0)
    ti, pi, overlap = ti[ok], pi[ok], overlap[ok]
    order = np.lexsort((-overlap, ti))
    ti, pi, overlap = ti[order], pi[order], overlap[order]
    first = np.r_[True, ti[1:] != ti[:-1]]
    ti, pi, overlap = ti[first], pi[first], overlap[first]
    area_t = np.bincount(t, minlength=int(t.max()) + 1)
    area_p = np.bincount(p, minlength=n_p)
    iou = np.zeros(area_t.size)
    iou[ti] = overlap / (area_t[ti] + area_p[pi] - overlap)
    present = np.flatnonzero(area_t)
    return iou[present[present > 0]]


def recovery(truth, labels, *, diameter_px):
    """IoU per well-defined true cell: 4-connected pieces of the exact labels (a periodic
    image cuts cells at its border) of at least MIN_PIECE of the mean cell area."""
    cells = measure.label(truth, background=0, connectivity=1)
    areas = np.bincount(cells.reshape(-1))
    iou = best_match_iou(cells, labels)
    present = np.flatnonzero(areas)
    present = present[present > 0]
    mean_area = math.pi * diameter_px**2 / 4.0
    return iou[areas[present] >= MIN_PIECE * mean_area]


def recovered(iou):
    return float(np.mean(iou > MIN_IOU))


def noisier(frame_labels, pixel_size, diameter):
    """The same tissue imaged with a quarter of the signal and twice the read noise."""
    return images.membrane_image(
        frame_labels, pixel_size=pixel_size, rng=5, line_width=0.06 * diameter,
        psf_sigma=0.04 * diameter, periodic=True, peak=250.0, read_noise=10.0)


@pytest.fixture(scope="module")
def ci():
    exp = ex.make_experiment(ex.load_case("ci", n_frames=1))
    f = exp.frames[0]
    return {"membrane": f.membrane, "labels": f.labels, "pixel_size": exp.pixel_size,
            "diameter": exp.case.diameter}


@pytest.fixture(scope="module")
def liquid():
    exp = ex.make_experiment(ex.load_case("liquid", relax_steps=2000, n_frames=1))
    f = exp.frames[0]
    return {"membrane": f.membrane, "labels": f.labels, "pixel_size": exp.pixel_size,
            "diameter": exp.case.diameter}


def run(case, image=None, **options):
    image = case["membrane"] if image is None else image
    return segment(image, pixel_size=case["pixel_size"], cell_diameter=case["diameter"],
                   **options)


def score(case, labels):
    return recovery(case["labels"], labels, diameter_px=case["diameter"] / case["pixel_size"])


# ------------------------------------------------------------- recovery of exact labels
@pytest.mark.parametrize("name", ["ci", "liquid"])
@pytest.mark.parametrize("noise", ["experiment", "noisier"])
def test_recovers_cells_of_synthetic_membrane_images(name, noise, request):
    case = request.getfixturevalue(name)
    image = case["membrane"] if noise == "experiment" else noisier(
        case["labels"], case["pixel_size"], case["diameter"])
    labels = run(case, image)
    assert labels.shape == image.shape and labels.dtype == np.uint16
    assert labels.min() >= 1  # confluent: no background, no watershed lines
    iou = score(case, labels)
    n_cells = int(case["labels"].max())
    assert iou.size >= n_cells  # every cell is scored (plus pieces wrapped at the border)
    assert recovered(iou) >= MIN_RECOVERED, (name, noise, recovered(iou), np.sort(iou)[:5])


def test_labels_are_consecutive_connected_and_touch(ci):
    labels = run(ci)
    n = int(labels.max())
    assert np.array_equal(np.unique(labels), np.arange(1, n + 1))
    four = ndimage.generate_binary_structure(2, 1)
    for k, region in enumerate(ndimage.find_objects(labels), start=1):
        _, pieces = ndimage.label(labels[region] == k, structure=four)
        assert pieces == 1
    # Numbered in raster order of their first pixel.
    _, first = np.unique(labels.reshape(-1), return_index=True)
    assert np.all(np.diff(first) > 0)


def test_small_regions_are_merged(ci):
    mean_area = math.pi * ci["diameter"] ** 2 / 4.0
    labels = run(ci, min_area=0.6 * mean_area)
    areas = np.bincount(labels.reshape(-1))[1:] * ci["pixel_size"] ** 2
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    inner = np.setdiff1d(np.arange(1, labels.max() + 1), border)
    assert areas[inner - 1].min() >= 0.6 * mean_area
    assert areas.min() >= 0.25 * 0.6 * mean_area  # border regions: a quarter of min_area
    assert labels.max() < run(ci).max()


# --------------------------------------------------------------- intensity scale, dtype
def test_float_and_8_bit_inputs_match_16_bit(ci):
    image = ci["membrane"]
    reference = run(ci, image)
    # Exact: the same values as float, and a power-of-two scale.
    assert np.array_equal(run(ci, image.astype(np.float64)), reference)
    assert np.array_equal(run(ci, image.astype(np.float32) * 4.0), reference)
    # Any affine scale: the same cells up to float rounding.
    scaled = run(ci, image.astype(np.float64) * 3.7e-3 - 0.2)
    assert scaled.max() == reference.max()
    assert np.mean(scaled == reference) > 0.999
    # 8 bits: quantisation noise moves a few boundary pixels.
    lo, hi = float(image.min()), float(image.max())
    eight = np.round((image - lo) / (hi - lo) * 255).astype(np.uint8)
    labels8 = run(ci, eight)
    assert abs(int(labels8.max()) - int(reference.max())) <= 1
    assert recovered(best_match_iou(reference, labels8)) >= MIN_RECOVERED
    assert recovered(score(ci, labels8)) >= MIN_RECOVERED


def test_stack_is_segmented_frame_by_frame(ci):
    other = noisier(ci["labels"], ci["pixel_size"], ci["diameter"])
    flat = np.full_like(other, 100)
    stack = np.stack([ci["membrane"], other, flat])
    labels = run(ci, stack)
    assert labels.shape == stack.shape and labels.dtype == np.uint16
    assert np.array_equal(labels[0], run(ci, stack[0]))
    assert np.array_equal(labels[1], run(ci, stack[1]))
    assert not labels[2].any()  # a frame without contrast: no cells


def test_line_width_option_agrees_with_estimate(ci):
    d = ci["diameter"]
    # As imaged: a 0.06 d line blurred by a 0.04 d PSF, FWHM about 2.2 px here.
    width = math.hypot(0.06 * d, 2.3548 * 0.04 * d) + ci["pixel_size"]
    labels = run(ci, line_width=width)
    assert recovered(score(ci, labels)) >= MIN_RECOVERED


# ------------------------------------------------------------------ outside the tissue
@pytest.fixture(scope="module")
def colony(ci):
    """The whole cells of the ci tissue (those not cut by the periodic box's edge) with
    40 px (2 diameters) of empty medium around them."""
    d = ci["diameter"]
    labels = ci["labels"]
    cut = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    truth = np.pad(np.where(np.isin(labels, cut), 0, labels), 40)
    image = images.membrane_image(truth, pixel_size=ci["pixel_size"], rng=9,
                                  line_width=0.06 * d, psf_sigma=0.04 * d)
    return dict(ci, labels=truth, membrane=image)


def test_detect_outside_sets_the_medium_to_zero(colony, ci):
    plain = run(colony)
    assert plain.min() >= 1  # without the option the medium is labelled too
    labels = run(colony, detect_outside=True)
    assert np.mean((labels == 0) == (colony["labels"] == 0)) > 0.995
    assert recovered(score(colony, labels)) >= MIN_RECOVERED
    # A confluent tissue has no outside: the option changes nothing.
    assert np.array_equal(run(ci, detect_outside=True), run(ci))


def test_tissue_mask_bounds_the_cells(colony):
    mask = colony["labels"] > 0
    labels = run(colony, tissue_mask=mask)
    assert not labels[~mask].any() and labels[mask].min() >= 1
    assert recovered(score(colony, labels)) >= MIN_RECOVERED
    stack = run(colony, np.stack([colony["membrane"]] * 2), tissue_mask=mask)
    assert np.array_equal(stack[1], labels)


# ---------------------------------------------------------------- kernels vs skimage
def test_seed_minima_are_the_h_minima():
    rng = np.random.default_rng(3)
    image = ndimage.gaussian_filter(rng.normal(size=(80, 90)), 3.0).astype(np.float32)
    inside = np.ones(image.shape, dtype=bool)
    levels, step = seg._quantised(image, inside)
    grid = levels.reshape(image.shape).astype(float)
    h = 200
    seeds = seg._dynamic_minima(levels, inside.reshape(-1).view(np.uint8), *image.shape, h)
    regions, n = ndimage.label(h_minima(grid, h), structure=np.ones((3, 3)))
    hit = regions.reshape(-1)[seeds]
    assert n == seeds.size and np.array_equal(np.sort(hit), np.arange(1, n + 1))


def test_flood_matches_skimage_watershed(ci):
    image = seg._blur(ci["membrane"].astype(np.float32), 1.0)
    inside = np.ones(image.shape, dtype=bool)
    levels, _ = seg._quantised(image, inside)
    markers = np.zeros(image.shape, dtype=np.int32)
    rows, cols = np.nonzero(ndimage.minimum_filter(image, 15) == image)
    markers[rows, cols] = np.arange(1, rows.size + 1)
    ours = seg._flood(levels, markers.reshape(-1), inside.reshape(-1).view(np.uint8),
                      *image.shape).reshape(image.shape)
    theirs = watershed(levels.reshape(image.shape), markers)
    assert np.mean(ours == theirs) > 0.995


# ---------------------------------------------------------------------------- imports
@pytest.fixture(scope="module")
def truth():
    return tifffile.imread(DATA / "truth.tif")


def test_label_tiff_with_sparse_ids(truth):
    s = read_segmentation(DATA / "labels_sparse.tif")
    raw = tifffile.imread(DATA / "labels_sparse.tif")
    assert s.kind == "labels" and s.n_cells == truth.max() and s.labels.dtype == np.uint16
    assert raw.max() > 65535  # ids beyond uint16 are mapped back exactly
    assert np.array_equal(np.r_[0, s.original_ids][s.labels], raw)
    assert np.all(np.diff(s.original_ids) > 0)
    assert np.array_equal(np.asarray(s), s.labels)
    assert np.all(best_match_iou(truth, s.labels) == 1.0)


def test_png_masks(truth):
    s = read_segmentation(DATA / "masks.png")
    assert s.kind == "labels" and np.array_equal(s.labels, truth)
    assert np.array_equal(s.original_ids, 3 * np.arange(1, truth.max() + 1))


def test_cellpose_seg_npy_needs_trust(truth):
    with pytest.raises(InputError) as info:
        read_segmentation(DATA / "cells_seg.npy")
    message = str(info.value)
    for phrase in ("cells_seg.npy", "pickled", "runs code", "trust=True", "--trust-pickle",
                   "TIFF or PNG"):
        assert phrase in message
    s = read_segmentation(DATA / "cells_seg.npy", trust=True)
    assert s.kind == "cellpose" and np.array_equal(s.labels, truth)


def test_cellpose_dict_without_masks(tmp_path):
    path = tmp_path / "x_seg.npy"
    np.save(path, {"outlines": np.zeros((4, 4))}, allow_pickle=True)
    with pytest.raises(InputError, match="'masks'"):
        read_segmentation(path, trust=True)
    with pytest.raises(InputError, match="pickled"):
        read_segmentation(path, kind="labels", trust=True)


def test_plain_npy_and_npz(tmp_path, truth):
    np.save(tmp_path / "labels.npy", truth.astype(np.int32) * 2)
    assert np.array_equal(read_segmentation(tmp_path / "labels.npy").labels, truth)
    np.savez(tmp_path / "two.npz", image=np.ones(3), labels=truth)
    assert np.array_equal(read_segmentation(tmp_path / "two.npz").labels, truth)
    np.savez(tmp_path / "other.npz", a=truth, b=truth)
    with pytest.raises(InputError, match="key="):
        read_segmentation(tmp_path / "other.npz")
    assert np.array_equal(read_segmentation(tmp_path / "other.npz", key="b").labels, truth)
    with pytest.raises(InputError, match="no array 'c'"):
        read_segmentation(tmp_path / "other.npz", key="c")
    with pytest.raises(InputError, match="plain array"):
        read_segmentation(tmp_path / "labels.npy", kind="cellpose")


def test_label_stack_keeps_ids_across_frames(tmp_path, truth):
    stack = np.stack([truth, np.where(truth == 5, 0, truth)]).astype(np.uint16) * 10
    tifffile.imwrite(tmp_path / "stack.tif", stack)
    s = read_segmentation(tmp_path / "stack.tif")
    assert s.labels.shape == stack.shape
    assert np.array_equal(np.r_[0, s.original_ids][s.labels], stack)


def test_skeleton_rgb(truth):
    s = read_segmentation(DATA / "skeleton_rgb.tif")
    assert s.kind == "skeleton" and s.n_cells == truth.max()
    assert recovered(best_match_iou(truth, s.labels)) >= MIN_RECOVERED
    assert np.mean((s.labels == 0) == (truth == 0)) > 0.99  # the medium stays outside


def test_skeleton_labels_touch(truth):
    labels = read_segmentation(DATA / "skeleton_rgb.tif").labels
    inner = ndimage.binary_erosion(truth > 0, iterations=2)
    assert labels[inner].min() >= 1  # no line of 0 left between cells


def test_boundary_mask_with_gaps(truth):
    s = read_segmentation(DATA / "boundaries.png")
    assert s.kind == "boundaries" and s.n_cells == truth.max()
    assert recovered(best_match_iou(truth, s.labels)) >= MIN_RECOVERED
    # Without closing the gaps, cells leak into each other.
    assert read_segmentation(DATA / "boundaries.png", max_gap=0).n_cells < truth.max()


def test_boundary_value_selects_the_lines(tmp_path, truth):
    lines = cv2.imread(str(DATA / "boundaries.png"), cv2.IMREAD_UNCHANGED) > 0
    pytfm_like = np.where(lines, 2, 0).astype(np.uint8)
    pytfm_like[:3] = 1  # another class (the integration outline) that is no boundary
    np.savez(tmp_path / "mask.npz", mask=pytfm_like)
    s = read_segmentation(tmp_path / "mask.npz", boundary_value=2)
    assert s.kind == "boundaries" and s.n_cells == truth.max()
    with pytest.raises(InputError, match="no pixel has boundary_value"):
        read_segmentation(tmp_path / "mask.npz", boundary_value=7)


def test_labels_from_boundaries_outside_rules():
    b = np.zeros((40, 60), dtype=bool)
    b[:, 20] = b[:, 40] = True
    assert labels_from_boundaries(b).max() == 3
    assert labels_from_boundaries(b, border_outside=True).max() == 0
    assert labels_from_boundaries(b, max_area=500).max() == 0
    b[10:30, 45] = True  # a 10 x 20 notch is still one region with the rest of its column
    assert labels_from_boundaries(b).max() == 3
    with pytest.raises(InputError, match="max_gap"):
        labels_from_boundaries(b, max_gap=-1)


def test_relabel():
    new, ids = relabel(np.array([[4.0, 0.0], [4.0, 9.0]]))
    assert new.tolist() == [[1, 0], [1, 2]] and ids.tolist() == [4, 9]
    with pytest.raises(InputError, match="negative"):
        relabel(np.array([[-1, 2]]))
    with pytest.raises(InputError, match="non-integer"):
        relabel(np.array([[0.5, 2.0]]))


# ---------------------------------------------------------------------- error paths
def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_segmentation(tmp_path / "absent.tif")
    with pytest.raises(InputError, match="not a regular file"):
        read_segmentation(tmp_path)
    for name in ("bad.tif", "bad.png", "bad.npy", "bad.npz"):
        (tmp_path / name).write_bytes(b"this is not an image at all")
        with pytest.raises(InputError, match=f"{name}: not a readable"):
            read_segmentation(tmp_path / name)
    good = (DATA / "masks.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(good[: len(good) // 3])
    with pytest.raises(InputError, match="cut.png"):
        read_segmentation(tmp_path / "cut.png")
    (tmp_path / "labels.jpg").write_bytes(b"")
    with pytest.raises(InputError, match="unknown file type"):
        read_segmentation(tmp_path / "labels.jpg")
    with pytest.raises(InputError, match="kind must be one of"):
        read_segmentation(DATA / "masks.png", kind="cellpos")


def test_wrong_dimensionality_and_content(tmp_path, ci):
    tifffile.imwrite(tmp_path / "hyper.tif", np.zeros((2, 2, 8, 8), dtype=np.uint16))
    with pytest.raises(InputError, match=r"expected a 2-D .* got shape \(2, 2, 8, 8\)"):
        read_segmentation(tmp_path / "hyper.tif")
    colour = np.zeros((16, 16, 3), dtype=np.uint8)
    colour[..., 0] = 255
    tifffile.imwrite(tmp_path / "colour.tif", colour, photometric="rgb")
    with pytest.raises(InputError, match="colour image"):
        read_segmentation(tmp_path / "colour.tif")
    tifffile.imwrite(tmp_path / "membrane.tif", ci["membrane"])
    with pytest.raises(InputError, match="intensity image"):
        read_segmentation(tmp_path / "membrane.tif")
    tifffile.imwrite(tmp_path / "float.tif", ci["membrane"] / 7.0)
    with pytest.raises(InputError, match="intensity image"):
        read_segmentation(tmp_path / "float.tif", kind="labels")
    tifffile.imwrite(tmp_path / "foreground.tif", np.ones((10, 10), dtype=np.uint8))
    with pytest.raises(InputError, match="foreground mask"):
        read_segmentation(tmp_path / "foreground.tif")
    for bad in (np.zeros(10), np.zeros((2, 3, 4, 5)), np.zeros((0, 5))):
        with pytest.raises(InputError, match="image must be a non-empty"):
            segment(bad, pixel_size=1.0, cell_diameter=10.0)
    with pytest.raises(InputError, match="RGB"):
        segment(np.zeros((50, 50, 3)), pixel_size=1.0, cell_diameter=10.0)


def test_resolution_and_option_checks(ci):
    image = ci["membrane"]
    with pytest.raises(InputError, match=r"gives 3.* px per cell diameter.*at least 4"):
        segment(image, pixel_size=1.0, cell_diameter=3.0)
    with pytest.raises(InputError, match="pixel_size must be a positive"):
        segment(image, pixel_size=0.0, cell_diameter=3.0)
    with pytest.raises(InputError, match="cell_diameter must be a positive"):
        segment(image, pixel_size=1.0, cell_diameter="big")
    for name in ("line_width", "min_area", "seed_depth"):
        with pytest.raises(InputError, match=f"{name} must be a positive"):
            segment(image, pixel_size=1.0, cell_diameter=20.0, **{name: -1.0})
    with pytest.raises(InputError, match="NaN"):
        segment(np.full((30, 30), np.nan), pixel_size=1.0, cell_diameter=10.0)
    with pytest.raises(InputError, match="real numbers"):
        segment(np.zeros((30, 30), dtype=bool), pixel_size=1.0, cell_diameter=10.0)
    with pytest.raises(InputError, match="tissue_mask must have the frame shape"):
        segment(image, pixel_size=1.0, cell_diameter=20.0, tissue_mask=np.ones((3, 3)))
    with pytest.raises(InputError, match="tissue_mask must be boolean"):
        segment(image, pixel_size=1.0, cell_diameter=20.0,
                tissue_mask=np.full(image.shape, 2))
    with pytest.raises(InputError, match="detect_outside"):
        segment(image, pixel_size=1.0, cell_diameter=20.0, detect_outside="yes")


def test_docstring_examples():
    result = doctest.testmod(seg, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0
