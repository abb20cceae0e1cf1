"""One pipeline from microscopy files to stress maps, in three typed steps.

    boundary images --segment--> labels --extract--> CellNetwork --+
    traction files --read_traction--> TractionField ---------------+--> infer --> export

- :func:`load_experiment` reads the inputs into an :class:`Experiment`: the
  label stack (segmented from boundary images, or read from labels of any
  tool) and one traction field per frame, aligned with the image and coarsened
  as asked;
- :func:`analyse` extracts each frame's network, infers its mechanics and
  tracks cells across frames, returning :class:`Results` (per-frame results
  and the tables);
- :func:`write_results` writes the tables, calibrated TIFF maps, PNG figures
  and ``metadata.json`` into a folder.

:func:`run` chains the three. Every option lives in one frozen
:class:`Options` (defaults defined there only; the CLI builds one from its
flags), and :func:`analyse_frame` is the per-frame step for callers that
already have a label image and a traction field. The exported ``labels.tif`` is
the label image each frame was analysed with, after the extraction's repairs:
label ``k`` is row ``cell == k - 1`` of ``cells.csv``, whose ``cell_id`` is the
input's own label.

Alignment: the image and the traction grid share a physical origin (pixel
``(row, col)`` of the image is centred at ``((col + 0.5) p, (row + 0.5) p)``;
traction coordinates are converted with their own pixel size when they are in
pixels) unless ``offset`` shifts the traction field. A traction field that does
not cover the tissue is an error that says by how much.
"""

from __future__ import annotations

import dataclasses
import glob
import io
import itertools
import json
import threading
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from threadpoolctl import threadpool_limits
from tqdm.auto import tqdm

from tfminfer import _allocator, _checks, export, inference
from tfminfer._atomic import atomic_write_bytes
from tfminfer._output_folder import check_replaceable, replacing_folder
from tfminfer.attenuation import corrected_infer
from tfminfer.continuum import StressMap, bism, cell_averages
from tfminfer.errors import InputError
from tfminfer.extract import DEFAULT_AREA_TOLERANCE, ExtractionReport, extract_network
from tfminfer.frames import (
    LabelFrames,
    RepeatedFrame,
    SegmentedFrames,
    TractionFrames,
    coarsen,
)
from tfminfer.fttc import FttcOptions
from tfminfer.io import (
    file_sha256,
    write_csv,
    write_label_tiff,
    write_map_tiff,
    write_metadata,
    write_traction_csv,
)
from tfminfer.io.images import open_stack, resolve_calibration
from tfminfer.io.segmentations import KINDS as SEGMENTATION_KINDS
from tfminfer.io.tiff import tiff_pixel_size
from tfminfer.movie import (
    frame_record,
    open_record,
    record_field,
    record_network,
    record_stress_map,
    record_table,
    record_units,
    run_movie,
)
from tfminfer.network import CellNetwork, Outside, cell_areas
from tfminfer.point_spread import PSF_MAX, PsfEstimate, estimate_psf
from tfminfer.shape_inference import ShapeInference, infer_from_shape
from tfminfer.tracking import iter_tracks
from tfminfer.traction import TractionField
from tfminfer.units import PHYSICAL, units_of
from tfminfer.workers import run_tasks

__all__ = [
    "CalibrationWarning",
    "Experiment",
    "FrameResult",
    "Options",
    "Results",
    "RunReport",
    "analyse",
    "analyse_frame",
    "coarsen",
    "compute_tractions",
    "file_calibration",
    "load_experiment",
    "run_positions",
    "run",
    "write_results",
]

#: Plausible cell diameters [µm]; outside them the pixel size is almost surely wrong.
CELL_DIAMETER_RANGE_UM = (1.0, 1000.0)
#: A traction element wider than this many cell diameters cannot resolve cells (a
#: mistyped traction pixel size scales the elements with the field).
MAX_ELEMENT_PER_CELL = 4.0
#: ``metadata.json``'s ``format`` of a results folder (an --out that may be replaced).
RESULTS_FORMAT = "tfminfer-results/1"
# What replaces an output folder, and what an earlier one looks like.
RESULTS_FOLDER = {"format": RESULTS_FORMAT, "what": "results",
                  "legacy_keys": ("tfminfer_version", "parameters", "frames")}
#: ``metadata.json``'s ``format`` of a folder of tractions computed from displacements.
TRACTIONS_FORMAT = "tfminfer-tractions/1"
#: Largest traction grid [elements] whose continuum map uses the smoothness prior; larger
#: grids use BISM's independent prior (memory: see _continuum).
CONTINUUM_SMOOTH_MAX = 300 * 300
#: Frames with more cells estimate the point-spread width on a central window of this many.
PSF_WINDOW_CELLS = 6000
#: Most cells of a frame whose inference is corrected for junction-position errors
#: (``Options.junction_error``): the correction's cost grows faster than the tissue (3, 25
#: and 103 s for 400, 1 600 and 3 200 cells, docs/validation/attenuation.md).
ATTENUATION_MAX_CELLS = 2000
#: Largest relative difference between a pixel size or frame interval given and the file's
#: own before a CalibrationWarning.
CALIBRATION_RTOL = 0.01
#: What ``Options.outside`` may say.
OUTSIDE = ("auto", "medium", "unknown")
_MAPS = ("pressure", "tension", "sigma_n", "sigma_s")


