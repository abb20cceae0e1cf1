"""Command-line front end: parses arguments and calls the library, nothing more.

``tfminfer demo`` runs the main job; ``tfminfer simulate`` runs (or resumes) an
SPV trajectory; ``tfminfer synthesize`` writes a synthetic TFM experiment;
``tfminfer infer`` and ``tfminfer run`` analyse experiments (labels or images
plus traction files) through :mod:`tfminfer.pipeline`, whose ``Options`` hold
every default; ``tfminfer sweep`` runs an SPV parameter sweep.
``main(argv)`` returns the exit status: 0 on success, 2 for bad input (the
message names the argument or file and the fix).

The library is imported by the command that needs it, and only that command's
options are built (with their defaults read from the library): the library
takes over a second to import (numba, scipy, pandas), and ``tfminfer --help``
should not wait for it.
"""

from __future__ import annotations

import argparse
import re
import sys
import warnings

from tfminfer import __version__
from tfminfer.errors import InputError

__all__ = ["main"]


def _simulate(args) -> int:
    from tfminfer import spv

    if args.resume:
        given = [name for name, default in args.run_defaults.items()
                 if getattr(args, name) != default]
        if given:
            flags = " ".join(f"--{name.replace('_', '-')}" for name in given)
            raise InputError(f"--resume continues the run in {args.out} with its own options; "
                             f"drop {flags} (only --steps can change, to extend the run)")
        state = spv.resume(args.out, n_steps=args.steps, progress=not args.quiet)
        done = ("resumed" if args.steps is None
                else f"resumed, run extended to {args.steps} steps in total")
    else:
        params = spv.Params(p0=args.p0, v0=args.v0, dr=args.dr, dt=args.dt, a0=args.a0,
                            ka=args.ka, kp=args.kp, mu=args.mu)
        seed = spv.check_seed(args.seed, "--seed")
        state = spv.init(spv.check_n_cells(args.n_cells, "--cells"), params, rng=seed)
        steps = args.new_run_steps if args.steps is None else args.steps
        state = spv.simulate(state, params, steps, out=args.out, save_every=args.save_every,
                             progress=not args.quiet, overwrite=args.overwrite,
                             init_seed=seed)
        done = "done"
    print(f"step {state.step} ({done}): shape index q = {spv.shape_index(state):.4f}; "
          f"trajectory in {args.out}")
    return 0


def _synthesize(args) -> int:
    from tfminfer.synthetic import experiment as ex

    overrides = {} if args.frames is None else {"n_frames": args.frames}
    case = ex.load_case(args.case, **overrides)
    exp = ex.make_experiment(case, progress=not args.quiet)
    ex.write_experiment(exp, args.out)
    f = exp.frames[0]
    print(f"case {case.name}: {case.n_cells} cells, {len(exp.frames)} frame(s), "
          f"images {f.labels.shape[1]} x {f.labels.shape[0]} px, traction grid "
          f"{f.field.shape[1]} x {f.field.shape[0]}; written to {args.out}")
    return 0


