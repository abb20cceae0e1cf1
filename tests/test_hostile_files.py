"""Hostile and malformed input files: each is built here, a few bytes to a few kB.

MATLAB v7.3 files that read other files (external links, external raw storage,
virtual datasets), link and reference cycles, files whose headers declare far
more data than they hold (v7.3, v5, TIFF, PNG), and valid v7.3 files holding
variable-length strings. Memory is measured with :mod:`tracemalloc`, which sees
NumPy's (and so h5py's and scipy's) array allocations.
"""

import io
import os
import struct
import subprocess
import sys
import tracemalloc
import zipfile
import zlib

import cv2
import h5py
import numpy as np
import pytest
import scipy.io
import tifffile

from tfminfer.errors import InputError
from tfminfer.io import _source, read_segmentation, read_stack, read_traction, read_traction_series

TX = np.arange(12.0).reshape(3, 4)
TY = -2.0 * TX
MIB = 2**20


def put(group, name, value):
    """A MATLAB double as MATLAB -v7.3 stores it (transposed)."""
    ds = group.create_dataset(name, data=np.asarray(value, dtype=float).T)
    ds.attrs["MATLAB_class"] = np.bytes_("double")
    return ds


def mat73(path):
    return h5py.File(path, "w", userblock_size=512)


def read(path, **kw):
    return read_traction(path, pixel_size=1.0, grid_step=1, **kw)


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


# --------------------------------------------------------------------------------------
# 1. v7.3 files that read other files
# --------------------------------------------------------------------------------------


def test_mat73_external_link_is_refused(tmp_path):
    with h5py.File(tmp_path / "other.h5", "w") as g:
        put(g, "Tx", TX)
    p = tmp_path / "ext.mat"
    with mat73(p) as f:
        f["Tx"] = h5py.ExternalLink(str(tmp_path / "other.h5"), "/Tx")
        put(f, "Ty", TY)
    with pytest.raises(InputError, match=r"ext\.mat: variable 'Tx' is an external link"):
        read(p)


def test_mat73_external_raw_storage_is_refused(tmp_path):
    secret = tmp_path / "secret.bin"
    secret.write_bytes(TX.T.tobytes())
    p = tmp_path / "raw.mat"
    with mat73(p) as f:
        ds = f.create_dataset("Tx", shape=TX.T.shape, dtype="<f8",
                              external=[(str(secret), 0, TX.nbytes)])
        ds.attrs["MATLAB_class"] = np.bytes_("double")
        put(f, "Ty", TY)
    with pytest.raises(InputError, match=r"raw\.mat: variable 'Tx' is stored in the external"):
        read(p)


def test_mat73_virtual_dataset_is_refused(tmp_path):
    with h5py.File(tmp_path / "src.h5", "w") as g:
        put(g, "Tx", TX)
    layout = h5py.VirtualLayout(shape=TX.T.shape, dtype="<f8")
    layout[:] = h5py.VirtualSource(str(tmp_path / "src.h5"), "Tx", shape=TX.T.shape)
    p = tmp_path / "vds.mat"
    with mat73(p) as f:
        f.create_virtual_dataset("Tx", layout).attrs["MATLAB_class"] = np.bytes_("double")
        put(f, "Ty", TY)
    with pytest.raises(InputError, match=r"vds\.mat: variable 'Tx' is a virtual dataset"):
        read(p)


def test_mat73_external_link_in_a_struct_is_refused(tmp_path):
    p = tmp_path / "s.mat"
    with mat73(p) as f:
        s = f.create_group("S")
        put(s, "Tx", TX)
        s["Ty"] = h5py.ExternalLink("/etc/hostname", "/Ty")
    with pytest.raises(InputError, match=r"variable 'S\.Ty' is an external link"):
        read(p)


# --------------------------------------------------------------------------------------
# 2. cycles
# --------------------------------------------------------------------------------------


def _cell(group, name, refs):
    ds = group.create_dataset(name, shape=(1, len(refs)), dtype=h5py.ref_dtype)
    ds.attrs["MATLAB_class"] = np.bytes_("cell")
    for k, r in enumerate(refs):
        ds[0, k] = r
    return ds


