"""Command line of the full model: ``python -m fullmodel <command> …``.

    python -m fullmodel coefficients --json [--nz 8] [--levels 2] [--k 0.2] [--ny 32]
    python -m fullmodel column --h 4.1 --delta 1.2 --json [--n 64] [--branch upper]
    mpirun -n N python -m fullmodel run case.toml [--output DIR] [--restart] [--overwrite]

Machine-readable output is one JSON object on stdout (``--json``); logs go
to stderr.  Bad arguments: one message on stderr, exit code 2, nothing done.
Under ``mpirun`` only rank 0 prints.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from mpi4py import MPI


def _positive(kind):
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not (value > 0 and math.isfinite(value)):
            raise argparse.ArgumentTypeError(f"must be positive, got {text}")
        return value
    return parse


def _delta(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not 0.0 <= value < 2.0:
        raise argparse.ArgumentTypeError(f"delta must lie in [0, 2), got {text}")
    return value


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m fullmodel", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    c = sub.add_parser("coefficients", help="μ, α1 (both closures), α2 from 3D Stokes flow")
    c.add_argument("--json", action="store_true", help="print one JSON object")
    c.add_argument("--nz", type=_positive(int), default=8, help="layers of the finest mesh")
    c.add_argument("--levels", type=_positive(int), default=2,
                   help="meshes nz/2^m for the mesh-error estimate (≥ 2 for an estimate)")
    c.add_argument("--k", type=_positive(float), default=0.2,
                   help="largest wavenumber (k h) of the long-wave extrapolation")
    c.add_argument("--ny", type=_positive(int), default=32, help="cells per half-wavelength")
    c.add_argument("--closure", choices=("both", "paper", "traction_free"), default="both")
    c.add_argument("--solver", choices=("direct", "iterative"), default="direct")

    col = sub.add_parser("column", help="the uniform steady column of a flat layer")
    col.add_argument("--h", type=_positive(float), required=True, help="layer thickness")
    col.add_argument("--delta", type=_delta, required=True, help="control parameter δ")
    col.add_argument("--G", type=float, default=1.0, help="g sin φ")
    col.add_argument("--eta", type=_positive(float), default=1.0, help="viscosity η")
    col.add_argument("--n", type=_positive(int), default=64, help="cells in z (P2)")
    col.add_argument("--grading", type=_positive(float), default=1.0)
    col.add_argument("--branch", choices=("upper", "lower"), default="upper")
    col.add_argument("--json", action="store_true", help="print one JSON object")

    run = sub.add_parser("run", help="a time-dependent chute run from a case file "
                         "(format: fullmodel/case.py, fullmodel/cases/README.md)")
    run.add_argument("case", help="the case file (TOML)")
    run.add_argument("--output", help="output folder (overrides output.directory)")
    run.add_argument("--restart", action="store_true",
                     help="continue from the output folder's checkpoint.h5")
    run.add_argument("--overwrite", action="store_true",
                     help="replace a previous run's files in the output folder")
    run.add_argument("--t-end", type=_positive(float), help="end time (overrides time.t_end)")
    run.add_argument("--index", type=int, help="with a [sweep] table: run only this case "
                     "(independent jobs); default: every case in turn")
    return parser


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    comm = MPI.COMM_WORLD
    if args.command == "run":
        from .simulation import run_case_file

        return run_case_file(args.case, output=args.output, restart=args.restart,
                             overwrite=args.overwrite, t_end=args.t_end, index=args.index,
                             comm=comm)
    if args.command == "coefficients":
        from .coefficients import measure_all

        closures = ("paper", "traction_free") if args.closure == "both" else (args.closure,)
        result = measure_all(args.nz, k=args.k, ny=args.ny, levels=args.levels,
                             closures=closures, solver=args.solver, comm=comm)
        result["ranks"] = comm.size
    else:
        from .column import ColumnError, solve_column

        try:
            state = solve_column(args.h, args.delta, G=args.G, eta=args.eta, n=args.n,
                                 grading=args.grading, branch=args.branch)
        except ColumnError as exc:
            print(f"python -m fullmodel column: {exc}", file=sys.stderr)
            return 1
        result = state.summary() | {"n": args.n, "branch": args.branch}
    if comm.rank == 0:
        if args.json:
            print(json.dumps(result, indent=1, default=float))
        else:
            for key, value in result.items():
                print(f"{key}: {value}")
    return 0