def _pipeline(args) -> int:
    from tfminfer import pipeline

    if args.shape_prior and args.regularization is not None:
        raise InputError("--shape-prior replaces the regularisation; leave out --regularization")
    regularization = (pipeline.Options.__dataclass_fields__["regularization"].default
                      if args.regularization is None else args.regularization)
    regularization = None if regularization == "none" else regularization
    if regularization is not None and regularization not in ("gcv", "lcurve", "auto"):
        try:
            regularization = float(regularization)
        except ValueError:
            raise InputError(f"--regularization must be auto, gcv, lcurve, none or a number; got "
                             f"{args.regularization!r}") from None
    sign = {} if args.traction_sign is None else {"traction_sign": args.traction_sign}
    psf = args.psf
    if psf != "auto":
        try:
            psf = float(psf)
        except ValueError:
            raise InputError(f"--psf must be auto or a width in µm; got {args.psf!r}") from None
    if args.shape_prior:
        regularization = None
    pixel_size, frame_interval = _calibration(args)
    fttc = None if args.displacements is None else _fttc_options(args)
    options = pipeline.Options(
        **sign, pixel_size=pixel_size, cell_diameter=getattr(args, "cell_diameter", None),
        traction_pixel_size=args.traction_pixel_size, traction_units=args.traction_units,
        traction_grid_step=args.traction_grid_step,
        traction_image_shape=None if args.image_shape is None else tuple(args.image_shape),
        traction_variables=_variables(args.variables),
        offset=None if args.offset is None else tuple(args.offset), grid=args.grid,
        frame_interval=frame_interval, outside=args.outside,
        medium_reach=args.medium_reach, psf=psf, subpixel=args.subpixel,
        outline_tolerance=args.outline_tolerance, area_tolerance=args.area_tolerance,
        label_kind=getattr(args, "label_kind", "auto"),
        boundary_value=getattr(args, "boundary_value", None),
        outline_value=getattr(args, "outline_value", None),
        max_gap=getattr(args, "max_gap", None), tension_model=args.tension_model,
        method=args.method, regularization=regularization, shape_prior=args.shape_prior,
        junction_error=args.correct_junction_error,
        trust_pickle=args.trust_pickle, fttc=fttc,
        displacement_units=args.displacement_units, continuum=not args.no_continuum,
        figures=not args.no_figures)
    common = {"options": options, "workers": args.workers, "scheduler": args.scheduler,
              "restart": args.restart, "skip_missing": args.skip_missing_frames,
              "frames": args.frames, "progress": not args.quiet}
    if args.positions:
        table = pipeline.run_positions(_positions(args), out=args.out, **common)
        print(table.to_string(index=False))
        print(f"{len(table)} position(s); table in {args.out}/{pipeline.POSITIONS_TABLE}")
        return 0
    report = pipeline.run(
        images=getattr(args, "images", None), labels=getattr(args, "labels", None),
        traction=_one_or_list(args.traction), displacements=_one_or_list(args.displacements),
        out=args.out, **common)
    print(report.summary())
    return 0


_PLACE = "{position}"


def _positions(args):
    """Each --positions folder's inputs: the input flags with {position} replaced by it,
    traction and displacement patterns expanded (sorted) when they name no file."""
    import glob
    from pathlib import Path

    flags = {"images": getattr(args, "images", None), "labels": getattr(args, "labels", None),
             "traction": args.traction, "displacements": args.displacements}
    given = [v for v in flags.values() if v is not None]
    if not any(_PLACE in x for v in given for x in ([v] if isinstance(v, str) else v)):
        raise InputError(f"--positions: put {_PLACE} in the input paths, e.g. --labels "
                         f"'{_PLACE}/labels.tif' --traction '{_PLACE}/t_*.csv'")
    positions = {}
    for folder in args.positions:
        name = Path(folder).name or str(folder)
        if name in positions:
            raise InputError(f"--positions: two positions are named {name!r}; give folders "
                             "with different names")
        inputs = {}
        for key, value in flags.items():
            if value is None:
                continue
            if isinstance(value, str):
                inputs[key] = value.replace(_PLACE, str(folder))
                continue
            paths = []
            for pattern in (v.replace(_PLACE, str(folder)) for v in value):
                found = [pattern] if Path(pattern).exists() else sorted(glob.glob(pattern))
                if not found:
                    raise InputError(f"--positions {folder}: no file matches {pattern!r} "
                                     f"(--{key})")
                paths.extend(found)
            inputs[key] = paths[0] if len(paths) == 1 else paths
        positions[name] = inputs
    return positions


def _one_or_list(paths):
    return None if paths is None else paths if len(paths) > 1 else paths[0]


def _number_or(value, words, flag, what):
    """A flag's value as a float, or one of the words it may also be."""
    if value in words:
        return value
    try:
        return float(value)
    except ValueError:
        raise InputError(f"{flag} must be {what} or one of {', '.join(words)}; got "
                         f"{value!r}") from None