@pytest.mark.parametrize("kind", ["soft", "hard", "reference"])
def test_mat73_cycles_are_refused(tmp_path, kind):
    p = tmp_path / f"{kind}.mat"
    with mat73(p) as f:
        put(f, "Tx", TX)
        put(f, "Ty", TY)
        s = f.create_group("S")
        if kind == "soft":
            s["loop"] = h5py.SoftLink("/S")
        elif kind == "hard":
            s["loop"] = s
        else:
            refs = f.create_group("#refs#")
            c = _cell(refs, "c", [put(refs, "a", TX).ref])
            c[0, 0] = c.ref  # the cell holds itself
            s["loop"] = c
    with pytest.raises(InputError, match=rf"{kind}\.mat: variable 'S\.loop.*' leads back to"):
        read(p)


def test_mat73_shared_reference_is_not_a_cycle(tmp_path):
    """Two cells of one array holding the same dataset (a DAG, no cycle) read as two frames."""
    p = tmp_path / "dag.mat"
    with mat73(p) as f:
        refs = f.create_group("#refs#")
        a, b = put(refs, "a", TX), put(refs, "b", TY)
        _cell(f, "Tx", [a.ref, a.ref])
        _cell(f, "Ty", [b.ref, b.ref])
    t = read_traction_series(p, pixel_size=1.0, grid_step=1)
    assert len(t) == 2
    for fr in t:
        np.testing.assert_array_equal(fr.tx, TX)  # exact: doubles copied, never computed
        np.testing.assert_array_equal(fr.ty, TY)


# --------------------------------------------------------------------------------------
# 4. variable-length strings
# --------------------------------------------------------------------------------------


def test_mat73_variable_length_string_is_read(tmp_path):
    assert h5py.string_dtype() == h5py.ref_dtype  # why a plain dtype comparison cannot work
    p = tmp_path / "str.mat"
    with mat73(p) as f:
        put(f, "Tx", TX)
        put(f, "Ty", TY)
        f.create_dataset("note", data="traction from a PIV run", dtype=h5py.string_dtype())
        f.create_dataset("notes", data=["a", "bc"], dtype=h5py.string_dtype())
    t = read(p)
    np.testing.assert_array_equal(t.tx, TX)
    np.testing.assert_array_equal(t.ty, TY)
    with pytest.raises(InputError, match=r"'note' must be a 2-D array.*_Opaque"):
        read(p, variables={"tx": "note", "ty": "Ty"})
    with pytest.raises(InputError, match=r"'notes' holds string, not numeric coordinates"):
        read(p, variables={"x": "notes", "y": "notes"})


# --------------------------------------------------------------------------------------
# 3. declared sizes: MATLAB v7.3 and v5
# --------------------------------------------------------------------------------------


def test_mat73_reads_only_used_variables(tmp_path):
    """An unused 4000 x 4000 double (128 MB, chunked with no chunk written: a few kB on disk)."""
    p = tmp_path / "unused.mat"
    with mat73(p) as f:
        put(f, "Tx", TX)
        put(f, "Ty", TY)
        f.create_dataset("big", shape=(4000, 4000), dtype="<f8", chunks=(1000, 1000))
    assert p.stat().st_size < 64 * 1024
    peak, t = peak_bytes(lambda: read(p))
    np.testing.assert_array_equal(t.tx, TX)
    assert peak < 16 * MIB  # reading "big" would allocate 128 MiB


def test_mat73_declared_size_is_checked_before_allocating(tmp_path):
    """A 2 kB file whose Tx declares 100 000 x 100 000 doubles (74.5 GiB)."""
    p = tmp_path / "bomb.mat"
    with mat73(p) as f:
        f.create_dataset("Tx", shape=(100_000, 100_000), dtype="<f8", chunks=(1000, 1000))
        put(f, "Ty", TY)
    assert p.stat().st_size < 8 * 1024
    peak, err = peak_bytes(lambda: read(p))
    assert isinstance(err, InputError)
    assert "bomb.mat: variable 'Tx' declares shape (100000, 100000) x 8 bytes" in str(err)
    assert "74.5 GiB, above the limit of 2 GiB (per array)" in str(err)
    assert peak < 16 * MIB


