"""Lazy image stacks (tfminfer.io.stacks): sources, calibration, refusals, laziness, pickling.

Every stack is written here with tifffile or cv2 from known pixels, so a frame read back is
compared exactly (integer pixels: no tolerance) and a calibration against the value written
(relative 1e-12: only the unit conversion's rounding).
"""

from __future__ import annotations

import multiprocessing
import operator
import pickle
import struct
import sys
import tracemalloc
import types
import zlib
from concurrent.futures import ProcessPoolExecutor
from datetime import timedelta

import cv2
import numpy as np
import pytest
import tifffile

from tfminfer.errors import InputError
from tfminfer.io import _source
from tfminfer.io.images import read_stack
from tfminfer.io.stacks import MICROSCOPE_EXTRA, ImageStack, open_stack, resolve_calibration
from tfminfer.io.tiff import write_calibrated_tiff

MIB = 2**20


def movie(n, ny=6, nx=7, dtype=np.uint16, seed=0):
    """(n, ny, nx) frames, each different (frame k's values start at 1000 k)."""
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 1000, size=(n, ny, nx))
    return (base + 1000 * np.arange(n)[:, None, None]).astype(dtype)


def peak_bytes(fn):
    """Peak traced allocation [bytes] while ``fn()`` runs, and its result or InputError."""
    tracemalloc.start()
    try:
        try:
            out = fn()
        except InputError as exc:
            out = exc
        return tracemalloc.get_traced_memory()[1], out
    finally:
        tracemalloc.stop()


def assert_frames(stack, truth):
    assert stack.shape == truth.shape
    assert len(stack) == len(truth)
    assert stack.dtype == truth.dtype
    for k, frame in enumerate(stack):
        np.testing.assert_array_equal(frame, truth[k])


# ---------------------------------------------------------------------------- one TIFF


def test_plain_tiff_stack_and_single_image(tmp_path):
    truth = movie(5)
    tifffile.imwrite(tmp_path / "m.tif", truth, photometric="minisblack")
    stack = open_stack(tmp_path / "m.tif", what="boundary images")
    assert isinstance(stack, ImageStack) and stack.source == "tiff" and stack.memory_mapped
    assert_frames(stack, truth)
    assert (stack.pixel_size, stack.interval) == (None, None)
    np.testing.assert_array_equal(stack[-1], truth[4])
    tifffile.imwrite(tmp_path / "one.tif", truth[2])
    np.testing.assert_array_equal(read_stack(tmp_path / "one.tif", what="labels"), truth[2:3])


def test_compressed_big_endian_and_float_stacks_read_exactly(tmp_path):
    truth = movie(4)
    tifffile.imwrite(tmp_path / "z.tif", truth, compression="zlib", photometric="minisblack")
    z = open_stack(tmp_path / "z.tif", what="images")
    assert not z.memory_mapped
    assert_frames(z, truth)
    tifffile.imwrite(tmp_path / "be.tif", truth.astype(">u2"), byteorder=">",
                     photometric="minisblack")
    be = open_stack(tmp_path / "be.tif", what="images")
    assert be.memory_mapped and be[1].dtype == np.dtype("=u2")
    assert_frames(be, truth)
    floats = truth.astype(np.float32) / 7
    tifffile.imwrite(tmp_path / "f.tif", floats, photometric="minisblack")
    assert_frames(open_stack(tmp_path / "f.tif", what="images"), floats)


def test_ome_tiff_calibration_in_other_units(tmp_path):
    truth = movie(5)
    tifffile.imwrite(tmp_path / "m.ome.tif", truth, ome=True, metadata={
        "axes": "TYX", "PhysicalSizeX": 650.0, "PhysicalSizeXUnit": "nm",
        "PhysicalSizeY": 650.0, "PhysicalSizeYUnit": "nm",
        "TimeIncrement": 1.5, "TimeIncrementUnit": "min"})
    stack = open_stack(tmp_path / "m.ome.tif", what="boundary images")
    assert stack.source == "ome-tiff" and stack.memory_mapped
    assert_frames(stack, truth)
    assert stack.pixel_size == pytest.approx(0.65, rel=1e-12)
    assert stack.interval == pytest.approx(90.0, rel=1e-12)
    assert stack.pixel_size_source == "OME-XML PhysicalSizeX"
    assert stack.interval_source == "OME-XML TimeIncrement"


