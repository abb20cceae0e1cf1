"""Figures of networks, tractions and stresses: the one module that imports matplotlib.

Every function draws on a Matplotlib ``Axes`` and returns it: pass ``ax`` to
draw into a panel of your own figure, or leave it ``None`` for a new figure.
Nothing is shown or saved here; call ``ax.figure.savefig(...)`` yourself.

- :func:`cell_map`: cells filled by a per-cell value (pressure, tension, a
  stress component), red positive (contractile) and blue negative with the
  default ``RdBu_r`` map and limits symmetric about 0;
- :func:`traction_quiver`: arrows of a traction field at the element centres;
- :func:`stress_map`: the paper's Fig. 2A/B look, a cell map of the normal
  (or shear) stress of a ``(C, 2, 2)`` stress array with the tractions on top;
- :func:`comparison`: inferred against true values with the line y = x and
  the coefficient of determination in the legend;
- :func:`curve`: several y series against one x, for degradation curves.

Axes follow the image convention of tfminfer (``docs/conventions.md``): x to
the right, y *downward*, equal aspect, so a map lies as the image it came from
would. A periodic network is drawn with the periodic images of the cells that
stick out of the box, clipped to the box, so the box is filled.
"""

from __future__ import annotations

import io

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import PolyCollection
from matplotlib.patches import Rectangle

from tfminfer._atomic import atomic_write_bytes
from tfminfer.errors import InputError
from tfminfer.metrics import r_squared
from tfminfer.network import CellNetwork, cell_polygons
from tfminfer.stress import stress_components
from tfminfer.traction import TractionField

__all__ = ["cell_map", "comparison", "curve", "stress_map", "traction_quiver"]

_COMPONENTS = {"normal": (0, r"$\sigma_n$"), "difference": (1, r"$\sigma_d$"),
               "shear": (2, r"$\sigma_s$")}


def _axes(ax):
    if ax is None:
        _, ax = plt.subplots()
    return ax


def _frame(ax, x0, x1, y0, y1, fresh):
    """Image-convention limits (y down), grown to what the axes already show unless fresh."""
    if not fresh:
        xa, xb = sorted(ax.get_xlim())
        ya, yb = sorted(ax.get_ylim())
        x0, x1, y0, y1 = min(xa, x0), max(xb, x1), min(ya, y0), max(yb, y1)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y1, y0)
    ax.set_aspect("equal")


def _check_network(network):
    if not isinstance(network, CellNetwork):
        raise InputError(f"network must be a CellNetwork; got {type(network).__name__}")


def _polygons(network, periodic_copies):
    """Cell polygons as a list of (k, 2) arrays and the cell index of each."""
    corners = cell_polygons(network)
    off = network.cell_offsets
    polys = [corners[off[c]:off[c + 1]] for c in range(network.n_cells)]
    cells = list(range(network.n_cells))
    if network.box is None or not periodic_copies:
        return polys, np.asarray(cells, dtype=int)
    lx, ly = network.box
    lo = np.array([p.min(axis=0) for p in polys])
    hi = np.array([p.max(axis=0) for p in polys])
    out, owner = [], []
    for sx in (-1, 0, 1):
        for sy in (-1, 0, 1):
            shift = np.array([sx * lx, sy * ly])
            # Keep a copy if its bounding box overlaps the box's interior.
            keep = np.all((lo + shift < (lx, ly)) & (hi + shift > 0), axis=1)
            for c in np.flatnonzero(keep):
                out.append(polys[c] + shift)
                owner.append(c)
    return out, np.asarray(owner, dtype=int)


def _limits(values, vmin, vmax, symmetric):
    """Colour limits: as given, else symmetric about 0 or the data range."""
    if vmin is not None and vmax is not None:
        return float(vmin), float(vmax)
    finite = values[np.isfinite(values)]
    if symmetric:
        given = vmin if vmin is not None else vmax
        m = abs(float(given)) if given is not None else (
            float(np.abs(finite).max()) if finite.size else 1.0)
        m = m if m > 0 else 1.0
        return -m, m
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    return (lo if vmin is None else float(vmin)), (hi if vmax is None else float(vmax))


