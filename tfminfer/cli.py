"""Command-line front end: parses arguments and calls the library, nothing more.

``tfminfer demo`` runs the main job; ``tfminfer simulate`` runs (or resumes) an
SPV trajectory; ``tfminfer synthesize`` writes a synthetic TFM experiment;
``tfminfer infer`` and ``tfminfer run`` analyse experiments (labels or images
plus traction files) through :mod:`tfminfer.pipeline`, whose ``Options`` hold
every default; ``tfminfer sweep`` runs an SPV parameter sweep.
``main(argv)`` returns the exit status: 0 on success, 2 for bad input (the
message names the argument or file and the fix).
"""

from __future__ import annotations

import argparse
import sys

from tfminfer import __version__, inference, pipeline, spv
from tfminfer.demo import run_demo
from tfminfer.errors import InputError
from tfminfer.spv import Params
from tfminfer.sweep import SweepSpec, run_sweep
from tfminfer.synthetic import experiment as ex

__all__ = ["main"]


def _simulate(args) -> int:
    if args.resume:
        state = spv.resume(args.out, progress=not args.quiet)
    else:
        params = spv.Params(p0=args.p0, v0=args.v0, dr=args.dr, dt=args.dt, a0=args.a0,
                            ka=args.ka, kp=args.kp, mu=args.mu)
        state = spv.init(args.n_cells, params, rng=args.seed)
        state = spv.simulate(state, params, args.steps, out=args.out,
                             save_every=args.save_every, progress=not args.quiet,
                             overwrite=args.overwrite)
    print(f"step {state.step}: shape index q = {spv.shape_index(state):.4f}; "
          f"trajectory in {args.out}")
    return 0


def _synthesize(args) -> int:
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
    regularization = None if args.regularization == "none" else args.regularization
    if regularization is not None and regularization not in ("gcv", "lcurve", "auto"):
        try:
            regularization = float(regularization)
        except ValueError:
            raise InputError(f"--regularization must be auto, gcv, lcurve, none or a number; got "
                             f"{args.regularization!r}") from None
    options = pipeline.Options(
        pixel_size=args.pixel_size, cell_diameter=getattr(args, "cell_diameter", None),
        traction_pixel_size=args.traction_pixel_size, traction_units=args.traction_units,
        traction_sign=-1 if args.substrate_on_cells else args.traction_sign,
        traction_grid_step=args.traction_grid_step,
        offset=None if args.offset is None else tuple(args.offset), grid=args.grid,
        frame_interval=args.frame_interval, outside=args.outside,
        tension_model=args.tension_model, method=args.method, regularization=regularization,
        trust_pickle=args.trust_pickle, figures=not args.no_figures)
    report = pipeline.run(
        images=getattr(args, "images", None), labels=getattr(args, "labels", None),
        traction=args.traction if len(args.traction) > 1 else args.traction[0],
        out=args.out, options=options, progress=not args.quiet)
    print(report.summary())
    return 0


def _option_default(name):
    return pipeline.Options.__dataclass_fields__[name].default


def _add_inference_options(p):
    p.add_argument("--traction", nargs="+", required=True,
                   help="traction file(s): one multi-frame file or one per frame")
    p.add_argument("--pixel-size", type=float, required=True, help="image pixel size [µm]")
    p.add_argument("--traction-pixel-size", type=float, default=None,
                   help="pixel size [µm] of the traction coordinates (default: --pixel-size)")
    p.add_argument("--traction-units", default=None,
                   help="traction units (Pa, kPa, nN/um2); default from the file, else Pa")
    p.add_argument("--traction-grid-step", type=float, default=None,
                   help="pixels between grid points of bare grids without coordinates (pyTFM)")
    p.add_argument("--traction-sign", type=int, choices=[1, -1],
                   default=_option_default("traction_sign"),
                   help="1: the file stores the tissue's traction on the substrate (default); "
                        "-1: the substrate's force on the cells")
    p.add_argument("--substrate-on-cells", action="store_true",
                   help="the same as --traction-sign -1")
    p.add_argument("--offset", type=float, nargs=2, default=None, metavar=("DX", "DY"),
                   help="shift [µm] added to the traction coordinates")
    p.add_argument("--grid", type=float, default=None,
                   help="coarsen the traction grid to elements of this size [µm]")
    p.add_argument("--frame-interval", type=float, default=None, help="time between frames [s]")
    p.add_argument("--outside", choices=list(pipeline.OUTSIDE),
                   default=_option_default("outside"),
                   help="what lies outside the cells (auto: label 0 = medium, image border = "
                        "unknown)")
    p.add_argument("--tension-model", choices=list(inference.TENSION_MODELS),
                   default=_option_default("tension_model"))
    p.add_argument("--method", choices=list(inference.METHODS),
                   default=_option_default("method"))
    p.add_argument("--regularization", default=_option_default("regularization"),
                   help="auto (default: gcv for small systems, lcurve for large), gcv, lcurve, "
                        "a weight, or none")
    p.add_argument("--trust-pickle", action="store_true",
                   help="allow loading Cellpose _seg.npy files (they can run code: only "
                        "for files you made)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG stress maps")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_pipeline)


