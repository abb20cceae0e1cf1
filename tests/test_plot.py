"""Plotting: every function draws what it says on a small periodic SPV tissue.

Checked on the drawn artists, not on pixels, except for one rendering test:
with the periodic copies the cells must fill the box (no background shows).
"""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402
from matplotlib.quiver import Quiver  # noqa: E402

from tfminfer import InputError, spv  # noqa: E402
from tfminfer import plot as tp  # noqa: E402
from tfminfer import stress as st  # noqa: E402
from tfminfer.synthetic import tractions as tr  # noqa: E402
from tfminfer.traction import TractionField  # noqa: E402


@pytest.fixture(scope="module")
def net():
    return spv.to_network(spv.run(spv.init(36, spv.Params(), rng=1), spv.Params(v0=0), 50))


@pytest.fixture(scope="module")
def truth(net):
    return st.shape_stress(net, ka=1, kp=1, a0=1, p0=3.8)


@pytest.fixture(scope="module")
def field(net, truth):
    return tr.grid_tractions(net, truth.pressure, truth.edge_tension, element_size=0.5)


@pytest.fixture(autouse=True)
def close_figures():
    yield
    plt.close("all")


def polys(ax):
    found = [c for c in ax.collections
             if isinstance(c, PolyCollection) and not isinstance(c, Quiver)]
    assert len(found) == 1
    return found[0]


def test_cell_map_draws_every_cell_and_its_periodic_images(net, truth):
    ax = tp.cell_map(net, truth.pressure, periodic_copies=False, colorbar=False)
    assert isinstance(ax, plt.Axes)
    assert len(polys(ax).get_paths()) == net.n_cells
    ax = tp.cell_map(net, truth.pressure)
    coll = polys(ax)
    n = len(coll.get_paths())
    # Cells crossing the box edge add copies; no cell is shifted by more than one box.
    assert net.n_cells < n < 9 * net.n_cells
    assert set(np.unique(coll.get_array())) == set(truth.pressure)
    # Image convention: y grows downward; the view is the box, equal aspect.
    assert ax.yaxis_inverted() and ax.get_ylim() == (net.box[1], 0.0)
    assert ax.get_xlim() == (0.0, net.box[0]) and ax.get_aspect() == 1.0
    assert len(ax.figure.axes) == 2  # the colour bar


@pytest.mark.parametrize("copies", [True, False])
def test_periodic_copies_fill_the_box(net, copies):
    fig = plt.figure(figsize=(2, 2), dpi=60)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_axis_off()
    tp.cell_map(net, np.ones(net.n_cells), ax=ax, cmap=ListedColormap(["#ff0000"]),
                colorbar=False, edgecolor="none", periodic_copies=copies)
    polys(ax).set_antialiased(False)  # no blended seams between neighbouring cells
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[2:-2, 2:-2, :3].astype(int)
    red = (rgb[..., 0] == 255) & (rgb[..., 1] == 0) & (rgb[..., 2] == 0)
    if copies:
        assert red.all()
    else:
        assert 0.5 < red.mean() < 0.99  # the cells that stick out leave holes


def test_cell_map_colour_limits(net, truth):
    p = truth.pressure
    m = np.abs(p).max()
    assert polys(tp.cell_map(net, p, colorbar=False)).get_clim() == (-m, m)
    assert polys(tp.cell_map(net, p, vmin=-0.1, vmax=0.3, colorbar=False)).get_clim() == (
        -0.1, 0.3)
    assert polys(tp.cell_map(net, p, vmax=0.2, colorbar=False)).get_clim() == (-0.2, 0.2)
    low, high = polys(tp.cell_map(net, p, symmetric=False, colorbar=False)).get_clim()
    assert (low, high) == (p.min(), p.max())


def test_undetermined_cells_are_masked(net, truth):
    values = truth.pressure.copy()
    values[[0, 5]] = np.nan
    coll = polys(tp.cell_map(net, values, periodic_copies=False, colorbar=False))
    assert coll.get_array().mask[[0, 5]].all() and coll.get_array().mask.sum() == 2
    assert np.isfinite(coll.get_clim()).all()


def test_cell_map_rejects_bad_values(net):
    with pytest.raises(InputError, match=r"one entry per cell, shape \(36,\)"):
        tp.cell_map(net, np.zeros(net.n_cells - 1))
    with pytest.raises(InputError, match="CellNetwork"):
        tp.cell_map(np.zeros((3, 2)), np.zeros(3))