def test_mat73_total_of_used_variables_is_limited(tmp_path, monkeypatch):
    p = tmp_path / "two.mat"
    with mat73(p) as f:
        put(f, "Tx", np.zeros((512, 512)))  # 2 MiB each
        put(f, "Ty", np.zeros((512, 512)))
    monkeypatch.setattr(_source, "MAX_FILE_BYTES", 3 * MIB)
    with pytest.raises(InputError, match=r"two\.mat: the variables \['Tx', 'Ty'\] declare "
                                         r"4194304 bytes = 0\.00391 GiB, above the limit of "
                                         r"0\.00293 GiB \(for all arrays read from one file\)"):
        read(p)
    monkeypatch.setattr(_source, "MAX_FILE_BYTES", 4 * MIB)  # exactly the two arrays: allowed
    assert read(p).tx.shape == (512, 512)


def _mat5_with_declared(path, *, n, unused, compress):
    """v5 file whose variable 'big' (unused) or 'Tx' declares n x n doubles; holds 7 x 9."""
    variables = {"Tx": TX, "Ty": TY, "big": np.zeros((7, 9))} if unused else \
        {"Tx": np.zeros((7, 9)), "Ty": TY}
    scipy.io.savemat(path, variables, do_compression=compress)
    raw = path.read_bytes()
    old_dims, new_dims = struct.pack("<IIii", 5, 8, 7, 9), struct.pack("<IIii", 5, 8, n, n)
    if not compress:
        assert raw.count(old_dims) == 1
        path.write_bytes(raw.replace(old_dims, new_dims))
        return
    out, pos = raw[:128], 128
    while pos < len(raw):  # miCOMPRESSED elements: patch the dims and data size inside
        typ, nbytes = struct.unpack("<II", raw[pos:pos + 8])
        body = zlib.decompress(raw[pos + 8:pos + 8 + nbytes])
        body = body.replace(old_dims, new_dims).replace(
            struct.pack("<II", 9, 7 * 9 * 8), struct.pack("<II", 9, (n * n * 8) % 2**32))
        z = zlib.compress(body)
        out += struct.pack("<II", typ, len(z)) + z
        pos += 8 + nbytes
    path.write_bytes(out)


def test_mat5_unused_overdeclared_variable_is_not_read(tmp_path):
    p = tmp_path / "unused5.mat"
    _mat5_with_declared(p, n=100_000, unused=True, compress=False)
    t = read(p)
    np.testing.assert_array_equal(t.tx, TX)
    np.testing.assert_array_equal(t.ty, TY)


@pytest.mark.parametrize("compress", [False, True])
def test_mat5_declared_size_is_checked_before_allocating(tmp_path, compress):
    """Compressed, scipy would allocate the declared data size (2.7 GB here) before reading."""
    p = tmp_path / "bomb5.mat"
    _mat5_with_declared(p, n=100_000, unused=False, compress=compress)
    assert p.stat().st_size < 4096
    peak, err = peak_bytes(lambda: read(p))
    assert isinstance(err, InputError)
    assert "bomb5.mat: variable 'Tx' declares shape (100000, 100000) x 8 bytes" in str(err)
    assert peak < 16 * MIB


# --------------------------------------------------------------------------------------
# 3. declared sizes: TIFF and PNG
# --------------------------------------------------------------------------------------


def tiff_header(width, height, *, bits=32, sample_format=3):
    """A minimal little-endian TIFF: one uncompressed strip declared, 8 bytes present."""
    entries = [(256, 4, width), (257, 4, height), (258, 3, bits), (259, 3, 1), (262, 3, 1),
               (273, 4, None), (277, 3, 1), (278, 4, height), (279, 4, 8),
               (339, 3, sample_format)]
    data_offset = 8 + 2 + 12 * len(entries) + 4
    out = b"II*\x00" + struct.pack("<IH", 8, len(entries))
    for tag, typ, value in entries:
        value = data_offset if value is None else value
        packed = struct.pack("<HH", value, 0) if typ == 3 else struct.pack("<I", value)
        out += struct.pack("<HHI", tag, typ, 1) + packed
    return out + struct.pack("<I", 0) + bytes(8)


def test_tiff_header_builder_is_a_valid_tiff(tmp_path):
    """The same builder with a small size reads back: the bombs below differ only in size."""
    p = tmp_path / "small.tif"
    p.write_bytes(tiff_header(2, 1))
    np.testing.assert_array_equal(tifffile.imread(p), np.zeros((1, 2), np.float32))


