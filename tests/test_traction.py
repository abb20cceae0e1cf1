"""TractionField and the traction readers/writers.

Every fixture is written here, into ``tmp_path``, in the layout of the
third-party format it stands for (ImageJ FTTC tables, MATLAB v5 cell arrays,
MATLAB v7.3 HDF5 with ``#refs#``, pyTFM ``*tx.npy`` folders, ImageJ TIFF).
Tolerances: CSV is exact (``%.17g``), TIFF tractions are float32
(``rtol=1e-7`` relative to the largest value), coordinates rebuilt from a
spacing agree to ``rtol=1e-12``.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io
import tifffile
from hypothesis import given, settings
from hypothesis import strategies as st

from tfminfer import InputError
from tfminfer.io import read_traction, read_traction_series, write_traction_csv, write_traction_tiff
from tfminfer.traction import TractionField, TractionWarning

# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------


def field(ny=4, nx=5, h=1.5, origin=(3.0, -1.5), seed=0, masked=((1, 2),), units="um"):
    """A deterministic field with some masked elements."""
    rng = np.random.default_rng(seed)
    tx = rng.normal(0, 200, (ny, nx))
    ty = rng.normal(0, 200, (ny, nx))
    mask = np.ones((ny, nx), bool)
    for iy, ix in masked:
        mask[iy, ix] = False
    tu = "Pa" if units == "um" else "sim"
    return TractionField.from_grid(
        tx, ty, element_size=h, origin=origin, length_unit=units, traction_unit=tu, mask=mask
    )


def assert_same_field(a, b, *, rtol=0.0, coord_rtol=0.0):
    assert a.shape == b.shape
    assert (a.length_unit, a.traction_unit) == (b.length_unit, b.traction_unit)
    np.testing.assert_array_equal(a.mask, b.mask)
    np.testing.assert_allclose(a.x, b.x, rtol=coord_rtol, atol=0)
    np.testing.assert_allclose(a.y, b.y, rtol=coord_rtol, atol=0)
    assert a.element_size == pytest.approx(b.element_size, rel=max(coord_rtol, 1e-15))
    scale = max(np.abs(a.tx).max(), np.abs(a.ty).max())
    np.testing.assert_allclose(a.tx, b.tx, rtol=0, atol=rtol * scale)
    np.testing.assert_allclose(a.ty, b.ty, rtol=0, atol=rtol * scale)


def table_rows(f, *, order="x", fmt="{:.17g}", sep=" ", magnitude=False):
    """Rows x y tx ty [|t|] of a field, in pixel-free units, x- or y-fastest."""
    rows = []
    yy, xx = np.meshgrid(f.y, f.x, indexing="ij")
    idx = [(iy, ix) for iy in range(f.shape[0]) for ix in range(f.shape[1])]
    if order == "y":
        idx = [(iy, ix) for ix in range(f.shape[1]) for iy in range(f.shape[0])]
    for iy, ix in idx:
        if not f.mask[iy, ix]:
            continue
        vals = [xx[iy, ix], yy[iy, ix], f.tx[iy, ix], f.ty[iy, ix]]
        if magnitude:
            vals.append(np.float32(np.hypot(f.tx[iy, ix], f.ty[iy, ix])))
        rows.append(sep.join(fmt.format(v) for v in vals))
    return rows


def write_mat73(path, variables):
    """Write ``variables`` the way MATLAB -v7.3 does: HDF5 with a 512-byte
    header, arrays transposed, cell arrays as object references into ``#refs#``,
    structs as groups."""
    with h5py.File(path, "w", userblock_size=512) as f:
        refs = f.create_group("#refs#")

        def put(group, name, value):
            if isinstance(value, dict):
                g = group.create_group(name)
                g.attrs["MATLAB_class"] = np.bytes_("struct")
                for k, v in value.items():
                    put(g, k, v)
            elif isinstance(value, list):  # a MATLAB {n x 1} cell, stored as (1, n)
                arr = np.empty((1, len(value)), dtype=h5py.ref_dtype)
                for i, v in enumerate(value):
                    d = refs.create_dataset(f"r{len(refs)}", data=np.asarray(v).T)
                    d.attrs["MATLAB_class"] = np.bytes_("double")
                    arr[0, i] = d.ref
                ds = group.create_dataset(name, data=arr)
                ds.attrs["MATLAB_class"] = np.bytes_("cell")
            elif isinstance(value, str):  # char arrays are uint16 code units
                ds = group.create_dataset(name, data=np.array([[ord(c)] for c in value], "u2"))
                ds.attrs["MATLAB_class"] = np.bytes_("char")
            elif np.size(value) == 0:  # MATLAB stores [] as its dimensions plus a flag
                ds = group.create_dataset(name, data=np.array([0, 0], "u8"))
                ds.attrs["MATLAB_class"] = np.bytes_("double")
                ds.attrs["MATLAB_empty"] = np.uint8(1)
            else:
                ds = group.create_dataset(name, data=np.asarray(value).T)
                ds.attrs["MATLAB_class"] = np.bytes_("double")

        for k, v in variables.items():
            put(f, k, v)
    header = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: test HDF5 schema 1.00 ."
    with open(path, "r+b") as fh:
        fh.write(header.ljust(116) + b"\x00" * 8 + b"\x00\x02IM")


def meshgrid_px(f, pixel_size):
    """PIVlab-style pixel meshgrids (ny, nx) for a field in um."""
    return np.meshgrid(f.x / pixel_size, f.y / pixel_size)


# --------------------------------------------------------------------------------------
# the data model
# --------------------------------------------------------------------------------------


def test_from_grid_geometry_and_mask():
    tx = np.array([[1.0, np.nan, 3.0], [4.0, 5.0, 6.0]])
    t = TractionField.from_grid(
        tx, np.zeros((2, 3)), element_size=2.0, origin=(10.0, 20.0),
        length_unit="um", traction_unit="Pa",
    )  # fmt: skip
    np.testing.assert_array_equal(t.x, [11.0, 13.0, 15.0])
    np.testing.assert_array_equal(t.y, [21.0, 23.0])
    assert t.shape == (2, 3)
    assert t.extent == (10.0, 16.0, 20.0, 24.0)
    assert t.element_area == 4.0 and t.valid_area == 20.0
    assert t.mask.tolist() == [[True, False, True], [True, True, True]]
    assert t.tx[0, 1] == 0.0 and np.isfinite(t.tx).all()  # NaN stored as 0, mask False
    with pytest.raises(ValueError):
        t.tx[0, 0] = 7.0  # read-only arrays
    assert t.force_unit == "nN"


def test_forces_in_nanonewton_and_from_forces_inverse():
    t = TractionField.from_grid(
        np.full((2, 2), 1.0), np.full((2, 2), -2.0), element_size=1.0,
        length_unit="um", traction_unit="Pa",
    )  # fmt: skip
    # 1 Pa on 1 um^2 is 1e-12 N = 1e-3 nN
    np.testing.assert_allclose(t.forces()[..., 0], 1e-3)
    np.testing.assert_allclose(t.net_force(), [4e-3, -8e-3])
    f = field()
    back = TractionField.from_forces(
        *np.moveaxis(np.where(f.mask[..., None], f.forces(), np.nan), -1, 0),
        element_size=f.element_size, origin=(3.0, -1.5), length_unit="um", traction_unit="Pa",
    )  # fmt: skip
    assert_same_field(f, back, rtol=1e-14)
    s = field(units="sim")
    assert s.force_unit == "sim"
    np.testing.assert_allclose(s.forces()[..., 0], s.tx * s.element_area)


@pytest.mark.parametrize("n, h", [(8, 1.0), (7, 2.5)])
def test_first_moment_of_linear_field(n, h):
    # t = -k r on a square of side L = n h centred on the origin. Midpoint rule:
    # sum_i x_i^2 h = L^3/12 - L h^2/12 exactly, so M_xx = -k L^2 (L^2 - h^2)/12
    # (x 1e-3 for nN), M_xy = 0, and the continuum value is -k L^4/12.
    k, L = 3.0, n * h
    t0 = TractionField.from_grid(
        np.zeros((n, n)), np.zeros((n, n)), element_size=h, origin=(-L / 2, -L / 2),
        length_unit="um", traction_unit="Pa",
    )  # fmt: skip
    xx, yy = np.meshgrid(t0.x, t0.y)
    t = TractionField.from_grid(
        -k * xx, -k * yy, element_size=h, origin=(-L / 2, -L / 2),
        length_unit="um", traction_unit="Pa",
    )  # fmt: skip
    expected = -k * 1e-3 * L**2 * (L**2 - h**2) / 12
    M = t.first_moment()
    np.testing.assert_allclose(M, [[expected, 0], [0, expected]], atol=1e-12 * abs(expected))
    np.testing.assert_allclose(t.net_force(), 0, atol=1e-12)
    # mean-stress identity: sigma = -M / A is isotropic and contractile (> 0)
    sigma = -M / t.valid_area
    assert sigma[0, 0] == pytest.approx(k * 1e-3 * (L**2 - h**2) / 12)
    assert abs(expected - (-k * 1e-3 * L**4 / 12)) <= k * 1e-3 * L**2 * h**2 / 12 + 1e-12
    # index layout: M[i, j] = int r_i t_j, so tx = -k y fills M[1, 0] only
    s = TractionField.from_grid(
        -k * yy, np.zeros((n, n)), element_size=h, origin=(-L / 2, -L / 2),
        length_unit="um", traction_unit="Pa",
    )  # fmt: skip
    np.testing.assert_allclose(
        s.first_moment(), [[0, 0], [expected, 0]], atol=1e-12 * abs(expected)
    )


def test_first_moment_origin_shift():
    f = field(ny=5, nx=6)
    o1, o2 = np.array([1.0, 2.0]), np.array([-4.0, 7.5])
    m1 = f.first_moment(origin=tuple(o1))
    m2 = f.first_moment(origin=tuple(o2))
    np.testing.assert_allclose(m2, m1 - np.outer(o2 - o1, f.net_force()), rtol=1e-12)
    centre = (0.5 * (f.x[0] + f.x[-1]), 0.5 * (f.y[0] + f.y[-1]))
    np.testing.assert_allclose(f.first_moment(), f.first_moment(origin=centre))


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(tx=np.zeros((3, 5))), "tx: expected shape"),
        (dict(x=np.array([0.0, 1.0, 2.5, 3.5, 4.5])), "uniform"),
        (dict(element_size=2.0), "uniform"),
        (dict(x=np.array([0.0, np.nan, 2.0, 3.0, 4.0])), "finite"),
        (dict(x=np.arange(5.0)[::-1]), "increasing"),
        (dict(element_size=-1.0), "element_size"),
        (dict(traction_unit="kPa"), "length_unit"),
        (dict(length_unit="sim"), "length_unit"),
        (dict(mask=np.ones((4, 5))), "boolean"),
        (dict(metadata=[1]), "metadata"),
    ],
)
def test_field_validation(change, match):
    good = dict(
        x=np.arange(5.0), y=np.arange(4.0), tx=np.zeros((4, 5)), ty=np.zeros((4, 5)),
        element_size=1.0, length_unit="um", traction_unit="Pa",
    )  # fmt: skip
    TractionField(**good)
    with pytest.raises(InputError, match=match):
        TractionField(**{**good, **change})


# --------------------------------------------------------------------------------------
# writers round-trip
# --------------------------------------------------------------------------------------


def test_csv_round_trip_exact(tmp_path):
    f = field()
    out = write_traction_csv(f, tmp_path / "sub" / "t.csv")
    text = out.read_text()
    assert text.splitlines()[0] == "x_um,y_um,tx_Pa,ty_Pa"
    assert "nan" in text  # the masked element
    back = read_traction(out)
    assert_same_field(f, back)
    assert back.metadata["coordinates_in_file"] == "um"
    assert not list(tmp_path.glob("sub/.*.tmp"))  # no temporary left behind


def test_csv_round_trip_simulation_units(tmp_path):
    f = field(units="sim", h=0.1, origin=(0.0, 0.0))
    back = read_traction(write_traction_csv(f, tmp_path / "s.csv"))
    assert_same_field(f, back)
    assert back.length_unit == "sim" and back.traction_unit == "sim"


@settings(max_examples=20, deadline=None)
@given(
    ny=st.integers(1, 6),
    nx=st.integers(2, 6),
    h=st.floats(1e-3, 1e3),
    ox=st.floats(-1e4, 1e4),
    oy=st.floats(-1e4, 1e4),
    seed=st.integers(0, 2**16),
)
def test_csv_round_trip_property(ny, nx, h, ox, oy, seed):
    f = field(ny=ny, nx=nx, h=h, origin=(ox, oy), seed=seed, masked=())
    with tempfile.TemporaryDirectory() as d:
        back = read_traction(write_traction_csv(f, Path(d) / "t.csv"))
    assert_same_field(f, back, coord_rtol=1e-12)
    np.testing.assert_array_equal(f.tx, back.tx)


@pytest.mark.parametrize("paired", [False, True])
def test_tiff_round_trip(tmp_path, paired):
    f = field(h=0.7, origin=(2.1, -3.5))
    paths = write_traction_tiff(f, tmp_path / "t.tif", paired=paired)
    assert [p.name for p in paths] == (["t_tx.tif", "t_ty.tif"] if paired else ["t.tif"])
    back = read_traction(paths[0])
    assert_same_field(f, back, rtol=1e-7, coord_rtol=1e-12)
    assert back.metadata["format"] == "tiff"
    # what ImageJ sees: float32, 1/h pixels per micron, origin in pixels, NaN at the mask
    with tifffile.TiffFile(paths[0]) as tif:
        ij = tif.imagej_metadata
        num, den = tif.pages.first.tags["XResolution"].value
        data = tif.asarray()
    assert data.dtype == np.float32
    assert ij["unit"] == "micron" and den / num == pytest.approx(0.7)
    assert ij["xorigin"] == pytest.approx(-(2.1 / 0.7))
    assert np.isnan(data[..., 1, 2]).all()


def test_tiff_round_trip_simulation_units(tmp_path):
    f = field(units="sim", h=0.25, origin=(0.0, 0.0))
    (p,) = write_traction_tiff(f, tmp_path / "s.tiff")
    assert_same_field(f, read_traction(p), rtol=1e-7, coord_rtol=1e-12)


# --------------------------------------------------------------------------------------
# text tables
# --------------------------------------------------------------------------------------


def test_imagej_fttc_table_whitespace_five_columns(tmp_path):
    # ImageJ FTTC plugin: "x y Tx Ty |T|", pixels and Pa, no header, |T| in float32
    ps = 0.5
    f = field(h=16 * ps, origin=(14 * ps, 13 * ps), masked=())
    px = TractionField.from_grid(
        f.tx, f.ty, element_size=16.0, origin=(14.0, 13.0), length_unit="um",
        traction_unit="Pa",
    )  # fmt: skip
    p = tmp_path / "Traction_PIV1.txt"
    p.write_text("\n".join(table_rows(px, magnitude=True, sep="  ")) + "\n")
    t = read_traction(p, pixel_size=ps)
    assert_same_field(f, t)
    assert t.metadata["coordinates_in_file"] == "px" and t.metadata["pixel_size_um"] == ps
    np.testing.assert_array_equal(t.x, px.x * ps)


def test_comma_csv_with_header_and_y_fastest_order(tmp_path):
    f = field()
    for order in ("x", "y"):
        p = tmp_path / f"{order}.csv"
        p.write_text("x,y,tx,ty\n" + "\n".join(table_rows(f, order=order, sep=",")))
        assert_same_field(f, read_traction(p, coordinates="um"))


def test_semicolon_table_without_header_decimal_comma_shuffled(tmp_path):
    f = field(h=0.5, origin=(0.0, 0.0))
    rows = table_rows(f, sep=";", fmt="{:.17g}")
    rows = [";".join(tok.replace(".", ",") for tok in r.split(";")) for r in rows]
    rows = [rows[i] for i in np.random.default_rng(1).permutation(len(rows))]
    p = tmp_path / "t.txt"
    p.write_text("\n".join(rows))
    assert_same_field(f, read_traction(p, coordinates="um"))


def test_tab_table_with_bracketed_units_and_comments(tmp_path):
    f = field(h=2.0, origin=(0.0, 0.0))
    p = tmp_path / "t.tsv"
    rows = table_rows(TractionField.from_grid(
        f.tx / 1000, f.ty / 1000, element_size=2.0, length_unit="um", traction_unit="Pa",
        mask=f.mask,
    ), sep="\t")  # fmt: skip
    p.write_text("# exported by hand\nX [um]\tY [um]\tTx (kPa)\tTy (kPa)\n" + "\n".join(rows))
    t = read_traction(p)
    assert t.metadata["traction_unit_in_file"] == "kPa"
    assert_same_field(f, t, rtol=1e-15)


def test_table_missing_points_become_mask(tmp_path):
    f = field(masked=((0, 0), (2, 3), (3, 4)))  # (0, 0) and the last corner: edges missing
    p = tmp_path / "t.csv"
    p.write_text("x_um,y_um,tx_Pa,ty_Pa\n" + "\n".join(table_rows(f, sep=",")))
    t = read_traction(p)
    assert_same_field(f, t)
    assert t.mask.sum() == f.mask.size - 3


def test_table_whole_missing_column_is_recovered(tmp_path):
    mask = np.ones((3, 5), bool)
    mask[:, 2] = False  # no point at all with the middle x
    f = field(ny=3, nx=5, masked=[(i, 2) for i in range(3)])
    p = tmp_path / "t.csv"
    p.write_text("x,y,tx,ty\n" + "\n".join(table_rows(f, sep=",")))
    t = read_traction(p, coordinates="um")
    assert_same_field(f, t, coord_rtol=1e-12)
    np.testing.assert_array_equal(t.mask, mask)


def test_table_with_rounded_coordinates_is_regularised(tmp_path):
    # third-party tables print positions with few digits; nodes are snapped onto one
    # uniform square grid. Printing to 6 digits moves x ~ 130 by up to 5e-4, so the
    # fitted spacing over a 14-unit span is good to ~1e-4 relative.
    f = field(h=10.35 / 3, origin=(123.4567, 89.0123), masked=())
    p = tmp_path / "t.txt"
    p.write_text("\n".join(table_rows(f, fmt="{:.6g}")))
    t = read_traction(p, coordinates="um")
    np.testing.assert_allclose(t.x, f.x, rtol=5e-6)
    np.testing.assert_allclose(t.y, f.y, rtol=5e-6)
    assert t.element_size == pytest.approx(f.element_size, rel=1e-4)
    np.testing.assert_allclose(np.diff(t.x), t.element_size, rtol=1e-9)
    np.testing.assert_allclose(t.tx, f.tx, rtol=1e-5)


@pytest.mark.parametrize("suffix", [".out", ".bin"])
def test_formats_detected_from_content(tmp_path, suffix):
    f = field()
    csv = write_traction_csv(f, tmp_path / "t.csv").rename(tmp_path / f"t{suffix}")
    assert_same_field(f, read_traction(csv))
    (tif,) = write_traction_tiff(f, tmp_path / "t.tif")
    tif = tif.rename(tmp_path / f"m{suffix}")
    assert read_traction(tif).metadata["format"] == "tiff"
    np.savez(tmp_path / "z.npz", tx=f.tx, ty=f.ty)
    z = (tmp_path / "z.npz").rename(tmp_path / f"z{suffix}")
    assert read_traction(z, pixel_size=1.0, grid_step=1).metadata["format"] == "npz"
    scipy.io.savemat(tmp_path / "m.mat", {"Tx": f.tx, "Ty": f.ty})
    m = (tmp_path / "m.mat").rename(tmp_path / f"mat{suffix}")
    assert read_traction(m, pixel_size=1.0, grid_step=1).metadata["format"] == "mat-v5"
    write_mat73(tmp_path / "h.mat", {"Tx": f.tx, "Ty": f.ty})
    h = (tmp_path / "h.mat").rename(tmp_path / f"h{suffix}")
    assert read_traction(h, pixel_size=1.0, grid_step=1).metadata["format"] == "mat-v7.3"
    np.save(tmp_path / "a_tx.npy", f.tx)
    np.save(tmp_path / "a_ty.npy", f.ty)
    for c in ("tx", "ty"):
        (tmp_path / f"a_{c}.npy").rename(tmp_path / f"a_{c}{suffix}")
    a = read_traction(tmp_path / f"a_tx{suffix}", pixel_size=1.0, grid_step=1)
    assert a.metadata["format"] == "npy"


def test_table_named_columns_in_any_order_and_variables(tmp_path):
    f = field(masked=())
    rows = [r.split(",") for r in table_rows(f, sep=",")]
    p = tmp_path / "t.csv"
    p.write_text(
        "id,ty,tx,y,x\n" + "\n".join(",".join(["7", r[3], r[2], r[1], r[0]]) for r in rows)
    )
    assert_same_field(f, read_traction(p, coordinates="um"))
    q = tmp_path / "u.csv"
    q.write_text("a,b,c,d\n" + "\n".join(",".join(r) for r in rows))
    by_name = read_traction(
        q, coordinates="um", variables={"x": "a", "y": "b", "tx": "c", "ty": "d"}
    )
    by_index = read_traction(q, coordinates="um", variables={"x": 0, "y": 1, "tx": 2, "ty": 3})
    assert_same_field(f, by_name)
    assert_same_field(f, by_index)


def test_table_magnitude_column_mismatch_warns(tmp_path):
    f = field(masked=())
    rows = [r.rsplit(" ", 1)[0] + " 1.0" for r in table_rows(f, magnitude=True)]
    p = tmp_path / "t.txt"
    p.write_text("\n".join(rows))
    with pytest.warns(TractionWarning, match="magnitude column"):
        read_traction(p, coordinates="um")


# --------------------------------------------------------------------------------------
# npz, npy pairs and pyTFM folders
# --------------------------------------------------------------------------------------


def test_npz_with_vectors_and_meshgrids(tmp_path):
    f = field()
    tx = np.where(f.mask, f.tx, np.nan)
    ty = np.where(f.mask, f.ty, np.nan)
    np.savez(tmp_path / "a.npz", tx=tx, ty=ty, x=f.x, y=f.y)
    assert_same_field(f, read_traction(tmp_path / "a.npz", coordinates="um"))
    X, Y = meshgrid_px(f, 0.25)
    np.savez(tmp_path / "b.npz", Tx=tx, Ty=ty, x=X, y=Y)
    assert_same_field(f, read_traction(tmp_path / "b.npz", pixel_size=0.25), coord_rtol=1e-15)


def test_npz_bare_grid_frames_and_reversed_y(tmp_path):
    rng = np.random.default_rng(3)
    tx, ty = rng.normal(size=(2, 3, 4, 5))
    np.savez(tmp_path / "c.npz", t_x=tx, t_y=ty)
    fields = read_traction_series(tmp_path / "c.npz", pixel_size=0.2, grid_step=10)
    assert len(fields) == 3
    np.testing.assert_allclose(fields[2].x, (np.arange(5) + 0.5) * 2.0)
    np.testing.assert_array_equal(fields[2].tx, tx[2])
    # y given decreasing (bottom row first): rows are put back in increasing y
    np.savez(tmp_path / "d.npz", tx=tx[0], ty=ty[0], x=np.arange(5.0), y=np.arange(4.0)[::-1])
    t = read_traction(tmp_path / "d.npz", coordinates="um")
    np.testing.assert_array_equal(t.y, np.arange(4.0))
    np.testing.assert_array_equal(t.tx, tx[0][::-1])


def test_pytfm_folder_and_npy_pair(tmp_path):
    # pyTFM: 05tx.npy/05ty.npy on a (ny, nx) grid over an (H, W) bead image, Pa
    rng = np.random.default_rng(4)
    tx, ty = rng.normal(0, 100, (2, 9, 10))
    tx[0, 0] = np.nan
    np.save(tmp_path / "05tx.npy", tx)
    np.save(tmp_path / "05ty.npy", ty)
    np.save(tmp_path / "05u.npy", ty)  # displacements alongside are ignored
    H, W = 95, 104
    step = np.mean([H / 9, W / 10])
    for path in (tmp_path, tmp_path / "05tx.npy", tmp_path / "05ty.npy"):
        t = read_traction(path, pixel_size=0.2, image_shape=(H, W))
        np.testing.assert_allclose(t.x, (np.arange(10) + 0.5) * step * 0.2, rtol=1e-15)
        assert t.element_size == pytest.approx(step * 0.2, rel=1e-15)
        assert not t.mask[0, 0] and t.mask.sum() == 89
        np.testing.assert_array_equal(t.ty, np.where(t.mask, ty, 0.0))
    assert read_traction(tmp_path, pixel_size=0.2, grid_step=10).element_size == 2.0


def test_folder_with_several_pairs_is_a_series_in_natural_order(tmp_path):
    for k in (1, 2, 10):
        np.save(tmp_path / f"frame{k}_tx.npy", np.full((3, 3), float(k)))
        np.save(tmp_path / f"frame{k}_ty.npy", np.zeros((3, 3)))
    fields = read_traction_series(tmp_path, pixel_size=1.0, grid_step=1)
    assert [f.tx[0, 0] for f in fields] == [1.0, 2.0, 10.0]
    assert fields[2].metadata["frame_label"] == "frame10"
    with pytest.raises(InputError, match="holds 3 frames; pass frame="):
        read_traction(tmp_path, pixel_size=1.0, grid_step=1)
    assert read_traction(tmp_path, pixel_size=1.0, grid_step=1, frame=1).tx[0, 0] == 2.0


# --------------------------------------------------------------------------------------
# MATLAB
# --------------------------------------------------------------------------------------


def mdck_like_frames(n=3, ny=5, nx=7, seed=5):
    """Frames like traction_force.mat: Pa with an outer ring of NaN, px meshgrids."""
    rng = np.random.default_rng(seed)
    txs, tys = rng.normal(0, 300, (2, n, ny, nx))
    for a in (txs, tys):
        a[:, 0, :] = a[:, -1, :] = a[:, :, 0] = a[:, :, -1] = np.nan
    X, Y = np.meshgrid(22 + 16 * np.arange(nx), 21 + 16 * np.arange(ny))
    return txs, tys, X.astype(np.uint16), Y.astype(np.uint16)


def cell(arrays):
    c = np.empty((len(arrays), 1), dtype=object)
    for i, a in enumerate(arrays):
        c[i, 0] = a
    return c


def check_mdck_frames(fields, txs, X, Y, ps):
    assert len(fields) == txs.shape[0]
    for k, t in enumerate(fields):
        np.testing.assert_allclose(t.x, X[0] * ps, rtol=1e-15)
        np.testing.assert_allclose(t.y, Y[:, 0] * ps, rtol=1e-15)
        assert t.element_size == pytest.approx(16 * ps)
        np.testing.assert_array_equal(t.mask, np.isfinite(txs[k]))
        np.testing.assert_array_equal(t.tx[t.mask], txs[k][t.mask])
        assert t.metadata["frame"] == k


def test_mat_v5_cell_arrays_of_frames(tmp_path):
    txs, tys, X, Y = mdck_like_frames()
    p = tmp_path / "traction_force.mat"
    scipy.io.savemat(
        p, {"Tx": cell(txs), "Ty": cell(tys), "T": cell(np.hypot(txs, tys)),
            "x_TFM": cell([X] * 3), "y_TFM": cell([Y] * 3)},
    )  # fmt: skip
    ps = 0.646875
    fields = read_traction_series(p, pixel_size=ps)
    check_mdck_frames(fields, txs, X, Y, ps)
    assert fields[0].metadata["format"] == "mat-v5"
    assert fields[0].metadata["variables"] == {"tx": "Tx", "ty": "Ty", "x": "x_TFM", "y": "y_TFM"}
    one = read_traction(p, pixel_size=ps, frame=2)
    np.testing.assert_array_equal(one.ty, fields[2].ty)


def test_mat_v5_struct_3d_array_and_named_variables(tmp_path):
    txs, tys, X, Y = mdck_like_frames(n=2)
    p = tmp_path / "s.mat"
    # MATLAB stacks frames along the third dimension: ny x nx x nt
    scipy.io.savemat(
        p, {"res": {"forceX": np.moveaxis(txs, 0, -1), "forceY": np.moveaxis(tys, 0, -1),
                    "gx": X.astype(float), "gy": Y.astype(float)}},
    )  # fmt: skip
    names = {"tx": "res.forceX", "ty": "res.forceY", "x": "res.gx", "y": "res.gy"}
    check_mdck_frames(read_traction_series(p, pixel_size=0.5, variables=names), txs, X, Y, 0.5)


def test_mat_v73_hdf5_cells_structs_transposed(tmp_path):
    txs, tys, X, Y = mdck_like_frames(ny=4, nx=6)
    p = tmp_path / "v73.mat"
    write_mat73(
        p, {"Tx": list(txs), "Ty": list(tys), "x_TFM": list([X.astype(float)] * 3),
            "y_TFM": list([Y.astype(float)] * 3), "units": "Pa", "T": np.zeros((0, 0))},
    )  # fmt: skip
    fields = read_traction_series(p, pixel_size=0.5)
    check_mdck_frames(fields, txs, X, Y, 0.5)
    assert fields[0].metadata["format"] == "mat-v7.3"
    q = tmp_path / "struct73.mat"
    write_mat73(q, {"S": {"tx": txs[1], "ty": tys[1], "x": X[0].astype(float),
                          "y": Y[:, 0].astype(float)}})  # fmt: skip
    t = read_traction(q, pixel_size=0.5)
    check_mdck_frames([t], txs[1:2], X, Y, 0.5)


def test_mat_ambiguous_and_missing_variables(tmp_path):
    a = np.ones((3, 4))
    p = tmp_path / "amb.mat"
    scipy.io.savemat(p, {"Tx": a, "t_x": a, "Ty": a})
    with pytest.raises(InputError, match="several variables could be tx"):
        read_traction(p, pixel_size=1.0, grid_step=1)
    t = read_traction(p, pixel_size=1.0, grid_step=1, variables={"tx": "t_x"})
    assert t.metadata["variables"]["tx"] == "t_x"
    q = tmp_path / "piv.mat"
    scipy.io.savemat(q, {"u_original": cell([a]), "v_original": cell([a]), "x": cell([a])})
    with pytest.raises(InputError, match="displacements, not tractions"):
        read_traction(q, pixel_size=1.0)
    with pytest.raises(InputError, match="is not a variable of the file"):
        read_traction(p, pixel_size=1.0, grid_step=1, variables={"tx": "nope"})


# --------------------------------------------------------------------------------------
# TIFF from other software
# --------------------------------------------------------------------------------------


def test_two_channel_tiff_channel_last_and_multiframe(tmp_path):
    rng = np.random.default_rng(6)
    data = rng.normal(0, 100, (3, 4, 5, 2)).astype(np.float32)
    p = tmp_path / "last.tif"
    tifffile.imwrite(p, data[0], photometric="minisblack", planarconfig="contig")
    t = read_traction(p, pixel_size=0.3, grid_step=1)
    np.testing.assert_array_equal(t.tx, data[0, ..., 0])
    np.testing.assert_array_equal(t.ty, data[0, ..., 1])
    np.testing.assert_allclose(t.x, (np.arange(5) + 0.5) * 0.3)
    r = tmp_path / "plain.tif"  # no axes metadata: channel axis found by its size 2
    tifffile.imwrite(r, np.moveaxis(data[0], -1, 0), photometric="minisblack")
    np.testing.assert_array_equal(read_traction(r, pixel_size=0.3, grid_step=1).ty, data[0, ..., 1])
    tifffile.imwrite(r, np.moveaxis(data, -1, 1), photometric="minisblack")
    assert len(read_traction_series(r, pixel_size=0.3, grid_step=1)) == 3
    q = tmp_path / "tcyx.tif"
    tifffile.imwrite(q, np.moveaxis(data, -1, 1), imagej=True, metadata={"axes": "TCYX"})
    fields = read_traction_series(q, pixel_size=0.3, grid_step=1)
    assert len(fields) == 3
    np.testing.assert_array_equal(fields[2].ty, data[2, ..., 1])


def test_paired_multipage_tiff_and_imagej_calibration(tmp_path):
    rng = np.random.default_rng(7)
    tx, ty = rng.normal(0, 100, (2, 2, 3, 4)).astype(np.float32)
    # ImageJ calibration only (no tfminfer keys): 0.5 um per pixel, origin at pixel (2, 1)
    meta = {"axes": "TYX", "unit": "micron", "xorigin": 2.0, "yorigin": 1.0}
    for comp, data in (("tx", tx), ("ty", ty)):
        tifffile.imwrite(tmp_path / f"map_{comp}.tif", data, imagej=True,
                         resolution=(2.0, 2.0), metadata=meta)  # fmt: skip
    fields = read_traction_series(tmp_path / "map_ty.tif")
    assert len(fields) == 2
    np.testing.assert_allclose(fields[0].x, (np.arange(4) + 0.5 - 2.0) * 0.5)
    np.testing.assert_allclose(fields[0].y, (np.arange(3) + 0.5 - 1.0) * 0.5)
    np.testing.assert_array_equal(fields[1].tx, tx[1])
    assert fields[0].metadata["coordinates_in_file"] == "um"
    assert len(read_traction_series(tmp_path)) == 2  # the folder finds the pair
    with pytest.raises(InputError, match="contradicts the file"):
        read_traction(tmp_path / "map_tx.tif", coordinates="px", pixel_size=1.0, frame=0)


# --------------------------------------------------------------------------------------
# units, sign, pixel size
# --------------------------------------------------------------------------------------


def write_simple_csv(tmp_path, tx, ty, header="x,y,tx,ty"):
    p = tmp_path / "simple.csv"
    rows = [f"{ix},{iy},{tx},{ty}" for iy in range(2) for ix in range(3)]
    p.write_text(header + "\n" + "\n".join(rows))
    return p


@pytest.mark.parametrize("units, factor", [("Pa", 1), ("kPa", 1000), ("nN/um2", 1000)])
def test_traction_unit_conversion_exact(tmp_path, units, factor):
    p = write_simple_csv(tmp_path, 0.123, -4.5)
    t = read_traction(p, coordinates="um", units=units)
    assert t.traction_unit == "Pa"
    assert t.tx[0, 0] == 0.123 * factor and t.ty[0, 0] == -4.5 * factor
    assert t.metadata["traction_factor"] == factor


def test_sim_units_and_sign_flip(tmp_path):
    p = write_simple_csv(tmp_path, 2.0, 3.0)
    s = read_traction(p, units="sim")
    assert (s.length_unit, s.traction_unit, s.tx[0, 0]) == ("sim", "sim", 2.0)
    flipped = read_traction(p, coordinates="um", sign=-1)
    assert flipped.tx[0, 0] == -2.0 and flipped.ty[1, 2] == -3.0
    assert flipped.metadata["sign"] == -1


def test_pixel_size_converts_coordinates(tmp_path):
    p = write_simple_csv(tmp_path, 1.0, 1.0)
    t = read_traction(p, pixel_size=0.25)
    np.testing.assert_array_equal(t.x, [0.0, 0.25, 0.5])
    assert t.element_size == 0.25 and t.length_unit == "um"


def test_absurd_magnitude_warns(tmp_path):
    p = write_simple_csv(tmp_path, 5e3, 0.0)
    with pytest.warns(TractionWarning, match="unit mistake"):
        t = read_traction(p, coordinates="um", units="kPa")
    assert t.tx[0, 0] == 5e6
    with pytest.warns(TractionWarning, match="unit mistake"):
        read_traction_series([p, p], coordinates="um", units="kPa")


# --------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------


def test_missing_and_unknown_files(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_traction(tmp_path / "nope.csv", pixel_size=1.0)
    p = tmp_path / "blob.xyz"
    p.write_bytes(b"\x00\x01\x02garbage\x00" * 20)
    with pytest.raises(InputError, match="unknown traction file format.*'table'"):
        read_traction(p, pixel_size=1.0)
    with pytest.raises(InputError, match="holds no .*pairs"):
        read_traction(tmp_path, pixel_size=1.0)


CORRUPT = {
    "bad.mat": b"MATLAB 5.0 MAT-file" + b"\x07" * 200,
    "bad.npz": b"PK\x03\x04" + b"garbage" * 30,
    "bad.tif": b"II*\x00garbage" * 20,
    "bad_tx.npy": b"\x93NUMPY" + b"garbage" * 30,
    "bad73.mat": b"\x00" * 512 + b"\x89HDF\r\n\x1a\n" + b"garbage" * 30,
}


@pytest.mark.parametrize("name", sorted(CORRUPT))
def test_corrupt_files(tmp_path, name):
    p = tmp_path / name
    p.write_bytes(CORRUPT[name])
    if name.endswith(".npy"):
        np.save(tmp_path / "bad_ty.npy", np.zeros((2, 2)))
    with pytest.raises(InputError, match=f"{name}: could not read"):
        read_traction(p, pixel_size=1.0, grid_step=1)


def test_binary_content_with_table_extension(tmp_path):
    p = tmp_path / "t.txt"
    p.write_bytes(b"\x00\x01" * 50)
    with pytest.raises(InputError, match="binary file"):
        read_traction(p, pixel_size=1.0)


@pytest.mark.parametrize(
    "rows, match",
    [
        (["0 0 1 1", "1 0 1 1", "2.4 0 1 1", "0 1 1 1"], "regular grid"),
        (["0 0 1 1", "1 0 1 1", "0 2 1 1", "1 2 1 1"], "square elements"),
        (["0 0 1 1", "1 0 1 1", "1 0 2 2"], "more than one row"),
        (["0 0 1 1", "0 0 1 1"], "one position"),
        (["0 0 1 1", "1 0 1"], "columns"),
        (["0 0 1 1 1 1"], "4 or 5 columns"),
        (["0 0 1 1", "1 0 a 1"], "not a number"),
        (["0 0 nan nan", "1 0 nan nan"], "no valid traction"),
        (["nan 0 1 1", "1 0 1 1"], "non-finite x/y"),
    ],
)
def test_bad_tables(tmp_path, rows, match):
    p = tmp_path / "t.txt"
    p.write_text("\n".join(rows))
    with pytest.raises(InputError, match=match):
        read_traction(p, coordinates="um")


def test_bad_headers(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("a,b,c,d\n0,0,1,1\n1,0,1,1")
    with pytest.raises(InputError, match="found no column for"):
        read_traction(p, coordinates="um")
    p.write_text("x_px,y_um,tx,ty\n0,0,1,1\n1,0,1,1")
    with pytest.raises(InputError, match="different units"):
        read_traction(p, pixel_size=1.0)
    p.write_text("x_um,y_um,tx_kPa,ty_kPa\n0,0,1,1\n1,0,1,1")
    with pytest.raises(InputError, match="contradicts the file"):
        read_traction(p, units="Pa")
    p.write_text("x,y,tx\n0,0,1,1\n1,0,1,1")
    with pytest.raises(InputError, match="the header has 3 names"):
        read_traction(p, coordinates="um")
    p.write_text("x,y,tx,ty\n")
    with pytest.raises(InputError, match="no data rows"):
        read_traction(p, coordinates="um")


def test_mismatched_component_shapes(tmp_path):
    np.savez(tmp_path / "m.npz", tx=np.ones((3, 4)), ty=np.ones((3, 5)))
    with pytest.raises(InputError, match="same grid"):
        read_traction(tmp_path / "m.npz", pixel_size=1.0, grid_step=1)
    np.save(tmp_path / "ptx.npy", np.ones((3, 4)))
    np.save(tmp_path / "pty.npy", np.ones((4, 3)))
    with pytest.raises(InputError, match="same grid"):
        read_traction(tmp_path / "ptx.npy", pixel_size=1.0, grid_step=1)


def test_all_nan_field(tmp_path):
    np.savez(tmp_path / "n.npz", tx=np.full((3, 3), np.nan), ty=np.zeros((3, 3)))
    with pytest.raises(InputError, match="no valid traction"):
        read_traction(tmp_path / "n.npz", pixel_size=1.0, grid_step=1)


def test_unit_and_coordinate_choices(tmp_path):
    p = write_simple_csv(tmp_path, 1.0, 1.0)
    with pytest.raises(InputError, match="pass pixel_size=.*coordinates='um'"):
        read_traction(p)
    with pytest.raises(InputError, match="no pixel_size was given"):
        read_traction(p, coordinates="px")
    with pytest.raises(InputError, match="drop pixel_size"):
        read_traction(p, coordinates="um", pixel_size=0.5)
    with pytest.raises(InputError, match="simulation units must be used for both"):
        read_traction(p, coordinates="sim", units="Pa")
    np.savez(tmp_path / "b.npz", tx=np.ones((2, 2)), ty=np.ones((2, 2)))
    with pytest.raises(InputError, match="no coordinates; pass grid_step"):
        read_traction(tmp_path / "b.npz", pixel_size=1.0)
    with pytest.raises(InputError, match="drop grid_step"):
        read_traction(p, coordinates="um", grid_step=2)


def test_single_component_file_and_single_channel_tiff(tmp_path):
    np.save(tmp_path / "alone.npy", np.ones((2, 2)))
    with pytest.raises(InputError, match="single component file"):
        read_traction(tmp_path / "alone.npy", pixel_size=1.0, grid_step=1)
    tifffile.imwrite(tmp_path / "one.tif", np.ones((3, 4), np.float32), photometric="minisblack")
    with pytest.raises(InputError, match="two-channel TIFF"):
        read_traction(tmp_path / "one.tif", pixel_size=1.0, grid_step=1)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(format="xls"), "format: expected"),
        (dict(units="mN"), "units: expected"),
        (dict(coordinates="mm"), "coordinates: expected"),
        (dict(pixel_size=-1.0), "pixel_size"),
        (dict(sign=2), "sign: expected"),
        (dict(frame=1), "out of range"),
        (dict(frame=1.0), "integer frame index"),
        (dict(variables={"u": "U"}), "unknown keys"),
        (dict(grid_step=0), "grid_step"),
        (dict(image_shape=(10,)), "image_shape"),
        (dict(image_shape=(10, 10), grid_step=1.0), "got both"),
    ],
)
def test_bad_options(tmp_path, kwargs, match):
    p = write_simple_csv(tmp_path, 1.0, 1.0)
    with pytest.raises(InputError, match=match):
        read_traction(p, **{"coordinates": "um", **kwargs})


def test_bad_series_and_writer_arguments(tmp_path):
    with pytest.raises(InputError, match="non-empty sequence"):
        read_traction_series([], pixel_size=1.0)
    with pytest.raises(InputError, match="expected a TractionField"):
        write_traction_csv(np.zeros((2, 2)), tmp_path / "x.csv")
    with pytest.raises(InputError, match="expected a TractionField"):
        write_traction_tiff("field", tmp_path / "x.tif")


def test_bad_table_variables_and_header_units(tmp_path):
    p = write_simple_csv(tmp_path, 1.0, 1.0)
    for variables, match in [
        ({"x": 9}, "not a column number"),
        ({"x": "nope"}, "does not name one column"),
        ({"x": 1.5}, "expected a 0-based column number"),
    ]:
        with pytest.raises(InputError, match=match):
            read_traction(p, coordinates="um", variables=variables)
    p.write_text("x,y,tx,ty,Tx\n0,0,1,1,1\n1,0,1,1,1")
    with pytest.raises(InputError, match="both look like tx"):
        read_traction(p, coordinates="um")
    p.write_text("x_um,y_um,tx [mPa],ty [mPa]\n0,0,1,1\n1,0,1,1")
    with pytest.raises(InputError, match="not a known traction unit"):
        read_traction(p)
    p.write_text("x [px] y [px] tx ty\n0 0 1 1\n1 0 1 1")  # whitespace header with units
    assert read_traction(p, pixel_size=2.0).element_size == 2.0


def test_bad_array_layouts(tmp_path):
    a = np.ones((3, 4))
    X, Y = np.meshgrid(np.arange(4.0), np.arange(3.0))
    cases = [
        (dict(tx=a, ty=a, x=Y, y=X), "not a meshgrid"),
        (dict(tx=a, ty=a, x=np.arange(5.0), y=np.arange(3.0)), "expected a vector of 4"),
        (dict(tx=a, ty=a, x=[0, 1, 3, 4.0], y=np.arange(3.0)), "not uniformly spaced"),
        (dict(tx=a, ty=a, x=[0, 2, 1, 3.0], y=np.arange(3.0)), "not monotonic"),
        (dict(tx=a, ty=a, x=np.arange(4.0), y=2 * np.arange(3.0)), "square elements"),
        (dict(tx=a, ty=a, x=[0, np.nan, 2, 3], y=np.arange(3.0)), "non-finite coordinates"),
        (dict(tx=a, ty=a, x=np.arange(4.0)), "but not the other one"),
        (dict(tx=np.ones((2, 3, 4)), ty=np.ones((3, 3, 4))), "holds 2 frames"),
        (dict(tx=np.ones(4), ty=np.ones(4)), "must be a 2-D array"),
        (dict(tx=np.ones((1, 1)), ty=np.ones((1, 1)), x=[0.0], y=[0.0]), "single element"),
    ]
    for i, (arrays, match) in enumerate(cases):
        np.savez(tmp_path / f"{i}.npz", **arrays)
        with pytest.raises(InputError, match=match):
            read_traction(tmp_path / f"{i}.npz", coordinates="um", frame=0)
    np.savez(tmp_path / "ok.npz", tx=a, ty=a, x=np.arange(4.0)[::-1], y=np.arange(3.0))
    assert read_traction(tmp_path / "ok.npz", coordinates="um").x[0] == 0.0
    scipy.io.savemat(tmp_path / "c.mat", {"Tx": cell([a, np.ones((2, 2, 2))]), "Ty": cell([a, a])})
    with pytest.raises(InputError, match="frame 1 of 'Tx' is not"):
        read_traction(tmp_path / "c.mat", pixel_size=1.0, grid_step=1, frame=0)
    scipy.io.savemat(tmp_path / "d.mat", {"Tx": a, "Ty": a, "x": cell([a[0]] * 3), "y": a[:, 0]})
    with pytest.raises(InputError, match="cell array of 3 items"):
        read_traction(tmp_path / "d.mat", pixel_size=1.0)
    with pytest.raises(InputError, match="only to text tables"):
        read_traction(tmp_path / "d.mat", pixel_size=1.0, variables={"magnitude": "T"})


def test_bad_folders_and_format_choices(tmp_path):
    np.save(tmp_path / "a_tx.npy", np.ones((2, 2)))
    np.save(tmp_path / "a_ty.npy", np.ones((2, 2)))
    tifffile.imwrite(tmp_path / "b_tx.tif", np.ones((2, 2), np.float32), photometric="minisblack")
    tifffile.imwrite(tmp_path / "b_ty.tif", np.ones((2, 2), np.float32), photometric="minisblack")
    opts = dict(pixel_size=1.0, grid_step=1)
    with pytest.raises(InputError, match="both .npy and .tif"):
        read_traction(tmp_path, **opts)
    assert read_traction(tmp_path, format="npy", **opts).metadata["format"] == "npy"
    assert read_traction(tmp_path, format="tiff", **opts).metadata["format"] == "tiff"
    with pytest.raises(InputError, match="is a folder"):
        read_traction(tmp_path, format="mat", **opts)
    with pytest.raises(InputError, match="does not apply"):
        read_traction(tmp_path, format="npy", variables={"tx": "a"}, **opts)
    with pytest.raises(InputError, match="does not apply"):
        read_traction(tmp_path / "a_tx.npy", variables={"tx": "a"}, **opts)
    with pytest.raises(InputError, match="expected a file or folder path"):
        read_traction(3, **opts)


def test_bad_field_inputs():
    with pytest.raises(InputError, match="2-D"):
        TractionField.from_grid(
            np.ones(3), np.ones(3), element_size=1.0, length_unit="um", traction_unit="Pa"
        )
    with pytest.raises(InputError, match="origin"):
        TractionField.from_grid(
            np.ones((2, 2)), np.ones((2, 2)), element_size=1.0, length_unit="um",
            traction_unit="Pa", origin=(0.0,),
        )  # fmt: skip
    good = dict(x=[0.0, 1.0], y=[0.0], element_size=1.0, length_unit="um", traction_unit="Pa")
    with pytest.raises(InputError, match="numeric"):
        TractionField(tx=[["a", "b"]], ty=[[0.0, 0.0]], **good)
    with pytest.raises(InputError, match="1-D"):
        TractionField(tx=[[0.0]], ty=[[0.0]], **{**good, "x": [[0.0]]})
    with pytest.raises(InputError, match="element_size"):
        TractionField(tx=[[0.0, 0.0]], ty=[[0.0, 0.0]], **{**good, "element_size": "one"})