@dataclass(frozen=True, kw_only=True)
class Options:
    """Every option of an analysis, checked once; the CLI's flags map one to one.

    Parameters
    ----------
    pixel_size : float
        Image pixel size [µm].
    cell_diameter : float, optional
        Expected cell diameter [µm] for segmentation; required with images.
    traction_pixel_size : float, optional
        Pixel size [µm] of the traction file's coordinates when they are in
        pixels (default ``pixel_size``: a traction grid computed on images of
        the same camera).
    traction_units : str, optional
        Unit of the tractions in the file (Pa, kPa, nN/um2); default: the
        file's own, else Pa.
    traction_sign : {1, -1}
        -1 for files that store the substrate's force on the cells.
    traction_grid_step : float, optional
        Pixels between the points of a bare grid without coordinates (pyTFM).
    traction_image_shape : (int, int), optional
        ``(height, width)`` [px] of the image a bare grid was computed on (pyTFM: the grid
        step is then ``mean(H / ny, W / nx)``); instead of ``traction_grid_step``.
    traction_variables : dict, optional
        Which variables or columns of the traction (or displacement) files hold what:
        ``{"tx": "Tx", "ty": "Ty", "x": ..., "y": ...}`` (``"ux"``, ``"uy"`` for
        displacements); default: recognised by name.
    offset : (float, float), optional
        Shift [µm] added to the traction coordinates.
    grid : float, optional
        Coarsen the traction grid to elements of this size [µm] (a whole
        multiple of its spacing) before inference.
    frame_interval : float, optional
        Time between frames [s] for the tissue time series.
    outside : {"auto", "medium", "unknown"}
        ``"auto"``: what the extraction found (label 0 is the medium, the image
        border the unknown beyond the field of view); otherwise every outer
        edge is the medium, or every outer edge is unknown.
    medium_reach : float, optional
        Medium tractions within this distance [µm] of the tissue count for the
        nearest tissue element (:func:`tfminfer.inference.grid_system`);
        default five traction elements.
    psf : "auto" or float
        Standard deviation of the TFM point spread [µm] that the forward
        model applies (:mod:`tfminfer.forcebalance`); 0 for exact tractions.
        "auto" (default) estimates it once, on the first frame, by
        cross-validation (:func:`tfminfer.point_spread.estimate_psf`) and uses
        it for every frame; the estimate is written to ``metadata.json``.
    subpixel : bool, optional
        Locate junctions to a fraction of a pixel: on the membranes' intensity
        ridges when the labels were segmented from boundary images, else on
        the traced label boundaries (:func:`tfminfer.extract.extract_network`);
        False keeps pixel corners. None (default): on for traction-based
        inference (validated: ``docs/validation/pipeline.md``); for shape-only
        inference on when the labels were segmented from membrane images
        (junctions and arcs fitted together on the ridges: median tension
        correlation through images 0.84 against 0.39 at the pixel corners) and
        off for label files, where fitting the label boundaries measured worse
        (``docs/validation/shape_inference.md``).
    outline_tolerance : float, optional
        How closely [px] colony outlines at the medium follow the cells
        (default: the extraction's, 1 px; in shape-only analyses the fitted
        arcs follow them instead).
    area_tolerance : float
        Cells whose polygon area differs from their pixel area by more than
        this fraction are flagged ``misshapen`` in ``cells.csv``.
    label_kind : str
        What a ``labels`` file holds (:func:`tfminfer.io.read_segmentation`
        kinds; "auto" detects it). A pyTFM mask ("pytfm") also gives the
        traction integration area, which then sets the first-moment rows.
    boundary_value, outline_value : int, optional
        Pixel values in a ``labels`` file of the cell boundaries (skeleton, boundary
        image, pyTFM mask; default: the nonzero pixels, pyTFM's 2) and of a pyTFM mask's
        traction-area outline (default 1) (:func:`tfminfer.io.read_segmentation`).
    max_gap : int, optional
        Gaps [px] in drawn boundaries to close (``read_segmentation``'s; default: 0, 3 for
        boundary images).
    shape_prior : bool
        Fit the paper's shape model with per-cell deviations instead of the
        smoothness prior (:mod:`tfminfer.shape_prior`); excludes
        ``regularization``.
    junction_error : float, optional
        Standard deviation [px] of each coordinate of the junctions found: given, the
        attenuation of tensions and stresses by these errors is corrected
        (:func:`tfminfer.attenuation.corrected_infer`; 0.11 px,
        ``attenuation.JUNCTION_STD_PX``, was measured for sub-pixel junctions at about
        20 px per cell). Off by default; it needs sub-pixel junctions, and frames of
        more than :data:`ATTENUATION_MAX_CELLS` cells are inferred without it, with a
        warning. Validated in ``docs/validation/attenuation.md`` (the solid tissue's mean
        stress from 4-7 % to 0.5-3.5 % low at SNR 10 and above).
    tension_model, method, prior
        Passed to :func:`tfminfer.inference.infer`.
    regularization : None, float, "gcv", "lcurve" or "auto"
        Default "auto" (see :func:`tfminfer.inference.solve`): segmented
        geometry is never exact (vertices within about a pixel), and on
        synthetic images a smoothness prior with its weight from GCV raises the
        per-cell agreement markedly (``docs/validation``); None for the plain
        least-squares solution.
    trust_pickle : bool
        Allow Cellpose ``_seg.npy`` files (pickles: only for files you made).
    fttc : tfminfer.fttc.FttcOptions, optional
        The gel and FTTC settings, to compute each frame's tractions from substrate
        displacements (``load_experiment(displacements=...)``).
    displacement_units : str, optional
        Unit of the displacements in the files ("px" for PIVlab, pyTFM and ImageJ PIV,
        "um"); default: what the file says. Pixels are converted with
        ``traction_pixel_size`` (default ``pixel_size``).
    continuum : bool
        Also map the stress of the tissue as a continuum from the tractions (BISM,
        :func:`tfminfer.continuum.bism`: free edge for a colony, unknown where the field
        of view cuts the tissue), with its posterior standard deviation: maps
        ``continuum_*.tif`` on the traction grid, the map averaged over each cell in
        ``cells.csv`` beside the cell-resolved stresses, and a side-by-side figure.
    figures : bool
        Write a PNG stress map with the traction quiver per frame.
    """

    pixel_size: float
    cell_diameter: float | None = None
    traction_pixel_size: float | None = None
    traction_units: str | None = None
    traction_sign: int = 1
    traction_grid_step: float | None = None
    traction_image_shape: tuple[int, int] | None = None
    traction_variables: dict | None = None
    offset: tuple[float, float] | None = None
    grid: float | None = None
    frame_interval: float | None = None
    outside: str = "auto"
    medium_reach: float | None = None
    psf: object = "auto"
    subpixel: bool | None = None
    outline_tolerance: float | None = None
    area_tolerance: float = DEFAULT_AREA_TOLERANCE
    label_kind: str = "auto"
    boundary_value: int | None = None
    outline_value: int | None = None
    max_gap: int | None = None
    tension_model: str = "cell"
    method: str = "lsmr"
    regularization: object = "auto"
    prior: str = "smooth"
    shape_prior: bool = False
    junction_error: float | None = None
    trust_pickle: bool = False
    fttc: FttcOptions | None = None
    displacement_units: str | None = None
    continuum: bool = True
    figures: bool = True

    def __post_init__(self):
        put = object.__setattr__
        put(self, "pixel_size", _checks.positive_float(self.pixel_size, "pixel_size",
                                                       unit="µm per pixel"))
        for name, unit in (("cell_diameter", "µm"), ("traction_pixel_size", "µm per pixel"),
                           ("traction_grid_step", "pixels"), ("grid", "µm"),
                           ("frame_interval", "s")):
            value = getattr(self, name)
            if value is not None:
                put(self, name, _checks.positive_float(value, name, unit=unit))
        if self.medium_reach is not None:
            put(self, "medium_reach", _checks.nonnegative_float(self.medium_reach,
                                                                "medium_reach", unit="µm"))
        if isinstance(self.traction_sign, bool) or self.traction_sign not in (1, -1):
            raise InputError(f"traction_sign must be 1 or -1; got {self.traction_sign!r}")
        put(self, "traction_sign", int(self.traction_sign))
        if self.traction_units is not None and not isinstance(self.traction_units, str):
            raise InputError(f"traction_units must be a unit name such as 'Pa' or 'kPa'; got "
                             f"{self.traction_units!r}")
        if self.offset is not None:
            put(self, "offset", _checks.finite_pair(self.offset, "offset", unit="µm"))
        if self.traction_image_shape is not None:
            put(self, "traction_image_shape", tuple(self.traction_image_shape))
        if self.traction_variables is not None:
            if not isinstance(self.traction_variables, dict):
                raise InputError(f"traction_variables must be a dict such as {{'tx': 'Tx'}}; "
                                 f"got {self.traction_variables!r}")
            put(self, "traction_variables", dict(self.traction_variables))
        _checks.choice(self.outside, "outside", OUTSIDE)
        _checks.choice(self.tension_model, "tension_model", inference.TENSION_MODELS)
        _checks.choice(self.method, "method", inference.METHODS)
        _checks.choice(self.prior, "prior", inference.PRIORS)
        if isinstance(self.regularization, str):
            _checks.choice(self.regularization, "regularization", inference.WEIGHT_RULES)
        elif self.regularization is not None:
            put(self, "regularization", _checks.nonnegative_float(
                self.regularization, "regularization", fix="give a weight >= 0, None, "
                f"or one of {', '.join(inference.WEIGHT_RULES)}"))
        if self.psf != "auto":
            put(self, "psf", _checks.nonnegative_float(
                self.psf, "psf", unit="µm", fix="give a width >= 0 in µm or 'auto'"))
        if self.outline_tolerance is not None:
            put(self, "outline_tolerance", _checks.nonnegative_float(
                self.outline_tolerance, "outline_tolerance", unit="px"))
        put(self, "area_tolerance", _checks.positive_float(self.area_tolerance,
                                                           "area_tolerance", unit="fraction"))
        _checks.choice(self.label_kind, "label_kind", SEGMENTATION_KINDS)
        for name in ("boundary_value", "outline_value", "max_gap"):
            value = getattr(self, name)
            if value is not None:
                put(self, name, _checks.positive_int(value, name, minimum=0))
        if self.subpixel is not None:
            _checks.flag(self.subpixel, "subpixel")
        _checks.flag(self.shape_prior, "shape_prior")
        if self.shape_prior and self.regularization is not None:
            raise InputError("shape_prior replaces the regularisation; set regularization=None "
                             "(--regularization none) with it")
        if self.junction_error is not None:
            put(self, "junction_error", _checks.nonnegative_float(
                self.junction_error, "junction_error", unit="px"))
            if self.subpixel is False:
                raise InputError("junction_error: the correction is for sub-pixel junctions "
                                 "(pixel corners are off by 0.5-0.8 px, beyond its range); "
                                 "drop subpixel=False (--no-subpixel) or junction_error")
        _checks.flag(self.trust_pickle, "trust_pickle")
        if self.fttc is not None and not isinstance(self.fttc, FttcOptions):
            raise InputError(f"fttc must be a tfminfer.fttc.FttcOptions (the gel); got "
                             f"{type(self.fttc).__name__}")
        if self.displacement_units is not None and not isinstance(self.displacement_units, str):
            raise InputError(f"displacement_units must be a unit name such as 'px' or 'um'; "
                             f"got {self.displacement_units!r}")
        _checks.flag(self.continuum, "continuum")
        _checks.flag(self.figures, "figures")

    def parameters(self) -> dict:
        """The options as written to ``metadata.json``, with units in the names."""
        return {
            "pixel_size": self.pixel_size, "cell_diameter": self.cell_diameter,
            "traction_units": self.traction_units, "traction_sign": self.traction_sign,
            "traction_grid_step_px": self.traction_grid_step,
            "traction_image_shape_px": (None if self.traction_image_shape is None
                                        else list(self.traction_image_shape)),
            "traction_variables": self.traction_variables,
            "offset_um": None if self.offset is None else list(self.offset),
            "grid_um": self.grid, "frame_interval_s": self.frame_interval,
            "outside": self.outside, "medium_reach_um": self.medium_reach,
            "psf_um": self.psf, "subpixel": self.subpixel,
            "outline_tolerance_px": self.outline_tolerance,
            "area_tolerance": self.area_tolerance, "label_kind": self.label_kind,
            "boundary_value": self.boundary_value, "outline_value": self.outline_value,
            "max_gap_px": self.max_gap, "tension_model": self.tension_model,
            "method": self.method, "regularization": self.regularization, "prior": self.prior,
            "shape_prior": self.shape_prior, "junction_error_px": self.junction_error,
            "fttc": None if self.fttc is None else self.fttc.parameters(),
            "displacement_units": self.displacement_units, "continuum": self.continuum,
        }


