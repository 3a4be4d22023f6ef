"""Command line of the full model: ``python -m fullmodel <command> …``.

    python -m fullmodel coefficients --json [--nz 8] [--levels 2] [--k 0.2] [--ny 32]
    python -m fullmodel column --h 4.1 --delta 1.2 --json [--n 64] [--branch upper]
    mpirun -n N python -m fullmodel run case.toml [--output DIR] [--restart] [--overwrite]
                                                  [--wall-time HH:MM:SS]
                                                  [--start-from OTHER_RUN/checkpoint.h5]
    python -m fullmodel stability --delta0 1.5 --G 0.2 --alpha-y 0.5 --beta 3.14 --J0 0.2
        [--eta 1] [--Gn 0] [--closure paper|traction_free] [--ky K …] [--kx K] [--n N] --json

Machine-readable output is one JSON object on stdout (``--json``); logs go
to stderr.  Bad arguments: one message on stderr, exit code 2, nothing done.
Under ``mpirun`` only rank 0 prints, and every rank exits with the same code:

    0   finished
    1   failed (the run cannot continue, or an output file could not be written;
        the last checkpoint is kept)
    2   bad input: arguments, case file, a physically impossible case (nothing written)
    75  checkpointed, not finished: SIGTERM or SIGUSR1 (to every rank; mpirun forwards
        SIGUSR1) or --wall-time stopped the run after a step and a checkpoint;
        continue with --restart

An error is printed once, by rank 0, with the rank it came from.  (A rank that fails
while the others wait in a collective operation cannot tell rank 0: it prints its
error itself and aborts the job, exit code 1.)  Before any form is compiled, stale
entries of the FFCx JIT cache (left by a killed compile) are removed.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import traceback

import numpy as np
from mpi4py import MPI

from common.serialize import json_dumps

from . import batch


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

    st = sub.add_parser("stability", help="the exact linear theory of the layer: λ(kx, ky), "
                        "band, spatial and absolute growth (fullmodel.stability)")
    st.add_argument("--delta0", type=_delta, required=True, help="control parameter δ0")
    st.add_argument("--G", type=float, default=1.0, help="g sin φ (≥ 0; > 0 with --J0)")
    st.add_argument("--Gn", type=float, default=0.0, help="g cos φ in the static stress")
    st.add_argument("--eta", type=float, default=1.0, help="viscosity η (> 0)")
    st.add_argument("--alpha-y", type=float, default=0.0, help="αy (the paper's αy - αz)")
    st.add_argument("--alpha-x", type=float, default=0.0, help="αx")
    st.add_argument("--alpha-z", type=float, default=0.0, help="αz")
    st.add_argument("--beta", type=float, default=0.0, help="β in δ = δ0 - β ∂x h")
    st.add_argument("--closure", choices=("paper", "traction_free"), default="paper")
    state = st.add_mutually_exclusive_group(required=True)
    state.add_argument("--J0", type=_positive(float), help="inlet flux (upper branch)")
    state.add_argument("--h0", type=_positive(float), help="layer thickness instead of J0")
    st.add_argument("--ky", type=_positive(float), nargs="+",
                    help="transverse wavenumbers (default k h0 = 0.1 0.25 0.5 1 2)")
    st.add_argument("--kx", type=float, default=0.0, help="downhill wavenumber of 'growth'")
    st.add_argument("--n", type=_positive(int), default=24, help="Chebyshev degree N in z")
    st.add_argument("--no-spatial", action="store_true", help="skip the spatial growth rates")
    st.add_argument("--no-absolute", action="store_true", help="skip the absolute growth rate")
    st.add_argument("--json", action="store_true", help="print one JSON object")

    run = sub.add_parser("run", help="a time-dependent chute run from a case file "
                         "(format: fullmodel/case.py, fullmodel/cases/README.md)")
    run.add_argument("case", help="the case file (TOML)")
    run.add_argument("--output", help="output folder (overrides output.directory)")
    run.add_argument("--restart", action="store_true",
                     help="continue from the output folder's checkpoint.h5")
    run.add_argument("--start-from", metavar="CHECKPOINT",
                     help="start a new run from another run's checkpoint (other physics, "
                     "or another mesh of the same chute: interpolated, "
                     "fullmodel/remesh.py) instead of the case's initial state")
    run.add_argument("--overwrite", action="store_true",
                     help="replace a previous run's files in the output folder")
    run.add_argument("--t-end", type=_positive(float), help="end time (overrides time.t_end)")
    run.add_argument("--index", type=int, help="with a [sweep] table: run only this case "
                     "(independent jobs); default: every case in turn")
    run.add_argument("--wall-time", type=_wall_time, metavar="HH:MM:SS",
                     help="stop cleanly (checkpoint, exit code 75) before this much wall "
                     "time since the program's start is spent, judged from the measured "
                     "step and checkpoint cost; give a few minutes less than the job's "
                     "limit")
    return parser


def _wall_time(text):
    try:
        return batch.parse_wall_time(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


AGREE_TIMEOUT = 20.0  # seconds a failing rank waits for the others before it aborts


def _finish(comm, code: int, error: str | None) -> int:
    """Every rank's exit code and error, agreed on a communicator of their own.

    A rank that failed waits ``AGREE_TIMEOUT`` seconds for the others; if they do not
    come (they wait in a collective of the run), it prints its error and aborts the job.
    """
    mine = np.array([code], dtype=np.int64)
    codes = np.zeros(comm.size, dtype=np.int64)
    request = comm.Iallgather(mine, codes)
    if error is None:
        request.Wait()
    else:
        deadline = time.monotonic() + AGREE_TIMEOUT
        while not request.Test():
            if time.monotonic() > deadline:
                sys.stderr.write(f"python -m fullmodel: rank {comm.rank}: {error}\n"
                                 f"(the other ranks wait in a collective operation: "
                                 f"aborting the job)\n")
                sys.stderr.flush()
                MPI.COMM_WORLD.Abort(batch.EXIT_FAILED)
            time.sleep(0.05)
    errors = comm.gather(error, root=0)
    if comm.rank == 0:
        for rank, e in enumerate(errors):
            if e is not None:
                where = f"rank {rank}: " if comm.size > 1 else ""
                print(f"python -m fullmodel: {where}{e}", file=sys.stderr)
                break
    return int(codes.max())


def _print_result(result: dict, as_json: bool, comm) -> None:
    """One JSON object, or key: value lines, on rank 0's stdout."""
    if comm.rank == 0:
        if as_json:
            print(json_dumps(result))
        else:
            for key, value in result.items():
                print(f"{key}: {value}")


