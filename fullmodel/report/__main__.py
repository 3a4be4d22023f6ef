"""``python -m fullmodel.report {run,compute,render} OUT``: see ``fullmodel.report``."""

from __future__ import annotations

import argparse
import sys

from mpi4py import MPI

from common.logs import get_logger
from common.records import ConfigError

log = get_logger("fullmodel.report")


def main(argv=None) -> int:
    from .compute import SECTIONS

    ap = argparse.ArgumentParser(prog="python -m fullmodel.report",
                                 description="the full model against the thin-layer theory")
    ap.add_argument("command", choices=("run", "compute", "render"),
                    help="run = compute + render")
    ap.add_argument("out", help="results folder")
    ap.add_argument("--config", default="coarse",
                    help="preset 'coarse' (default, minutes on 2 cores), 'full' (research "
                         "resolution) or a TOML file (fields: ReportConfig)")
    ap.add_argument("--full", action="store_const", const="full", dest="config",
                    help="the same as --config full")
    ap.add_argument("--sections", nargs="+", choices=SECTIONS, default=list(SECTIONS),
                    help="compute only these sections")
    args = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    if args.command in ("run", "compute"):
        from .compute import compute_all
        from .config import load

        try:
            cfg = load(args.config)
        except ConfigError as exc:
            if comm.rank == 0:
                print(f"python -m fullmodel.report: {exc}", file=sys.stderr)
            return 2
        compute_all(cfg, args.out, sections=args.sections, comm=comm)
    if args.command in ("run", "render") and comm.rank == 0:
        from .render import ReportInputError, render

        try:
            path = render(args.out)
        except ReportInputError as exc:
            print(f"python -m fullmodel.report: {exc}", file=sys.stderr)
            return 2
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