def _fttc_options(args):
    from tfminfer.fttc import WEIGHT_CHOICES, FttcOptions

    if args.young is None or args.poisson is None:
        raise InputError("tractions from displacements need the gel: --young (Pa) and "
                         "--poisson, and --thickness (µm) unless the gel is much thicker "
                         "than the cells (default: a half-space)")
    thickness = _number_or(args.thickness, ("inf",), "--thickness", "a thickness in µm")
    return FttcOptions(young=args.young, poisson=args.poisson,
                       thickness=None if thickness == "inf" else thickness,
                       weight=_number_or(args.weight, WEIGHT_CHOICES, "--weight",
                                         "a weight in m/Pa"),
                       filter_sigma=args.filter_sigma,
                       pad={"double": True, "none": False, "square": "square"}[args.pad],
                       drift=args.drift)


def _gel_options(p):
    from tfminfer.fttc import WEIGHT_CHOICES, FttcOptions

    default = FttcOptions.__dataclass_fields__
    g = p.add_argument_group("gel and FTTC (with --displacements)")
    g.add_argument("--young", type=float, default=None, help="Young's modulus of the gel [Pa]")
    g.add_argument("--poisson", type=float, default=None, help="Poisson ratio, in (0, 0.5]")
    g.add_argument("--thickness", default="inf",
                   help="gel thickness [µm] (default: inf, a half-space)")
    g.add_argument("--weight", default=default["weight"].default,
                   help=f"Tikhonov weight lambda [m/Pa] (the ImageJ FTTC plugin's "
                        f"regularization factor; 0: none) or how to choose it per frame: "
                        f"{', '.join(WEIGHT_CHOICES)} (default %(default)s)")
    g.add_argument("--filter-sigma", type=float, default=None,
                   help="Gaussian filter of the tractions [µm] (pyTFM: filter_size x grid "
                        "step); default none")
    g.add_argument("--drift", choices=["mean", "margin"], default=None,
                   help="subtract the mean displacement of the whole field or of its outer "
                        "10 %% (default: none)")
    g.add_argument("--pad", choices=["double", "none", "square"], default="double",
                   help="zero-padding of the FFT: to about twice the grid, none (the ImageJ "
                        "FTTC plugin) or a square of the larger side (pyTFM) "
                        "(default %(default)s)")
    g.add_argument("--displacement-units", default=None,
                   help="unit of the displacements in the files: px (PIVlab, pyTFM, ImageJ "
                        "PIV) or um (default: what the file says)")


def _grid_options(p):
    p.add_argument("--image-shape", type=int, nargs=2, default=None, metavar=("H", "W"),
                   help="height and width [px] of the image a bare grid was computed on "
                        "(pyTFM: grid step mean(H / ny, W / nx)), instead of a grid step")
    p.add_argument("--variables", nargs="+", default=None, metavar="ROLE=NAME",
                   help="which variables or columns of the files hold what, e.g. tx=Tx ty=Ty "
                        "x=x_TFM y=y_TFM (ux=, uy= for displacements; a column number for "
                        "tables); default: recognised by name")


def _variables(items):
    """``["tx=Tx", "ty=3"]`` as ``{"tx": "Tx", "ty": 3}`` (numbers are table columns)."""
    if items is None:
        return None
    out = {}
    for item in items:
        role, sep, name = item.partition("=")
        if not sep or not role or not name:
            raise InputError(f"--variables: expected ROLE=NAME items such as tx=Tx; got "
                             f"{item!r}")
        out[role.strip()] = int(name) if name.strip().isdigit() else name.strip()
    return out


def _traction(args) -> int:
    from tfminfer import pipeline

    written = pipeline.compute_tractions(
        _one_or_list(args.displacements), args.out, fttc=_fttc_options(args),
        units=args.displacement_units, pixel_size=args.pixel_size, grid_step=args.grid_step,
        image_shape=None if args.image_shape is None else tuple(args.image_shape),
        variables=_variables(args.variables), skip_missing=args.skip_missing_frames,
        progress=not args.quiet)
    print(f"{len(written)} traction field(s) in {args.out} (read them with --traction)")
    return 0