def test_ome_interval_from_plane_delta_t(tmp_path):
    times_ms = [0.0, 30_000.0, 60_000.0, 90_500.0]  # one late frame: the median step is used
    tifffile.imwrite(tmp_path / "d.ome.tif", movie(4), ome=True, metadata={
        "axes": "TYX", "PhysicalSizeX": 0.5, "PhysicalSizeY": 0.5,
        "Plane": {"DeltaT": times_ms, "DeltaTUnit": ["ms"] * 4}})
    stack = open_stack(tmp_path / "d.ome.tif", what="images")
    assert stack.pixel_size == 0.5
    assert stack.interval == pytest.approx(30.0, rel=1e-12)
    assert stack.interval_source == "OME-XML Plane DeltaT (median of steps 30 to 30.5 s)"


def test_ome_non_square_pixels_are_refused(tmp_path):
    tifffile.imwrite(tmp_path / "r.ome.tif", movie(2), ome=True, metadata={
        "axes": "TYX", "PhysicalSizeX": 0.5, "PhysicalSizeY": 0.6})
    with pytest.raises(InputError, match=r"r\.ome\.tif: OME-XML PhysicalSizeX/Y states pixels "
                                         r"0\.5 µm wide and 0\.6 µm high"):
        open_stack(tmp_path / "r.ome.tif", what="images")


def test_ome_positions_need_a_series(tmp_path):
    first, second = movie(3, 6, 7, np.uint8), movie(2, 8, 9, np.uint8, seed=1)
    with tifffile.TiffWriter(tmp_path / "two.ome.tif", ome=True) as w:
        w.write(first, metadata={"axes": "TYX", "PhysicalSizeX": 1.0, "PhysicalSizeY": 1.0})
        w.write(second, metadata={"axes": "TYX", "PhysicalSizeX": 2.0, "PhysicalSizeY": 2.0,
                                  "TimeIncrement": 5.0})
    with pytest.raises(InputError, match=r"holds 2 image series \(positions\) for images; pass "
                                         r"series=0 to 1"):
        open_stack(tmp_path / "two.ome.tif", what="images")
    stack = open_stack(tmp_path / "two.ome.tif", what="images", series=1)
    assert_frames(stack, second)
    assert (stack.pixel_size, stack.interval) == (2.0, 5.0)
    assert_frames(open_stack(tmp_path / "two.ome.tif", what="images", series=0), first)
    with pytest.raises(InputError, match="series 2 is not in the file, which holds 2"):
        open_stack(tmp_path / "two.ome.tif", what="images", series=2)


def test_imagej_hyperstack_channel_and_calibration(tmp_path):
    truth = movie(6).reshape(3, 1, 2, 6, 7)  # T, Z, C
    tifffile.imwrite(tmp_path / "h.tif", truth, imagej=True, resolution=(1 / 650, 1 / 650),
                     metadata={"axes": "TZCYX", "unit": "nm", "finterval": 2.0, "tunit": "min"})
    with pytest.raises(InputError, match=r"expected a 2-D image or a \(T, Y, X\) stack for "
                                         r"images; got shape \(3, 2, 6, 7\) \(axes 'TCYX'\); "
                                         "pass channel= to choose one channel"):
        open_stack(tmp_path / "h.tif", what="images")
    stack = open_stack(tmp_path / "h.tif", what="images", channel=1)
    assert stack.source == "imagej"
    assert_frames(stack, truth[:, 0, 1])
    assert stack.pixel_size == pytest.approx(0.65, rel=1e-12)
    assert stack.interval == pytest.approx(120.0, rel=1e-12)
    assert (stack.pixel_size_source, stack.interval_source) == ("ImageJ unit and resolution",
                                                               "ImageJ finterval")
    with pytest.raises(InputError, match="channel 2 is not in the file, which has 2"):
        open_stack(tmp_path / "h.tif", what="images", channel=2)