def cell_map(network: CellNetwork, values, *, ax=None, cmap="RdBu_r", vmin=None, vmax=None,
             symmetric=True, colorbar=True, label=None, edgecolor="k", linewidth=0.3,
             periodic_copies=True):
    """Fill every cell polygon with the colour of a per-cell value.

    Parameters
    ----------
    network : CellNetwork
    values : (C,) array_like of float
        One value per cell; NaN cells (e.g. undetermined pressures) are grey.
    ax : matplotlib.axes.Axes, optional
        Axes to draw on; default a new figure.
    cmap : str or matplotlib.colors.Colormap
        Default ``"RdBu_r"``: red positive (contractile), blue negative.
    vmin, vmax : float, optional
        Colour limits. Default: with ``symmetric``, ``-m`` and ``m`` with ``m``
        the largest ``|value|`` (or the one limit given, mirrored); otherwise
        the data range.
    symmetric : bool
        Limits symmetric about 0 (so white is 0), unless both are given.
    colorbar : bool
        Add a colour bar next to the axes.
    label : str, optional
        Colour-bar label.
    edgecolor : color
        Colour of the cell outlines (``"none"`` for none).
    linewidth : float
        Outline width [points].
    periodic_copies : bool
        For a periodic network, also draw each cell shifted by ``±box`` where
        the copy overlaps the box, and clip to the box, so the box is filled.

    Returns
    -------
    matplotlib.axes.Axes
        With the cells as a ``PolyCollection`` (``ax.collections[-1]`` before
        any later drawing); y increases downward.

    Raises
    ------
    InputError
        If ``network`` is not a CellNetwork or ``values`` has the wrong length.
    """
    _check_network(network)
    values = np.asarray(values, dtype=float)
    if values.shape != (network.n_cells,):
        raise InputError(f"values must have one entry per cell, shape ({network.n_cells},); "
                         f"got shape {values.shape}")
    ax = _axes(ax)
    fresh = not ax.has_data()
    polys, owner = _polygons(network, periodic_copies)
    vmin, vmax = _limits(values, vmin, vmax, symmetric)
    colours = plt.get_cmap(cmap).with_extremes(bad="0.8")
    coll = PolyCollection(polys, array=np.ma.masked_invalid(values[owner]), cmap=colours,
                          edgecolors=edgecolor, linewidths=linewidth)
    coll.set_clim(vmin, vmax)
    ax.add_collection(coll)
    if network.box is not None:
        lx, ly = network.box
        coll.set_clip_path(Rectangle((0.0, 0.0), lx, ly, transform=ax.transData))
        _frame(ax, 0.0, lx, 0.0, ly, fresh)
    else:
        lo, hi = network.vertices.min(axis=0), network.vertices.max(axis=0)
        _frame(ax, lo[0], hi[0], lo[1], hi[1], fresh)
    if colorbar:
        ax.figure.colorbar(coll, ax=ax, label=label, shrink=0.8)
    return ax