def _traction_options(p):
    p.add_argument("--displacements", nargs="+", required=True,
                   help="displacement file(s): one multi-frame file (PIVlab .mat, .npz) or one "
                        "per frame (ImageJ PIV tables, pyTFM .npy pairs, TIFF pairs)")
    p.add_argument("--pixel-size", type=float, default=None,
                   help="µm per pixel of the displacement files' pixels (PIV coordinates and "
                        "displacements in px)")
    p.add_argument("--grid-step", type=float, default=None,
                   help="pixels between grid points of bare grids without coordinates (pyTFM)")
    _grid_options(p)
    _gel_options(p)
    p.add_argument("--skip-missing-frames", action="store_true",
                   help="skip the frames missing from numbered files (recorded)")
    p.add_argument("--out", required=True, help="output folder (replaced whole)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_traction)


def _calibration(args):
    """--pixel-size and --frame-interval, from the image file where not given."""
    from tfminfer import pipeline
    from tfminfer.io.images import resolve_calibration

    path = getattr(args, "images", None) or args.labels
    if args.positions:  # every position takes the first one's calibration
        path = path.replace(_PLACE, str(args.positions[0]))
    if args.pixel_size is not None and args.frame_interval is not None:
        return args.pixel_size, args.frame_interval
    cal = pipeline.file_calibration(path)
    pixel_size, _ = resolve_calibration(cal["pixel_size"], args.pixel_size, name="--pixel-size",
                                        unit="µm", source=cal["pixel_size_source"])
    interval, _ = resolve_calibration(cal["interval"], args.frame_interval,
                                      name="--frame-interval", unit="s",
                                      source=cal["interval_source"], required=False)
    if args.pixel_size is None:
        print(f"{pixel_size:.6g} µm per pixel, from {cal['pixel_size_source']}")
    if args.frame_interval is None and interval is not None:
        print(f"{interval:.6g} s between frames, from {cal['interval_source']}")
    return pixel_size, interval


def _inference_options(p):
    from tfminfer import inference, pipeline
    from tfminfer.attenuation import JUNCTION_STD_PX

    def default(name):
        return pipeline.Options.__dataclass_fields__[name].default

    source = p.add_mutually_exclusive_group()
    source.add_argument("--traction", nargs="+", default=None,
                        help="traction file(s): one multi-frame file or one per frame; without "
                             "them (or --displacements), relative tensions and pressures from "
                             "the cells' shapes alone")
    source.add_argument("--displacements", nargs="+", default=None,
                        help="substrate displacement file(s) instead of --traction: each "
                             "frame's tractions by FTTC with the gel options below")
    p.add_argument("--pixel-size", type=float, default=None,
                   help="image pixel size [µm] (default: the image file's calibration: "
                        "OME-XML, ImageJ or TIFF resolution in µm)")
    p.add_argument("--traction-pixel-size", type=float, default=None,
                   help="pixel size [µm] of the traction coordinates (default: --pixel-size)")
    p.add_argument("--traction-units", default=None,
                   help="traction units (Pa, kPa, nN/um2); default from the file, else Pa")
    p.add_argument("--traction-grid-step", type=float, default=None,
                   help="pixels between grid points of bare grids without coordinates (pyTFM)")
    _grid_options(p)
    sign = p.add_mutually_exclusive_group()
    # Default None (Options holds the default) so that argparse sees an explicit
    # "--traction-sign 1" and refuses it beside --substrate-on-cells.
    sign.add_argument("--traction-sign", type=int, choices=[1, -1], default=None,
                      help=f"1: the file stores the tissue's traction on the substrate "
                           f"(default {default('traction_sign')}); -1: the substrate's force on "
                           f"the cells")
    sign.add_argument("--substrate-on-cells", dest="traction_sign", action="store_const",
                      const=-1, help="the same as --traction-sign -1")
    p.add_argument("--offset", type=float, nargs=2, default=None, metavar=("DX", "DY"),
                   help="shift [µm] added to the traction coordinates")
    p.add_argument("--grid", type=float, default=None,
                   help="coarsen the traction grid to elements of this size [µm]")
    p.add_argument("--frame-interval", type=float, default=None,
                   help="time between frames [s] (default: the image file's, if it states one)")
    p.add_argument("--outside", choices=list(pipeline.OUTSIDE), default=default("outside"),
                   help="what lies outside the cells (auto: label 0 = medium, image border = "
                        "unknown) (default %(default)s)")
    p.add_argument("--medium-reach", type=float, default=default("medium_reach"),
                   help="medium tractions within this distance [µm] of the tissue count for "
                        "the nearest tissue element (default: 5 traction elements)")
    p.add_argument("--psf", default=default("psf"),
                   help="standard deviation [µm] of the TFM point spread the model applies "
                        "(0: exact tractions); auto (default): estimated from the first frame")
    p.add_argument("--subpixel", action=argparse.BooleanOptionalAction,
                   default=default("subpixel"),
                   help="fit junctions to the membranes (or the traced boundaries) to a "
                        "fraction of a pixel (--no-subpixel: pixel corners); default: on with "
                        "tractions, and for shape-only inference when the labels were "
                        "segmented from membrane images (junctions and arcs on their ridges)")
    p.add_argument("--outline-tolerance", type=float, default=default("outline_tolerance"),
                   help="how closely [px] colony outlines at the medium follow the cells "
                        "(default 1 px)")
    p.add_argument("--area-tolerance", type=float, default=default("area_tolerance"),
                   help="flag cells whose polygon area differs from their pixel area by more "
                        "than this fraction (default %(default)s)")
    p.add_argument("--shape-prior", action="store_true",
                   help="fit the vertex model's shape law (K_A, A_0, K_P, P_0) with per-cell "
                        "deviations instead of the smoothness prior")
    p.add_argument("--correct-junction-error", type=float, nargs="?", default=None,
                   const=JUNCTION_STD_PX, metavar="PX",
                   help="correct the attenuation of tensions by junction-position errors of "
                        f"PX per coordinate (default {JUNCTION_STD_PX:g} px, measured for "
                        "sub-pixel junctions at ~20 px per cell); frames of up to "
                        f"{pipeline.ATTENUATION_MAX_CELLS} cells")
    p.add_argument("--tension-model", choices=list(inference.TENSION_MODELS),
                   default=default("tension_model"),
                   help="cell: one cortical tension per cell, an edge's tension the sum of its "
                        "two cells' (the paper's); edge: one tension per edge "
                        "(default %(default)s)")
    p.add_argument("--method", choices=list(inference.METHODS), default=default("method"),
                   help="least-squares solver: lsmr (sparse iterative, any size), direct "
                        "(sparse LU, faster up to ~10^4 cells) or pinv (dense, small "
                        "systems) (default %(default)s)")
    # Default None (Options holds the default) so that --shape-prior can refuse an explicit one.
    p.add_argument("--regularization", default=None,
                   help=f"{default('regularization')} (default: gcv, on a central window of a "
                        "large tissue), gcv, lcurve, a weight, or none")
    p.add_argument("--trust-pickle", action="store_true",
                   help="allow loading Cellpose _seg.npy files (they can run code: only "
                        "for files you made)")
    _gel_options(p)
    p.add_argument("--no-continuum", action="store_true",
                   help="skip the continuum (BISM) stress maps from the tractions and their "
                        "per-cell averages")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG stress maps")
    p.add_argument("--frames", "--frame", type=int, nargs="+", default=None, metavar="K",
                   help="analyse only these frames (0-based); a single label image then goes "
                        "with each chosen frame of a traction series (default: every frame)")
    p.add_argument("--skip-missing-frames", action="store_true",
                   help="analyse the frames that have a traction file when numbered files "
                        "leave gaps (the gaps are recorded in metadata.json)")
    _worker_options(p, what="frames")
    p.add_argument("--positions", nargs="+", default=None, metavar="FOLDER",
                   help="several experiments (positions) as one job: {position} in the input "
                        "paths stands for each folder; results in --out/NAME per position and "
                        "a table across them, positions.csv")
    p.add_argument("--restart", action="store_true",
                   help="discard the finished frames of an interrupted run of --out instead of "
                        "resuming it")
    p.add_argument("--out", required=True,
                   help="output folder; an interrupted run of the same command resumes")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_pipeline)