@dataclass(frozen=True, eq=False)
class Experiment:
    """The inputs of an analysis, opened: each frame is read when it is indexed.

    Attributes
    ----------
    labels : sequence of (Y, X) ndarray of int
        One label image per frame (0 = no cell), read
        (:class:`tfminfer.frames.LabelFrames`) or segmented
        (:class:`tfminfer.frames.SegmentedFrames`) when indexed; ``labels.shape`` is
        ``(T, Y, X)``. ``numpy.stack(list(labels))`` reads them all.
    fields : sequence of TractionField or None
        One per frame, aligned with the image (``offset``) and coarsened
        (``grid``), in µm and Pa (:class:`tfminfer.frames.TractionFrames`); None for
        every frame of a shape-only analysis and for the frames in ``missing``.
    inputs : list of Path
        The files read (their hashes go into ``metadata.json``).
    segmented : bool
        The labels were segmented from boundary images.
    traction_pixel_size : float or None
        Pixel size used for traction coordinates in pixels [µm] (of the first
        frame's field); None when the file's coordinates were physical.
    coarsening_factor : int or None
        Elements of the file per element of ``fields`` along each axis (first frame).
    area : (Y, X) ndarray of bool or None
        The traction integration area drawn with the labels (pyTFM masks), on
        the image's pixels; None when the labels gave none.
    images : sequence of (Y, X) ndarray, or None
        The boundary images the labels were segmented from
        (:func:`tfminfer.io.images.open_stack`).
    missing : list of int
        Frames not analysed: not chosen (``frames``), or without a traction field
        (skipped with ``skip_missing``).
    chosen : list of int or None
        The frames asked for (None: all).
    skip_missing : bool
        Frames without a traction field may be skipped.
    """

    labels: object
    fields: object
    inputs: list
    segmented: bool
    traction_pixel_size: float | None
    coarsening_factor: int | None
    area: np.ndarray | None = None
    images: object = None
    missing: list = field(default_factory=list)
    chosen: list | None = None
    skip_missing: bool = False


@dataclass(frozen=True, eq=False)
class FrameResult:
    """One analysed frame: its labels, network, extraction report, field, inference and
    continuum stress map (:func:`tfminfer.continuum.bism`; None without tractions or with
    ``Options.continuum`` False)."""

    frame: int
    labels: np.ndarray
    network: CellNetwork
    extraction: ExtractionReport
    field: TractionField | None
    inference: inference.Inference | ShapeInference
    track_ids: np.ndarray
    continuum: StressMap | None = None


@dataclass(frozen=True, eq=False)
class Results:
    """What :func:`analyse` found: per-frame results, the tables of the whole stack, and
    the point-spread estimate when ``Options.psf`` was "auto" (else None); ``records``
    are the frames as :func:`write_results` writes them."""

    frames: list
    cells: pd.DataFrame
    edges: pd.DataFrame
    tissue: pd.DataFrame
    psf: PsfEstimate | None = None
    records: list = field(default_factory=list, repr=False)


@dataclass
class RunReport:
    """What :func:`write_results` wrote: per-frame summaries and the files."""

    out: Path
    frames: list = field(default_factory=list)
    files: list = field(default_factory=list)

    def summary(self) -> str:
        lines = [f"{len(self.frames)} frame(s) analysed; results in {self.out}"]
        for row in self.frames:
            head = (f"  frame {row['frame']}: {row['n_cells']} cells, tissue sigma_n = "
                    f"{row['sigma_n']:.4g} {row['stress_unit']}, ")
            if "junctions_used" in row:
                lines.append(head + f"shape only, {row['junctions_used']} junctions balanced")
            else:
                rank = "rank not computed" if row["rank"] is None else f"rank {row['rank']}"
                lines.append(head + f"{rank} of {row['unknowns']} unknowns, "
                                    f"{row['elements_used']} traction elements used, "
                                    f"{row['undetermined_cells']} cells undetermined, "
                                    f"{row['prior_dominated']} decided by the prior")
        return "\n".join(lines)


# ------------------------------------------------------------------------- loading
def load_experiment(*, traction=None, options: Options, images=None, labels=None,
                    displacements=None, skip_missing=False, frames=None) -> Experiment:
    """Open the label stack (or the images to segment) and the traction fields.

    Frames are read (and segmented) when they are indexed, so that a movie is never
    held in memory whole; what can be checked without reading every frame is checked
    now: the files, the number of frames, missing frames, the calibration, and the
    first frame's traction field.

    Parameters
    ----------
    traction : path, list of paths or None
        One multi-frame traction file or one file per frame (any format of
        :func:`tfminfer.io.read_traction`; files with frame numbers in their names
        are ordered by them); None for shape-only inference
        (:mod:`tfminfer.shape_inference`: relative tensions and pressures
        from the curved membranes).
    options : Options
    images : path, optional
        Boundary images to segment: a TIFF (2-D or a (T, Y, X) stack), or anything
        :func:`tfminfer.io.images.open_stack` opens.
    labels : path, optional
        Label image(s) instead of ``images`` (TIFF/PNG labels, Cellpose
        ``_seg.npy`` with ``trust_pickle``, skeletons; see
        :func:`tfminfer.io.read_segmentation`).
    displacements : path or list of paths, optional
        Substrate displacement files instead of ``traction`` (any format of
        :func:`tfminfer.io.read_displacements`): each frame's tractions are computed by
        FTTC with ``options.fttc`` (the gel).
    skip_missing : bool
        Frames missing from numbered traction (or displacement) files are skipped (and recorded)
        instead of an error.
    frames : sequence of int, optional
        Analyse these frames only (0-based; the others are listed in ``missing``). A single
        label image then goes with each chosen frame of a traction series.

    Returns
    -------
    Experiment
    """
    if not isinstance(options, Options):
        raise InputError(f"options must be a tfminfer.pipeline.Options; got "
                         f"{type(options).__name__}")
    if (images is None) == (labels is None):
        raise InputError("give either images (to segment) or labels, not both or neither")
    _checks.flag(skip_missing, "skip_missing")
    area = raw = None
    _compare_calibration(images if images is not None else labels, options)
    if images is not None:
        raw = open_stack(images, what="boundary images")
        stack = _segmented_frames(images, raw, options)
    else:
        stack = LabelFrames(labels, kind=options.label_kind, trust=options.trust_pickle,
                            boundary_value=options.boundary_value,
                            outline_value=options.outline_value, max_gap=options.max_gap)
        area = stack.area
    # A folder or glob of frames is recorded as its files.
    inputs = list(raw.files) if images is not None else [Path(labels)]
    if traction is not None and displacements is not None:
        raise InputError("give traction files or displacement files, not both")
    if displacements is not None and options.fttc is None:
        raise InputError("tractions from displacements need the gel: options.fttc = "
                         "tfminfer.fttc.FttcOptions(young=..., poisson=..., thickness=...) "
                         "(--young, --poisson, --thickness)")
    chosen = None if frames is None else _frame_list(frames)
    if traction is None and displacements is None:
        return Experiment(labels=stack, fields=[None] * len(stack), inputs=inputs,
                          segmented=images is not None, traction_pixel_size=None,
                          coarsening_factor=None, area=area, images=raw,
                          missing=_not_chosen(chosen, len(stack), []), chosen=chosen,
                          skip_missing=skip_missing)
    if displacements is not None:
        read = {"units": options.displacement_units,
                "pixel_size": options.traction_pixel_size or options.pixel_size}
    else:
        read = {"units": options.traction_units, "pixel_size": options.traction_pixel_size,
                "image_pixel_size": options.pixel_size, "sign": options.traction_sign}
    read.update(grid_step=options.traction_grid_step, image_shape=options.traction_image_shape,
                variables=options.traction_variables)
    single = chosen is not None and len(stack) == 1
    fields = TractionFrames(
        traction if displacements is None else displacements,
        n_frames=None if single else len(stack), offset=options.offset, grid=options.grid,
        skip_missing=skip_missing, read=read,
        fttc=None if displacements is None else options.fttc)
    if single and len(fields) > 1:
        stack = RepeatedFrame(stack, len(fields))
        raw = None if raw is None else RepeatedFrame(raw, len(fields))
    missing = _not_chosen(chosen, len(fields), fields.missing)
    first = next((k for k in range(len(fields)) if k not in missing), None)
    if first is None:
        raise InputError("no frame is left to analyse: every chosen frame lacks a traction "
                         "file")
    field0 = fields[first]
    return Experiment(labels=stack, fields=fields, inputs=inputs + fields.inputs,
                      segmented=images is not None,
                      traction_pixel_size=field0.metadata.get("pixel_size_um"),
                      coarsening_factor=field0.metadata.get("coarsened_by", 1)
                      if options.grid is not None else None,
                      area=area, images=raw, missing=missing, chosen=chosen,
                      skip_missing=skip_missing)


