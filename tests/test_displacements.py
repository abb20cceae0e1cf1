"""Displacement readers: the traction loaders reading displacement components.

Fixtures are written here in the layouts of PIVlab (.mat cell arrays), ImageJ PIV
(whitespace tables), pyTFM (.npy pairs), TIFF pairs and .npz; each test compares
the field read with the values written, converted by hand.
"""

import numpy as np
import pytest
import tifffile
from scipy.io import savemat

from tfminfer.displacement import DisplacementField
from tfminfer.errors import InputError
from tfminfer.fttc import traction_from_displacements
from tfminfer.io import read_displacement_series, read_displacements, read_traction
from tfminfer.io.displacements import DisplacementWarning

PX = 0.5  # um per pixel


def grid(ny=3, nx=4, step=16, seed=0):
    rng = np.random.default_rng(seed)
    xs = step * (np.arange(nx) + 1.0)
    ys = step * (np.arange(ny) + 1.0)
    return xs, ys, rng.standard_normal((ny, nx)), rng.standard_normal((ny, nx))


def write_table(path, xs, ys, ux, uy, *, header=None, drop=None, shuffle=False):
    rows = [(x, y, ux[j, i], uy[j, i]) for j, y in enumerate(ys) for i, x in enumerate(xs)]
    if drop is not None:
        rows.pop(drop)
    if shuffle:
        rows = [rows[k] for k in np.random.default_rng(1).permutation(len(rows))]
    lines = ([header] if header else []) + [" ".join(repr(float(v)) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_imagej_piv_table_in_pixels(tmp_path):
    xs, ys, ux, uy = grid()
    p = write_table(tmp_path / "PIV1.txt", xs, ys, ux, uy, drop=5, shuffle=True)
    u = read_displacements(p, units="px", pixel_size=PX)
    assert isinstance(u, DisplacementField) and u.length_unit == "um"
    np.testing.assert_allclose(u.x, xs * PX)
    np.testing.assert_allclose(u.y, ys * PX)
    assert u.element_size == pytest.approx(16 * PX)
    expect = ux * PX
    missing = np.unravel_index(5, ux.shape)
    assert not u.mask[missing] and u.mask.sum() == ux.size - 1
    expect[missing] = 0.0
    np.testing.assert_allclose(u.ux, expect, rtol=1e-15)
    assert u.metadata["displacement_unit_in_file"] == "px"
    assert u.metadata["pixel_size_um"] == PX


def test_table_header_declares_the_units(tmp_path):
    xs, ys, ux, uy = grid()
    p = write_table(tmp_path / "u.csv", xs, ys, ux, uy, header="x_px y_px ux_um uy_um")
    u = read_displacements(p, pixel_size=PX)
    np.testing.assert_allclose(u.ux, ux)  # already um
    np.testing.assert_allclose(u.x, xs * PX)
    with pytest.raises(InputError, match="units='px' contradicts the file, which declares 'um'"):
        read_displacements(p, units="px", pixel_size=PX)


def test_named_columns_with_variables(tmp_path):
    xs, ys, ux, uy = grid()
    p = write_table(tmp_path / "u.txt", xs, ys, ux, uy, header="X Y dispA dispB")
    u = read_displacements(p, units="um", coordinates="um",
                           variables={"ux": "dispA", "uy": "dispB"})
    np.testing.assert_allclose(u.uy, uy)
    with pytest.raises(InputError, match="found no column for \\['ux', 'uy'\\]"):
        read_displacements(p, units="um")
    with pytest.raises(InputError, match="variables: unknown keys \\['tx'\\]"):
        read_displacements(p, units="um", variables={"tx": "dispA"})


def test_units_must_be_known_and_pixels_need_a_pixel_size(tmp_path):
    xs, ys, ux, uy = grid()
    p = write_table(tmp_path / "PIV1.txt", xs, ys, ux, uy)
    with pytest.raises(InputError, match="the unit of the displacements is unknown"):
        read_displacements(p)
    with pytest.raises(InputError, match="in pixels but no pixel_size was given"):
        read_displacements(p, units="px")
    with pytest.raises(InputError, match="neither the displacements"):
        read_displacements(p, units="um", pixel_size=PX)
    with pytest.raises(InputError, match="units: expected one of 'px', 'um', 'sim'"):
        read_displacements(p, units="Pa")


def test_magnitude_column_is_checked(tmp_path):
    xs, ys, ux, uy = grid()
    rows = [f"{x} {y} {float(ux[j, i])!r} {float(uy[j, i])!r} 99.0"
            for j, y in enumerate(ys) for i, x in enumerate(xs)]
    p = tmp_path / "u.txt"
    p.write_text("\n".join(rows))
    with pytest.warns(DisplacementWarning, match="differs from hypot\\(ux, uy\\)"):
        read_displacements(p, units="px", pixel_size=PX)


def pivlab(tmp_path, n_frames=2):
    ny, nx = 3, 4
    xs, ys = np.meshgrid(16.0 * (np.arange(nx) + 1), 16.0 * (np.arange(ny) + 1))
    rng = np.random.default_rng(2)
    data = {k: rng.standard_normal((n_frames, ny, nx)) for k in
            ("u_original", "v_original", "u_filtered", "v_filtered")}
    data["u_filtered"][0, 1, 2] = np.nan

    def cell(arrs):
        c = np.empty((len(arrs), 1), dtype=object)
        for k, a in enumerate(arrs):
            c[k, 0] = a
        return c

    mat = {"x": cell([xs] * n_frames), "y": cell([ys] * n_frames),
           "typevector_original": cell([np.ones((ny, nx))] * n_frames)}
    mat.update({k: cell(list(v)) for k, v in data.items()})
    p = tmp_path / "PIVlab.mat"
    savemat(p, mat)
    return p, data


def test_pivlab_mat_prefers_the_filtered_field(tmp_path):
    p, data = pivlab(tmp_path)
    with pytest.raises(InputError, match="holds 2 frames; pass frame=k"):
        read_displacements(p, units="px", pixel_size=PX)
    u = read_displacements(p, frame=1, units="px", pixel_size=PX)
    np.testing.assert_allclose(u.ux, data["u_filtered"][1] * PX)
    np.testing.assert_allclose(u.uy, data["v_filtered"][1] * PX)
    assert u.metadata["variables"]["tx"] == "u_filtered"
    first = read_displacements(p, frame=0, units="px", pixel_size=PX)
    assert not first.mask[1, 2] and first.mask.sum() == 11  # PIVlab's NaN: a hole
    np.testing.assert_allclose(first.x, 16.0 * PX * np.arange(1, 5))


def test_pivlab_mat_variant_and_series(tmp_path):
    p, data = pivlab(tmp_path)
    series = read_displacement_series(p, units="px", pixel_size=PX, variant="original")
    assert len(series) == 2 and [f.metadata["frame"] for f in series] == [0, 1]
    np.testing.assert_allclose(series[0].ux, data["u_original"][0] * PX)
    assert series[0].metadata["variant"] == "original"
    with pytest.raises(InputError, match="variant='smoothed' matches none"):
        read_displacements(p, frame=0, units="px", pixel_size=PX, variant="smoothed")
    # the traction reader says what the file is
    with pytest.raises(InputError, match="read it with read_displacements"):
        read_traction(p, frame=0, pixel_size=PX)


def test_pytfm_npy_pair_and_folder(tmp_path):
    rng = np.random.default_rng(3)
    for stem in ("01", "02"):
        np.save(tmp_path / f"{stem}u.npy", rng.standard_normal((10, 12)))
        np.save(tmp_path / f"{stem}v.npy", rng.standard_normal((10, 12)))
    u = read_displacements(tmp_path / "01v.npy", units="px", pixel_size=0.2,
                           image_shape=(100, 126))
    np.testing.assert_allclose(u.ux, np.load(tmp_path / "01u.npy") * 0.2)
    np.testing.assert_allclose(u.uy, np.load(tmp_path / "01v.npy") * 0.2)
    step = (100 / 10 + 126 / 12) / 2  # pyTFM's grid step [px]
    assert u.element_size == pytest.approx(step * 0.2)
    assert u.metadata["files"][0].endswith("01u.npy")
    series = read_displacement_series(tmp_path, units="px", pixel_size=0.2, grid_step=10.0)
    assert [f.metadata["frame_label"] for f in series] == ["01", "02"]
    with pytest.raises(InputError, match="holds no \\*tx.npy/\\*ty.npy"):
        read_traction(tmp_path, pixel_size=0.2, grid_step=10.0)


def test_single_component_file_is_refused(tmp_path):
    np.save(tmp_path / "05u.npy", np.zeros((4, 4)))
    with pytest.raises(InputError, match="a single component file.*05u.npy \\+ 05v.npy"):
        read_displacements(tmp_path / "05u.npy", units="px", pixel_size=0.2, grid_step=1.0)


def test_tiff_pair_and_npz(tmp_path):
    rng = np.random.default_rng(4)
    ux, uy = rng.standard_normal((2, 6, 7)).astype(np.float32)
    tifffile.imwrite(tmp_path / "map_ux.tif", ux)
    tifffile.imwrite(tmp_path / "map_uy.tif", uy)
    u = read_displacements(tmp_path / "map_ux.tif", units="um", grid_step=2.0)
    np.testing.assert_allclose(u.uy, uy)
    assert u.element_size == 2.0 and u.x[0] == 1.0
    x, y = np.arange(7) * 3.0, np.arange(6) * 3.0
    np.savez(tmp_path / "u.npz", ux=ux, uy=uy, x=x, y=y)
    v = read_displacements(tmp_path / "u.npz", units="px", pixel_size=PX)
    np.testing.assert_allclose(v.ux, ux * PX, rtol=1e-7)
    np.testing.assert_allclose(v.x, x * PX)


def test_a_tfminfer_traction_tiff_is_not_read_as_displacements(tmp_path):
    from tfminfer.io import write_traction_tiff
    from tfminfer.traction import TractionField

    t = TractionField.from_grid(np.ones((3, 3)), np.zeros((3, 3)), element_size=1.0,
                                length_unit="um", traction_unit="Pa")
    (p,) = write_traction_tiff(t, tmp_path / "t.tif")
    with pytest.raises(InputError, match="declares tractions in 'Pa'"):
        read_displacements(p, units="um")


def test_read_then_fttc_equals_fttc_of_the_array(tmp_path):
    xs, ys, ux, uy = grid(8, 10)
    p = write_table(tmp_path / "PIV1.txt", xs, ys, ux, uy)
    u = read_displacements(p, units="px", pixel_size=PX)
    direct = DisplacementField(x=xs * PX, y=ys * PX, ux=ux * PX, uy=uy * PX,
                               element_size=16 * PX, length_unit="um")
    a = traction_from_displacements(u, young=1e4, poisson=0.5, weight=1e-10)
    b = traction_from_displacements(direct, young=1e4, poisson=0.5, weight=1e-10)
    np.testing.assert_array_equal(a.tx, b.tx)
    assert a.metadata["displacement_source"] == str(p)


def test_an_irregular_table_is_refused(tmp_path):
    xs = np.array([16.0, 32.0, 57.0, 64.0])  # 57 is 9 px off its node: not a regular grid
    ys = np.array([16.0, 32.0])
    p = write_table(tmp_path / "PIV1.txt", xs, ys, np.zeros((2, 4)), np.zeros((2, 4)))
    with pytest.raises(InputError, match="do not lie on a regular grid"):
        read_displacements(p, units="px", pixel_size=PX)
