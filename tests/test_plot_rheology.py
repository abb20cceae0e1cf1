"""Rheology plots: phase diagrams of sweep tables and correlation curves (no simulation)."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
from matplotlib.collections import QuadMesh  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from tfminfer import InputError  # noqa: E402
from tfminfer import plot as tp  # noqa: E402

pytestmark = pytest.mark.filterwarnings("error")


@pytest.fixture
def table():
    """A 4 x 3 (p0, v0) grid, two seeds each; q rises with p0 and v0 across 3.813."""
    rows = []
    for seed in (0, 1):
        for v0 in (0.05, 0.2, 0.8):
            for p0 in (3.5, 3.7, 3.9, 4.1):
                q = 3.7 + 0.3 * (p0 - 3.5) + 0.1 * v0 + 0.001 * seed
                solid = q < 3.813
                rows.append({"v0": v0, "p0": p0, "seed": seed, "q": q,
                             "tau_m": np.nan if solid else 10.0 / (q - 3.8),
                             "tau_m_reached": not solid, "d_eff": 10 ** (20 * (q - 3.85))})
    return pd.DataFrame(rows)


def _mesh(ax):
    return next(c for c in ax.collections if isinstance(c, QuadMesh))


def test_phase_diagram_grid_mean_and_contour(table):
    ax = tp.phase_diagram(table, "q")
    z = _mesh(ax).get_array()
    assert z.shape == (3, 4)  # v0 up, p0 across
    expected = 3.7 + 0.3 * (3.9 - 3.5) + 0.1 * 0.2 + 0.0005  # mean of the two seeds
    assert z[1, 2] == pytest.approx(expected)
    assert [t.get_text() for t in ax.get_xticklabels()] == ["3.5", "3.7", "3.9", "4.1"]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["0.05", "0.2", "0.8"]
    # Axes and colour bar name the quantities in words with their units, not the columns.
    assert ax.get_xlabel() == r"preferred perimeter $p_0$ [$\sqrt{a_0}$]"
    assert ax.get_ylabel() == r"self-propulsion speed $v_0$ [$\sqrt{a_0}\,\mu k_A a_0$]"
    assert ax.figure.axes[-1].get_ylabel() == (r"shape index $q = \langle P / \sqrt{A} "
                                               r"\rangle$ [dimensionless]")
    # The q = 3.813 contour is drawn (white halo + dashed black) and the legend says what it
    # is; nothing is hatched here (every q is defined), so the legend does not mention it.
    dashed = [c for c in ax.collections if "--" in str(c.get_linestyle()) or
              any(d is not None and d[1] for d in c.get_linestyle())]
    assert len(dashed) == 1
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert texts == ["q = 3.813: solid-fluid transition"]
    plt.close(ax.figure)
    # Columns the table does not describe keep their names; no contour, no legend.
    ax = tp.phase_diagram(table.assign(extra=1.0), "extra", contour_q=None)
    assert ax.figure.axes[-1].get_ylabel() == "extra" and ax.get_legend() is None
    plt.close(ax.figure)


def test_phase_diagram_hatches_not_reached(table):
    ax = tp.phase_diagram(table, "tau_m", log=True, label="tau")
    z = _mesh(ax).get_array()
    solid = (table.groupby(["v0", "p0"]).tau_m_reached.all().values == False)  # noqa: E712
    assert np.all(np.ma.getmaskarray(z).ravel() == solid)
    hatched = [p for p in ax.patches if isinstance(p, Rectangle) and p.get_hatch()]
    assert len(hatched) == solid.sum() > 0
    assert ax.figure.axes[-1].get_ylabel() == "tau"
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert texts[0] == "no value: not reached in the record, or undefined"
    assert ax.get_legend().legend_handles[0].get_hatch() == hatched[0].get_hatch()
    plt.close(ax.figure)


def test_phase_diagram_into_given_axes_and_errors(table):
    fig, axs = plt.subplots(1, 2)
    out = tp.phase_diagram(table, "d_eff", ax=axs[1], log=True, contour_q=None, cmap="magma")
    assert out is axs[1]
    with pytest.raises(InputError, match="no column"):
        tp.phase_diagram(table, "eta_eff", ax=axs[0])
    plt.close(fig)


def test_correlation_curves_normalised_and_logx():
    t = np.arange(50) * 0.5
    curves = {"liquid": (t, 2.0 * np.exp(-t)), "solid": (t, 3.0 * np.ones_like(t))}
    ax = tp.correlation_curves(curves, logx=True)
    lines = [ln for ln in ax.get_lines() if ln.get_label() in curves]
    assert len(lines) == 2
    x, y = lines[0].get_data()
    assert x[0] > 0 and y[0] == pytest.approx(np.exp(-0.5))
    assert np.allclose(lines[1].get_ydata(), 1.0)
    assert ax.get_xscale() == "log"
    plt.close(ax.figure)
    ax = tp.correlation_curves(curves, normalise=False)
    assert ax.get_lines()[0].get_ydata()[0] == pytest.approx(2.0)
    plt.close(ax.figure)


def test_correlation_curves_rejects_bad_input():
    with pytest.raises(InputError):
        tp.correlation_curves({})
    with pytest.raises(InputError, match="same non-zero length"):
        tp.correlation_curves({"a": (np.arange(3), np.arange(4))})
    with pytest.raises(InputError, match="normalise"):
        tp.correlation_curves({"a": (np.arange(3), np.zeros(3))})


def test_save_phase_diagrams_draws_the_columns_present(table, tmp_path):
    import matplotlib.image as mpimg

    path = tp.save_phase_diagrams(tmp_path / "maps.png", table)
    image = mpimg.imread(path)
    # q, d_eff and tau_m are in the table: one row of three 5.2 x 4.2 in panels at 100 dpi
    assert image.shape[:2] == (420, 1560)
    again = tp.save_phase_diagrams(tmp_path / "again.png", table)
    assert again.read_bytes() == path.read_bytes()  # no timestamps: reproducible
    # Panels are titled with the quantity in words, colour bars with the unit, and one
    # legend under the panels explains the hatching and the dashed line.
    fig = tp._phase_figure(table, tp.SWEEP_MAPS)
    panels = [ax for ax in fig.axes if ax.get_title()]
    assert [ax.get_title() for ax in panels] == [
        r"shape index $q = \langle P / \sqrt{A} \rangle$",
        r"effective diffusivity $D_\mathrm{eff} = D_s / D_0$",
        r"shear-stress correlation time $\tau_m$"]
    bars = [ax.get_ylabel() for ax in fig.axes if not ax.get_title()]
    assert bars == ["[dimensionless]", "[dimensionless]", r"[$1 / (\mu k_A a_0)$]"]
    assert all(ax.get_legend() is None for ax in fig.axes)
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == [
        "q = 3.813: solid-fluid transition",
        "no value: not reached in the record, or undefined"]
    with pytest.raises(InputError, match="none of the columns"):
        tp.save_phase_diagrams(tmp_path / "x.png", table[["v0", "p0"]])
    with pytest.raises(InputError, match="empty"):
        tp.save_phase_diagrams(tmp_path / "x.png", table.iloc[0:0])
    with pytest.raises(InputError, match="2 values of dr"):
        tp.save_phase_diagrams(tmp_path / "x.png", table.assign(dr=table.seed * 0.9 + 0.1))
