"""Results a biologist can open: per-cell, per-edge and tissue tables, per-cell maps.

Every table names its units in its column names (``_um``, ``_nN``,
``_nN_per_um`` for physical data, ``_sim`` for simulation units).
:func:`per_cell_map` paints a per-cell quantity onto the label image (NaN
outside cells). The files are written by :mod:`tfminfer.io`: tables with
:func:`~tfminfer.io.write_csv`, maps with :func:`~tfminfer.io.write_map_tiff`
(float32, ImageJ calibration, so Fiji shows lengths in µm), ``metadata.json``
with :func:`~tfminfer.io.write_metadata`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from tfminfer import stress as st
from tfminfer.network import cell_areas, cell_centroids, cell_perimeters, edge_lengths

__all__ = [
    "cell_columns",
    "cell_table",
    "edge_columns",
    "edge_table",
    "per_cell_map",
    "tissue_columns",
    "tissue_row",
]

def cell_table(result, *, frame=0, track_ids=None):
    """Per-cell results of one frame as a DataFrame.

    Columns: frame, cell, cell_id (label), track_id, then :func:`cell_columns`
    (geometry, pressure and tension (cell model) with their standard errors,
    stresses), boundary, uncertain, and for traction inference prior_dominated
    (values decided more by the regularisation than by the data).
    """
    net = result.network
    data = {
        "frame": frame,
        "cell": np.arange(net.n_cells),
        "cell_id": net.cell_ids,
        "track_id": net.cell_ids if track_ids is None else np.asarray(track_ids),
    }
    data.update(cell_columns(net, result.pressure, result.cell_stress,
                             cell_tension=result.cell_tension,
                             pressure_stderr=result.pressure_stderr,
                             cell_tension_stderr=result.cell_tension_stderr,
                             units=result.units))
    data.update({"boundary": net.boundary, "uncertain": result.uncertain})
    prior = getattr(result, "prior_dominated", None)  # traction inference only
    if prior is not None:
        data["prior_dominated"] = prior
    return pd.DataFrame(data)


def cell_columns(network, pressure, stress, *, cell_tension=None, pressure_stderr=None,
                 cell_tension_stderr=None, units=None):
    """The per-cell columns shared by results and ground-truth tables, named with their units.

    Parameters
    ----------
    network : CellNetwork
    pressure : (C,) array_like
    stress : (C, 2, 2) array_like
        Cell stress tensors.
    cell_tension, pressure_stderr, cell_tension_stderr : (C,) array_like, optional
        Left out when None.
    units : Units, optional
        Of the mechanical columns (default ``network.units``; e.g. its
        ``relative()`` for shape-only results); geometry uses ``network.units``.

    Returns
    -------
    dict of str -> (C,) ndarray
        centroid_x, centroid_y, area, perimeter, shape_index, pressure
        (+ stderr), tension (+ stderr), sigma_xx, sigma_xy, sigma_yy,
        sigma_n, sigma_s; units from ``network.units``.
    """
    g = network.units
    u = units or g
    centroids = cell_centroids(network)
    areas = cell_areas(network)
    perims = cell_perimeters(network)
    stress = np.asarray(stress)
    normal, _, shear = st.stress_components(stress)
    data = {
        g.column("centroid_x", "length"): centroids[:, 0],
        g.column("centroid_y", "length"): centroids[:, 1],
        g.column("area"): areas,
        g.column("perimeter", "length"): perims,
        "shape_index": perims / np.sqrt(areas),
        u.column("pressure"): pressure,
    }
    optional = ((u.column("pressure_stderr", "pressure"), pressure_stderr),
                (u.column("tension"), cell_tension),
                (u.column("tension_stderr", "tension"), cell_tension_stderr))
    data.update({name: v for name, v in optional if v is not None})
    data.update(_stress_columns(u, stress[:, 0, 0], stress[:, 0, 1], stress[:, 1, 1], normal,
                                shear))
    return data


def tissue_columns(units, tissue):
    """The tissue-stress columns of a time-series row: tensor, normal, shear and area."""
    t = tissue
    return _stress_columns(units, t.tensor[0, 0], t.tensor[0, 1], t.tensor[1, 1], t.normal,
                           t.shear) | {units.column("area"): t.area}


def _stress_columns(units, xx, xy, yy, normal, shear):
    names = ("sigma_xx", "sigma_xy", "sigma_yy", "sigma_n", "sigma_s")
    values = (xx, xy, yy, normal, shear)
    return {units.column(n, "stress"): v for n, v in zip(names, values, strict=True)}


def edge_table(result, *, frame=0):
    """Per-edge results of one frame: vertices, cells on each side, length, curvature,
    tension (with its standard error when the model estimates edge tensions)."""
    net = result.network
    data = {"frame": frame} | edge_columns(net, result.edge_tension, units=result.units)
    data["medium"] = result.medium
    if result.edge_tension_stderr is not None:
        data[result.units.column("tension_stderr", "tension")] = result.edge_tension_stderr
    return pd.DataFrame(data)


def edge_columns(network, edge_tension, *, units=None):
    """The per-edge columns shared by results and ground-truth tables.

    Parameters
    ----------
    network : CellNetwork
    edge_tension : (E,) array_like
    units : Units, optional
        Of the tension (default ``network.units``).

    Returns
    -------
    dict of str -> (E,) ndarray
        edge, srce, trgt, cell_left, cell_right, chord length, signed
        curvature (0 = straight), tension.
    """
    g = network.units
    return {
        "edge": np.arange(network.n_edges),
        "srce": network.edges[:, 0],
        "trgt": network.edges[:, 1],
        "cell_left": network.edge_cells[:, 0],
        "cell_right": network.edge_cells[:, 1],
        g.column("length"): edge_lengths(network),
        g.column("curvature"): network.edge_curvatures,
        (units or g).column("tension"): np.asarray(edge_tension),
    }


def tissue_row(result, *, frame=0, time=None):
    """Tissue-level mean stress of one frame as a dict (one row of the time series)."""
    net = result.network
    u = result.units
    t = result.tissue_stress
    row = {"frame": frame}
    if time is not None:
        row[u.column("time")] = time
    row.update(tissue_columns(u, t))
    row.update({
        "n_cells": net.n_cells,
        "rank": -1 if result.rank is None else result.rank,
        "condition": result.condition,
        "residual_rms": float(np.sqrt(np.mean(result.residual**2)))
        if result.residual.size else 0.0,
    })
    return row


def per_cell_map(labels, values, *, cell_of_label=None):
    """Image of a per-cell quantity: each pixel takes its cell's value, NaN outside.

    Parameters
    ----------
    labels : (Y, X) ndarray of int
        Label image; label ``l`` belongs to cell ``cell_of_label[l]`` (default
        ``l - 1``), ``-1`` or 0-labels give NaN.
    values : (C,) array_like
    cell_of_label : (max_label + 1,) array_like of int, optional

    Returns
    -------
    (Y, X) float32 ndarray
    """
    labels = np.asarray(labels)
    values = np.asarray(values, dtype=np.float64)
    if cell_of_label is None:
        cell_of_label = np.arange(int(labels.max(initial=0)) + 1) - 1
    cell_of_label = np.asarray(cell_of_label)
    lookup = np.full(cell_of_label.size, np.nan)
    ok = (cell_of_label >= 0) & (cell_of_label < values.size)
    lookup[ok] = values[cell_of_label[ok]]
    return lookup[labels].astype(np.float32)