def _frame_list(frames):
    try:
        chosen = sorted({_checks.positive_int(k, "frames", minimum=0) for k in frames})
    except TypeError:
        raise InputError(f"frames: expected frame indices (0-based), got {frames!r}") from None
    if not chosen:
        raise InputError("frames: give at least one frame index (0-based)")
    return chosen


def _not_chosen(chosen, n, missing):
    """The frames not analysed: those missing, and those not chosen."""
    if chosen is None:
        return list(missing)
    if chosen[-1] >= n:
        raise InputError(f"frames: the input has {n} frame(s) (0 to {n - 1}); got frame "
                         f"{chosen[-1]}")
    return sorted(set(missing) | (set(range(n)) - set(chosen)))


class CalibrationWarning(UserWarning):
    """A pixel size or frame interval given that differs from what the image file states;
    the value given is used."""


def file_calibration(path) -> dict:
    """The pixel size [µm] and frame interval [s] an image or label file states.

    Read from OME-XML, ImageJ metadata or a TIFF's resolution
    (:func:`tfminfer.io.images.open_stack`); files in other units (simulation units)
    or without a calibration state None.

    Returns
    -------
    dict
        ``pixel_size``, ``interval`` (float or None) and where each came from
        (``pixel_size_source``, ``interval_source``).
    """
    if not Path(path).is_dir() and not glob.has_magic(str(path)):
        _checks.regular_file(path, "images or labels")
    try:
        stack = open_stack(path, what="calibration")
    except InputError:
        # Not a stack of grey frames (an RGB skeleton, a Cellpose .npy): its ImageJ
        # calibration, if it is a TIFF.
        stated = tiff_pixel_size(path) if Path(path).suffix.lower() in (".tif", ".tiff") else None
        ok = stated is not None and stated[1] == PHYSICAL.key
        return {"pixel_size": stated[0] if ok else None,
                "pixel_size_source": f"{path} (ImageJ calibration)" if ok else None,
                "interval": None, "interval_source": None}
    return {"pixel_size": stack.pixel_size,
            "pixel_size_source": f"{path} ({stack.pixel_size_source or 'no calibration'})",
            "interval": stack.interval,
            "interval_source": f"{path} ({stack.interval_source or 'no frame interval'})"}


def _compare_calibration(path, options):
    """Warn when the pixel size or frame interval given differs from the file's."""
    cal = file_calibration(path)
    for name, stated, given, source, unit in (
            ("pixel_size", cal["pixel_size"], options.pixel_size, cal["pixel_size_source"], "µm"),
            ("frame_interval", cal["interval"], options.frame_interval, cal["interval_source"],
             "s")):
        _, message = resolve_calibration(stated, given, name=name, unit=unit, source=source,
                                         rtol=CALIBRATION_RTOL, required=False)
        if message:
            warnings.warn(message, CalibrationWarning, stacklevel=3)


def _segmented_frames(images, raw, options):
    if options.cell_diameter is None:
        raise InputError("segmenting images needs the expected cell diameter in µm "
                         "(cell_diameter / --cell-diameter)")
    # Segmentation's work arrays scale with the cell size in pixels: a cell larger than
    # the image is a wrong unit, not a tissue (1e4 µm on a 142 px image took 15.6 GB).
    diameter_px = options.cell_diameter / options.pixel_size
    if diameter_px > max(raw.shape[-2:]):
        raise InputError(
            f"{images}: --cell-diameter {options.cell_diameter:g} µm is {diameter_px:.3g} px "
            f"at {options.pixel_size:g} µm per pixel, larger than the image "
            f"({raw.shape[-1]} x {raw.shape[-2]} px); give the diameter in µm")
    return SegmentedFrames(raw, pixel_size=options.pixel_size,
                           cell_diameter=options.cell_diameter)


# ------------------------------------------------------------------------ analysis
def analyse(experiment: Experiment, *, options: Options, progress=False) -> Results:
    """Extract, infer and track every frame of an experiment, in this process, in memory.

    For movies use :func:`run`, which analyses the frames in parallel, writes them
    as they finish and resumes a killed run; both give the same results.
    Warnings raised while a frame is analysed are re-issued with the frame's
    number in front.

    Parameters
    ----------
    experiment : Experiment
        From :func:`load_experiment`.
    options : Options
        The same options the experiment was loaded with.
    progress : bool
        Show a progress bar.

    Returns
    -------
    Results
        Per-frame :class:`FrameResult` and the ``cells``, ``edges`` and
        ``tissue`` tables (units in the column names).
    """
    n = len(experiment.labels)
    frames = [k for k in range(n) if k not in experiment.missing]
    estimate_psf_first = options.psf == "auto" and experiment.fields[frames[0]] is not None
    # Stages of every frame (and the point-spread scan), so a single long frame shows progress.
    bar = tqdm(total=2 * len(frames) + estimate_psf_first, disable=not progress, unit="step")
    estimate = None
    results, records = [], []
    for k in frames:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            res, found = _frame_result(experiment, k, options, estimate_psf=estimate is None
                                       and estimate_psf_first, bar=bar, n=n)
        for w in caught:  # say which frame a warning is about
            warnings.warn(f"frame {k}: {w.message}", w.category, stacklevel=2)
        if found is not None:
            estimate = found
            options = dataclasses.replace(options, psf=estimate.psf)
        results.append(res)
        records.append(_record(res, options))
    bar.close()
    tables = _tables(records)
    results = [dataclasses.replace(res, track_ids=ids)
               for res, ids in zip(results, tables.track_ids, strict=True)]
    return Results(frames=results, cells=tables.cells, edges=tables.edges,
                   tissue=tables.tissue, psf=estimate, records=records)


def _frame_result(experiment, k, options, *, estimate_psf, bar=None, n=None,
                  extracted=None):
    """Frame ``k`` analysed (track ids not yet known), and the point-spread estimate made
    on it when ``estimate_psf``; ``extracted`` is the frame's :func:`_extracted_frame`
    when it was made already (by the process that estimated the point spread on it)."""
    estimate = None
    if extracted is None:
        extracted = _extracted_frame(experiment, k, options, bar=bar, n=n)
        if estimate_psf:
            estimate = _estimate_psf_of_extracted(experiment, k, options, extracted, bar=bar)
            options = dataclasses.replace(options, psf=estimate.psf)
    labels, field, network, report = extracted
    if bar is not None:
        bar.set_description(f"frame {k + 1}/{n}: infer")
    res = _infer_frame(network, report, labels, field, options=options, frame=k, tracks=None,
                       source=f"frame {k}", area=experiment.area)
    if bar is not None:
        bar.update(1)
    return res, estimate


def _extracted_frame(experiment, k, options, *, bar=None, n=None):
    """Frame ``k``'s labels, traction field, network and extraction report: the part of
    its analysis that does not depend on the point-spread width."""
    if bar is not None:
        bar.set_description(f"frame {k + 1}/{n}: extract")
    labels = experiment.labels[k]
    field = experiment.fields[k]
    image = None if experiment.images is None else experiment.images[k]
    network, report = _extract_frame(labels, field, options, source=f"frame {k}", image=image)
    if bar is not None:
        bar.update(1)
    return labels, field, network, report


def _estimate_psf_of_extracted(experiment, k, options, extracted, *, bar=None):
    """The point-spread estimate of frame ``k`` from its :func:`_extracted_frame`."""
    if bar is not None:
        bar.set_description("point-spread width")
    labels, field, network, _ = extracted
    _check_coverage(network, field, f"frame {k}")
    image = None if experiment.images is None else experiment.images[k]
    estimate = _estimate_psf_of_frame(network, labels, image, field, experiment.area, options,
                                      source=f"frame {k}")
    if bar is not None:
        bar.update(1)
    return estimate


def _analyse_one(experiment, k, options, *, estimate_psf, bar=None, extracted=None):
    """Frame ``k`` as a record (:func:`tfminfer.movie.frame_record`) and the point-spread
    estimate made on it when ``estimate_psf``: the task of one worker (``bar``, in this
    process only, shows its stages; ``extracted`` as in :func:`_frame_result`)."""
    res, estimate = _frame_result(experiment, k, options, estimate_psf=estimate_psf, bar=bar,
                                  n=len(experiment.labels), extracted=extracted)
    if estimate is not None:
        options = dataclasses.replace(options, psf=estimate.psf)
    return _record(res, options), estimate


def _record(res, options):
    time = None if options.frame_interval is None else res.frame * options.frame_interval
    return frame_record(res, input_labels=res.labels,
                        tissue=export.tissue_row(res.inference, frame=res.frame, time=time),
                        summary=_frame_summary(res, res.inference.units),
                        cell_columns=_continuum_columns(res, options))


