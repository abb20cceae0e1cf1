"""Command-line front end: parses arguments and calls the library, nothing more.

``tfminfer demo`` runs the main job; ``tfminfer simulate`` runs (or resumes) an
SPV trajectory; ``tfminfer synthesize`` writes a synthetic TFM experiment.
``main(argv)`` returns the exit status: 0 on success, 2 for bad input (the
message names the argument or file and the fix).
"""

from __future__ import annotations

import argparse
import sys

from tfminfer.errors import InputError

__all__ = ["main"]


def _simulate(args) -> int:
    from tfminfer import spv

    if args.resume:
        state = spv.resume(args.out, progress=not args.quiet)
    else:
        params = spv.Params(p0=args.p0, v0=args.v0, dr=args.dr, dt=args.dt, a0=args.a0,
                            ka=args.ka, kp=args.kp, mu=args.mu)
        state = spv.init(args.cells, params, rng=args.seed)
        state = spv.simulate(state, params, args.steps, out=args.out,
                             save_every=args.save_every, progress=not args.quiet,
                             overwrite=args.overwrite)
    print(f"step {state.step}: shape index q = {spv.shape_index(state):.4f}; "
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


def _demo(args) -> int:
    from tfminfer.demo import run_demo

    report = run_demo(out=args.out, progress=not args.quiet, seed=args.seed)
    print(report.summary())
    return 0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tfminfer",
        description="Traction-based mechanical inference for epithelial monolayers.",
    )
    from tfminfer import __version__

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

    sim = sub.add_parser("simulate", help="run an SPV simulation and save its trajectory")
    sim.add_argument("--cells", type=int, default=400, help="number of cells N")
    sim.add_argument("--p0", type=float, default=3.8, help="preferred perimeter P0")
    sim.add_argument("--v0", type=float, default=0.1, help="self-propulsion speed")
    sim.add_argument("--dr", type=float, default=1.0, help="rotational diffusion rate")
    sim.add_argument("--dt", type=float, default=0.01, help="time step")
    sim.add_argument("--a0", type=float, default=1.0, help="preferred area A0")
    sim.add_argument("--ka", type=float, default=1.0, help="area stiffness K_A")
    sim.add_argument("--kp", type=float, default=1.0, help="perimeter stiffness K_P")
    sim.add_argument("--mu", type=float, default=1.0, help="mobility")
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
