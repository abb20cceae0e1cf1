"""One pipeline from microscopy files to stress maps.

    boundary images --segment--> labels --extract--> CellNetwork --+
    traction files --read_traction--> TractionField ---------------+--> infer --> export

:func:`analyse_frame` takes one label image and one traction field in physical
units and returns the inference of that frame; :func:`run` does a whole
time-lapse: segmentation (or given labels), tracking, alignment of each
traction field with its frame, inference and export of per-cell, per-edge and
tissue tables, float32 TIFF maps, PNG figures and ``metadata.json``. The exported
``labels.tif`` is the label image each frame was analysed with, after the
extraction's repairs: label ``k`` is row ``cell == k - 1`` of ``cells.csv``,
whose ``cell_id`` is the input's own label.

Alignment: the image and the traction grid share a physical origin (pixel
``(row, col)`` of the image is centred at ``((col + 0.5) p, (row + 0.5) p)``;
traction coordinates are converted with their own pixel size when they are in
pixels) unless ``offset`` shifts the traction field. A traction field that does
not cover the tissue is an error that says by how much.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tfminfer.errors import InputError
from tfminfer.io import read_stack
from tfminfer.traction import TractionField

__all__ = ["FrameResult", "RunReport", "analyse_frame", "coarsen", "run"]

#: Plausible cell diameters [µm]; outside them the pixel size is almost surely wrong.
CELL_DIAMETER_RANGE_UM = (1.0, 1000.0)


@dataclass(frozen=True, eq=False)
class FrameResult:
    """One analysed frame: its labels, network, traction field and inference."""

    frame: int
    labels: np.ndarray
    network: object
    field: TractionField
    inference: object
    track_ids: np.ndarray
    extraction: object  # tfminfer.extract.ExtractionReport: repaired labels, repairs


@dataclass
class RunReport:
    """What :func:`run` did: frames analysed, files written, per-frame summaries."""

    out: Path
    frames: list = field(default_factory=list)
    files: list = field(default_factory=list)

    def summary(self) -> str:
        lines = [f"{len(self.frames)} frame(s) analysed; results in {self.out}"]
        for row in self.frames:
            lines.append(
                f"  frame {row['frame']}: {row['n_cells']} cells, tissue sigma_n = "
                f"{row['sigma_n']:.4g} {row['stress_unit']}, rank {row['rank']}, "
                f"{row['elements_used']} traction elements used")
        return "\n".join(lines)


def coarsen(field: TractionField, factor: int) -> TractionField:
    """Sum the forces of ``factor x factor`` blocks of elements into one element.

    Elements of an incomplete block at the far edges are dropped; a block with
    any masked element is masked.
    """
    if not isinstance(factor, (int, np.integer)) or factor < 1:
        raise InputError(f"the coarsening factor must be a positive integer; got {factor!r}")
    if factor == 1:
        return field
    ny, nx = (s // factor for s in field.shape)
    if ny == 0 or nx == 0:
        raise InputError(f"a grid of {field.element_size * factor:g} {field.length_unit} is "
                         f"larger than the traction field ({field.shape[1]} x "
                         f"{field.shape[0]} elements of {field.element_size:g})")
    f = field.forces()[: ny * factor, : nx * factor].reshape(ny, factor, nx, factor, 2)
    m = field.mask[: ny * factor, : nx * factor].reshape(ny, factor, nx, factor)
    h = field.element_size
    origin = (field.x[0] - h / 2, field.y[0] - h / 2)
    forces = f.sum(axis=(1, 3))
    return TractionField.from_forces(
        forces[..., 0], forces[..., 1], element_size=h * factor, length_unit=field.length_unit,
        traction_unit=field.traction_unit, origin=origin, mask=m.all(axis=(1, 3)),
        metadata={**field.metadata, "coarsened_by": int(factor)})


def _shifted(field, offset):
    if offset is None or (offset[0] == 0 and offset[1] == 0):
        return field
    return TractionField(x=field.x + offset[0], y=field.y + offset[1], tx=field.tx, ty=field.ty,
                         element_size=field.element_size, length_unit=field.length_unit,
                         traction_unit=field.traction_unit, mask=field.mask,
                         metadata={**field.metadata, "offset": list(map(float, offset))},
                         coverage=field.coverage)


def _check_cell_size(labels, pixel_size, source):
    n = int(np.unique(labels[labels > 0]).size)
    if n == 0:
        raise InputError(f"{source}: the label image has no cells")
    diameter = np.sqrt(4.0 * np.count_nonzero(labels) / n / np.pi) * pixel_size
    lo, hi = CELL_DIAMETER_RANGE_UM
    if not lo <= diameter <= hi:
        raise InputError(
            f"{source}: with pixel size {pixel_size:g} µm the cells are {diameter:.3g} µm across "
            f"(expected {lo:g}-{hi:g} µm for epithelial cells); check --pixel-size (µm per "
            "pixel of the image, not of the traction grid)")
    return diameter


def _check_coverage(network, field, source):
    lo = network.vertices.min(axis=0)
    hi = network.vertices.max(axis=0)
    xmin, xmax, ymin, ymax = field.extent
    miss = [("left", xmin - lo[0]), ("right", hi[0] - xmax), ("top", ymin - lo[1]),
            ("bottom", hi[1] - ymax)]
    worst = [(side, d) for side, d in miss if d > 2 * field.element_size]
    if worst:
        said = ", ".join(f"{d:.3g} {field.length_unit} on the {side}" for side, d in worst)
        raise InputError(
            f"{source}: the traction field (x {xmin:.4g}..{xmax:.4g}, y {ymin:.4g}..{ymax:.4g} "
            f"{field.length_unit}) does not cover the tissue (x {lo[0]:.4g}..{hi[0]:.4g}, "
            f"y {lo[1]:.4g}..{hi[1]:.4g}): it misses {said}. Check the pixel sizes of the image "
            "and of the traction grid, or pass an offset")


def analyse_frame(labels, field: TractionField, *, pixel_size, frame=0, track_ids=None,
                  outside="auto", tension_model="cell", method="lsmr", regularization=None,
                  prior="smooth", medium_reach=None, source="frame") -> FrameResult:
    """Extract the network of one label image and infer its mechanics.

    Parameters
    ----------
    labels : (Y, X) ndarray of int
        Label image (0 = no cell).
    field : TractionField
        In µm and Pa (or simulation units for synthetic data), aligned with the
        image (same physical origin).
    pixel_size : float
        Image pixel size [µm, or the field's length unit].
    outside : {"auto", "medium", "unknown"}
        ``"auto"``: edges next to label 0 border the medium, edges on the image
        border are beyond the field of view.
    tension_model, method, regularization, prior, medium_reach
        Passed to :func:`tfminfer.inference.infer`.

    Returns
    -------
    FrameResult
    """
    from tfminfer import inference
    from tfminfer.extract import extract_network

    unit = field.length_unit
    if unit == "um":
        _check_cell_size(labels, pixel_size, source)
    network, extraction = extract_network(labels, pixel_size=pixel_size, length_unit=unit)
    outside_edges = None if outside == "auto" else outside  # None: network.edge_outside
    _check_coverage(network, field, source)
    result = inference.infer(network, field, outside=outside_edges, tension_model=tension_model,
                             method=method, regularization=regularization, prior=prior,
                             medium_reach=medium_reach)
    ids = network.cell_ids if track_ids is None else np.asarray(track_ids)
    return FrameResult(frame, np.asarray(labels), network, field, result, ids, extraction)


def _read_stack(path, what):
    return read_stack(path, what=what)


def run(*, traction, out, pixel_size, images=None, labels=None, cell_diameter=None,
        traction_pixel_size=None, traction_units=None, traction_sign=1,
        traction_grid_step=None, offset=None,
        grid=None, frame_interval=None, outside="auto", tension_model="cell", method="lsmr",
        regularization="auto", prior="smooth", trust_pickle=False, figures=True,
        progress=False) -> RunReport:
    """Segment (or read labels), extract, align, infer and export a whole stack.

    Parameters
    ----------
    traction : path or list of paths
        One multi-frame traction file or one file per frame (any format of
        :func:`tfminfer.io.read_traction`).
    out : path
        Output folder.
    pixel_size : float
        Image pixel size [µm].
    images : path, optional
        Boundary-image TIFF (2-D or a (T, Y, X) stack) to segment.
    labels : path, optional
        Label image(s) instead of ``images`` (TIFF/PNG labels, Cellpose
        ``_seg.npy`` with ``trust_pickle``, skeletons; see
        :func:`tfminfer.io.read_segmentation`).
    cell_diameter : float, optional
        Expected cell diameter [µm] for segmentation; required with ``images``.
    traction_pixel_size : float, optional
        Pixel size [µm] of the traction file's coordinates when they are in
        pixels (default ``pixel_size``).
    traction_units, traction_sign, traction_grid_step
        Passed to the reader (``units=``, ``sign=``, ``grid_step=``: pixels
        between the points of a bare grid without coordinates, e.g. pyTFM).
    offset : (2,) float, optional
        Shift [µm] added to the traction coordinates.
    grid : float, optional
        Coarsen the traction grid to elements of this size [µm] (a whole
        multiple of its spacing) before inference.
    frame_interval : float, optional
        Time between frames [s] for the tissue time series.
    outside, tension_model, method, prior
        See :func:`analyse_frame`.
    regularization : None, float, "gcv", "lcurve" or "auto"
        Default "auto" (see :func:`tfminfer.inference.solve`): segmented
        geometry is never exact (vertices within about a pixel), and on
        synthetic images a smoothness prior with its weight from GCV raises the
        per-cell agreement markedly (``docs/validation``); None for the plain
        least-squares solution.
    figures : bool
        Write a PNG stress map with the traction quiver per frame.
    progress : bool
        Show a progress bar.

    Returns
    -------
    RunReport
    """
    import pandas as pd
    from tqdm.auto import tqdm

    from tfminfer import export
    from tfminfer.io import (
        read_traction_series,
        write_csv,
        write_label_tiff,
        write_map_tiff,
        write_metadata,
    )
    from tfminfer.tracking import track_labels

    if (images is None) == (labels is None):
        raise InputError("give either images (to segment) or labels, not both or neither")
    try:
        pixel_size = float(pixel_size)
    except (TypeError, ValueError):
        raise InputError(f"pixel_size must be a number of µm per pixel; got {pixel_size!r}") \
            from None
    if not np.isfinite(pixel_size) or pixel_size <= 0:
        raise InputError(f"pixel_size must be a positive number of µm per pixel; got {pixel_size}")
    out = Path(out)
    inputs = [images or labels] + ([traction] if isinstance(traction, (str, Path))
                                   else list(traction))
    if images is not None:
        from tfminfer.segment import segment

        if cell_diameter is None:
            raise InputError("segmenting images needs the expected cell diameter in µm "
                             "(cell_diameter / --cell-diameter)")
        raw = _read_stack(images, "boundary images")
        stack = np.stack([segment(frame, pixel_size=pixel_size, cell_diameter=cell_diameter)
                          for frame in tqdm(raw, disable=not progress, desc="segment")])
    else:
        from tfminfer.io import read_segmentation

        is_tiff = Path(labels).suffix.lower() in (".tif", ".tiff")
        raw = _read_stack(labels, "labels") if is_tiff else None
        if raw is not None and raw.shape[0] > 1:
            # A label stack keeps its ids (tracking matches cells by overlap anyway).
            if not np.issubdtype(raw.dtype, np.integer) or raw.min() < 0:
                raise InputError(f"{labels}: a label stack must hold non-negative integers; "
                                 f"got {raw.dtype}")
            stack = raw
        else:
            stack = read_segmentation(labels, trust=trust_pickle).labels[None]
    source = traction if isinstance(traction, (str, Path)) else list(traction)
    traction_pixels = traction_pixel_size
    try:
        fields = read_traction_series(source, units=traction_units,
                                      pixel_size=traction_pixel_size, sign=traction_sign,
                                      grid_step=traction_grid_step)
    except InputError as exc:
        if traction_pixel_size is not None or "pixel" not in str(exc):
            raise
        # Coordinates in pixels and no traction pixel size: the traction grid was
        # computed on images of the same camera (recorded in the metadata).
        traction_pixels = pixel_size
        fields = read_traction_series(source, units=traction_units, pixel_size=pixel_size,
                                      sign=traction_sign, grid_step=traction_grid_step)
    if len(fields) != len(stack):
        raise InputError(
            f"the image stack has {len(stack)} frame(s) but the traction input has "
            f"{len(fields)}; give one traction field per frame")
    tracks = track_labels(stack)
    out.mkdir(parents=True, exist_ok=True)
    report = RunReport(out=out)
    cells, edges, tissue = [], [], []
    maps = {name: [] for name in ("pressure", "tension", "sigma_n", "sigma_s")}
    repaired_stack = []
    factor = None
    for k in tqdm(range(len(stack)), disable=not progress, desc="infer"):
        f = _shifted(fields[k], offset)
        if grid is not None:
            ratio = grid / f.element_size
            factor = int(round(ratio))
            if factor < 1 or abs(ratio - factor) > 1e-6 * ratio:
                raise InputError(f"grid {grid:g} µm is not a whole multiple of the traction "
                                 f"spacing {f.element_size:g} µm")
            f = coarsen(f, factor)
        labels_k = stack[k]
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            res = analyse_frame(labels_k, f, pixel_size=pixel_size, frame=k, outside=outside,
                                tension_model=tension_model, method=method,
                                regularization=regularization, prior=prior,
                                source=f"frame {k}")
        for w in caught:  # say which frame a warning is about
            warnings.warn(f"frame {k}: {w.message}", w.category, stacklevel=2)
        net, inf = res.network, res.inference
        track_ids = np.array([tracks[k].get(int(c), -1) for c in net.cell_ids])
        cells.append(export.cell_table(inf, frame=k, track_ids=track_ids))
        edges.append(export.edge_table(inf, frame=k))
        tissue.append(export.tissue_row(inf, frame=k, time=None if frame_interval is None
                                        else k * frame_interval))
        repaired = res.extraction.labels  # cell index + 1, after the extraction's repairs
        repaired_stack.append(repaired)
        normal, _, shear = _components(inf.cell_stress)
        values = {"pressure": inf.pressure, "sigma_n": normal, "sigma_s": shear,
                  "tension": inf.cell_tension if inf.cell_tension is not None
                  else np.full(net.n_cells, np.nan)}
        for name, v in values.items():
            maps[name].append(export.per_cell_map(repaired, v))
        if figures:
            from tfminfer.plot import save_stress_map

            unit = "nN/µm" if f.length_unit == "um" else "sim"
            report.files.append(save_stress_map(
                out / f"stress_map_{k:04d}.png", net, inf.cell_stress, field=f,
                title=f"frame {k}: inferred normal stress [{unit}], tractions (arrows)"))
        report.frames.append({
            "frame": k, "n_cells": net.n_cells, "sigma_n": inf.tissue_stress.normal,
            "stress_unit": "nN/µm" if f.length_unit == "um" else "sim", "rank": inf.rank,
            "elements_used": inf.system.diagnostics.get("elements_used"),
        })
    report.files.append(write_label_tiff(out / "labels.tif", np.stack(repaired_stack),
                                                pixel_size=pixel_size,
                                                unit="um" if fields[0].length_unit == "um"
                                                else "sim"))
    report.files.append(write_csv(out / "cells.csv", pd.concat(cells)))
    report.files.append(write_csv(out / "edges.csv", pd.concat(edges)))
    report.files.append(write_csv(out / "tissue.csv", pd.DataFrame(tissue)))
    physical = fields[0].length_unit == "um"
    units = ({"pressure": "nN/um", "tension": "nN", "sigma_n": "nN/um", "sigma_s": "nN/um"}
             if physical else dict.fromkeys(maps, "sim"))
    for name, frames in maps.items():
        report.files.append(write_map_tiff(
            out / f"{name}.tif", np.stack(frames).squeeze(), pixel_size=pixel_size,
            unit="um" if physical else "sim", quantity=f"{name} [{units[name]}]"))
    parameters = {
        "pixel_size": pixel_size, "cell_diameter": cell_diameter,
        "traction_pixel_size": traction_pixels,
        "traction_units": traction_units, "traction_sign": traction_sign,
        "traction_grid_step_px": traction_grid_step,
        "offset_um": None if offset is None else list(map(float, offset)),
        "grid_um": grid, "coarsening_factor": factor, "frame_interval_s": frame_interval,
        "outside": outside, "tension_model": tension_model, "method": method,
        "regularization": regularization, "prior": prior,
        "segmented": images is not None,
    }
    report.files.append(write_metadata(
        out / "metadata.json", parameters=parameters,
        units={"length": "um", "traction": "Pa", "force": "nN", "tension": "nN",
               "pressure": "nN/um (= mN/m)", "stress": "nN/um (= mN/m)", "time": "s"}
        if physical else {"all": "simulation units (length sqrt(a0))"},
        inputs=inputs, extra={"frames": report.frames}))
    return report


def _components(stress):
    from tfminfer.stress import stress_components

    return stress_components(stress)