def _continuum_columns(res, options):
    """The continuum map averaged over each cell: columns of ``cells.csv``."""
    if res.continuum is None:
        return None
    avg = cell_averages(res.continuum, res.extraction.labels, pixel_size=options.pixel_size)
    units = res.inference.units
    cell = avg.labels - 1  # the exported labels are cell + 1
    columns = {}
    for name, values in (("continuum_sigma_xx", avg.sxx), ("continuum_sigma_yy", avg.syy),
                         ("continuum_sigma_n", avg.sn), ("continuum_sigma_s", avg.sxy),
                         ("continuum_sigma_n_std", avg.sn_std),
                         ("continuum_sigma_s_std", avg.sxy_std)):
        full = np.full(res.network.n_cells, np.nan)
        if values is not None:
            full[cell] = values
        columns[units.column(name, "stress")] = full
    coverage = np.zeros(res.network.n_cells)
    coverage[cell] = avg.coverage
    columns["continuum_coverage"] = coverage
    return columns


@dataclass
class _Tables:
    cells: pd.DataFrame
    edges: pd.DataFrame
    tissue: pd.DataFrame
    summaries: list
    track_ids: list


def _tables(records):
    """The tables of every frame, with the cells tracked across frames, from the records."""
    track_ids = []
    cells = list(_cell_tables(records, track_ids))
    edges = [record_table(open_record(r), "edges") for r in records]
    tissue, summaries = _frame_rows(records)
    return _Tables(cells=pd.concat(cells), edges=pd.concat(edges), tissue=pd.DataFrame(tissue),
                   summaries=summaries, track_ids=track_ids)


def _cell_tables(records, track_ids=None):
    """The cells table of each frame in turn, with its ``track_id`` column (the tracks
    are followed on the input labels as the records come); each frame's ids are appended
    to ``track_ids`` when given."""
    for rec, tracks in _tracked(open_record(r) for r in records):
        table = record_table(rec, "cells")
        ids = np.array([tracks.get(int(c), -1) for c in rec["cell_ids"]], dtype=np.int64)
        table["track_id"] = ids
        if track_ids is not None:
            track_ids.append(ids)
        yield table


def _frame_rows(records):
    """The tissue row and the summary of every frame (small: one dict each)."""
    tissue, summaries = [], []
    for r in records:
        rec = open_record(r)
        tissue.append(json.loads(str(rec["tissue"])))
        summaries.append(json.loads(str(rec["summary"])))
    return tissue, summaries


def _tracked(records):
    """``(record, tracks)`` for every record, tracking on the input labels as they come."""
    it = iter(records)
    held = []

    def labels():
        for rec in it:
            held.append(rec)
            yield rec["input_labels"]

    for tracks in iter_tracks(labels()):
        yield held.pop(0), tracks


