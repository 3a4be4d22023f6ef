"""The cost of a full-model run's steps, window by window, from its own step records.

    python benchmarks/run_step_cost.py RUN_DIR --windows 441:503,504:700 \
        [--labels before,after] [--output FILE.json]

A run's ``series.h5`` (``fullmodel.output``) keeps every accepted step's timers.  For
each window of step numbers (inclusive) this records the steps, the simulated time, the
wall time per step and per simulated time unit, the timer regions per step (Stokes
set-up, i.e. assembly and, when due, the factorization; Stokes solve; Newton; the rest),
the factorizations (steps whose Stokes set-up exceeded 3× the window's median: a
refactorization, not the in-place refill), the mean cycle length between them, and the
Stokes and Newton iterations.  Use it to compare the parts of one run made with
different solver settings (a ``--restart`` with a changed case), on the same chute and
the same state.  The series says nothing of what else ran on the machine: say it with
``--note``.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from common.cli import add_output_option
from common.serialize import emit_json
from fullmodel.output import read_series, step_costs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", help="a full-model run folder (series.h5)")
    ap.add_argument("--windows", required=True,
                    help="comma-separated FIRST:LAST step numbers (inclusive)")
    ap.add_argument("--labels", help="comma-separated names of the windows")
    ap.add_argument("--note", default="", help="what else ran on the machine (recorded)")
    add_output_option(ap, "write the JSON here (default: stdout only)")
    args = ap.parse_args(argv)
    try:
        windows = [tuple(int(v) for v in w.split(":")) for w in args.windows.split(",")]
        if any(len(w) != 2 or w[0] > w[1] for w in windows):
            raise ValueError
    except ValueError:
        ap.error(f"--windows must be FIRST:LAST[,FIRST:LAST...], got {args.windows!r}")
    labels = args.labels.split(",") if args.labels else [f"{a}:{b}" for a, b in windows]
    if len(labels) != len(windows):
        ap.error("give one label per window")
    try:
        series = read_series(args.run)
        result = {"run": str(pathlib.Path(args.run).resolve()), "note": args.note,
                  "windows": {label: step_costs(series["steps"], list(series["columns"]),
                                                  *w) for label, w in zip(labels, windows,
                                                                          strict=True)}}
    except (OSError, ValueError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    first = result["windows"][labels[0]]["simulated_time_per_wall_second"]
    result["simulated_time_speedup"] = {
        label: w["simulated_time_per_wall_second"] / first
        for label, w in result["windows"].items()}
    emit_json(result, args.output)
    return 0


if __name__ == "__main__":
    sys.exit(main())