def test_imagej_grey_channels_are_frames_composite_channels_are_not(tmp_path):
    """tifffile writes a 3-D ImageJ stack without axes as grey "channels" (as this project's
    label and map files were before they said TYX); Fiji keeps real channels composite."""
    truth = movie(5)
    write_calibrated_tiff(tmp_path / "grey.tif", truth, pixel_size=0.25, unit="um")
    stack = open_stack(tmp_path / "grey.tif", what="labels")
    assert stack.frame_axis == "C" and stack.pixel_size == 0.25
    assert_frames(stack, truth)
    tifffile.imwrite(tmp_path / "two.tif", truth[:2], imagej=True,
                     metadata={"axes": "CYX", "mode": "composite"})
    with pytest.raises(InputError, match=r"got shape \(2, 6, 7\) \(axes 'CYX'\); pass "
                                         "channel= to choose one channel"):
        open_stack(tmp_path / "two.tif", what="images")
    assert_frames(open_stack(tmp_path / "two.tif", what="images", channel=1), truth[1:2])


def test_imagej_z_slices_are_frames_but_not_beside_time(tmp_path):
    truth = movie(4)
    tifffile.imwrite(tmp_path / "z.tif", truth, imagej=True, metadata={"axes": "ZYX"})
    stack = open_stack(tmp_path / "z.tif", what="images")
    assert stack.frame_axis == "Z"
    assert_frames(stack, truth)
    tifffile.imwrite(tmp_path / "tz.tif", movie(6).reshape(3, 2, 6, 7), imagej=True,
                     metadata={"axes": "TZYX"})
    with pytest.raises(InputError, match=r"got shape \(3, 2, 6, 7\) \(axes 'TZYX'\); give one "
                                         "plane per time point"):
        open_stack(tmp_path / "tz.tif", what="images")


def test_plain_tiff_resolution_in_centimetres_and_inches(tmp_path):
    tifffile.imwrite(tmp_path / "cm.tif", movie(2), photometric="minisblack",
                     resolution=(1e4 / 0.325, 1e4 / 0.325), resolutionunit="CENTIMETER")
    stack = open_stack(tmp_path / "cm.tif", what="images")
    assert stack.pixel_size == pytest.approx(0.325, rel=1e-12)
    assert stack.pixel_size_source == "TIFF resolution (pixels per cm)"
    # 72 dpi is every writer's default, not a specimen's scale
    tifffile.imwrite(tmp_path / "in.tif", movie(2), photometric="minisblack",
                     resolution=(72, 72), resolutionunit="INCH")
    assert open_stack(tmp_path / "in.tif", what="images").pixel_size is None


def test_tiff_frames_that_are_not_2d_grey_are_refused(tmp_path):
    tifffile.imwrite(tmp_path / "rgb.tif", np.zeros((6, 7, 3), np.uint8), photometric="rgb")
    with pytest.raises(InputError, match=r"rgb\.tif: frame 0 \(page 0\) has shape \(6, 7, 3\) "
                                         r"\(axes 'YXS'\), not a 2-D grey image \(images\)"):
        open_stack(tmp_path / "rgb.tif", what="images")
    tifffile.imwrite(tmp_path / "rgbt.tif", np.zeros((2, 6, 7, 3), np.uint8), photometric="rgb")
    with pytest.raises(InputError, match="convert the frames to grey"):
        open_stack(tmp_path / "rgbt.tif", what="images")


def test_tiff_pages_that_differ_in_shape_are_refused(tmp_path):
    p = tmp_path / "mixed.tif"
    frames = [np.zeros((6, 7), np.uint16), np.zeros((6, 7), np.uint16),
              np.zeros((5, 7), np.uint16)]
    for k, frame in enumerate(frames):
        tifffile.imwrite(p, frame, append=k > 0)
    with pytest.raises(InputError, match=r"mixed\.tif: frame 2 \(page 2\) is \(5, 7\) uint16, "
                                         r"but frame 0 is \(6, 7\) uint16 \(labels\)"):
        open_stack(p, what="labels")