def _estimate_psf_of_frame(network, labels, image, field, area, options, *, source):
    """The point-spread width of a frame, on a central window of about
    :data:`PSF_WINDOW_CELLS` cells when the frame has more: one blur holds for the whole
    field, and the scan's systems grow with the cells times the width scanned (an 8192^2
    frame of 80 000 cells took 11 GB). The window is cut from the label image, so its cells
    on the cut see an unknown outside, as at any edge of a field of view."""
    if network.n_cells <= PSF_WINDOW_CELLS:
        return _estimate_psf(network, field, area, options)
    ny, nx = labels.shape
    side = int(np.sqrt(PSF_WINDOW_CELLS / network.n_cells * ny * nx))
    r0, c0 = max(0, (ny - side) // 2), max(0, (nx - side) // 2)
    crop = (slice(r0, r0 + side), slice(c0, c0 + side))
    p = options.pixel_size
    # The traction elements over the window and a margin as wide as the widest spread
    # scanned, in the window's coordinates.
    margin = PSF_MAX * field.element_size
    keep_x = (field.x > c0 * p - margin) & (field.x < (c0 + side) * p + margin)
    keep_y = (field.y > r0 * p - margin) & (field.y < (r0 + side) * p + margin)
    rows, cols = np.ix_(keep_y, keep_x)
    window = TractionField(
        x=field.x[keep_x] - c0 * p, y=field.y[keep_y] - r0 * p, tx=field.tx[rows, cols],
        ty=field.ty[rows, cols], element_size=field.element_size,
        length_unit=field.length_unit, traction_unit=field.traction_unit,
        mask=field.mask[rows, cols], coverage=field.coverage[rows, cols],
        metadata={**field.metadata, "psf_window_px": [r0, c0, side]})
    sub, _ = _extract_frame(labels[crop], window, options, source=f"{source} (psf window)",
                            image=None if image is None else image[crop])
    return _estimate_psf(sub, window, None if area is None else area[crop], options)


def _estimate_psf(network, field, area, options):
    """The point-spread width of the first frame's tractions (the same TFM settings
    blur every frame of a movie alike)."""
    return estimate_psf(network, field, tension_model=options.tension_model,
                        outside=None if options.outside == "auto" else options.outside,
                        medium_reach=options.medium_reach,
                        moment_area=_moment_area(area, field, options.pixel_size),
                        prior=options.prior)


def _extract(labels, options, *, image, length_unit, fit_arcs=False):
    # Shape-only inference (fit_arcs) from labels alone keeps pixel corners unless asked;
    # from a membrane image it fits junctions and arcs on its ridges: see Options.subpixel.
    subpixel = ((not fit_arcs or image is not None) if options.subpixel is None
                else options.subpixel)
    # The boundary image, when the labels were segmented from one, places the junctions on
    # the membranes' intensity ridges (finer than the labels' pixels).
    return extract_network(labels, pixel_size=options.pixel_size,
                           length_unit=length_unit, fit_arcs=fit_arcs, subpixel=subpixel,
                           outline_tolerance=options.outline_tolerance,
                           area_tolerance=options.area_tolerance,
                           image=image if subpixel else None)


def _moment_area(area, field, pixel_size):
    """The traction elements whose centres fall in the integration area drawn on the image."""
    if area is None:
        return None
    xs, ys = field.grid.centres()
    col = np.floor(xs / pixel_size).astype(int)
    row = np.floor(ys / pixel_size).astype(int)
    ok_c = (col >= 0) & (col < area.shape[1])
    ok_r = (row >= 0) & (row < area.shape[0])
    inside = np.zeros(field.shape, dtype=bool)
    inside[np.ix_(ok_r, ok_c)] = area[np.ix_(row[ok_r], col[ok_c])]
    return inside


def analyse_frame(labels, field: TractionField | None, *, options: Options, frame=0,
                  tracks=None, source="frame", area=None, image=None) -> FrameResult:
    """Extract the network of one label image and infer its mechanics.

    Parameters
    ----------
    labels : (Y, X) ndarray of int
        Label image (0 = no cell).
    field : TractionField or None
        In µm and Pa (or simulation units for synthetic data), aligned with the
        image (same physical origin). None: shape-only inference
        (:func:`tfminfer.shape_inference.infer_from_shape`) on the network
        extracted with arcs fitted to the membranes, lengths in µm.
    options : Options
        ``pixel_size`` is the image's [µm, or the field's length unit];
        ``outside``, ``tension_model``, ``method``, ``regularization`` and
        ``prior`` go to the inference (``outside`` and ``tension_model`` only,
        shape-only).
    frame : int
    tracks : dict of int -> int, optional
        Track id of each input label (from :func:`tfminfer.tracking.track_labels`);
        default: the labels themselves.
    source : str
        Named in error messages.
    area : (Y, X) ndarray of bool, optional
        Traction integration area on the image's pixels (pyTFM masks): the
        elements inside it make the first-moment rows of a free colony.
    image : (Y, X) ndarray, optional
        The boundary image the labels were segmented from.

    Returns
    -------
    FrameResult
    """
    if options.psf == "auto" and field is not None:
        raise InputError("analyse_frame needs a point-spread width: estimate it first "
                         "(tfminfer.point_spread.estimate_psf, as analyse does) or give psf")
    network, report = _extract_frame(labels, field, options, image=image, source=source)
    return _infer_frame(network, report, labels, field, options=options, frame=frame,
                        tracks=tracks, source=source, area=area)


def _extract_frame(labels, field, options, *, image, source):
    """The network of one frame, in the field's length unit (µm for shape-only)."""
    unit = PHYSICAL if field is None else units_of(field.length_unit)
    if unit.physical:
        _check_cell_size(labels, options.pixel_size, source)
    return _extract(labels, options, image=image, length_unit=unit.key,
                    fit_arcs=field is None)


def _infer_frame(network, report, labels, field, *, options, frame, tracks, source, area):
    """Inference (traction-based, or shape-only without a field) on an extracted frame."""
    ids = (network.cell_ids if tracks is None
           else np.array([tracks.get(int(c), -1) for c in network.cell_ids]))
    if field is None:
        if options.outside != "auto":
            outer = network.edge_outside != Outside.INTERIOR
            code = Outside.MEDIUM if options.outside == "medium" else Outside.UNKNOWN
            network = dataclasses.replace(network, edge_outside=np.where(
                outer, code, Outside.INTERIOR).astype(np.int8))
        result = infer_from_shape(network, tension_model=options.tension_model)
        return FrameResult(frame, np.asarray(labels), network, report, None, result, ids)
    _check_coverage(network, field, source)
    kwargs = {"outside": None if options.outside == "auto" else options.outside,
              "tension_model": options.tension_model, "method": options.method,
              "regularization": options.regularization, "prior": options.prior,
              "psf": options.psf, "medium_reach": options.medium_reach,
              "moment_area": _moment_area(area, field, options.pixel_size),
              "shape_prior": options.shape_prior}
    correct = options.junction_error is not None
    if correct and network.n_cells > ATTENUATION_MAX_CELLS:
        warnings.warn(f"{network.n_cells} cells, more than ATTENUATION_MAX_CELLS = "
                      f"{ATTENUATION_MAX_CELLS}: inferred without the junction-error "
                      "correction (its cost grows faster than the tissue)", UserWarning,
                      stacklevel=2)
        correct = False
    if correct:
        result = corrected_infer(network, field,
                                 junction_std=options.junction_error * options.pixel_size,
                                 **kwargs)
    else:
        result = inference.infer(network, field, **kwargs)
    stress_map = _continuum(network, field, options, area) if options.continuum else None
    return FrameResult(frame, np.asarray(labels), network, report, field, result, ids,
                       stress_map)


def _continuum(network, field, options, area):
    """The BISM map of a frame: a free edge when the tissue is a colony inside the field of
    view (every outer edge faces the medium), else unknown."""
    outside = options.outside
    if outside == "auto":
        cut = (network.edge_outside == Outside.UNKNOWN).any()
        outside = "unknown" if cut else "medium"
    tissue = _moment_area(area, field, options.pixel_size)
    # The smoothness prior's factor grows faster than the grid (0.84 GB at 256^2, over 3 GB
    # at 500^2, an 8192^2 frame's grid): above CONTINUUM_SMOOTH_MAX elements, BISM's own
    # independent prior, whose dual system stays small.
    prior = "smooth" if field.shape[0] * field.shape[1] <= CONTINUUM_SMOOTH_MAX else "ridge"
    # One BLAS thread: the posterior std's probing rounds differently with more (1e-15 of
    # the std in the cells' averages), and each process caches it from the first frame it
    # maps, so a frame's bytes would depend on the process that ran it. One thread is also
    # no slower (2048^2 frame: 1.2 s against 1.3-1.5 s on two).
    with threadpool_limits(limits=1, user_api="blas"):
        return bism(field, boundary="free" if outside == "medium" else "unknown",
                    tissue=None if tissue is None or not tissue.any() else tissue, prior=prior)


def _check_cell_size(labels, pixel_size, source):
    n = int(np.unique(labels[labels > 0]).size)
    if n == 0:
        raise InputError(f"{source}: the label image has no cells (every pixel is 0); check "
                         "that the file holds labels (--label-kind names what it holds) or, for "
                         "boundary images, --cell-diameter")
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
    diameter = float(np.sqrt(4.0 * np.mean(cell_areas(network)) / np.pi))
    fix = ("check --traction-pixel-size (µm per pixel of the traction coordinates), "
           "--traction-grid-step and --grid")
    if field.element_size > MAX_ELEMENT_PER_CELL * diameter:
        raise InputError(
            f"{source}: one traction element ({field.element_size:.4g} {field.length_unit}) "
            f"spans {field.element_size / diameter:.3g} cell diameters ({diameter:.4g} "
            f"{field.length_unit}): no per-cell inference is possible; {fix}")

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


# ------------------------------------------------------------------------- writing
def write_results(results: Results, out, *, experiment: Experiment,
                  options: Options) -> RunReport:
    """Write tables, calibrated maps, figures and ``metadata.json`` into ``out``.

    Files: ``cells.csv``, ``edges.csv``, ``tissue.csv``, ``labels.tif`` (the
    repaired labels the results refer to), ``pressure.tif``, ``tension.tif``,
    ``sigma_n.tif``, ``sigma_s.tif`` (float32, NaN outside cells),
    ``stress_map_FFFF.png`` (with ``options.figures``) and ``metadata.json``.

    Parameters
    ----------
    results : Results
        From :func:`analyse`.
    out : path
        Output folder: new, empty, or an earlier tfminfer output, which is
        replaced whole. Everything is written into a fresh hidden sibling
        folder first and swapped in at the end (``metadata.json`` last), so a
        reused folder never mixes two runs and a killed run leaves the earlier
        output as it was. A folder with other files is refused.
    experiment : Experiment
        The experiment analysed: its inputs are hashed into ``metadata.json``.
    options : Options
        Recorded in ``metadata.json``; ``figures`` and ``pixel_size`` apply.

    Returns
    -------
    RunReport
    """
    return write_records_folder(results.records, out, experiment=experiment, options=options,
                                psf=results.psf)


def write_records_folder(records, out, *, experiment, options, psf, workers=1,
                         progress=False, produce=None) -> RunReport:
    """Write the outputs of frame records into ``out``, replaced whole (see
    :func:`write_results`).

    Parameters
    ----------
    records : sequence of dict or path
        The frame records in frame order: dicts, or ``.npz`` paths read one at a time.
    out : path
    experiment, options
        As in :func:`write_results`.
    psf : tfminfer.point_spread.PsfEstimate or None, or a callable returning one
        The point-spread estimate the frames used, recorded in ``metadata.json``; a
        callable is asked once the records are made (``produce`` may estimate it).
    workers : int
        Local processes drawing the figures.
    produce : callable, optional
        Makes the records (paths) while the outputs are written: called in this thread
        as ``produce(arrived)``, it calls ``arrived(i)`` when ``records[i]`` exists
        (the files there before need not be announced), in any order. Meanwhile the
        outputs made frame by frame (``labels.tif``, ``cells.csv``, ``edges.csv``, the
        per-cell map stacks) are written in other threads, each taking the frames in
        order as soon as they exist; ``arrived`` raises their error, if any, so that
        ``produce`` stops. The rest (figures, ``tissue.csv``, the continuum maps,
        ``metadata.json``) needs every frame and is written when ``produce`` returns.
        The files are those written from the finished records, byte for byte.

    Returns
    -------
    RunReport
    """
    out = Path(out)
    with replacing_folder(out, **RESULTS_FOLDER) as folder:
        if produce is None:
            streamed = [write(records) for write in _streamed_writers(records, folder, options)]
        else:
            streamed = _write_while_producing(records, folder, options, produce)
        if callable(psf):
            psf = psf()
        report = _write_files(records, folder, streamed, experiment=experiment,
                              options=options, psf=psf, workers=workers, progress=progress)
    report.out = out
    report.files = [out / Path(f).name for f in report.files]
    return report


class _Stopped(Exception):
    """The records stopped coming: the run that made them failed or was interrupted."""


class _Arrivals:
    """Which records exist, for writers that take them in frame order as they come."""

    def __init__(self, records):
        self._records = records
        self._waiting = {i for i, r in enumerate(records) if not Path(r).exists()}
        self._changed = threading.Condition()
        self.stopped = False
        self.error = None

    def arrived(self, i):
        with self._changed:
            self._waiting.discard(i)
            self._changed.notify_all()
        if self.error is not None:
            raise self.error

    def stop(self, error=None):
        with self._changed:
            self.stopped = True
            if self.error is None and error is not None:
                self.error = error
            self._changed.notify_all()

    def close(self):
        """The producer is done: every record must exist now."""
        with self._changed:
            self._waiting = {i for i in self._waiting if not Path(self._records[i]).exists()}
        if self._waiting:
            self.stop(RuntimeError(f"frame records {sorted(self._waiting)} were never made"))

    def in_order(self, records):
        """``records`` one by one, each once it exists."""
        for i, r in enumerate(records):
            if i:
                # The last frame's arrays are freed: give them back (see _allocator), or
                # each writer's arena keeps its largest frame resident.
                _allocator.trim()
            with self._changed:
                while i in self._waiting and not self.stopped:
                    self._changed.wait()
                if self.stopped:
                    raise _Stopped
            yield r


def _write_while_producing(records, out, options, produce):
    """The streamed outputs (:func:`_streamed_writers`), each written in its own thread
    while ``produce`` makes the records here (see :func:`write_records_folder`)."""
    arrivals = _Arrivals(records)
    results = {}

    def write(i, writer):
        try:
            results[i] = writer(arrivals.in_order(records))
        except _Stopped:
            pass
        except BaseException as err:  # noqa: BLE001 - handed to produce and raised there
            arrivals.stop(err)

    threads = [threading.Thread(target=write, args=(i, writer), daemon=True,
                                name=f"tfminfer-writer-{i}")
               for i, writer in enumerate(_streamed_writers(records, out, options))]
    for t in threads:
        t.start()
    try:
        produce(arrivals.arrived)
        arrivals.close()
    except BaseException:
        arrivals.stop()
        raise
    finally:
        for t in threads:
            t.join()
    if arrivals.error is not None:
        raise arrivals.error
    return [results[i] for i in range(len(threads))]


class _MoreLabels(Exception):
    """A frame has more labels than a uint16 label stack holds."""


def _streamed_writers(records, out, options):
    """The outputs written frame by frame: one function per file, taking the records in
    frame order and returning the path written (or None for ``labels.tif`` when a frame
    has more than 65 535 labels: it is then written at the end, as uint32)."""
    n = len(records)

    def first_of(sources):
        it = iter(sources)
        first = next(it)
        rec = open_record(first)
        return rec, record_units(rec), itertools.chain([first], it)

    def labels(sources):
        rec, units, sources = first_of(sources)

        def frames():
            for r in sources:
                rec = open_record(r)
                # The dtype the whole stack gets from its largest label (cell count).
                if json.loads(str(rec["summary"]))["n_cells"] > _UINT16_MAX:
                    raise _MoreLabels
                yield rec["labels"]

        try:
            return write_label_tiff(out / "labels.tif", frames(), pixel_size=options.pixel_size,
                                    unit=units.key, interval=options.frame_interval,
                                    shape=(n, *rec["labels"].shape), max_label=_UINT16_MAX)
        except _MoreLabels:
            return None

    def cells(sources):
        return write_csv(out / "cells.csv", _cell_tables(sources))

    def edges(sources):
        return write_csv(out / "edges.csv",
                         (record_table(open_record(r), "edges") for r in sources))

    def cell_map(name):
        def write(sources):
            rec, units, sources = first_of(sources)
            return write_map_tiff(
                out / f"{name}.tif", (_cell_map(open_record(r), name) for r in sources),
                pixel_size=options.pixel_size, unit=units.key,
                quantity=f"{name} [{units.label(_MAP_QUANTITIES[name])}]",
                interval=options.frame_interval, shape=(n, *rec["labels"].shape))
        return write

    return [labels, cells, edges, *(cell_map(name) for name in _MAPS)]


_UINT16_MAX = int(np.iinfo(np.uint16).max)
_MAP_QUANTITIES = {"pressure": "pressure", "tension": "tension", "sigma_n": "stress",
                   "sigma_s": "stress"}


def _write_files(records, out, streamed, *, experiment, options, psf, workers, progress):
    """Everything but the streamed outputs (``streamed``: the paths their writers
    returned), and the report listing every file."""
    tissue, summaries = _frame_rows(records)
    units = record_units(open_record(records[0]))
    report = RunReport(out=out, frames=summaries)
    if options.figures:
        # One colour scale for every frame of a movie: the 98th percentile of |sigma_n|.
        normal = np.concatenate([open_record(r)["map/sigma_n"] for r in records])
        normal = np.abs(normal[np.isfinite(normal)])
        limit = float(np.percentile(normal, 98)) if normal.size else 1.0
        tasks = [(r, out, limit, experiment.fields[0] is None, options.pixel_size)
                 for r in records]
        bar = tqdm(total=len(tasks), disable=not progress, unit="frame", desc="figures")
        local = workers if all(isinstance(r, (str, Path)) for r in records) else 1
        for _, paths in run_tasks(_draw_frame, tasks, workers=min(local, len(tasks))):
            report.files.extend(paths)
            bar.update(1)
        bar.close()
        report.files.sort()
    label_file, cell_file, edge_file, *map_files = streamed
    if label_file is None:
        label_file = write_label_tiff(
            out / "labels.tif", (open_record(r)["labels"] for r in records),
            pixel_size=options.pixel_size, unit=units.key, interval=options.frame_interval,
            shape=(len(records), *open_record(records[0])["labels"].shape),
            max_label=max(int(row["n_cells"]) for row in summaries))
    report.files.extend([label_file, cell_file, edge_file,
                         write_csv(out / "tissue.csv", pd.DataFrame(tissue)), *map_files])
    report.files.extend(_write_continuum(records, out, units=units, options=options))
    parameters = options.parameters() | {
        "traction_pixel_size": experiment.traction_pixel_size,
        "coarsening_factor": experiment.coarsening_factor, "segmented": experiment.segmented}
    parameters |= {"frames_chosen": experiment.chosen, "skip_missing": experiment.skip_missing}
    if experiment.missing:
        parameters["skipped_frames"] = list(experiment.missing)
    if psf is not None:
        parameters["psf_estimate"] = {
            "psf_um": psf.psf, "weight": psf.weight, "at_bound": psf.at_bound,
            "scan": psf.table.to_dict(orient="list")}
    report.files.append(write_metadata(out / "metadata.json", parameters=parameters,
                                       units=units.metadata(), inputs=experiment.inputs,
                                       extra={"format": RESULTS_FORMAT,
                                              "frames": report.frames}))
    return report


# The continuum maps written, with the StressMap field each holds.
_CONTINUUM_FILES = (("continuum_sigma_xx", "sxx"), ("continuum_sigma_yy", "syy"),
                    ("continuum_sigma_xy", "sxy"), ("continuum_sigma_n", "sn"),
                    ("continuum_max_shear", "ss"))


def _write_continuum(records, out, *, units, options):
    """The continuum maps and their standard deviations as calibrated TIFF stacks on the
    traction grid (one file per frame instead when the frames' grids differ)."""
    first = open_record(records[0])
    if "continuum/sxx" not in first:
        return []
    grids = [json.loads(str(open_record(r)["continuum/grid"])) for r in records]
    same = all(g["shape"] == grids[0]["shape"] for g in grids)
    written = []
    for name, key in _CONTINUUM_FILES:
        for suffix, field_name in (("", key), ("_std", f"{key}_std")):
            if f"continuum/{field_name}" not in first:
                continue
            g = grids[0]
            what = (f"{name}{suffix} [{units.label('stress')}] on the traction grid: element "
                    f"[0, 0] at x, y = {g['origin'][0]:.6g}, {g['origin'][1]:.6g} "
                    f"{units.label('length')}")
            if same:
                written.append(write_map_tiff(
                    out / f"{name}{suffix}.tif",
                    (open_record(r)[f"continuum/{field_name}"] for r in records),
                    pixel_size=g["spacing"], unit=units.key, quantity=what,
                    interval=options.frame_interval, shape=(len(records), *g["shape"])))
                continue
            for r, grid in zip(records, grids, strict=True):
                rec = open_record(r)
                written.append(write_map_tiff(
                    out / f"{name}{suffix}_{int(rec['frame']):04d}.tif",
                    rec[f"continuum/{field_name}"], pixel_size=grid["spacing"], unit=units.key,
                    quantity=what))
    return written


def _cell_map(rec, name):
    return export.per_cell_map(rec["labels"], rec[f"map/{name}"])


def _draw_frame(task):
    """Worker: the stress map figure of one frame record; returns the PNG's path."""
    from tfminfer.plot import save_stress_map  # matplotlib: imported only when drawing

    source, out, limit, shape_only, pixel_size = task
    rec = open_record(source)
    k = int(rec["frame"])
    what = "from shape alone" if shape_only else "arrows: tractions"
    flagged = rec["flagged"]
    note = "\nhatched: cut by the field of view or decided by the prior" if flagged.any() else ""
    paths = [save_stress_map(
        Path(out) / f"stress_map_{k:04d}.png", record_network(rec), rec["cell_stress"],
        field=record_field(rec), units=record_units(rec), vmin=-limit, vmax=limit,
        flagged=flagged, title=f"frame {k}: inferred normal stress; {what}{note}")]
    stress_map = record_stress_map(rec)
    if stress_map is not None:
        import matplotlib.pyplot as plt

        from tfminfer.plot_continuum import side_by_side

        cells = rec["map/sigma_n"]
        titles = (f"frame {k}: continuum (BISM)", "cell-resolved inference")
        if stress_map.metadata.get("boundary") == "unknown":
            # A tissue cut by the field of view: the continuum map's mean is undetermined,
            # so both panels show the stress about their own median (the cut border cells
            # would pull a mean).
            stress_map = dataclasses.replace(
                stress_map, sn=stress_map.sn - np.nanmedian(stress_map.sn[stress_map.tissue]))
            cells = cells - np.nanmedian(cells)
            titles = tuple(f"{t}, median removed" for t in titles)
        fig = side_by_side(stress_map, rec["labels"], cells, pixel_size=pixel_size,
                           titles=titles)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
        plt.close(fig)
        paths.append(atomic_write_bytes(Path(out) / f"continuum_{k:04d}.png", buf.getvalue()))
    return paths


def _frame_summary(res, units):
    inf = res.inference
    row = {"frame": res.frame, "n_cells": res.network.n_cells,
           "sigma_n": inf.tissue_stress.normal, "stress_unit": units.label("stress")}
    if isinstance(inf, ShapeInference):
        return row | {"rank_deficiency": inf.rank_deficiency,
                      "junctions_used": int(inf.trusted_junctions.sum())}
    if res.continuum is not None:
        row["continuum_prior"] = res.continuum.metadata["prior"]
    if res.field is not None and "weight_m_per_Pa" in res.field.metadata:  # FTTC, per frame
        row["fttc_weight_m_per_Pa"] = res.field.metadata["weight_m_per_Pa"]
    if "attenuation" in inf.parameters:
        row["junction_error_correction"] = inf.parameters["attenuation"]["relative_change"]
    return row | {"rank": inf.rank, "unknowns": int(inf.system.shape[1]),
                  "elements_used": inf.system.diagnostics.get("elements_used"),
                  "undetermined_cells": int((~np.isfinite(inf.pressure)).sum()),
                  "prior_dominated": int(inf.prior_dominated.sum())}


def run(*, traction=None, out, options: Options, images=None, labels=None,
        displacements=None, workers=1, scheduler=None, restart=False, skip_missing=False,
        frames=None, progress=False) -> RunReport:
    """Load, analyse and write a whole experiment, frames in parallel and resumable.

    The frames are analysed on ``workers`` local processes (or a Dask cluster),
    each recorded as it finishes in a work folder ``.NAME.run`` beside ``out``; the
    same call after a kill analyses only the frames not yet recorded
    (:mod:`tfminfer.movie`). The outputs are those of :func:`load_experiment`,
    :func:`analyse` and :func:`write_results`, byte for byte, whatever ``workers``.

    Parameters
    ----------
    traction, images, labels, displacements, skip_missing, frames
        As in :func:`load_experiment`.
    out : path
        Output folder.
    options : Options
    workers : int
        Local worker processes (see :func:`tfminfer.workers.default_workers`).
    scheduler : str or distributed.Client, optional
        A Dask scheduler (``tcp://host:8786``) to run the frames on instead.
    restart : bool
        Discard the recorded frames of an earlier, unfinished run of ``out``.
    progress : bool
        Show progress bars.

    Returns
    -------
    RunReport
    """
    workers = _checks.positive_int(workers, "workers")
    _checks.flag(restart, "restart")
    check_replaceable(out, **RESULTS_FOLDER)
    experiment = load_experiment(traction=traction, options=options, images=images,
                                 labels=labels, displacements=displacements,
                                 skip_missing=skip_missing, frames=frames)
    return run_movie(experiment, out, options=options, workers=workers, scheduler=scheduler,
                     restart=restart, progress=progress)


def compute_tractions(displacements, out, *, fttc: FttcOptions, units=None, pixel_size=None,
                      grid_step=None, image_shape=None, variables=None, skip_missing=False,
                      progress=False) -> list[Path]:
    """Tractions from substrate displacement files by FTTC, written as traction files.

    Parameters
    ----------
    displacements : path or list of paths
        One multi-frame file or one file per frame (any format of
        :func:`tfminfer.io.read_displacements`; numbered files in the order of their
        numbers).
    out : path
        Output folder, replaced whole: ``traction_FFFF.csv`` per frame (``x y tx ty`` in µm
        and Pa, the tissue's traction on the substrate: ``--traction`` reads them) and
        ``metadata.json`` (the gel, the FTTC settings, each frame's weight and method).
    fttc : FttcOptions
        The gel and the FTTC settings.
    units, pixel_size, grid_step, image_shape, variables
        Of the displacement files, as :func:`tfminfer.io.read_displacements` takes them
        (``units="px"`` with ``pixel_size`` [µm] for PIVlab, pyTFM and ImageJ PIV).
    skip_missing : bool
        Frames missing from numbered files are skipped instead of an error.
    progress : bool
        Show a progress bar.

    Returns
    -------
    list of Path
        The traction files written.
    """
    if not isinstance(fttc, FttcOptions):
        raise InputError(f"fttc must be a tfminfer.fttc.FttcOptions (the gel); got "
                         f"{type(fttc).__name__}")
    single = isinstance(displacements, (str, Path))
    paths = [Path(displacements)] if single else [Path(d) for d in displacements]
    frames = TractionFrames(displacements, n_frames=None, fttc=fttc,
                            read={"units": units, "pixel_size": pixel_size,
                                  "grid_step": grid_step, "image_shape": image_shape,
                                  "variables": variables}, skip_missing=skip_missing)
    written, summary = [], []
    with replacing_folder(out, format=TRACTIONS_FORMAT, what="traction fields") as folder:
        for k in tqdm(range(len(frames)), disable=not progress, desc="FTTC", unit="frame"):
            field = frames[k]
            if field is None:
                continue
            name = f"traction_{k:04d}.csv"
            write_traction_csv(field, folder / name)
            written.append(Path(out) / name)
            summary.append({"frame": k, "file": name, **{
                key: field.metadata.get(key) for key in (
                    "method", "weight_m_per_Pa", "weight_choice", "weight_criterion",
                    "weight_at_search_bound", "drift_um", "displacement_source",
                    "displacement_frame")}})
        write_metadata(folder / "metadata.json", parameters={
            "fttc": fttc.parameters(), "displacement_units": units,
            "pixel_size_um": pixel_size, "grid_step_px": grid_step,
            "image_shape_px": None if image_shape is None else list(image_shape),
            "variables": variables,
            "skipped_frames": list(frames.missing)}, units=PHYSICAL.metadata(), inputs=paths,
            extra={"format": TRACTIONS_FORMAT, "frames": summary})
    return written


#: The table across the positions of a multi-position job, in its output folder.
POSITIONS_TABLE = "positions.csv"


def run_positions(positions, *, out, options: Options, workers=1, scheduler=None,
                  restart=False, skip_missing=False, frames=None,
                  progress=False) -> pd.DataFrame:
    """Run several experiments (positions of a dish) as one job: one output folder each
    and a table across them.

    Parameters
    ----------
    positions : dict of str -> dict
        For each position's name, its inputs as :func:`run` takes them (``images`` or
        ``labels``, ``traction`` or ``displacements``).
    out : path
        A folder holding one results folder per position (``out / name``) and
        ``positions.csv``: per position, its frames, the mean cell count, the tissue's
        mean normal stress over the frames with its standard deviation, and its folder.
    options : Options
        The same for every position.
    workers, scheduler, restart, skip_missing, frames, progress
        As in :func:`run`, for each position in turn. A position whose results are
        already in ``out`` with the same options and the same inputs (by hash) is not
        run again, so a killed job resumes; ``restart`` runs every position again.

    Returns
    -------
    pandas.DataFrame
        The table written to ``positions.csv``.
    """
    if not isinstance(positions, dict) or not positions:
        raise InputError("positions: expected a dict of position name -> its inputs, e.g. "
                         "{'pos1': {'labels': ..., 'traction': ...}}")
    out = Path(out)
    rows = []
    for name, inputs in positions.items():
        if not isinstance(inputs, dict):
            raise InputError(f"positions[{name!r}]: expected a dict of inputs (images or "
                             f"labels, traction or displacements); got {inputs!r}")
        folder = out / str(name)
        if restart or not _finished(folder, options, inputs, frames=frames,
                                    skip_missing=skip_missing):
            run(out=folder, options=options, workers=workers, scheduler=scheduler,
                restart=restart, skip_missing=skip_missing, frames=frames, progress=progress,
                **inputs)
        summaries = json.loads((folder / "metadata.json").read_text())["frames"]
        sigma = np.array([f["sigma_n"] for f in summaries], dtype=float)
        rows.append({"position": str(name), "frames": len(summaries),
                     "mean_cells": float(np.mean([f["n_cells"] for f in summaries])),
                     f"sigma_n_mean_{_unit_suffix(summaries)}": float(np.mean(sigma)),
                     f"sigma_n_std_{_unit_suffix(summaries)}": float(np.std(sigma)),
                     "results": str(folder)})
    table = pd.DataFrame(rows)
    write_csv(out / POSITIONS_TABLE, table)
    return table


def _unit_suffix(frames):
    return "nN_per_um" if frames[0]["stress_unit"] == PHYSICAL.label("stress") else "sim"


def _finished(folder, options, inputs, *, frames, skip_missing):
    """The results of ``inputs`` with ``options`` (and the same frames) are already in
    ``folder``."""
    try:
        meta = json.loads((folder / "metadata.json").read_text())
    except (OSError, ValueError):
        return False
    if not isinstance(meta, dict) or meta.get("format") != RESULTS_FORMAT:
        return False
    given = options.parameters() | {
        "frames_chosen": None if frames is None else _frame_list(frames),
        "skip_missing": bool(skip_missing)}
    recorded = meta.get("parameters", {})
    if any(recorded.get(k) != json.loads(json.dumps(v)) for k, v in given.items()):
        return False
    paths = []
    for key in ("images", "labels", "traction", "displacements"):
        value = inputs.get(key)
        if value is not None:
            paths.extend([value] if isinstance(value, (str, Path)) else value)
    hashes = meta.get("inputs", {})
    if images := inputs.get("images"):
        paths = [p for p in paths if p != images] + list(open_stack(images, what="images").files)
    return all(str(Path(p)) in hashes and hashes[str(Path(p))] == file_sha256(p)
               for p in paths)