def traction_quiver(field: TractionField, *, ax=None, scale=None, color="k", every=1,
                    width=None):
    """Arrows of a traction field at the element centres; masked elements are skipped.

    Parameters
    ----------
    field : TractionField
    ax : matplotlib.axes.Axes, optional
    scale : float, optional
        Traction per unit of arrow length [``traction_unit / length_unit``]
        (Matplotlib's ``quiver`` scale with ``scale_units="xy"``). Default: the
        98th-percentile traction magnitude is drawn ``every`` element sides long.
    color : color
    every : int
        Draw every ``every``-th element along each axis.
    width : float, optional
        Shaft width as a fraction of the axes width (Matplotlib's default if None).

    Returns
    -------
    matplotlib.axes.Axes
        Arrows point along the traction in (x, y) with y downward.
    """
    if not isinstance(field, TractionField):
        raise InputError(f"field must be a TractionField; got {type(field).__name__}")
    if not (isinstance(every, (int, np.integer)) and every >= 1):
        raise InputError(f"every must be an integer >= 1; got {every!r}")
    ax = _axes(ax)
    fresh = not ax.has_data()
    xx, yy = np.meshgrid(field.x, field.y)
    pick = (slice(None, None, every), slice(None, None, every))
    ok = field.mask[pick]
    x, y = xx[pick][ok], yy[pick][ok]
    tx, ty = field.tx[pick][ok], field.ty[pick][ok]
    if scale is None:
        mag = np.hypot(tx, ty)
        top = float(np.percentile(mag, 98)) if mag.size else 0.0
        scale = top / (every * field.element_size) if top > 0 else 1.0
    elif not (np.isfinite(scale) and scale > 0):
        raise InputError(f"scale must be a positive number; got {scale!r}")
    ax.quiver(x, y, tx, ty, angles="xy", scale_units="xy", scale=scale, color=color,
              width=width, pivot="middle")
    x0, x1, y0, y1 = field.extent
    _frame(ax, x0, x1, y0, y1, fresh)
    return ax


def stress_map(network: CellNetwork, stress, *, field=None, component="normal", ax=None,
               cmap="RdBu_r", vmin=None, vmax=None, colorbar=True, label=None, edgecolor="k",
               linewidth=0.3, every=1, scale=None, arrow_color="k"):
    """A cell map of one stress component, optionally with the tractions on top.

    Parameters
    ----------
    network : CellNetwork
    stress : (C, 2, 2) array_like
        Cell stress tensors (positive contractile), e.g. ``Inference.cell_stress``
        or ``ShapeStress.stress``.
    field : TractionField, optional
        Tractions drawn as arrows (:func:`traction_quiver`).
    component : {"normal", "shear", "difference"}
        ``sigma_n = (sxx + syy) / 2``, ``sigma_s = (sxy + syx) / 2`` or
        ``sigma_d = (sxx - syy) / 2``.
    ax, cmap, vmin, vmax, colorbar, edgecolor, linewidth
        As in :func:`cell_map` (limits symmetric about 0 by default).
    label : str, optional
        Colour-bar label; default the component's symbol.
    every, scale, arrow_color
        ``every``, ``scale`` and ``color`` of :func:`traction_quiver`.

    Returns
    -------
    matplotlib.axes.Axes
    """
    _check_network(network)
    if component not in _COMPONENTS:
        raise InputError(f"component must be one of {sorted(_COMPONENTS)}; got {component!r}")
    stress = np.asarray(stress, dtype=float)
    if stress.shape != (network.n_cells, 2, 2):
        raise InputError(f"stress must have shape ({network.n_cells}, 2, 2), one tensor per "
                         f"cell; got {stress.shape}")
    index, symbol = _COMPONENTS[component]
    values = stress_components(stress)[index]
    ax = cell_map(network, values, ax=ax, cmap=cmap, vmin=vmin, vmax=vmax, colorbar=colorbar,
                  label=symbol if label is None else label, edgecolor=edgecolor,
                  linewidth=linewidth)
    if field is not None:
        traction_quiver(field, ax=ax, scale=scale, color=arrow_color, every=every)
    return ax