def _worker_options(p, *, what):
    from tfminfer.workers import default_workers

    p.add_argument("--workers", type=int, default=default_workers(),
                   help=f"local processes running the {what} (default: the cores, "
                        "%(default)s)")
    p.add_argument("--scheduler", default=None,
                   help=f"dask.distributed scheduler address (tcp://host:8786) to run the {what} "
                        "on instead (needs tfminfer[dask]; its workers must see the same files)")


def _sweep(args) -> int:
    from tfminfer.sweep import SweepSpec, run_sweep

    spec = SweepSpec(v0=tuple(args.v0), p0=tuple(args.p0), dr=tuple(args.dr), a0=tuple(args.a0),
                     n_cells=args.n_cells, mean_area=args.mean_area, n_steps=args.steps,
                     relax_steps=args.relax_steps, sample_every=args.sample_every, dt=args.dt,
                     seed=args.seed)
    table = run_sweep(spec, out=args.out, workers=args.workers, scheduler=args.scheduler,
                      progress=not args.quiet)
    print(f"{len(table)} points in {args.out}")
    if args.figure:
        from tfminfer.plot import save_phase_diagrams  # matplotlib: imported only when drawing

        print(f"phase diagrams in {save_phase_diagrams(args.figure, table)}")
    return 0


def _demo(args) -> int:
    from tfminfer.demo import run_demo

    report = run_demo(out=args.out, progress=not args.quiet, seed=args.seed)
    print(report.summary())
    return 0