@pytest.mark.parametrize("reader", ["traction", "traction pair", "stack", "segmentation"])
def test_tiff_header_bomb_is_refused_before_allocating(tmp_path, reader):
    """A 142-byte TIFF declaring a 100 000 x 100 000 float32 page (37.3 GiB)."""
    raw = tiff_header(100_000, 100_000)
    assert len(raw) < 200
    p = tmp_path / "bomb_tx.tif"
    p.write_bytes(raw)
    (tmp_path / "bomb_ty.tif").write_bytes(raw)
    fn = {
        "traction": lambda: read_traction(p, format="tiff"),
        "traction pair": lambda: read_traction(p),
        "stack": lambda: read_stack(p, what="boundary images"),
        "segmentation": lambda: read_segmentation(p),
    }[reader]
    peak, err = peak_bytes(fn)
    assert isinstance(err, InputError), err
    assert "bomb_tx.tif: a TIFF page declares shape (100000, 100000) x 4 bytes" in str(err)
    assert "37.3 GiB" in str(err)
    assert peak < 16 * MIB


def test_tiff_stack_total_is_limited(tmp_path, monkeypatch):
    p = tmp_path / "stack.tif"
    # 8 KiB a page, 32 KiB in all
    tifffile.imwrite(p, np.zeros((4, 64, 64), np.uint16), photometric="minisblack")
    monkeypatch.setattr(_source, "MAX_FILE_BYTES", 24 * 1024)
    with pytest.raises(InputError, match=r"stack\.tif: the TIFF image series declares shape "
                                         r"\(4, 64, 64\) x 2 bytes"):
        read_stack(p, what="labels")
    monkeypatch.setattr(_source, "MAX_FILE_BYTES", 32 * 1024)
    assert read_stack(p, what="labels").shape == (4, 64, 64)


def png_header(width, height, *, depth=8, colour=0):
    def chunk(kind, data):
        crc = struct.pack(">I", zlib.crc32(kind + data))
        return struct.pack(">I", len(data)) + kind + data + crc

    ihdr = struct.pack(">IIBBBBB", width, height, depth, colour, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
            + chunk(b"IDAT", zlib.compress(bytes(width + 1))) + chunk(b"IEND", b""))