def _sweep(args) -> int:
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
    report = run_demo(out=args.out, progress=not args.quiet, seed=args.seed)
    print(report.summary())
    return 0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tfminfer",
        description="Traction-based mechanical inference for epithelial monolayers.",
    )
    parser.add_argument("--version", action="version", version=f"tfminfer {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="simulate a tissue and report what tfminfer measures")
    demo.add_argument("--out", default="tfminfer-demo", help="output folder (default %(default)s)")
    demo.add_argument("--seed", type=int, default=2017, help="random seed (default %(default)s)")
    demo.add_argument("--quiet", action="store_true", help="no progress bars")
    demo.set_defaults(func=_demo)

    syn = sub.add_parser("synthesize",
                         help="write a synthetic experiment: images, tractions, ground truth")
    syn.add_argument("case", help="bundled case name (solid, liquid, ci) or a case .json file")
    syn.add_argument("--out", required=True, help="output folder")
    syn.add_argument("--frames", type=int, default=None,
                     help="number of frames (a time-lapse stack); default from the case")
    syn.add_argument("--quiet", action="store_true", help="no progress bar")
    syn.set_defaults(func=_synthesize)

    inf = sub.add_parser("infer", help="infer stresses from a label image and tractions")
    inf.add_argument("--labels", required=True,
                     help="label image/stack (TIFF, PNG, Cellpose _seg.npy, skeleton)")
    _add_inference_options(inf)

    pipe = sub.add_parser("run", help="segment boundary images, then infer as `infer`")
    pipe.add_argument("--images", required=True, help="boundary-image TIFF (frame or stack)")
    pipe.add_argument("--cell-diameter", type=float, required=True,
                      help="expected cell diameter [µm]")
    _add_inference_options(pipe)

    # Defaults come from the library (spv.Params, SweepSpec), never copied here.
    model, spec = Params(), SweepSpec()
    sw = sub.add_parser("sweep", help="SPV parameter sweep reduced to rheological observables")
    sw.add_argument("--v0", type=float, nargs="+", required=True, help="speeds")
    sw.add_argument("--p0", type=float, nargs="+", required=True, help="preferred perimeters")
    sw.add_argument("--dr", type=float, nargs="+", default=list(spec.dr),
                    help="rotational diffusion rates (default %(default)s)")
    sw.add_argument("--a0", type=float, nargs="+", default=list(spec.a0),
                    help="preferred areas (default %(default)s)")
    sw.add_argument("--n-cells", "--cells", type=int, default=spec.n_cells,
                    help="cells per point (default %(default)s)")
    sw.add_argument("--mean-area", type=float, default=spec.mean_area,
                    help="mean cell area setting the box, L = sqrt(n-cells * mean-area) "
                         "(default %(default)s)")
    sw.add_argument("--steps", type=int, default=spec.n_steps,
                    help="recorded steps per point (default %(default)s)")
    sw.add_argument("--relax-steps", "--relax", type=int, default=spec.relax_steps,
                    help="relaxation steps per point (default %(default)s)")
    sw.add_argument("--sample-every", type=int, default=spec.sample_every,
                    help="steps between samples (default %(default)s)")
    sw.add_argument("--dt", type=float, default=spec.dt,
                    help="integration time step (default %(default)s)")
    sw.add_argument("--seed", type=int, default=spec.seed,
                    help="sweep seed (default %(default)s)")
    sw.add_argument("--workers", type=int, default=2, help="local processes")
    sw.add_argument("--scheduler", default=None,
                    help="dask.distributed scheduler address (needs tfminfer[dask])")
    sw.add_argument("--out", required=True, help="results table (CSV); resumes if it exists")
    sw.add_argument("--figure", default=None,
                    help="also write heat maps of q, D_eff, stresses, tau_m, eta_eff (PNG)")
    sw.add_argument("--quiet", action="store_true")
    sw.set_defaults(func=_sweep)

    sim = sub.add_parser("simulate", help="run an SPV simulation and save its trajectory")
    sim.add_argument("--n-cells", "--cells", type=int, default=400,
                     help="number of cells N (default %(default)s)")
    for name, what in (("p0", "preferred perimeter P0"), ("v0", "self-propulsion speed"),
                       ("dr", "rotational diffusion rate"), ("dt", "integration time step"),
                       ("a0", "preferred area A0"), ("ka", "area stiffness K_A"),
                       ("kp", "perimeter stiffness K_P"), ("mu", "mobility")):
        sim.add_argument(f"--{name}", type=float, default=getattr(model, name),
                         help=f"{what} (default %(default)s)")
    sim.add_argument("--steps", type=int, default=10000, help="number of steps")
    sim.add_argument("--save-every", type=int, default=100, help="steps between saved frames")
    sim.add_argument("--seed", type=int, default=0, help="random seed")
    sim.add_argument("--out", required=True, help="trajectory folder")
    sim.add_argument("--resume", action="store_true",
                     help="continue the trajectory in --out (other options are read from it)")
    sim.add_argument("--overwrite", action="store_true", help="replace a trajectory in --out")
    sim.add_argument("--quiet", action="store_true", help="no progress bar")
    sim.set_defaults(func=_simulate)
    return parser


def main(argv=None) -> int:
    """Run the command line; return the exit status."""
    args = _parser().parse_args(argv)
    try:
        return args.func(args)
    except InputError as exc:
        print(f"tfminfer {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