def _demo_options(p):
    p.add_argument("--out", default="tfminfer-demo", help="output folder (default %(default)s)")
    p.add_argument("--seed", type=int, default=2017, help="random seed (default %(default)s)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_demo)


def _synthesize_options(p):
    p.add_argument("case", help="bundled case name (solid, liquid, ci) or a case .json file")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--frames", type=int, default=None,
                   help="number of frames (a time-lapse stack); default from the case")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_synthesize)


def _infer_options(p):
    from tfminfer.io.segmentations import KINDS

    p.add_argument("--labels", required=True,
                   help="label image/stack (TIFF, PNG, Cellpose _seg.npy, skeleton, pyTFM mask)")
    p.add_argument("--label-kind", choices=list(KINDS), default="auto",
                   help="what the labels file holds (default: detected); pytfm: a pyTFM mask "
                        "(1 = traction-area outline, 2 = cell borders), whose area sets the "
                        "colony's traction balance")
    p.add_argument("--boundary-value", type=int, default=None, metavar="V",
                   help="pixel value of the cell boundaries in a skeleton, boundary image or "
                        "pyTFM mask (default: the nonzero pixels; pyTFM: 2)")
    p.add_argument("--outline-value", type=int, default=None, metavar="V",
                   help="pixel value of a pyTFM mask's traction-area outline (default 1)")
    p.add_argument("--max-gap", type=int, default=None, metavar="PX",
                   help="close gaps of up to PX pixels in drawn boundaries (default 0; 3 for "
                        "boundary images)")
    _inference_options(p)


def _run_options(p):
    p.add_argument("--images", required=True, help="boundary-image TIFF (frame or stack)")
    p.add_argument("--cell-diameter", type=float, required=True,
                   help="expected cell diameter [µm]")
    _inference_options(p)