def test_png_header_builder_is_a_valid_png(tmp_path):
    image = cv2.imdecode(np.frombuffer(png_header(3, 1), np.uint8), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(image, np.zeros((1, 3), np.uint8))


def test_png_header_bomb_is_refused(tmp_path):
    """100 000 x 100 000 8-bit RGBA (37.3 GiB): refused from the IHDR, before decoding."""
    p = tmp_path / "bomb.png"
    p.write_bytes(png_header(100_000, 100_000, colour=6))
    with pytest.raises(InputError, match=r"bomb\.png: the PNG image declares shape "
                                         r"\(100000, 100000, 4\) x 1 bytes = 37\.3 GiB"):
        read_segmentation(p)


def test_png_named_file_in_another_format_is_refused(tmp_path):
    """cv2 decodes by content, not name: a TIFF named .png would escape the PNG header check.

    (Any format cv2 reads, up to its own 2**30 pixels; this one is above that, so before the
    check cv2 raised cv2.error.)
    """
    p = tmp_path / "tiff_inside.png"
    p.write_bytes(tiff_header(40_000, 40_000, bits=16, sample_format=1))
    with pytest.raises(InputError, match=r"tiff_inside\.png: not a readable PNG file \(no PNG "
                                         r"signature"):
        read_segmentation(p)


def test_png_that_opencv_refuses_is_an_input_error(tmp_path):
    """40 000 x 40 000 grey (1.5 GiB, within our limit) is above OpenCV's 2**30 pixels."""
    p = tmp_path / "large.png"
    p.write_bytes(png_header(40_000, 40_000))
    with pytest.raises(InputError, match=r"large\.png: not a readable PNG file "
                                         r"\(pixels <= CV_IO_MAX_IMAGE_PIXELS\)"):
        read_segmentation(p)


# --------------------------------------------------------------------------------------
# 3. declared sizes: .npy and .npz
# --------------------------------------------------------------------------------------


def npy_header(shape, descr="<f8"):
    """A .npy file declaring ``shape`` that holds 8 bytes of data."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": descr, "fortran_order": False, "shape": shape})
    return buf.getvalue() + bytes(8)


def test_npy_header_builder_is_a_valid_npy():
    np.testing.assert_array_equal(np.load(io.BytesIO(npy_header((1,)))), [0.0])


@pytest.mark.parametrize("reader", ["traction pair", "segmentation"])
def test_npy_header_bomb_is_refused_before_allocating(tmp_path, reader):
    p = tmp_path / "bomb_tx.npy"
    p.write_bytes(npy_header((100_000, 100_000)))
    (tmp_path / "bomb_ty.npy").write_bytes(npy_header((100_000, 100_000)))
    fn = (lambda: read(p)) if reader == "traction pair" else (lambda: read_segmentation(p))
    peak, err = peak_bytes(fn)
    assert isinstance(err, InputError), err
    assert "bomb_tx.npy: the .npy array declares shape (100000, 100000) x 8 bytes" in str(err)
    assert peak < 16 * MIB


def _npz(path, members):
    with zipfile.ZipFile(path, "w") as z:
        for name, raw in members.items():
            z.writestr(f"{name}.npy", raw)


def test_npz_unused_overdeclared_array_is_not_read(tmp_path):
    p = tmp_path / "unused.npz"
    _npz(p, {"big": npy_header((100_000, 100_000))})
    with zipfile.ZipFile(p, "a") as z:
        for name, a in (("tx", TX), ("ty", TY)):
            buf = io.BytesIO()
            np.save(buf, a)
            z.writestr(f"{name}.npy", buf.getvalue())
    peak, t = peak_bytes(lambda: read(p))
    np.testing.assert_array_equal(t.tx, TX)
    assert peak < 16 * MIB


@pytest.mark.parametrize("reader", ["traction", "segmentation"])
def test_npz_header_bomb_is_refused_before_allocating(tmp_path, reader):
    p = tmp_path / "bomb.npz"
    _npz(p, {"tx": npy_header((100_000, 100_000)), "ty": npy_header((2, 2))})
    fn = (lambda: read(p)) if reader == "traction" else (lambda: read_segmentation(p, key="tx"))
    peak, err = peak_bytes(fn)
    assert isinstance(err, InputError), err
    assert "declares shape (100000, 100000) x 8 bytes = 74.5 GiB" in str(err)
    assert "bomb.npz: " in str(err) and "'tx'" in str(err)
    assert peak < 16 * MIB


# --------------------------------------------------------------------------------------
# 1 and 2: a FIFO as external storage, and an exponential tree of references
# --------------------------------------------------------------------------------------


def _read_in_child(p):
    """read_traction(p) in a child process, printing its InputError; TimeoutExpired if stuck."""
    code = ("import sys; from tfminfer.io import read_traction; from tfminfer.errors import "
            "InputError\ntry:\n    read_traction(sys.argv[1], pixel_size=1.0, grid_step=1)\n"
            "except InputError as e:\n    print(e)")
    return subprocess.run([sys.executable, "-c", code, str(p)], capture_output=True, text=True,
                          timeout=60)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs a POSIX FIFO")
def test_mat73_external_storage_on_a_fifo_does_not_hang(tmp_path):
    """Read in a child process: following the FIFO would block it until the timeout."""
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    p = tmp_path / "fifo.mat"
    with mat73(p) as f:
        f.create_dataset("Tx", shape=(4, 3), dtype="<f8", external=[(str(fifo), 0, 96)])
        put(f, "Ty", TY)
    out = _read_in_child(p)
    assert "fifo.mat: variable 'Tx' is stored in the external file(s)" in out.stdout, out.stderr


def test_mat73_exponential_reference_tree_is_bounded(tmp_path):
    """Each cell holds the next one twice: 40 levels describe 2**40 leaves in a few kB.

    Read in a child process: expanding the tree would run until the timeout.
    """
    p = tmp_path / "laughs.mat"
    with mat73(p) as f:
        put(f, "Tx", TX)
        put(f, "Ty", TY)
        refs = f.create_group("#refs#")
        ref = put(refs, "leaf", TX).ref
        for k in range(40):
            ref = _cell(refs, f"c{k}", [ref, ref]).ref
        f["C"] = f[ref]
    out = _read_in_child(p)
    assert "laughs.mat: variable 'C{" in out.stdout, out.stderr
    assert "more than 1000000 objects" in out.stdout