def test_traction_quiver_skips_masked_elements(field):
    ax = tp.traction_quiver(field)
    (q,) = [c for c in ax.collections if isinstance(c, Quiver)]
    assert q.N == field.tx.size
    np.testing.assert_allclose(q.U, field.tx.ravel())
    np.testing.assert_allclose(q.V, field.ty.ravel())
    assert ax.yaxis_inverted()  # +ty draws downward, as in the image
    mask = np.ones(field.shape, dtype=bool)
    mask[:3] = False
    masked = TractionField(x=field.x, y=field.y, tx=field.tx, ty=field.ty,
                           element_size=field.element_size, length_unit="sim",
                           traction_unit="sim", mask=mask)
    (q,) = tp.traction_quiver(masked, every=2).collections
    assert q.N == mask[::2, ::2].sum()
    with pytest.raises(InputError, match="TractionField"):
        tp.traction_quiver(np.zeros((4, 4)))
    with pytest.raises(InputError, match="every"):
        tp.traction_quiver(field, every=0)


def test_stress_map_is_a_cell_map_with_tractions(net, truth, field):
    ax = tp.stress_map(net, truth.stress, field=field, component="shear")
    coll = polys(ax)
    shear = st.stress_components(truth.stress)[2]
    assert set(np.unique(coll.get_array())) == set(shear)
    assert coll.get_clim() == (-np.abs(shear).max(), np.abs(shear).max())
    assert sum(isinstance(c, Quiver) for c in ax.collections) == 1
    # Tractions on top of the map keep the map's (box) view.
    assert ax.get_ylim() == (net.box[1], 0.0)
    ax = tp.stress_map(net, truth.stress)
    assert not any(isinstance(c, Quiver) for c in ax.collections)
    with pytest.raises(InputError, match=r"shape \(36, 2, 2\)"):
        tp.stress_map(net, truth.stress[:, 0])
    with pytest.raises(InputError, match="component"):
        tp.stress_map(net, truth.stress, component="xx")


def test_saved_stress_maps_are_reproducible_and_take_fixed_limits(net, truth, field, tmp_path):
    flagged = np.arange(net.n_cells) % 5 == 0
    a = tp.save_stress_map(tmp_path / "a.png", net, truth.stress, field=field, vmin=-2, vmax=2,
                           flagged=flagged, title="frame 0")
    b = tp.save_stress_map(tmp_path / "b.png", net, truth.stress, field=field, vmin=-2, vmax=2,
                           flagged=flagged, title="frame 0")
    assert a.read_bytes() == b.read_bytes()
    c = tp.save_stress_map(tmp_path / "c.png", net, truth.stress, field=field)
    assert c.read_bytes() != a.read_bytes()  # other limits, nothing hatched


@pytest.mark.parametrize("value, rounded", [(0.37, 0.2), (1.0, 1.0), (7.9, 5.0), (230.0, 200.0),
                                            (1.5e-3, 1e-3)])
def test_scale_arrows_have_round_lengths(value, rounded):
    assert tp._round_value(value) == pytest.approx(rounded)


def test_comparison_scatter_and_r2(truth):
    t = truth.pressure
    ax = tp.comparison(t, t, label="exact")
    assert "exact (R² = 1.0000)" in [x.get_text() for x in ax.get_legend().get_texts()]
    noisy = t + np.random.default_rng(0).normal(scale=0.3 * t.std(), size=t.size)
    noisy[3] = np.nan
    ok = np.isfinite(noisy)
    r2 = 1 - np.sum((noisy[ok] - t[ok]) ** 2) / np.sum((t[ok] - t[ok].mean()) ** 2)
    tp.comparison(t, noisy, ax=ax)
    assert f"R² = {r2:.4f}" in [x.get_text() for x in ax.get_legend().get_texts()]
    assert len(ax.collections[-1].get_offsets()) == t.size - 1  # the NaN pair is left out
    assert sum(line.get_gid() == "tfminfer-diagonal" for line in ax.get_lines()) == 1
    with pytest.raises(InputError, match="same length"):
        tp.comparison(t, t[:-1])


def test_curve_draws_one_series_per_key():
    x = np.array([1.0, 2.0, 5.0])
    ax = tp.curve(x, {"a": [1e-3, 1e-2, 1e-1], "b": [1.0, np.nan, 2.0]},
                  errors={"a": [1e-4, 1e-3, 1e-2]}, logy=True, xlabel="s", ylabel="error")
    assert ax.get_yscale() == "log" and ax.get_xlabel() == "s"
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["a", "b"]
    with pytest.raises(InputError, match="length of x"):
        tp.curve(x, {"a": [1.0, 2.0]})
    with pytest.raises(InputError, match="not in ys"):
        tp.curve(x, {"a": x}, errors={"c": x})
