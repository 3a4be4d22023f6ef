r"""The paper's own chute (2000 × 200, h0 ≈ 4) in the full model, projected from measured costs.

Reads the step-cost benchmark's JSON (``benchmarks/fullmodel_step_cost.py``; its
``report-full`` chute: 64 × 20 × 4 cells, 150k Stokes DOFs, 2 ranks) and projects, for
the solver configurations measured there, the cost of one transit time of the paper's
chute.  Every assumption is a named argument and is written into the output:

- resolution: ``--dx`` (cells per unit length in x and y, the report's full chute has
  1) and ``--nz`` layers (4); Taylor–Hood P2–P1 DOFs counted on that structured mesh;
- time step: the measured mean Δt of the report's chute (the same physics: its limits,
  CFL, reaction and lateral diffusion, are within 13 % of each other there), scaled by
  ``--dt-scale`` for other parameters;
- transit time: Lx / c with c the kinematic wave speed 3 J0 / h0 … measured as the CFL
  limit of the report's chute (``--wave-speed``);
- cost per step: 'iterative-warm' (block AMG) linear in the DOFs (its iterations are
  bounded over refinement: ``benchmarks/stokes_solver.py``); 'new' ('factored', MUMPS)
  with the factorization's memory growing like N log N and its set-up like N^1.5 (nested
  dissection of a layer that is thin, hence a 2D problem with nz-deep separators), the
  triangular solves like N log N, one refactorization every ``--steps-per-factorization``
  steps;
- parallel efficiency ``--efficiency`` (0.8) when spreading the core-hours over ranks.

    python benchmarks/paper_chute_projection.py [benchmarks/results/fullmodel_step_cost.json]
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys

import numpy as np

from common.cli import add_output_option

ROOT = pathlib.Path(__file__).resolve().parents[1]


def taylor_hood_dofs(nx: int, ny: int, nz: int) -> int:
    p2 = (2 * nx + 1) * (2 * ny + 1) * (2 * nz + 1)
    p1 = (nx + 1) * (ny + 1) * (nz + 1)
    return 3 * p2 + p1


def _scaling(cfg: dict, n0: int, ranks: int, steps_per_factorization: float):
    """(core-seconds per step, bytes) as functions of the DOFs N, from one measurement."""
    core_s = cfg["seconds_per_step"] * ranks  # core-seconds per step at n0
    mem = cfg["kb_per_stokes_dof"] * 1024 * n0
    if cfg["solver"]["stokes"] not in ("factored", "direct"):
        return (lambda m: core_s * m / n0), (lambda m: mem * m / n0), \
            "linear in N (bounded iterations)"
    setup_share = cfg["timers_per_step"]["stokes_setup"] / cfg["seconds_per_step"]
    first = cfg["first_setup_s"] * ranks

    def cost(m):
        r = m / n0
        log_r = math.log(m) / math.log(n0)
        return (core_s * (1 - setup_share) * r * log_r  # solves: N log N
                + core_s * setup_share * r  # the in-place reassembly: linear
                + first * r**1.5 / steps_per_factorization)

    return cost, (lambda m: mem * (m / n0) * math.log(m) / math.log(n0)), (
        f"solves N log N, factorization N^1.5 every {steps_per_factorization:g} steps, "
        "memory N log N")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("step_cost", nargs="?",
                    default=str(ROOT / "benchmarks/results/fullmodel_step_cost.json"))
    ap.add_argument("--Lx", type=float, default=2000.0)
    ap.add_argument("--Ly", type=float, default=200.0)
    ap.add_argument("--dx", type=float, default=1.0, help="cell size in x and y")
    ap.add_argument("--nz", type=int, default=4)
    ap.add_argument("--dt-scale", type=float, default=1.0)
    ap.add_argument("--wave-speed", type=float, default=None,
                    help="kinematic wave speed (default: from the measured CFL limit)")
    ap.add_argument("--steps-per-factorization", type=float, default=50.0)
    ap.add_argument("--efficiency", type=float, default=0.8)
    add_output_option(ap, "path prefix of the .json and .md written",
                      default=str(ROOT / "benchmarks/results/paper_chute_projection"))
    args = ap.parse_args(argv)

    measured = json.loads(pathlib.Path(args.step_cost).read_text())
    chute = measured["chutes"]["report-full"]
    ranks = measured["ranks"]
    n0 = chute["stokes_dofs"]
    mesh0 = chute["mesh"]
    nx, ny = round(args.Lx / args.dx), round(args.Ly / args.dx)
    n = taylor_hood_dofs(nx, ny, args.nz)
    rows, per_step_at = {}, {}
    for name, cfg in chute["configs"].items():
        dt = cfg["mean_dt"] * args.dt_scale
        cfl = cfg["limits_last_step"]["cfl"]
        speed = args.wave_speed or 0.5 * (mesh0["Lx"] / mesh0["nx"]) / cfl  # cfl = 0.5 dx / c
        transit = args.Lx / speed
        steps = transit / dt
        cost, memory, scaling = _scaling(cfg, n0, ranks, args.steps_per_factorization)
        per_step_at[name] = cost
        core_hours = steps * cost(n) / 3600
        rows[name] = {
            "solver": cfg["solver"]["stokes"], "scaling": scaling,
            "dofs": n, "memory_GB": memory(n) / 1e9, "dt": dt, "wave_speed": speed,
            "transit_time": transit, "steps_per_transit": steps,
            "core_seconds_per_step": cost(n),
            "core_hours_per_transit": core_hours,
            "ranks_for_one_transit_per_day": math.ceil(core_hours / (24 * args.efficiency)),
        }
    # Up to which size the kept factorization pays against the block-AMG solver.
    crossover = None
    if "new" in per_step_at and "iterative-warm" in per_step_at:
        sizes = n0 * np.logspace(-1, 4, 400)
        worse = [m for m in sizes if per_step_at["new"](m) > per_step_at["iterative-warm"](m)]
        crossover = float(worse[0]) if worse else None
    doc = {"assumptions": vars(args) | {"measured_dofs": n0, "measured_ranks": ranks,
                                        "measured_mesh": mesh0, "cells": [nx, ny, args.nz],
                                        "measured_date": measured.get("date")},
           "projection": rows,
           "factored_pays_up_to_dofs": crossover}
    pathlib.Path(args.output + ".json").write_text(json.dumps(doc, indent=1) + "\n")
    lines = [f"# The paper's chute ({args.Lx:g} × {args.Ly:g}) in the full model",
             "",
             f"Projected from `{pathlib.Path(args.step_cost).name}` (report-full chute, "
             f"{n0} Stokes DOFs on {ranks} ranks); mesh {nx} × {ny} × {args.nz} cells "
             f"(dx = {args.dx:g}), assumptions in `{pathlib.Path(args.output).name}.json` "
             "and in "
             "the script's docstring.", "",
             "| configuration | Stokes DOFs | memory (GB) | Δt | steps per transit | "
             "core-s per step | core-hours per transit | ranks for a transit a day |",
             "|---|---|---|---|---|---|---|---|"]
    for name, r in rows.items():
        lines.append(f"| {name} ({r['solver']}) | {r['dofs']:.3g} | {r['memory_GB']:.0f} | "
                     f"{r['dt']:.2f} | {r['steps_per_transit']:.0f} | "
                     f"{r['core_seconds_per_step']:.3g} | {r['core_hours_per_transit']:.3g} | "
                     f"{r['ranks_for_one_transit_per_day']} |")
    if crossover:
        lines += ["", f"The kept factorization ('new') costs less per step than the block-AMG "
                  f"solver ('iterative-warm') up to about {crossover:.2g} Stokes DOFs "
                  f"(with these scalings)."]
    pathlib.Path(args.output + ".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