def test_tiff_written_one_page_at_a_time(tmp_path):
    """Each write of tifffile.TiffWriter is its own series; a file written frame by frame
    (here zlib pages, with one uncompressed among them) is the stack of its pages."""
    truth = movie(6)
    with tifffile.TiffWriter(tmp_path / "pages.tif") as w:
        for k, frame in enumerate(truth):
            w.write(frame, compression=None if k == 4 else "zlib", photometric="minisblack",
                    resolution=(1e4 / 0.5, 1e4 / 0.5), resolutionunit="CENTIMETER")
    with tifffile.TiffFile(tmp_path / "pages.tif") as tif:
        assert len(tif.series) == 6
    stack = open_stack(tmp_path / "pages.tif", what="images")
    assert (stack.frame_axis, stack.pixel_size) == ("page", 0.5)
    assert_frames(stack, truth)
    assert_frames(pickle.loads(pickle.dumps(stack)), truth)


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(InputError, match=r"absent\.tif: no such file \(boundary images\)"):
        open_stack(tmp_path / "absent.tif", what="boundary images")
    (tmp_path / "bad.tif").write_bytes(b"not a tiff")
    with pytest.raises(InputError, match=r"bad\.tif: not a readable TIFF \(labels\)"):
        open_stack(tmp_path / "bad.tif", what="labels")
    with pytest.raises(InputError, match="channel must be an index >= 0 or None; got -1"):
        open_stack(tmp_path / "bad.tif", what="labels", channel=-1)


# ----------------------------------------------------------------- huge declared sizes


def tiff_header(width, height):
    """A minimal little-endian float32 TIFF: one uncompressed strip declared, 8 bytes present."""
    entries = [(256, 4, width), (257, 4, height), (258, 3, 32), (259, 3, 1), (262, 3, 1),
               (273, 4, None), (277, 3, 1), (278, 4, height), (279, 4, 8), (339, 3, 3)]
    data_offset = 8 + 2 + 12 * len(entries) + 4
    out = b"II*\x00" + struct.pack("<IH", 8, len(entries))
    for tag, typ, value in entries:
        value = data_offset if value is None else value
        packed = struct.pack("<HH", value, 0) if typ == 3 else struct.pack("<I", value)
        out += struct.pack("<HHI", tag, typ, 1) + packed
    return out + struct.pack("<I", 0) + bytes(8)


def png_header(width, height, *, depth=8, colour=0):
    """A PNG signature and IHDR chunk declaring ``width`` x ``height``, and no pixels."""
    data = struct.pack(">IIBBBBB", width, height, depth, colour, 0, 0, 0)
    crc = struct.pack(">I", zlib.crc32(b"IHDR" + data))
    return b"\x89PNG\r\n\x1a\n" + struct.pack(">I", len(data)) + b"IHDR" + data + crc


def test_huge_declared_page_is_refused_before_allocating(tmp_path):
    """142 bytes declaring a 100 000² float32 page (37.3 GiB), alone and in a folder."""
    (tmp_path / "bomb.tif").write_bytes(tiff_header(100_000, 100_000))
    peak, err = peak_bytes(lambda: open_stack(tmp_path / "bomb.tif", what="images"))
    assert isinstance(err, InputError), err
    assert "bomb.tif: a TIFF page declares shape (100000, 100000) x 4 bytes = 37.3 GiB" in str(err)
    assert peak < 4 * MIB
    folder = tmp_path / "frames"
    folder.mkdir()
    cv2.imwrite(str(folder / "f0.png"), np.zeros((6, 7), np.uint8))
    (folder / "f1.png").write_bytes(png_header(100_000, 100_000, depth=16))
    peak, err = peak_bytes(lambda: open_stack(folder, what="images"))
    assert isinstance(err, InputError), err
    assert "f1.png: the PNG image declares shape (100000, 100000) x 2 bytes" in str(err)
    assert peak < 4 * MIB


