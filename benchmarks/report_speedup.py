r"""Two validation reports of the same configuration, made by different code: how much
faster the second one is, section by section and on the full chute run, and whether the
numbers #11 guards changed (λ(ky), κ, the h range, the far-end rms and corr(h, A)).

    python benchmarks/report_speedup.py BEFORE_DIR AFTER_DIR [--output JSON] [--note TEXT]

BEFORE_DIR and AFTER_DIR are results folders of ``python -m comparison.report run``
(``report.json`` and ``data/<section>.json``, whose ``wall_s`` are the sections' wall
times).  A guarded number passes when its relative change is at most 1e-3 or inside its
own error bar (``lambda_full_change`` for a 3D growth rate, ``kappa_change`` for κ), the
issue's rule.  When AFTER_DIR holds the chute run's ``fullmodel/series.h5``, its step
records give the run's own simulated time per wall-clock second and where the time
went (Stokes solve, Stokes set-up, Newton, the rest).  Exit code 0 when every guarded
number passes, 1 otherwise, 2 for unreadable input.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys

import numpy as np

from common.cli import add_output_option
from common.serialize import json_dumps
from comparison.report.diff import relative_difference

TOLERANCE = 1e-3  # #11: "1e-3 relative or inside the error bar, whichever is larger"


def guarded(report: dict) -> dict:
    """{name: (value, error bar or None)} of the numbers #11 names."""
    out = {}
    for closure, d in report["sections"]["growth"]["closures"].items():
        for r in d["rows"]:
            out[f"lambda_full[{closure}, ky={r['ky']:g}]"] = (r["lambda_full"],
                                                              r["lambda_full_change"])
    sp = report["spatial"]
    out["kappa_full"] = (sp["kappa_full"], sp["kappa_change"])
    ch = report["chute"]
    for i, end in enumerate(("min", "max")):
        out[f"chute h_{end}"] = (ch["h_range"]["full"][i], None)
    out["chute far-end rms_y(h)"] = (ch["full"]["rms_h_far_end"], None)
    out["chute far-end corr(h, A)"] = (ch["full"]["crest_correlation_far_end"], None)
    out["chute amplification rate"] = (ch["full"]["amplification_rate"], None)
    return out


def chute_steps(folder: pathlib.Path) -> dict | None:
    """The chute run's own cost from its step records (None without ``series.h5``)."""
    series = folder / "fullmodel" / "series.h5"
    if not series.exists():
        return None
    from fullmodel.output import read_series, step_costs

    d = read_series(folder / "fullmodel")
    steps = np.asarray(d["steps"])
    costs = step_costs(steps, list(d["columns"]))
    col = {name: steps[:, i] for i, name in enumerate(d["columns"])}
    n = costs["count"]
    return {"steps": n, "t_end": costs["t"][1], "wall_s": costs["seconds_per_step"] * n,
            "simulated_time_per_wall_second": costs["simulated_time_per_wall_second"],
            "mean_dt": costs["mean_dt"],
            "seconds": {k: v * n for k, v in costs["timers_per_step"].items()},
            "stokes_iterations_mean": costs["stokes_iterations_mean"],
            "newton_iterations_mean": costs["newton_iterations_mean"],
            "steps_over_2_s": int((col["wall"] > 2.0).sum()),  # the refactorizations
            "retried_steps": int((col["attempts"] > 1).sum())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("before")
    ap.add_argument("after")
    add_output_option(ap, "write the comparison as JSON here", old=())
    ap.add_argument("--note", default="", help="what else ran on the machine (recorded)")
    args = ap.parse_args(argv)
    folders = [pathlib.Path(args.before), pathlib.Path(args.after)]
    try:
        reports = [json.loads((f / "report.json").read_text()) for f in folders]
        walls = [{s: json.loads((f / "data" / f"{s}.json").read_text())["wall_s"]
                  for s in r["wall_s"]} for f, r in zip(folders, reports, strict=True)]
        ranks = [json.loads((f / "data" / "chute.json").read_text())["ranks"] for f in folders]
    except (OSError, ValueError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if reports[0]["config"]["name"] != reports[1]["config"]["name"]:
        print(f"error: reports of configurations {reports[0]['config']['name']!r} and "
              f"{reports[1]['config']['name']!r}", file=sys.stderr)
        return 2
    sections = [s for s in walls[0] if s in walls[1]]
    speedup = {s: walls[0][s] / walls[1][s] for s in sections if walls[1][s] > 0}
    total = [sum(w[s] for s in sections) for w in walls]
    numbers = []
    before, after = (guarded(r) for r in reports)
    for name in before:
        if name not in after:
            continue
        (a, bar_a), (b, bar_b) = before[name], after[name]
        rel = relative_difference(a, b)
        bar = max(abs(bar_a or 0.0), abs(bar_b or 0.0)) / max(abs(a), abs(b), 1e-300)
        numbers.append({"name": name, "before": a, "after": b, "relative": rel,
                        "error_bar_relative": bar or None,
                        "passes": rel <= max(TOLERANCE, bar)})
    record = {"benchmark": "report_speedup", "before": str(folders[0]),
              "after": str(folders[1]), "config": reports[1]["config"]["name"],
              "stokes": [r["config"]["stokes"] for r in reports], "ranks": ranks,
              "note": args.note, "load_average_now": [round(x, 2) for x in os.getloadavg()],
              "section_wall_s": {"before": walls[0], "after": walls[1]},
              "section_speedup": speedup, "total_wall_s": total,
              "total_speedup": total[0] / total[1],
              "chute_run_after": chute_steps(folders[1]), "guarded_numbers": numbers,
              "all_pass": all(n["passes"] for n in numbers)}
    text = json_dumps(record, indent=1)
    if args.output:
        pathlib.Path(args.output).write_text(text + "\n")
    print("sections: " + ", ".join(f"{s} {walls[0][s]:.4g} → {walls[1][s]:.4g} s "
                                    f"({speedup[s]:.3g}×)" for s in speedup))
    print(f"total {total[0]:.4g} → {total[1]:.4g} s ({record['total_speedup']:.3g}×)")
    worst = max(numbers, key=lambda n: n["relative"])
    print(f"{len(numbers)} guarded numbers, all pass: {record['all_pass']} (largest change "
          f"{worst['relative']:.2g} in {worst['name']})")
    return 0 if record["all_pass"] else 1


if __name__ == "__main__":
    sys.exit(main())
