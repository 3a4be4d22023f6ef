r"""How tight must a time step's solves be?  The solver tolerances against the time
step's own error, on the validation report's full chute (#11).

    mpirun -n 2 python benchmarks/solver_tolerance.py [--variants NAME ...] \
        [--repeat N] [--output DIR] [--note TEXT] [--from-runs] [--short]

Each variant is the report's full chute (``comparison/report/full.toml``: 64 × 20 × 4
cells, 1.5e5 Stokes DOFs, t = 0 … 160, inlet noise ε = 0.02) with a few solver or time
keys changed (:data:`VARIANTS`); the first one named is the reference.  ``half_dt``
halves all three time-step limits (CFL, reaction, lateral diffusion): its difference
from the reference is the time-discretization error the tolerances are set against.
Per run: its wall time and where it went (Stokes solve, Stokes set-up with the
factorizations, Newton), Stokes and Newton iterations, the factorizations; the chute's
numbers at t = 160 that the report states (far-end rms_y(h), corr(h, A) there, the h
range, the downstream amplification rate over 0.25–0.9 Lx); and the end state's largest
difference from the reference, in h0 and relative to the modulation; and the unit of
the SpMV-equivalents, one product with the run's Stokes operator at its end state,
measured right after the run (``spmv_unit_s``, best of three rounds of ten; the
set-up it needs is not timed), with the Stokes solve per step in it
(``stokes_solve_spmv_equivalents_per_step``).  Writes
``solver_tolerance.json``; run folders go to DIR/<variant>[_<k>] (``--repeat``: the
variants run in turn N times, so that the machine's drift falls on all of them).
``--from-runs`` analyses the folders DIR/<variant>[_<k>] of earlier calls (their cases
must be the variants'); ``--short``: a tiny chute (seconds, CI): the pipeline, not the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time

import numpy as np
from mpi4py import MPI

from common.cli import add_output_option
from common.serialize import json_dumps
from comparison.report.compute import full_chute_case
from comparison.report.config import load as load_report_config
from comparison.report.render import _corr, _fit_rate, _rms_across
from fullmodel.case import Case
from fullmodel.output import read_series, step_costs, write_atomic
from fullmodel.params import SOLVES_BEFORE_STEP_TOLERANCES
from fullmodel.runner import run_case
from fullmodel.simulation import Simulation

# name: (solver keys, time keys) over the report's full chute.  BEFORE: every solve to its
# own rtol from the last step's state, the tolerances before 2026-12-17.  A variant that
# does not set a key has the Solver default of the day it runs (step_rtol: 1e-3 since
# 2026-12-18, 1e-4 before; each record's "variants" lists the keys it set).
BEFORE = SOLVES_BEFORE_STEP_TOLERANCES
VARIANTS = {
    "rtol1e-10": (BEFORE, {}),
    "step_rtol1e-4": (BEFORE | {"step_rtol": 1e-4}, {}),  # the Stokes step tolerance alone
    "step_rtol1e-3": (BEFORE | {"step_rtol": 1e-3}, {}),
    # Both step tolerances (the Newton one since the evening of 2026-12-17).
    "newton_step_rtol1e-4": (BEFORE | {"step_rtol": 1e-4, "newton_step_rtol": 1e-4}, {}),
    # ... and the Stokes solve from the extrapolated flow: the defaults from then to
    # 2026-12-18 ("defaults": today's).
    "defaults": ({}, {}),
    "predictor": ({"step_rtol": 1e-4, "newton_step_rtol": 1e-4,
                   "stokes_predictor": "linear"}, {}),
    # The same with right-preconditioned GMRES (the defaults before 2026-12-18, which
    # apply the preconditioner once more per solve to build the solution).
    "predictor-gmres": ({"step_rtol": 1e-4, "newton_step_rtol": 1e-4,
                         "stokes_predictor": "linear", "stokes_krylov": "gmres"}, {}),
    # The same with and without the inlet forcing modes' flows in the guess (opt-in; on by
    # default on 2026-12-18's morning, when solver_tolerance_inlet_responses*.json ran: their
    # 'predictor' and 'iterative' had them), with the kept factors and with the block AMG.
    "predictor-inlet": ({"step_rtol": 1e-4, "newton_step_rtol": 1e-4,
                         "stokes_predictor": "linear", "stokes_inlet_responses": True}, {}),
    "iterative-inlet": ({"stokes": "iterative", "reuse_preconditioner": True,
                         "stokes_predictor": "linear", "stokes_inlet_responses": True}, {}),
    "predictor-no-inlet": ({"step_rtol": 1e-4, "newton_step_rtol": 1e-4,
                            "stokes_predictor": "linear", "stokes_inlet_responses": False},
                           {}),
    "iterative-no-inlet": ({"stokes": "iterative", "reuse_preconditioner": True,
                            "stokes_predictor": "linear", "stokes_inlet_responses": False},
                           {}),
    # The guess projected on the last two changes, with the inlet modes' flows (the
    # lever for stokes = "iterative"; with the kept factors it did not pay).
    "projection3": ({"step_rtol": 1e-4, "newton_step_rtol": 1e-4,
                     "stokes_predictor": "projection", "stokes_predictor_depth": 3,
                     "stokes_inlet_responses": True}, {}),
    # The defaults with MUMPS's LU and with its LDL^T of the symmetric indefinite matrix.
    "predictor-lu": ({"step_rtol": 1e-4, "newton_step_rtol": 1e-4,
                      "stokes_predictor": "linear", "stokes_factorization": "lu"}, {}),
    "predictor-ldlt": ({"step_rtol": 1e-4, "newton_step_rtol": 1e-4,
                        "stokes_predictor": "linear", "stokes_factorization": "ldlt"}, {}),
    # The Stokes step tolerance ten times looser, with the defaults' guess and with the
    # projected one (the inlet forcing split off): 2026-12-18.
    "predictor-step_rtol1e-3": ({"step_rtol": 1e-3, "newton_step_rtol": 1e-4,
                                 "stokes_predictor": "linear"}, {}),
    "projection3-step_rtol1e-3": ({"step_rtol": 1e-3, "newton_step_rtol": 1e-4,
                                   "stokes_predictor": "projection",
                                   "stokes_predictor_depth": 3,
                                   "stokes_inlet_responses": True}, {}),
    "iterative-step_rtol1e-4": ({"stokes": "iterative", "reuse_preconditioner": True,
                                 "step_rtol": 1e-4}, {}),
    "iterative-step_rtol1e-3": ({"stokes": "iterative", "reuse_preconditioner": True,
                                 "step_rtol": 1e-3}, {}),
    "rtol1e-8": (BEFORE | {"rtol": 1e-8, "newton_rtol": 1e-8}, {}),
    "rtol1e-6": (BEFORE | {"rtol": 1e-6, "newton_rtol": 1e-6}, {}),
    "half_dt": (BEFORE, {"cfl": 0.25, "reaction_safety": 0.25, "diffusion_safety": 0.2}),
    # The defaults with the iterative Stokes solver (block AMG, kept across steps): the
    # solver of chutes whose factorization does not fit; and with the block-diagonal
    # preconditioner that its "upper" one amounted to before the night of 2026-12-17.
    "iterative": ({"stokes": "iterative", "reuse_preconditioner": True}, {}),
    "iterative-diagonal": ({"stokes": "iterative", "reuse_preconditioner": True,
                            "stokes_block_preconditioner": "diagonal"}, {}),
    "iterative-gmres": ({"stokes": "iterative", "reuse_preconditioner": True,
                         "stokes_krylov": "gmres"}, {}),
    # ... with the column multigrid as the velocity block's preconditioner (opt-in).
    "iterative-columns": ({"stokes": "iterative", "reuse_preconditioner": True,
                           "stokes_velocity_amg": "columns"}, {}),
    # The Stokes guess projected on the last steps' changes instead of extrapolated
    # (stokes_predictor "projection"), with the kept factorization and with the block AMG.
    "projection": ({"step_rtol": 1e-4, "newton_step_rtol": 1e-4,
                    "stokes_predictor": "projection"}, {}),
    "iterative-projection": ({"stokes": "iterative", "reuse_preconditioner": True,
                              "stokes_predictor": "projection"}, {}),
    "iterative-projection3": ({"stokes": "iterative", "reuse_preconditioner": True,
                               "stokes_predictor": "projection", "stokes_predictor_depth": 3,
                               "stokes_inlet_responses": True}, {}),
}
# The additive column multigrid on the mesh partitioned by columns (the configuration that
# meets or touches every Stokes goal but the efficiency one, README): its mesh keys.
VARIANTS["iterative-columns-additive-partition"] = (
    VARIANTS["iterative-columns"][0] | {"stokes_column_pre_smoothing": "additive"}, {})
MESH_KEYS = {"iterative-columns-additive-partition": {"partition": "columns"}}
DEFAULT_VARIANTS = ("rtol1e-10", "step_rtol1e-4", "newton_step_rtol1e-4", "predictor",
                    "half_dt")
SHORT = {"mesh": {"Lx": 16.0, "Ly": 6.0, "nx": 8, "ny": 4, "nz": 3},
         "time": {"t_end": 6.0}, "output": {"series_interval": 1.0}}
FIT_WINDOW = (0.25, 0.9)  # of Lx: the report's window of the downstream rate


def case_for(name: str, folder: pathlib.Path, short: bool) -> Case:
    d = full_chute_case(load_report_config("full"), folder)
    solver, time_keys = VARIANTS[name]
    d["solver"] |= solver
    d["time"] |= time_keys
    d["mesh"] |= MESH_KEYS.get(name, {})
    d["output"]["xdmf_interval"] = 0.0  # the series holds what is compared
    if short:
        for table, keys in SHORT.items():
            d[table] |= keys
    return Case.from_dict(d)


def chute_numbers(series: dict) -> dict:
    """The report's numbers of the chute at the last record (``comparison.report.render``:
    walls, trapezoidal weights across y)."""
    h, A, x, y = series["h"][-1], series["A"][-1], series["x"], series["y"]
    w = np.full(y.size, y[1] - y[0])
    w[[0, -1]] /= 2
    rms = _rms_across(h, w)
    return {"t": float(series["time"][-1]), "rms_h_far_end": float(rms[-1]),
            "crest_correlation_far_end": _corr(h[:, -1], A[:, -1]),
            "h_min": float(h.min()), "h_max": float(h.max()),
            "amplification_rate": _fit_rate(x, rms, (FIT_WINDOW[0] * x[-1],
                                                     FIT_WINDOW[1] * x[-1]))}


def spmv_unit(case: Case, folder: pathlib.Path, comm) -> float:
    """Seconds of one product with the Stokes operator of the run in ``folder`` at its end
    state (collective): the run's case rebuilt from its checkpoint, the operator and its
    preconditioner set up (not timed), the best of three rounds of ten products."""
    sim = Simulation(case, comm=comm)
    try:
        sim.read_checkpoint(folder / "checkpoint.h5")
        sim.stokes.assemble_operator()
        return min(sim.stokes.matvec_time(10) for _ in range(3))
    finally:
        sim.stokes.destroy()


def analyse(folder: pathlib.Path) -> dict:
    series = read_series(folder)
    costs = step_costs(np.asarray(series["steps"]), list(series["columns"]))
    summary = json.loads((folder / "summary.json").read_text())
    n = costs["count"]
    unit = summary.get("spmv_unit_s")
    solve = costs["timers_per_step"]["stokes_solve"]
    return {"steps": n, "wall_s": costs["seconds_per_step"] * n,
            "spmv_unit_s": unit,
            "stokes_solve_spmv_equivalents_per_step": solve / unit if unit else None,
            "seconds": {k: v * n for k, v in costs["timers_per_step"].items()},
            "stokes_iterations_per_step": costs["stokes_iterations_mean"],
            "newton_iterations_per_step": costs["newton_iterations_mean"],
            "stokes_factorizations": summary.get("stokes_factorizations"),
            "mean_dt": costs["mean_dt"],
            "numbers": chute_numbers(series), "_h": series["h"][-1], "_A": series["A"][-1],
            "_h0": float(series["attrs"]["h0"])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variants", nargs="+", default=list(DEFAULT_VARIANTS),
                    choices=sorted(VARIANTS), help="the first is the reference")
    ap.add_argument("--repeat", type=int, default=1)
    add_output_option(ap, "folder of the runs and the record", default="solver-tolerance")
    ap.add_argument("--note", default="", help="what else ran on the machine (recorded)")
    ap.add_argument("--from-runs", action="store_true")
    ap.add_argument("--short", action="store_true")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        print("error: --repeat must be ≥ 1", file=sys.stderr)
        return 2
    comm = MPI.COMM_WORLD
    out = pathlib.Path(args.output)
    record = {"benchmark": "solver_tolerance", "short": args.short, "note": args.note,
              "ranks": comm.size, "from_runs": args.from_runs,
              "load_average_at_start": [round(v, 2) for v in os.getloadavg()],
              "variants": {n: {"solver": VARIANTS[n][0], "time": VARIANTS[n][1],
                               "mesh": MESH_KEYS.get(n, {})}
                           for n in args.variants}, "runs": []}
    t0 = time.perf_counter()
    if args.from_runs:  # every folder <variant> or <variant>_<k> there
        plan = [(name, f) for name in args.variants
                for f in sorted(out.glob(f"{name}*")) if f.name == name
                or (f.name[len(name):len(name) + 1] == "_" and f.name[len(name) + 1:].isdigit())]
    else:
        plan = [(name, out / (name if args.repeat == 1 else f"{name}_{k}"))
                for k in range(args.repeat) for name in args.variants]
    if not any(name == args.variants[0] for name, _ in plan):
        if comm.rank == 0:
            print(f"error: no run of the reference {args.variants[0]!r} in {out}",
                  file=sys.stderr)
        return 2
    for name, folder in plan:
        case = case_for(name, folder, args.short)
        if args.from_runs:
            stored = Case.from_toml(folder / "case.toml").to_dict()
            want = case.to_dict()
            stored["output"]["directory"] = want["output"]["directory"]
            if stored != want:
                if comm.rank == 0:
                    print(f"error: {folder}: its case is not the variant {name!r}",
                          file=sys.stderr)
                return 2
        else:
            code, summary, error = run_case(case, overwrite=True, comm=comm)
            unit = spmv_unit(case, folder, comm) if code == 0 else None
            if comm.rank == 0:
                write_atomic(folder / "summary.json", json_dumps(
                    (summary or {}) | {"exit_code": code, "error": error,
                                       "spmv_unit_s": unit}, indent=1))
            if code != 0:
                if comm.rank == 0:
                    print(f"error: {name}: the run failed: {error}", file=sys.stderr)
                return 1
        if comm.rank == 0:
            record["runs"].append({"variant": name, "folder": folder.name,
                                   **analyse(folder)})
    if comm.rank == 0:
        ref = next(r for r in record["runs"] if r["variant"] == args.variants[0])
        modulation = float(np.abs(ref["_h"] - ref["_h"].mean(axis=0)).max())  # over y
        h_ref, A_ref = ref["_h"], ref["_A"]
        for r in record["runs"]:
            dh = float(np.abs(r.pop("_h") - h_ref).max())
            dA = float(np.abs(r.pop("_A") - A_ref).max())
            r["end_state_difference"] = {"h_over_h0": dh / r.pop("_h0"), "A": dA,
                                         "h_over_modulation": dh / modulation}
            r["numbers_relative_change"] = {
                k: (v - ref["numbers"][k]) / abs(ref["numbers"][k])
                for k, v in r["numbers"].items() if k != "t"}
        by = {}
        for r in record["runs"]:
            by.setdefault(r["variant"], []).append(r["wall_s"])
        record["wall_s_by_variant"] = {n: {"runs": w, "median": float(np.median(w))}
                                       for n, w in by.items()}
        record["wall_s"] = time.perf_counter() - t0
        record["load_average_at_end"] = [round(v, 2) for v in os.getloadavg()]
        out.mkdir(parents=True, exist_ok=True)
        write_atomic(out / "solver_tolerance.json", json_dumps(record, indent=1))
        for r in record["runs"]:
            rel = r["numbers_relative_change"]
            print(f"{r['folder']}: {r['wall_s']:.4g} s, GMRES {r['stokes_iterations_per_step']:.3g}"
                  f"/step, {r['stokes_factorizations']} factorizations; far rms "
                  f"{rel['rms_h_far_end']:+.2e}, rate {rel['amplification_rate']:+.2e}, end "
                  f"state {r['end_state_difference']['h_over_modulation']:.2e} of the "
                  f"modulation", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