def test_truncated_uncompressed_tiff_is_refused_when_opened(tmp_path):
    """A 4 000² float32 page (61 MiB, under the limit) declared, 8 bytes present."""
    (tmp_path / "short.tif").write_bytes(tiff_header(4000, 4000))
    peak, err = peak_bytes(lambda: open_stack(tmp_path / "short.tif", what="images"))
    assert isinstance(err, InputError), err
    assert "short.tif: the file is truncated: its pixels need 64000134 bytes, it holds 142" in (
        str(err))
    assert peak < 4 * MIB


def test_read_stack_keeps_the_total_limit(tmp_path, monkeypatch):
    truth = movie(4, 64, 64)  # 8 KiB a frame, 32 KiB in all
    tifffile.imwrite(tmp_path / "m.tif", truth, photometric="minisblack")
    monkeypatch.setattr(_source, "MAX_FILE_BYTES", 24 * 1024)
    with pytest.raises(InputError, match=r"m\.tif: the TIFF image series declares shape "
                                         r"\(4, 64, 64\) x 2 bytes"):
        read_stack(tmp_path / "m.tif", what="labels")
    assert len(open_stack(tmp_path / "m.tif", what="labels")) == 4  # lazily: no total needed
    monkeypatch.setattr(_source, "MAX_FILE_BYTES", 32 * 1024)
    np.testing.assert_array_equal(read_stack(tmp_path / "m.tif", what="labels"), truth)


# ------------------------------------------------------------------------ laziness


@pytest.mark.parametrize(("compression", "frames_bound"), [(None, 2), ("zlib", 8)])
def test_one_frame_of_fifty_is_read_alone(tmp_path, compression, frames_bound):
    """Opening a 50-frame stack (6.25 MiB) and reading frame 37 allocates a few frames
    (128 KiB each), not the stack. Measured: 1.5 frames memory-mapped (the frame and the
    header parse), 5.8 for zlib pages (tifffile's decoding buffers for one page)."""
    truth = movie(50, 256, 256)
    p = tmp_path / "m.tif"
    tifffile.imwrite(p, truth, compression=compression, photometric="minisblack")
    frame_bytes = truth[0].nbytes

    def open_and_read():
        with open_stack(p, what="images") as stack:
            return stack[37]

    peak, frame = peak_bytes(open_and_read)
    np.testing.assert_array_equal(frame, truth[37])
    assert peak < frames_bound * frame_bytes, peak / frame_bytes


def test_a_damaged_page_spoils_only_its_own_frame(tmp_path):
    """Frame 3's compressed bytes are overwritten: frames 2 and 10 still read, so neither
    read decoded page 3; frame 3 itself is an InputError naming it."""
    truth = movie(50, 32, 32)
    p = tmp_path / "m.tif"
    tifffile.imwrite(p, truth, compression="zlib", photometric="minisblack")
    with tifffile.TiffFile(p) as tif:
        page = tif.pages[3]
        offset, count = page.dataoffsets[0], page.databytecounts[0]
    raw = bytearray(p.read_bytes())
    raw[offset:offset + count] = b"\xff" * count
    p.write_bytes(bytes(raw))
    stack = open_stack(p, what="images")
    np.testing.assert_array_equal(stack[10], truth[10])
    np.testing.assert_array_equal(stack[2], truth[2])
    with pytest.raises(InputError, match=r"m\.tif: frame 3 is not readable"):
        stack[3]


def test_index_outside_the_stack(tmp_path):
    tifffile.imwrite(tmp_path / "m.tif", movie(3), photometric="minisblack")
    stack = open_stack(tmp_path / "m.tif", what="images")
    with pytest.raises(InputError, match=r"frame 3 is not in a stack of 3 frame\(s\); frames "
                                         "are 0 to 2"):
        stack[3]
    with pytest.raises(IndexError):
        stack[-4]
    with pytest.raises(TypeError, match="a frame index must be an integer"):
        stack[0:2]


# ------------------------------------------------------------------------ pickling