def _sweep_options(p):
    from tfminfer.sweep import SweepSpec

    spec = SweepSpec()  # the defaults, defined there (and in spv.Params) only
    p.add_argument("--v0", type=float, nargs="+", required=True, help="speeds")
    p.add_argument("--p0", type=float, nargs="+", required=True, help="preferred perimeters")
    p.add_argument("--dr", type=float, nargs="+", default=list(spec.dr),
                   help="rotational diffusion rates (default %(default)s)")
    p.add_argument("--a0", type=float, nargs="+", default=list(spec.a0),
                   help="preferred areas (default %(default)s)")
    p.add_argument("--n-cells", "--cells", type=int, default=spec.n_cells,
                   help="cells per point (default %(default)s)")
    p.add_argument("--mean-area", type=float, default=spec.mean_area,
                   help="mean cell area setting the box, L = sqrt(n-cells * mean-area) "
                        "(default %(default)s)")
    p.add_argument("--steps", type=int, default=spec.n_steps,
                   help="recorded steps per point (default %(default)s)")
    p.add_argument("--relax-steps", "--relax", type=int, default=spec.relax_steps,
                   help="relaxation steps per point (default %(default)s)")
    p.add_argument("--sample-every", type=int, default=spec.sample_every,
                   help="steps between samples (default %(default)s)")
    p.add_argument("--dt", type=float, default=spec.dt,
                   help="integration time step (default %(default)s)")
    p.add_argument("--seed", type=int, default=spec.seed,
                   help="sweep seed (default %(default)s)")
    _worker_options(p, what="points")
    p.add_argument("--out", required=True, help="results table (CSV); resumes if it exists")
    p.add_argument("--figure", default=None,
                   help="also write heat maps of q, D_eff, stresses, tau_m, eta_eff (PNG)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_sweep)


def _simulate_options(p):
    from tfminfer.spv import Params

    model = Params()  # the defaults, defined there only
    p.add_argument("--n-cells", "--cells", type=int, default=400,
                   help="number of cells N (default %(default)s)")
    for name, what in (("p0", "preferred perimeter P0"), ("v0", "self-propulsion speed"),
                       ("dr", "rotational diffusion rate"), ("dt", "integration time step"),
                       ("a0", "preferred area A0"), ("ka", "area stiffness K_A"),
                       ("kp", "perimeter stiffness K_P"), ("mu", "mobility")):
        p.add_argument(f"--{name}", type=float, default=getattr(model, name),
                       help=f"{what} (default %(default)s)")
    # Default None: with --resume, no --steps means the run's own target.
    steps = 10000
    p.add_argument("--steps", type=int, default=None,
                   help=f"number of steps (default {steps}); with --resume, extend the run to "
                        f"this many steps in total")
    p.add_argument("--save-every", type=int, default=100,
                   help="steps between saved frames; the last step is saved too "
                        "(default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default %(default)s)")
    p.add_argument("--out", required=True, help="trajectory folder")
    p.add_argument("--resume", action="store_true",
                   help="continue the trajectory in --out (options other than --steps are "
                        "read from it)")
    p.add_argument("--overwrite", action="store_true", help="replace a trajectory in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    names = ("n_cells", "p0", "v0", "dr", "dt", "a0", "ka", "kp", "mu", "save_every", "seed",
             "overwrite")
    p.set_defaults(func=_simulate, new_run_steps=steps,
                   run_defaults={name: p.get_default(name) for name in names})


#: Every command: its one-line help and the function that adds its options.
COMMANDS = {
    "demo": ("simulate a tissue and report what tfminfer measures", _demo_options),
    "synthesize": ("write a synthetic experiment: images, tractions, ground truth",
                   _synthesize_options),
    "infer": ("infer stresses from a label image and tractions (or its shape alone)",
              _infer_options),
    "run": ("segment boundary images, then infer as `infer`", _run_options),
    "traction": ("tractions from substrate displacements (FTTC)", _traction_options),
    "sweep": ("SPV parameter sweep reduced to rheological observables", _sweep_options),
    "simulate": ("run an SPV simulation and save its trajectory", _simulate_options),
}


class _Parser(argparse.ArgumentParser):
    """argparse with its errors said in two lines, not after the whole usage block (the
    commands have dozens of options)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n({self.prog} --help lists the "
                     "options)\n")


def _parser(commands=None) -> argparse.ArgumentParser:
    """The parser, with the options of ``commands`` (default: every command)."""
    parser = _Parser(
        prog="tfminfer",
        description="Traction-based mechanical inference for epithelial monolayers.",
    )
    parser.add_argument("--version", action="version", version=f"tfminfer {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (text, add_options) in COMMANDS.items():
        command = sub.add_parser(name, help=text)
        if commands is None or name in commands:
            add_options(command)
    return parser


#: The library's argument names in its messages, and the flags that set them.
_FLAGS = (("grid_step=", "--traction-grid-step "), ("units=", "--traction-units "),
          ("kind=", "--label-kind "), ("overwrite=True", "--overwrite"),
          ("trust=True", "--trust-pickle"), ("pixel_size=", "--traction-pixel-size "),
          ("image_shape=", "--image-shape "), ("variables=", "--variables "),
          ("boundary_value=", "--boundary-value "), ("outline_value=", "--outline-value "),
          ("max_gap=", "--max-gap "), ("frame=", "--frames "))
_PLACEHOLDERS = {"kind=": "KIND", "units=": "UNIT", "grid_step=": "STEP", "pixel_size=": "SIZE",
                 "image_shape=": "H W", "variables=": "ROLE=NAME", "boundary_value=": "V",
                 "outline_value=": "V", "max_gap=": "PX", "frame=": "K"}
# Where the files read are displacements, some keywords are other flags.
_DISPLACEMENT_FLAGS = {"units=": "--displacement-units "}
_TRACTION_COMMAND_FLAGS = {"grid_step=": "--grid-step ", "pixel_size=": "--pixel-size ",
                           "units=": "--displacement-units "}


# Options checked by the library whose messages say "NAME must ...": their flags.
_OPTION_FLAGS = ("pixel_size", "cell_diameter", "traction_pixel_size", "traction_grid_step",
                 "grid", "frame_interval", "medium_reach", "offset", "psf", "outline_tolerance",
                 "area_tolerance", "workers", "young", "poisson", "thickness", "filter_sigma")
# Keyword arguments with a value written as Python, and the flags' way of writing it.
_PYTHON_VALUES = ((r"variables=\{[^}]*\}", "--variables ROLE=NAME ..."),
                  # The command line reads files by their extension and content.
                  (r"Pass format= one of [^.]* if the extension is misleading",
                   "Give the file the extension of its format if it is misleading"),
                  (r"pass the right format= or the right file",
                   "give the right file, or the file the extension of its format"),
                  (r"or pass format=", "or give the file the extension of its format"),
                  (r"weight=<", "--weight <"),
                  (r", variant=", ""),  # --variables names the variant's arrays
                  (r"\(coordinates='px'\), or coordinates='um' if they are already micrometres "
                   r"\(coordinates='sim' with units='sim' for simulations\)",
                   "or --traction-pixel-size 1 if they are already micrometres"),
                  (r"or raise (tfminfer\.io\._source\.MAX_\w+)", r"or, from Python, raise \1"),
                  (r"image_shape=\((\d+), (\d+)\)", r"--image-shape \1 \2"),
                  (r"thickness=None", "--thickness inf"),
                  (r"weight='(\w+)'", r"--weight \1"),
                  (r"young=", "--young "), (r"poisson=", "--poisson "))


def _for_the_command_line(message: str, args=None) -> str:
    """A library message with its keyword arguments named as this CLI's flags."""
    flags = dict(_FLAGS)
    if getattr(args, "command", None) == "traction":
        flags.update(_TRACTION_COMMAND_FLAGS)
    elif getattr(args, "displacements", None) is not None:
        flags.update(_DISPLACEMENT_FLAGS)
    for pattern, flag in _PYTHON_VALUES:
        message = re.sub(rf"(?<![\w-]){pattern}", flag, message)
    for name, flag in flags.items():
        # A keyword named without its value ("pass kind= ...") gets the flag's placeholder.
        if name.endswith("="):
            bare = flag.strip() + " " + _PLACEHOLDERS.get(name, "VALUE")
            message = re.sub(rf"(?<![\w-]){re.escape(name)}(?=[\s,.;:)]|$)", bare, message)
        message = re.sub(rf"(?<![\w-]){re.escape(name)}", flag, message)
    for name in _OPTION_FLAGS:
        flag = "--" + name.replace("_", "-")
        message = re.sub(rf"(?<![\w-]){name}(?= must)", flag, message)
        message = re.sub(rf"^{name}(?=:)", flag, message)
    return message


def main(argv=None) -> int:
    """Run the command line; return the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = _parser([a for a in argv if a in COMMANDS][:1]).parse_args(argv)

    def show(message, category, *_args, **_kwargs):
        # One line per warning, without the Python source line it was raised from.
        print(f"tfminfer {args.command}: warning: {_for_the_command_line(str(message), args)}",
              file=sys.stderr)

    with warnings.catch_warnings():
        warnings.showwarning = show
        try:
            return args.func(args)
        except InputError as exc:
            print(f"tfminfer {args.command}: error: {_for_the_command_line(str(exc), args)}",
                  file=sys.stderr)
            return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