def comparison(truth, inferred, *, ax=None, label=None, color=None, marker=".", size=12,
               xlabel="truth", ylabel="inferred"):
    """Scatter of inferred against true values with the line y = x and R² in the legend.

    Parameters
    ----------
    truth, inferred : (n,) array_like of float
        Paired values; pairs with a NaN or inf are left out.
    ax : matplotlib.axes.Axes, optional
    label : str, optional
        Legend entry, followed by ``(R² = ...)``.
    color, marker, size
        Scatter colour, marker and marker area [points²].
    xlabel, ylabel : str
        Axis labels.

    Returns
    -------
    matplotlib.axes.Axes
        R² is ``1 - sum (inferred - truth)² / sum (truth - mean truth)²``:
        the fraction of the truth's variance the inferred values explain about
        the line y = x (not the squared correlation; a biased estimate scores
        lower).
    """
    truth = np.asarray(truth, dtype=float).ravel()
    inferred = np.asarray(inferred, dtype=float).ravel()
    if truth.shape != inferred.shape:
        raise InputError(f"truth and inferred must have the same length; got {truth.size} "
                         f"and {inferred.size}")
    ok = np.isfinite(truth) & np.isfinite(inferred)
    ax = _axes(ax)
    r2 = r_squared(inferred[ok], truth[ok])
    text = f"R² = {r2:.4f}" if np.isfinite(r2) else "R² undefined"
    ax.scatter(truth[ok], inferred[ok], s=size, c=color, marker=marker,
               label=text if label is None else f"{label} ({text})")
    if not any(line.get_gid() == "tfminfer-diagonal" for line in ax.get_lines()):
        ax.axline((0.0, 0.0), slope=1.0, color="0.4", linewidth=0.8, linestyle="--",
                  gid="tfminfer-diagonal", zorder=0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(loc="upper left", fontsize="small")
    return ax


def curve(x, ys, *, ax=None, xlabel=None, ylabel=None, logy=False, logx=False, errors=None,
          marker="o"):
    """Several series against one x, with optional error bars: degradation curves.

    Parameters
    ----------
    x : (n,) array_like of float
    ys : dict of str -> (n,) array_like
        Legend label to y values; NaN points are left out of the line.
    ax : matplotlib.axes.Axes, optional
    xlabel, ylabel : str, optional
    logy, logx : bool
        Logarithmic y or x axis.
    errors : dict of str -> (n,) array_like, optional
        Error-bar half-lengths for some of the series (same keys as ``ys``).
    marker : str

    Returns
    -------
    matplotlib.axes.Axes
    """
    x = np.asarray(x, dtype=float).ravel()
    if not isinstance(ys, dict) or not ys:
        raise InputError("ys must be a non-empty dict of label -> values")
    errors = {} if errors is None else errors
    unknown = set(errors) - set(ys)
    if unknown:
        raise InputError(f"errors has keys {sorted(unknown)} that are not in ys")
    ax = _axes(ax)
    for name, y in ys.items():
        y = np.asarray(y, dtype=float).ravel()
        if y.shape != x.shape:
            raise InputError(f"ys[{name!r}] must have the length of x ({x.size}); got {y.size}")
        err = errors.get(name)
        if err is not None:
            err = np.asarray(err, dtype=float).ravel()
            if err.shape != x.shape:
                raise InputError(f"errors[{name!r}] must have the length of x ({x.size}); "
                                 f"got {err.size}")
        ax.errorbar(x, y, yerr=err, marker=marker, markersize=4, capsize=2, label=name)
    if logy:
        ax.set_yscale("log")
    if logx:
        ax.set_xscale("log")
    if xlabel is not None:
        ax.set_xlabel(xlabel)
    if ylabel is not None:
        ax.set_ylabel(ylabel)
    ax.legend(fontsize="small")
    return ax


def save_stress_map(path, network: CellNetwork, stress, *, field=None, component="normal",
                    title=None, units=None, vmin=None, vmax=None, flagged=None, dpi=110):
    """Write :func:`stress_map` as a PNG atomically, without timestamps (byte-reproducible).

    A figure for a paper or a movie: axes in the network's length unit, the colour
    bar named with its unit, a scale arrow for the tractions, the view cropped to
    the tissue (a traction grid larger than a colony is not drawn as a carpet),
    and the cells in ``flagged`` hatched.

    Parameters
    ----------
    path : path
        Output ``.png``.
    network, stress, field, component
        As in :func:`stress_map`.
    title : str, optional
    units : tfminfer.units.Units, optional
        Labels of the axes, colour bar and arrow (default ``network.units``).
    vmin, vmax : float, optional
        Colour limits; pass the same ones for every frame of a movie.
    flagged : (C,) array_like of bool, optional
        Cells to hatch (e.g. uncertain or prior-dominated ones).
    dpi : int
    """
    from matplotlib.figure import Figure
    from matplotlib.quiver import Quiver

    u = units or network.units
    fig = Figure(figsize=(6.4, 5.6), layout="constrained")
    ax = fig.add_subplot()
    symbol = _COMPONENTS.get(component, (None, component))[1]
    stress_map(network, stress, field=field, component=component, ax=ax, vmin=vmin, vmax=vmax,
               label=f"{symbol} [{u.label('stress')}]")
    if flagged is not None:
        flagged = np.asarray(flagged, dtype=bool)
        polys, owner = _polygons(network, False)
        ax.add_collection(PolyCollection([q for q, o in zip(polys, owner, strict=True)
                                          if flagged[o]], facecolor="none", edgecolor="0.35",
                                         hatch="///", linewidth=0.0))
    lo = network.vertices.min(axis=0)
    hi = network.vertices.max(axis=0)
    margin = 0.05 * float(np.max(hi - lo))
    ax.set_xlim(lo[0] - margin, hi[0] + margin)
    ax.set_ylim(hi[1] + margin, lo[1] - margin)  # y downward, as in the image
    length = u.label("length")
    ax.set_xlabel(f"x [{length}]")
    ax.set_ylabel(f"y [{length}]")
    arrows = [c for c in ax.collections if isinstance(c, Quiver)]
    if arrows and field is not None:
        mag = np.hypot(field.tx, field.ty)[field.mask]
        ref = _round_value(float(np.percentile(mag, 98))) if mag.size else 0.0
        if ref > 0:
            ax.quiverkey(arrows[-1], 0.86, -0.12, ref, f"{ref:g} {u.label('traction')}",
                         labelpos="E", coordinates="axes")
    if title:
        ax.set_title(title, loc="left", fontsize=9)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    return atomic_write_bytes(path, buf.getvalue())


def _round_value(x):
    """``x`` rounded down to 1, 2 or 5 times a power of ten (a scale-arrow length)."""
    power = 10.0 ** np.floor(np.log10(x))
    return float(max(m for m in (1.0, 2.0, 5.0) if m * power <= x) * power)


# ---- sweep tables and correlation curves (rheology) -------------------------------------------
def _edges_index(n):
    return np.arange(n + 1) - 0.5


#: What the columns of a sweep table are, in words, and their units (SPV simulation units:
#: length sqrt(a0), time 1/(mu ka a0), stress ka a0): panel titles and axis labels.
SWEEP_QUANTITIES = {
    "p0": (r"preferred perimeter $p_0$", r"$\sqrt{a_0}$"),
    "v0": (r"self-propulsion speed $v_0$", r"$\sqrt{a_0}\,\mu k_A a_0$"),
    "dr": (r"rotational diffusion rate $D_r$", r"$\mu k_A a_0$"),
    "a0": (r"preferred area $a_0$", "mean cell area"),
    "q": (r"shape index $q = \langle P / \sqrt{A} \rangle$", "dimensionless"),
    "d_eff": (r"effective diffusivity $D_\mathrm{eff} = D_s / D_0$", "dimensionless"),
    "sigma_n_int": (r"interaction normal stress $\sigma_n^\mathrm{int}$",
                    r"$k_A a_0$, > 0 contractile"),
    "sigma_n_swim": (r"swim normal stress $\sigma_n^\mathrm{swim}$",
                     r"$k_A a_0$, > 0 contractile"),
    "sigma_n_total": (r"total normal stress $\sigma_n^\mathrm{int} + \sigma_n^\mathrm{swim}$",
                      r"$k_A a_0$, > 0 contractile"),
    "tau_m": (r"shear-stress correlation time $\tau_m$", r"$1 / (\mu k_A a_0)$"),
    "eta_eff": (r"Green-Kubo viscosity $\eta_\mathrm{eff}$", r"$1 / \mu$"),
}

_HATCH = {"facecolor": "white", "edgecolor": "0.6", "hatch": "//", "linewidth": 0.0}
_NO_VALUE = "no value: not reached in the record, or undefined"


def _quantity_label(column):
    """``column`` in words with its unit when it is a sweep quantity, else the name."""
    if column not in SWEEP_QUANTITIES:
        return column
    words, unit = SWEEP_QUANTITIES[column]
    return f"{words} [{unit}]"


def phase_diagram(table, value, *, x="p0", y="v0", ax=None, cmap="viridis", log=False,
                  contour_q=3.813, label=None, vmin=None, vmax=None, legend=True):
    """Heat map of one column of a sweep table over a ``(x, y)`` grid, paper Fig. 1B style.

    Grid cells are drawn with equal size (one per distinct ``x`` and ``y`` value,
    ticks labelled with the values), so uneven or logarithmic grids read well.
    Several rows at one grid point (seeds) are averaged. Cells whose value is NaN,
    or where a ``<value>_reached`` column is False for any row, are drawn white
    and hatched: the paper's "diverged" (not reached within the record) regions.
    The ``q = contour_q`` line (the SPV's solid-fluid transition) is drawn
    dashed from the table's ``q`` column. Axes and colour bar name the sweep
    quantities in words with their units (:data:`SWEEP_QUANTITIES`).

    Parameters
    ----------
    table : pandas.DataFrame
        Sweep table (``tfminfer.sweep.run_sweep``) with columns ``x``, ``y``,
        ``value`` and, for the contour, ``q``.
    value : str
        Column to map.
    x, y : str
        Grid columns (default ``p0`` across, ``v0`` up).
    ax : matplotlib.axes.Axes, optional
    cmap : str or Colormap
    log : bool
        Logarithmic colour scale (non-positive values are treated as missing).
    contour_q : float or None
        Level of the shape-index contour; None for no contour.
    label : str, optional
        Colour-bar label (default: ``value`` in words with its unit).
    vmin, vmax : float, optional
        Colour limits.
    legend : bool
        Say in a legend what the hatching and the dashed line are (when drawn).

    Returns
    -------
    matplotlib.axes.Axes
    """
    ax, handles = _phase_diagram(table, value, x=x, y=y, ax=ax, cmap=cmap, log=log,
                                 contour_q=contour_q, label=label, vmin=vmin, vmax=vmax)
    if legend and handles:
        ax.legend(handles=handles, loc="best", fontsize="small", framealpha=0.9)
    return ax


def _phase_diagram(table, value, *, x, y, ax, cmap, log, contour_q, label, vmin, vmax):
    """:func:`phase_diagram` without its legend, and the legend's handles."""
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    for col in (x, y, value):
        if col not in getattr(table, "columns", ()):
            raise InputError(f"table has no column {col!r}; columns: "
                             f"{list(getattr(table, 'columns', []))}")
    xs = np.array(sorted(set(np.asarray(table[x], dtype=float))))
    ys = np.array(sorted(set(np.asarray(table[y], dtype=float))))
    ix = np.searchsorted(xs, np.asarray(table[x], dtype=float))
    iy = np.searchsorted(ys, np.asarray(table[y], dtype=float))

    def grid(values):
        total = np.zeros((ys.size, xs.size))
        count = np.zeros((ys.size, xs.size))
        values = np.asarray(values, dtype=float)
        ok = np.isfinite(values)
        np.add.at(total, (iy[ok], ix[ok]), values[ok])
        np.add.at(count, (iy[ok], ix[ok]), 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(count > 0, total / np.maximum(count, 1), np.nan)

    z = grid(table[value])
    bad = ~np.isfinite(z)
    reached_col = f"{value}_reached"
    if reached_col in table.columns:
        not_reached = np.zeros_like(bad)
        flags = ~np.asarray(table[reached_col]).astype(bool)
        np.logical_or.at(not_reached, (iy, ix), flags)
        bad |= not_reached
    if log:
        bad |= ~(z > 0)
    z = np.ma.masked_array(np.where(bad, np.nan, z), mask=bad)
    ax = _axes(ax)
    good = z.compressed()
    if log:
        lo = vmin if vmin is not None else (good.min() if good.size else 1.0)
        hi = vmax if vmax is not None else (good.max() if good.size else 10.0)
        norm = LogNorm(vmin=lo, vmax=hi if hi > lo else lo * 10)
    else:
        lo, hi = _limits(good, vmin, vmax, symmetric=False)
        norm = Normalize(vmin=lo, vmax=hi if hi > lo else lo + 1)
    mesh = ax.pcolormesh(_edges_index(xs.size), _edges_index(ys.size), z, cmap=cmap, norm=norm,
                         shading="flat")
    handles = []
    for j, i in zip(*np.nonzero(bad), strict=True):
        ax.add_patch(Rectangle((i - 0.5, j - 0.5), 1, 1, **_HATCH))
    if bad.any():
        handles.append(Patch(**{**_HATCH, "linewidth": 0.5}, label=_NO_VALUE))
    ax.figure.colorbar(mesh, ax=ax, label=_quantity_label(value) if label is None else label)
    if contour_q is not None and "q" in table.columns and xs.size > 1 and ys.size > 1:
        qz = grid(table["q"])
        if np.isfinite(qz).all() and qz.min() < contour_q < qz.max():
            ax.contour(np.arange(xs.size), np.arange(ys.size), qz, levels=[contour_q],
                       colors="w", linewidths=2.5)
            ax.contour(np.arange(xs.size), np.arange(ys.size), qz, levels=[contour_q],
                       colors="k", linewidths=1.0, linestyles="--")
            handles.append(Line2D([], [], color="k", linewidth=1.0, linestyle="--",
                                  label=f"q = {contour_q:g}: solid-fluid transition"))
    ax.set_xticks(np.arange(xs.size), [f"{v:g}" for v in xs])
    ax.set_yticks(np.arange(ys.size), [f"{v:g}" for v in ys])
    ax.set_xlim(-0.5, xs.size - 0.5)
    ax.set_ylim(-0.5, ys.size - 0.5)
    ax.set_xlabel(_quantity_label(x))
    ax.set_ylabel(_quantity_label(y))
    return ax, handles


#: Heat maps :func:`save_phase_diagrams` draws by default: column, colour map, log scale,
#: centred on zero.
SWEEP_MAPS = (("q", "viridis", False, False), ("d_eff", "magma", True, False),
              ("sigma_n_int", "RdBu_r", False, True), ("sigma_n_total", "RdBu_r", False, True),
              ("tau_m", "viridis", True, False), ("eta_eff", "viridis", True, False))


def save_phase_diagrams(path, table, *, maps=SWEEP_MAPS, dpi=100):
    """Write heat maps of a sweep table over (v0, p0) as one PNG, atomically.

    Each panel is :func:`phase_diagram` of one column (seeds averaged, not
    reached or undefined points hatched, the q = 3.813 contour dashed), titled
    with the quantity in words and its colour bar with its unit; one legend
    under the panels says what the hatching and the dashed line are. Columns
    the table lacks are skipped. Stress maps are centred on zero (red
    contractile).

    Parameters
    ----------
    path : path
        Output ``.png``.
    table : pandas.DataFrame
        Rows of :func:`tfminfer.sweep.run_sweep`.
    maps : sequence of (column, cmap, log, centred)
        ``centred``: symmetric colour limits about zero (stresses).
    dpi : int

    Returns
    -------
    pathlib.Path

    Raises
    ------
    InputError
        When the table is empty, has none of the columns, or holds several
        values of ``dr`` or ``a0`` (a map over (v0, p0) would average them as if
        they were seeds: draw each value's rows separately).
    """
    fig = _phase_figure(table, maps)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    return atomic_write_bytes(path, buf.getvalue())


def _phase_figure(table, maps):
    """The figure :func:`save_phase_diagrams` writes."""
    from matplotlib.figure import Figure

    if len(table) == 0:
        raise InputError("the sweep table is empty: run the sweep first")
    for extra in ("dr", "a0"):
        if extra in table.columns and table[extra].nunique() > 1:
            raise InputError(
                f"the sweep table holds {table[extra].nunique()} values of {extra}; the maps "
                f"are over (v0, p0): draw each {extra} separately, e.g. "
                f"save_phase_diagrams(path, table[table.{extra} == value])")
    chosen = [m for m in maps if m[0] in getattr(table, "columns", ())]
    if not chosen:
        raise InputError(f"the sweep table has none of the columns {[m[0] for m in maps]}; "
                         "pass the table run_sweep wrote")
    cols = min(3, len(chosen))
    rows = -(-len(chosen) // cols)
    fig = Figure(figsize=(5.2 * cols, 4.2 * rows), layout="constrained")
    legend = {}
    for k, (col, cmap, log, centred) in enumerate(chosen):
        ax = fig.add_subplot(rows, cols, k + 1)
        values = np.asarray(table[col], dtype=float)
        finite = np.abs(values[np.isfinite(values)])
        span = float(finite.max()) if finite.size and finite.max() > 0 else 1.0
        words, unit = SWEEP_QUANTITIES.get(col, (col, None))
        _, handles = _phase_diagram(
            table, col, x="p0", y="v0", ax=ax, cmap=cmap, log=log, contour_q=3.813,
            label=col if unit is None else f"[{unit}]", vmin=-span if centred else None,
            vmax=span if centred else None)
        legend.update({h.get_label(): h for h in handles})
        ax.set_title(words)
    if legend:
        fig.legend(handles=list(legend.values()), loc="outside lower center",
                   ncols=len(legend), frameon=False)
    return fig


def correlation_curves(curves, *, ax=None, normalise=True, logx=False):
    """Time correlation functions ``C(tau)`` of several runs on one Axes (paper Fig. 4A).

    Parameters
    ----------
    curves : dict of str -> (lags, C)
        Legend label to lag times and correlation values (same length).
    ax : matplotlib.axes.Axes, optional
    normalise : bool
        Plot ``C(tau) / C(0)`` (the value at the first lag).
    logx : bool
        Logarithmic lag axis (the zero lag is left out).

    Returns
    -------
    matplotlib.axes.Axes
    """
    if not isinstance(curves, dict) or not curves:
        raise InputError("curves must be a non-empty dict of label -> (lags, C)")
    ax = _axes(ax)
    for name, pair in curves.items():
        try:
            lags, c = pair
        except (TypeError, ValueError):
            raise InputError(f"curves[{name!r}] must be a pair (lags, C)") from None
        lags = np.asarray(lags, dtype=float).ravel()
        c = np.asarray(c, dtype=float).ravel()
        if lags.shape != c.shape or lags.size == 0:
            raise InputError(f"curves[{name!r}]: lags and C must have the same non-zero length; "
                             f"got {lags.size} and {c.size}")
        if normalise:
            if not np.isfinite(c[0]) or c[0] == 0:
                raise InputError(f"curves[{name!r}]: C(0) = {c[0]} cannot normalise")
            c = c / c[0]
        if logx:
            keep = lags > 0
            lags, c = lags[keep], c[keep]
        ax.plot(lags, c, label=name)
    ax.axhline(0.0, color="k", linewidth=0.6)
    if logx:
        ax.set_xscale("log")
    ax.set_xlabel(r"lag $\tau$")
    ax.set_ylabel(r"$C(\tau)/C(0)$" if normalise else r"$C(\tau)$")
    ax.legend(fontsize="small")
    return ax


__all__ += ["correlation_curves", "phase_diagram", "save_phase_diagrams"]