@pytest.mark.parametrize("compression", [None, "zlib"])
def test_pickled_stack_reopens_its_file(tmp_path, compression):
    truth = movie(20, 64, 64)
    tifffile.imwrite(tmp_path / "m.tif", truth, compression=compression,
                     photometric="minisblack")
    stack = open_stack(tmp_path / "m.tif", what="images")
    np.testing.assert_array_equal(stack[5], truth[5])  # opens the file handle or map
    raw = pickle.dumps(stack)
    assert len(raw) < truth[0].nbytes / 4  # where the frames are, not pixels or handles
    copy = pickle.loads(raw)
    stack.close()
    assert (copy.shape, copy.dtype, copy.memory_mapped) == (stack.shape, stack.dtype,
                                                            compression is None)
    assert_frames(copy, truth)


def test_a_spawned_worker_reads_its_own_frames(tmp_path):
    """A fresh interpreter (spawn: nothing inherited) receives the stacks and reads frames
    the parent never read, from a memory map and from zlib pages."""
    truth = movie(9, 16, 16)
    tifffile.imwrite(tmp_path / "raw.tif", truth, photometric="minisblack")
    tifffile.imwrite(tmp_path / "zip.tif", truth, compression="zlib", photometric="minisblack")
    stacks = [open_stack(tmp_path / name, what="images") for name in ("raw.tif", "zip.tif")]
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        frames = [pool.submit(operator.getitem, stack, 7) for stack in stacks]
        for frame in frames:
            np.testing.assert_array_equal(frame.result(), truth[7])


def test_pickled_folder_stack(tmp_path):
    truth = movie(3, dtype=np.uint8)
    for k, frame in enumerate(truth):
        cv2.imwrite(str(tmp_path / f"f{k}.png"), frame)
    copy = pickle.loads(pickle.dumps(open_stack(tmp_path, what="images")))
    assert_frames(copy, truth)


# ------------------------------------------------------------------ folders and globs


def test_png_folder_in_natural_order(tmp_path):
    truth = movie(11, dtype=np.uint16)
    for k, frame in enumerate(truth):
        cv2.imwrite(str(tmp_path / f"frame_{k + 1}.png"), frame)  # frame_1 ... frame_11
    (tmp_path / "notes.txt").write_text("ignored")
    (tmp_path / ".frame_0.png").write_bytes(b"a hidden file is not a frame")
    stack = open_stack(tmp_path, what="boundary images")
    assert (stack.source, stack.frame_axis) == ("files", "file")
    assert [f.name for f in stack.files[:3]] == ["frame_1.png", "frame_2.png", "frame_3.png"]
    assert stack.files[-1].name == "frame_11.png"
    assert_frames(stack, truth)
    np.testing.assert_array_equal(read_stack(tmp_path, what="images"), truth)


def test_tiff_glob_takes_the_first_file_calibration(tmp_path):
    truth = movie(3)
    for k, frame in enumerate(truth):
        tifffile.imwrite(tmp_path / f"t{k:02d}.tif", frame, imagej=True,
                         resolution=(1 / 0.4, 1 / 0.4), metadata={"unit": "um"})
    tifffile.imwrite(tmp_path / "other.tif", truth[0])
    stack = open_stack(tmp_path / "t*.tif", what="images")
    assert [f.name for f in stack.files] == ["t00.tif", "t01.tif", "t02.tif"]
    assert_frames(stack, truth)
    assert stack.pixel_size == pytest.approx(0.4, rel=1e-12)


def test_folder_frames_that_differ_are_refused(tmp_path):
    for k in range(3):
        cv2.imwrite(str(tmp_path / f"f{k}.png"), np.zeros((6, 7) if k != 2 else (6, 8), np.uint8))
    with pytest.raises(InputError, match=r"f2\.png: frame 2 is \(6, 8\) uint8, but frame 0 "
                                         r"\(f0\.png\) is \(6, 7\) uint8 \(labels\)"):
        open_stack(tmp_path, what="labels")
    cv2.imwrite(str(tmp_path / "f2.png"), np.zeros((6, 7), np.uint16))
    with pytest.raises(InputError, match=r"frame 2 is \(6, 7\) uint16, but frame 0"):
        open_stack(tmp_path, what="labels")


