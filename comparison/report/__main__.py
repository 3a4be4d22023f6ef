"""``python -m comparison.report {run,compute,render} --output OUT``: see ``comparison.report``.

(``OUT`` as a positional argument, the old spelling, is still accepted, with a deprecation
message.)
"""

from __future__ import annotations

import argparse
import sys
import traceback

from mpi4py import MPI

from common.cli import add_output_option, deprecated
from common.logs import get_logger
from common.records import ConfigError

from .compute import SECTIONS, compute_all
from .config import load
from .render import ReportInputError, render

log = get_logger("comparison.report")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m comparison.report",
                                 description="the full model against the thin-layer theory")
    ap.add_argument("command", choices=("run", "compute", "render"),
                    help="run = compute + render")
    add_output_option(ap, "results folder (required)", old=())
    ap.add_argument("out", nargs="?", help=argparse.SUPPRESS)  # the old spelling
    ap.add_argument("--config", default="coarse",
                    help="preset 'coarse' (default, minutes on 2 cores), 'full' (research "
                         "resolution) or a TOML file (fields: ReportConfig)")
    ap.add_argument("--full", action="store_const", const="full", dest="config",
                    help="the same as --config full")
    ap.add_argument("--sections", nargs="+", choices=SECTIONS, default=list(SECTIONS),
                    help="compute only these sections")
    args = ap.parse_args(argv)
    if args.out is not None:
        if args.output is not None:
            ap.error("give the results folder once, as --output OUT")
        deprecated(ap.prog, "the results folder as a positional argument", "--output OUT")
        args.output = args.out
    if args.output is None:
        ap.error("the results folder is required: --output OUT")
    comm = MPI.COMM_WORLD
    if args.command in ("run", "compute"):
        try:
            cfg = load(args.config)
        except ConfigError as exc:
            if comm.rank == 0:
                print(f"python -m comparison.report: {exc}", file=sys.stderr)
            return 2
        try:
            compute_all(cfg, args.output, sections=args.sections, comm=comm)
        except Exception:
            if comm.size == 1:
                raise
            # The other ranks may wait in a collective for this one (a section's rank-0
            # part failed inside a broadcast): end the job rather than hang it.
            traceback.print_exc()
            sys.stderr.write(f"python -m comparison.report: rank {comm.rank} failed "
                             "(above): aborting the job\n")
            sys.stderr.flush()
            comm.Abort(1)
    if args.command in ("run", "render") and comm.rank == 0:
        try:
            path = render(args.output)
        except ReportInputError as exc:
            print(f"python -m comparison.report: {exc}", file=sys.stderr)
            return 2
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