def _stability(args, comm) -> int:
    # Each subcommand imports its own modules: `stability` never loads the 3D model.
    from common.records import ConfigError

    from .params import Physics
    from .stability import StabilityError, summarize

    try:
        physics = Physics.from_dict({
            "G": args.G, "Gn": args.Gn, "eta": args.eta, "alpha_x": args.alpha_x,
            "alpha_y": args.alpha_y, "alpha_z": args.alpha_z, "delta0": args.delta0,
            "beta": args.beta, "closure": args.closure})
        result = summarize(physics, J0=args.J0, h0=args.h0, ky=args.ky, kx=args.kx, N=args.n,
                           spatial=not args.no_spatial, absolute=not args.no_absolute)
    except (ConfigError, StabilityError) as exc:
        if comm.rank == 0:
            print(f"python -m fullmodel stability: {exc}", file=sys.stderr)
        return 2
    _print_result(result, args.json, comm)
    return 0


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    comm = MPI.COMM_WORLD
    agree = comm.Dup()  # the final agreement never mixes with the run's collectives
    code, error = batch.EXIT_FAILED, None
    try:
        batch.clean_jit_cache(comm)
        code = _command(args, comm)
    except Exception as exc:  # noqa: BLE001 - an unexpected error: agreed on below
        error = f"{type(exc).__name__}: {exc}\n" + "".join(
            traceback.format_exception(exc)).rstrip()
    code = _finish(agree, code, error)
    agree.Free()
    return code


def _command(args, comm) -> int:
    if args.command == "run":  # subcommands import their modules (see _stability)
        from .runner import run_case_file

        return run_case_file(args.case, output=args.output, restart=args.restart,
                             overwrite=args.overwrite, t_end=args.t_end, index=args.index,
                             wall_time=args.wall_time, start_from=args.start_from,
                             comm=comm)
    if args.command == "stability":
        return _stability(args, comm)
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
    _print_result(result, args.json, comm)
    return 0