def test_folder_files_that_are_not_single_grey_frames(tmp_path):
    colour, multi, empty = (tmp_path / name for name in ("colour", "multi", "empty"))
    for folder in (colour, multi, empty):
        folder.mkdir()
    cv2.imwrite(str(colour / "a.png"), np.zeros((6, 7, 3), np.uint8))
    with pytest.raises(InputError, match=r"a\.png: frame 0 is a 8-bit PNG of colour type 2, "
                                         "not an 8- or 16-bit grey image"):
        open_stack(colour, what="images")
    tifffile.imwrite(multi / "a.tif", movie(1))
    tifffile.imwrite(multi / "b.tif", movie(2), photometric="minisblack")
    with pytest.raises(InputError, match=r"b\.tif: frame 1 holds 2 frames \(images\); a "
                                         "folder or glob stack takes one frame per file"):
        open_stack(multi, what="images")
    with pytest.raises(InputError, match=r"holds no TIFF or PNG files"):
        open_stack(empty, what="images")
    with pytest.raises(InputError, match=r"holds no files"):
        open_stack(tmp_path / "nothing_*.png", what="images")
    with pytest.raises(InputError, match="series= and channel= select within one file"):
        open_stack(multi, what="images", channel=0)


def test_folder_frame_damaged_after_opening(tmp_path):
    truth = movie(6, dtype=np.uint8)
    for k, frame in enumerate(truth):
        cv2.imwrite(str(tmp_path / f"f{k}.png"), frame)
    stack = open_stack(tmp_path, what="images")
    damaged = tmp_path / "f3.png"
    damaged.write_bytes(damaged.read_bytes()[:40])  # header kept, pixels cut
    np.testing.assert_array_equal(stack[5], truth[5])  # frame 5 never touches f3.png
    with pytest.raises(InputError, match=r"f3\.png: frame 3 is not a readable PNG file"):
        stack[3]


# ------------------------------------------------------------------- microscope files


def test_vendor_file_without_the_extra_names_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "bioio", None)  # import bioio then raises ImportError
    for suffix, plugin in ((".nd2", "bioio-nd2"), (".czi", "bioio-czi"), (".lif", "bioio-lif")):
        p = tmp_path / f"movie{suffix}"
        p.write_bytes(b"")
        with pytest.raises(InputError) as err:
            open_stack(p, what="boundary images")
        assert f"needs bioio and its {plugin} reader plugin" in str(err.value)
        assert f'pip install "{MICROSCOPE_EXTRA}"' in str(err.value)
    assert MICROSCOPE_EXTRA == "tfminfer[microscope]"


class FakeBioImage:
    """The part of bioio.BioImage that tfminfer uses, over arrays (S, T, C, Z, Y, X) per
    scene; it records the planes read, to show that a frame reads one plane."""

    files: dict = {}
    reads: list = []

    def __init__(self, path):
        self.data, self.pixel, self.interval = self.files[str(path)]
        self.scene = 0

    @property
    def scenes(self):
        return tuple(f"Scene:{k}" for k in range(len(self.data)))

    def set_scene(self, k):
        self.scene = k

    @property
    def dims(self):
        t, c, z, y, x = self.data[self.scene].shape
        return types.SimpleNamespace(order="TCZYX", T=t, C=c, Z=z, Y=y, X=x)

    @property
    def dtype(self):
        return self.data[self.scene].dtype

    @property
    def channel_names(self):
        return [f"ch{k}" for k in range(self.dims.C)]

    @property
    def physical_pixel_sizes(self):
        return types.SimpleNamespace(Z=None, Y=self.pixel, X=self.pixel)

    @property
    def time_interval(self):
        return self.interval

    def get_image_dask_data(self, order, *, T, C, Z):
        assert order == "YX"
        self.reads.append((self.scene, T, C, Z))
        plane = self.data[self.scene][T, C, Z]
        return types.SimpleNamespace(compute=lambda: plane.copy())


