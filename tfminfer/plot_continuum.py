"""Figures of continuum stress maps (:mod:`tfminfer.continuum`) beside cell-resolved stresses.

Plotting only; the maps and per-cell values come from :func:`tfminfer.continuum.bism`
and :func:`tfminfer.inference.infer` (or any per-cell values on a label image).
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from tfminfer.continuum import StressMap
from tfminfer.errors import InputError

__all__ = ["COMPONENTS", "side_by_side"]

#: Map components and their axis names.
COMPONENTS = {"sn": "σn", "ss": "max shear", "sxx": "σxx", "syy": "σyy", "sxy": "σxy"}


def side_by_side(stress_map: StressMap, labels, cell_values, *, pixel_size, cell_labels=None,
                 component="sn", titles=("continuum (BISM)", "cell-resolved"), vmax=None,
                 figsize=(10.0, 4.4)):
    """The continuum map and a per-cell map of one stress component, on one colour scale.

    Parameters
    ----------
    stress_map : StressMap
    labels : (H, W) array_like of int
        Label image (0 = no cell) in the map's frame, pixel ``[0, 0]`` at the origin.
    cell_values : (K,) array_like of float
        The per-cell value of the same component [stress unit]; NaN is drawn grey.
    pixel_size : float
        Pixel side [the map's length unit].
    cell_labels : (K,) array_like of int, optional
        The label of each value; default ``1 .. K``.
    component : {"sn", "ss", "sxx", "syy", "sxy"}
    titles : (str, str)
    vmax : float, optional
        Half-range of the symmetric colour scale; default the 98th percentile of
        ``|values|`` over both panels.
    figsize : (float, float)

    Returns
    -------
    matplotlib.figure.Figure
    """
    if component not in COMPONENTS:
        raise InputError(f"side_by_side component must be one of {sorted(COMPONENTS)}; got "
                         f"{component!r}")
    labels = np.asarray(labels)
    values = np.asarray(cell_values, dtype=float)
    ids = (np.arange(1, values.size + 1) if cell_labels is None
           else np.asarray(cell_labels, dtype=np.int64))
    if labels.ndim != 2 or ids.shape != values.shape:
        raise InputError(f"side_by_side: expected a 2-D label image and one label per value; "
                         f"got labels of shape {labels.shape}, {values.size} values and "
                         f"{ids.size} labels")
    lookup = np.full(int(max(labels.max(initial=0), ids.max(initial=0))) + 1, np.nan)
    lookup[ids] = values
    cells = np.where(labels > 0, lookup[np.clip(labels, 0, lookup.size - 1)], np.nan)
    field = getattr(stress_map, component)
    if vmax is None:
        both = np.concatenate([np.abs(field[np.isfinite(field)]),
                               np.abs(cells[np.isfinite(cells)])])
        vmax = float(np.percentile(both, 98)) if both.size else 1.0
    vmax = vmax if vmax > 0 else 1.0
    vmin = 0.0 if component == "ss" else -vmax
    cmap = plt.get_cmap("magma" if component == "ss" else "RdBu_r").with_extremes(bad="0.8")
    x0, x1, y0, y1 = stress_map.grid.extent
    h, w = labels.shape
    fig, axes = plt.subplots(1, 2, figsize=figsize, constrained_layout=True, sharex=True,
                             sharey=True)
    image = None
    for ax, data, extent, title in (
            (axes[0], field, (x0, x1, y1, y0), titles[0]),
            (axes[1], cells, (0.0, w * pixel_size, h * pixel_size, 0.0), titles[1])):
        image = ax.imshow(np.ma.masked_invalid(data), extent=extent, cmap=cmap, vmin=vmin,
                          vmax=vmax, interpolation="nearest")
        ax.set_title(title)
        ax.set_xlabel(f"x [{_length(stress_map)}]")
        ax.set_aspect("equal")
    axes[0].set_ylabel(f"y [{_length(stress_map)}]")
    fig.colorbar(image, ax=axes, shrink=0.85,
                 label=f"{COMPONENTS[component]} [{stress_map.unit}]")
    return fig


def _length(stress_map):
    return "µm" if stress_map.length_unit == "um" else "sim"
