"""tfminfer.io writers and the stack reader: calibration, byte-stable files, hashes, errors.

The traction readers and writers are tested in test_traction.py, segmentation imports
in test_segment.py and the Surface Evolver reader in test_evolver.py.
"""

import hashlib
import json

import numpy as np
import pytest
import tifffile

from tfminfer import InputError
from tfminfer.io import (
    file_sha256,
    read_stack,
    write_calibrated_tiff,
    write_csv,
    write_label_tiff,
    write_map_tiff,
    write_metadata,
)


def test_map_tiff_is_calibrated_and_byte_stable(tmp_path):
    stack = np.random.default_rng(0).random((2, 4, 5))
    quantity = "pressure [nN/µm]"
    a = write_map_tiff(tmp_path / "a.tif", stack, pixel_size=0.5, unit="um", quantity=quantity)
    b = write_map_tiff(tmp_path / "b.tif", stack, pixel_size=0.5, unit="um", quantity=quantity)
    assert a.read_bytes() == b.read_bytes()
    with tifffile.TiffFile(a) as tif:
        data = tif.asarray()
        res = tif.pages[0].tags["XResolution"].value
        assert tif.imagej_metadata["unit"] == "micron"
        # The quantity and its unit (non-ASCII included) survive in ImageJ's Info.
        assert tif.imagej_metadata["Info"] == f"tfminfer per-cell map: {quantity}"
    assert data.dtype == np.float32 and data.shape == (2, 4, 5)
    assert res[0] / res[1] == pytest.approx(2.0)


def test_metadata_records_inputs(tmp_path):
    src = tmp_path / "in.txt"
    src.write_text("hello")
    path = write_metadata(tmp_path / "m.json", parameters={"a": 1}, units={"l": "um"},
                          inputs=[src])
    meta = json.loads(path.read_text())
    assert meta["inputs"][str(src)] == file_sha256(src)
    assert meta["parameters"] == {"a": 1} and "tfminfer_version" in meta


def test_calibrated_tiff_units_and_resolution(tmp_path):
    data = np.arange(12, dtype=np.float32).reshape(3, 4)
    path = write_calibrated_tiff(tmp_path / "sim.tif", data, pixel_size=0.25, unit="sim",
                                 metadata={"axes": "YX", "Info": "test"})
    with tifffile.TiffFile(path) as tif:
        np.testing.assert_array_equal(tif.asarray(), data)
        assert tif.imagej_metadata["unit"] == "sim"
        assert tif.imagej_metadata["Info"] == "test"
        res = tif.pages[0].tags["XResolution"].value
    assert res[0] / res[1] == pytest.approx(4.0)


def test_label_tiff_dtype_follows_the_number_of_labels(tmp_path):
    few = write_label_tiff(tmp_path / "few.tif", [[0, 1], [2, 3]], pixel_size=1.0, unit="um")
    many = write_label_tiff(tmp_path / "many.tif", [[0, 70_000], [1, 2]], pixel_size=1.0, unit="um")
    assert tifffile.imread(few).dtype == np.uint16
    assert tifffile.imread(many).dtype == np.uint32
    assert tifffile.imread(many).tolist() == [[0, 70_000], [1, 2]]


def test_write_csv_keeps_full_precision(tmp_path):
    pd = pytest.importorskip("pandas")
    table = pd.DataFrame({"x_um": [0.1 + 0.2]})
    back = pd.read_csv(write_csv(tmp_path / "t.csv", table))
    assert back["x_um"][0] == 0.1 + 0.2


def test_a_table_written_piece_by_piece_is_the_table_concatenated(tmp_path):
    pd = pytest.importorskip("pandas")
    rng = np.random.default_rng(4)
    # Pieces as a movie's frames give them: same columns (here in another order in the
    # second piece), ints, floats with NaN, booleans.
    pieces = [pd.DataFrame({"frame": np.full(n, k), "x_um": rng.normal(size=n),
                            "flag": rng.random(n) < 0.5}) for k, n in enumerate((3, 0, 5))]
    pieces[1].loc[0] = [1, np.nan, False]
    pieces[2] = pieces[2][["x_um", "flag", "frame"]]
    whole = write_csv(tmp_path / "whole.csv", pd.concat(pieces))
    streamed = write_csv(tmp_path / "streamed.csv", iter(pieces))
    assert streamed.read_bytes() == whole.read_bytes()
    with pytest.raises(ValueError, match="columns"):
        write_csv(tmp_path / "bad.csv", iter([pieces[0], pieces[0].drop(columns="flag")]))
    assert not (tmp_path / "bad.csv").exists()


def test_folder_hash_covers_every_file_in_name_order(tmp_path):
    (tmp_path / "b.txt").write_bytes(b"2")
    (tmp_path / "a.txt").write_bytes(b"1")
    assert file_sha256(tmp_path) == hashlib.sha256(b"12").hexdigest()


def test_read_stack_frames_and_errors(tmp_path):
    tifffile.imwrite(tmp_path / "one.tif", np.ones((3, 4), np.uint16))
    assert read_stack(tmp_path / "one.tif", what="labels").shape == (1, 3, 4)
    tifffile.imwrite(tmp_path / "hyper.tif", np.zeros((2, 2, 3, 4), np.uint16))
    with pytest.raises(InputError, match="expected a 2-D image or a .T, Y, X. stack for labels"):
        read_stack(tmp_path / "hyper.tif", what="labels")
    with pytest.raises(InputError, match="no such file .boundary images."):
        read_stack(tmp_path / "absent.tif", what="boundary images")
    (tmp_path / "bad.tif").write_bytes(b"not a tiff")
    with pytest.raises(InputError, match="not a readable TIFF"):
        read_stack(tmp_path / "bad.tif", what="labels")


def test_image_pixel_size_is_used_only_where_the_coordinates_are_pixels(tmp_path):
    from tfminfer.io import read_traction

    pixels = tmp_path / "px.txt"
    pixels.write_text("x y tx ty\n" + "\n".join(
        f"{x} {y} 1.0 0.0" for y in (4, 12) for x in (4, 12)))
    microns = tmp_path / "um.csv"
    microns.write_text("x_um,y_um,tx_Pa,ty_Pa\n" + "\n".join(
        f"{x},{y},1.0,0.0" for y in (4, 12) for x in (4, 12)))
    # Unknown coordinate unit: read as pixels of the image.
    f = read_traction(pixels, image_pixel_size=0.5)
    assert f.element_size == 4.0 and f.metadata["pixel_size_um"] == 0.5
    # An explicit pixel_size wins; physical coordinates ignore the image's pixel size.
    assert read_traction(pixels, pixel_size=0.25, image_pixel_size=0.5).element_size == 2.0
    g = read_traction(microns, image_pixel_size=0.5)
    assert g.element_size == 8.0 and g.metadata["pixel_size_um"] is None