@pytest.fixture
def fake_bioio(monkeypatch):
    module = types.ModuleType("bioio")
    module.BioImage = FakeBioImage
    monkeypatch.setitem(sys.modules, "bioio", module)
    monkeypatch.setattr(FakeBioImage, "files", {})
    monkeypatch.setattr(FakeBioImage, "reads", [])
    return FakeBioImage


def test_vendor_file_through_bioio(tmp_path, fake_bioio):
    p = tmp_path / "movie.nd2"
    p.write_bytes(b"")
    truth = movie(8, 5, 6).reshape(4, 2, 1, 5, 6)  # T, C, Z
    fake_bioio.files[str(p)] = ([truth], 0.65, timedelta(milliseconds=1500))
    with pytest.raises(InputError, match=r"movie\.nd2: has 2 channels \['ch0', 'ch1'\] "
                                         r"\(images\); pass channel=0 to 1"):
        open_stack(p, what="images")
    stack = open_stack(p, what="images", channel=1)
    assert (stack.source, stack.frame_axis) == ("bioio", "T")
    assert (stack.pixel_size, stack.interval) == (0.65, 1.5)
    assert stack.interval_source == "bioio time_interval"
    np.testing.assert_array_equal(stack[2], truth[2, 1, 0])
    assert fake_bioio.reads == [(0, 2, 1, 0)]  # one plane, of frame 2 and channel 1
    copy = pickle.loads(pickle.dumps(stack))
    assert_frames(copy, truth[:, 1, 0])


def test_vendor_scenes_and_z_stacks(tmp_path, fake_bioio):
    p = tmp_path / "plate.czi"
    p.write_bytes(b"")
    a, b = movie(3, 4, 5)[:, None, None], movie(6, 4, 5, seed=1).reshape(3, 1, 2, 4, 5)
    fake_bioio.files[str(p)] = ([a, b], None, None)
    with pytest.raises(InputError, match=r"holds 2 scenes \(positions\) \['Scene:0', "
                                         r"'Scene:1'\] for images; pass series=0 to 1"):
        open_stack(p, what="images")
    stack = open_stack(p, what="images", series=0)
    assert (stack.pixel_size, stack.interval) == (None, None)
    assert_frames(stack, a[:, 0, 0])
    with pytest.raises(InputError, match=r"expected a 2-D image or a \(T, Y, X\) stack for "
                                         "images; got dimensions"):
        open_stack(p, what="images", series=1)


def test_vendor_file_bioio_cannot_open(tmp_path, fake_bioio):
    p = tmp_path / "movie.lif"
    p.write_bytes(b"")  # not in FakeBioImage.files: its constructor raises KeyError
    with pytest.raises(InputError, match=r"movie\.lif: bioio could not open the file "
                                         r".*pip install bioio-lif"):
        open_stack(p, what="images")


# --------------------------------------------------------------------- calibration policy


def test_resolve_calibration_policy():
    kw = {"name": "--pixel-size", "unit": "µm", "source": "m.ome.tif (OME-XML PhysicalSizeX)"}
    assert resolve_calibration(0.65, None, **kw) == (0.65, None)
    assert resolve_calibration(None, 0.5, **kw) == (0.5, None)
    assert resolve_calibration(0.65, 0.6504, **kw) == (0.6504, None)  # within rtol 1e-3
    value, message = resolve_calibration(0.65, 0.5, **kw)
    assert value == 0.5
    assert message == ("--pixel-size 0.5 µm overrides the 0.65 µm that m.ome.tif "
                       "(OME-XML PhysicalSizeX) states")
    assert resolve_calibration(None, None, name="--frame-interval", unit="s",
                               required=False) == (None, None)
    with pytest.raises(InputError, match=r"m\.ome\.tif \(OME-XML PhysicalSizeX\) states no "
                                         r"pixel size and none was given: pass --pixel-size "
                                         r"\[µm\]"):
        resolve_calibration(None, None, **kw)
    for bad in (0.0, -1.0, float("nan"), float("inf"), "abc", True):
        with pytest.raises(InputError, match="--pixel-size must be a positive number"):
            resolve_calibration(0.65, bad, **kw)
    assert resolve_calibration(0.0, None, required=False, **kw) == (None, None)
