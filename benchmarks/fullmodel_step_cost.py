r"""Cost of a full-model time step: today's solver configuration and the new one, side by side.

A step (``fullmodel.simulation``) is one Stokes solve (operator assembly and, when due,
preconditioner set-up, because the mesh moved), the column fluxes, the h update and
mesh motion, one Newton solve of ρ, and the mass check.  For every chute
(``--chutes``) this runs every solver configuration (``--configs``) from the same
initial state for ``--warmup`` + ``--steps`` steps, in one process, one after the
other, and records per configuration:

- seconds per step and per simulated time unit, mean Δt and the limit that binds;
- the timer regions per step: ``stokes_setup`` (assembly + factorization or AMG set-up),
  ``stokes_solve``, ``newton``, ``other``; the set-up share of the Stokes time;
- Stokes iterations and SpMV-equivalents per solve (solve seconds over the seconds of
  one product with the block operator, timed once after the window; and
  ``spmv_equivalents_per_solve_interleaved``, each step's solve over the product timed
  right after that step, outside its timing, the median), factorizations, Newton iterations and
  Jacobians per step;
- the peak resident memory per rank (reset before each configuration);
- the state after the last step against the first configuration's: max|Δh|/h0 and
  max|Δρ| (the configurations solve to the same tolerances, so these are at solver
  tolerance);

and ``simulated_time_speedup`` = (simulated time per wall second of each configuration)
/ (that of the first).  Warm-up steps (JIT, the dt ramp) are excluded from the means;
the factorization made in the warm-up is reported as ``first_setup_s``.

Configurations (``fullmodel.params.Solver`` keys over the chute's case):

- ``baseline``: the configuration before 2026-12-16, :data:`fullmodel.params.BASELINE_SOLVER`
  with the Stokes solver the chute's case file named then (``direct`` for the default
  case, ``iterative`` for the report's full chute): a fresh preconditioner or
  factorization every step, zero initial guess, a fresh Jacobian and factorization every
  Newton iteration;
- ``new``: the ``Solver`` defaults: ``factored`` Stokes (a MUMPS factorization kept as
  the GMRES preconditioner across steps), warm start from the flow the last two steps
  extrapolate to, the Stokes and Newton step tolerances, chord Newton (``reuse``), the
  operator refilled by the vectorized assembly (``operator_assembly``);
- ``new-step_rtol0``: ``new`` with every Stokes solve to ``rtol`` and every Newton solve to
  ``newton_rtol`` from the last step's state
  (:data:`fullmodel.params.SOLVES_BEFORE_STEP_TOLERANCES`: as before 2026-12-17);
- ``new-newton_rtol``: ``new`` with every Newton solve of ρ to ``newton_rtol``
  (``newton_step_rtol = 0``, as before the evening of 2026-12-17): the Newton step
  tolerance's share; ``new-no-predictor``: ``new`` with the Stokes solve started from the
  last step's flow (``stokes_predictor = "none"``), not the one the last two steps
  extrapolate to: the predictor's share;
- ``new-dolfinx-assembly``: ``new`` as it was before 2026-12-17, with dolfinx's block
  assembly of the operator on every step (and no step tolerances);
- ``iterative-warm``: ``iterative`` (block AMG) with warm start, the AMG set-up kept
  across steps and the chord Newton (``iterative-warm-no-predictor``: without the
  extrapolated warm start; ``iterative-warm-projection`` and ``new-projection``: with
  the guess projected on the last steps' changes, ``stokes_predictor = "projection"``,
  the last 4 steps' flows, or 6 with the suffix ``6``);
  ``iterative-warm-nodal``: the same as it was before
  2026-12-17's last changes, with the velocity block's systems AMG, dolfinx's assembly
  of the nest on every step, no Newton step tolerance and GMRES's block-diagonal
  preconditioner (``iterative-warm`` has a scalar AMG per velocity component, the
  vectorized refill of the nest and the Newton step tolerance since then, the block
  upper-triangular preconditioner since the night of 2026-12-17);
  ``iterative-warm-dolfinx-assembly``: ``iterative-warm`` with dolfinx's assembly of the
  nest (the refill's share);
  ``iterative-warm-diagonal``: ``iterative-warm`` with the block-diagonal preconditioner
  that GMRES's "upper" one amounted to before the night of 2026-12-17 (the triangular one's share);
- ``new-rtol1e-8``: ``new`` with both tolerances 1e-8 instead of 1e-10 and no step
  tolerances (what a fixed looser tolerance would buy, and how far the state moves).

- ``factored-before-amortized``: ``new`` with the kept factorization's rebuild rules of
  before 2026-12-16, :data:`fullmodel.params.FACTORED_BEFORE_AMORTIZED` (after a solve
  of more than 5 iterations, or once the surface has moved by 5 % of h0);
- ``new-blr1e-4``: ``new`` with MUMPS block low-rank factors (``blr_tolerance`` 1e-4);
- ``new-step_rtol1e-4``, ``iterative-warm-step_rtol1e-4``, ``new-projection-inlet-step_rtol1e-4``:
  ``new``, ``iterative-warm``, ``new-projection-inlet`` with the Stokes step tolerance of
  before 2026-12-18 (1e-4; ``fullmodel.params.STOKES_STEP_RTOL`` is 1e-3 since);
- ``new-lu``, ``new-ldlt``: ``new`` with MUMPS's LU (the default) and with its LDLᵀ of the
  symmetric indefinite matrix (``stokes_factorization``);
- ``new-amortized-last`` (``new-projection-amortized-last``): ``new`` (with the projected
  guess) with the amortized rule deciding on the last solve's cost alone
  (``amortized_window = 0``), as before the night of 2026-12-17, not on the last quarter
  of the cycle's;
- ``new-amortized-seconds``: ``new`` with the amortized rule on measured seconds
  (``rebuild_rule = "amortized_seconds"``, the default of 2026-12-16) instead of counted
  costs.

With a kept MUMPS factorization, ``factor_cost_model`` records what prices it for the
``"amortized"`` rule: MUMPS's estimated (and effective) flops and factor entries of the
last factorization, its measured set-up seconds, the measured seconds per Krylov
iteration on kept factors, and the flop-rate ratio they imply
(``solve_to_factor_flop_rate``, the rule's constant
:data:`fullmodel.params.SOLVE_TO_FACTOR_FLOP_RATE`).

Chutes: ``default`` (``fullmodel/cases/default.toml``), ``report-full`` (the
validation report's full chute, ``comparison/report/full.toml``: 64 × 20, 150k DOFs),
and ``run:DIR``: a run folder's case started from its checkpoint, i.e. the nonlinear
stage, where the rebuild rules differ (the first steps of a fresh chute hardly move it).
``NAME@section.key=value`` overrides a key of the chute's case: e.g.
``report-full@inlet.correlation_time=20``, the report's chute with an inlet noise ten
times smoother in time (knots 23 steps apart, not 2.3).

    mpirun -n 2 python benchmarks/fullmodel_step_cost.py \
        --output benchmarks/results/fullmodel_step_cost.json
    python benchmarks/fullmodel_step_cost.py --short --output /tmp/s.json     # CI: seconds
"""

from __future__ import annotations

import argparse
import collections
import datetime
import json
import logging
import os
import pathlib
import platform
import sys
import time

import numpy as np
from mpi4py import MPI

from common.cli import add_output_option
from common.memory import peak_resident_mb, reset_peak_resident
from common.serialize import emit_json
from comparison.report.compute import full_chute_case
from comparison.report.config import load as load_report_config
from fullmodel.case import Case, load_case
from fullmodel.params import (
    BASELINE_SOLVER,
    FACTORED_BEFORE_AMORTIZED,
    SOLVE_TO_RTOL,
    SOLVES_BEFORE_STEP_TOLERANCES,
)
from fullmodel.simulation import Simulation

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCHEMA = "fullmodel_step_cost/2"

# The Stokes solver each chute's case file named before 2026-12-16 (they name 'factored'
# now): the baseline's.
BASELINE_STOKES = {"default": "direct", "report-full": "iterative", "report-coarse": "direct"}

# The Solver defaults of today, spelled out (the case files may set other keys).
NEW = {"stokes": "factored", "warm_start": True, "newton_jacobian": "reuse"}
# The same with the block-AMG Krylov solver, its AMG set-up kept across steps.
ITERATIVE_WARM = NEW | {"stokes": "iterative", "reuse_preconditioner": True}

CONFIGS = {
    "baseline": lambda chute: BASELINE_SOLVER | {"stokes": BASELINE_STOKES.get(chute,
                                                                             "iterative")},
    "new": lambda chute: dict(NEW),
    # 'new' before the step tolerance (2026-12-17): every solve to rtol.
    "new-step_rtol0": lambda chute: NEW | SOLVES_BEFORE_STEP_TOLERANCES,
    # 'new' before the Newton step tolerance (the evening of 2026-12-17): the lever alone.
    "new-newton_rtol": lambda chute: NEW | {"newton_step_rtol": 0.0},
    # 'new' with the Stokes solve from the last step's flow, not the extrapolated one.
    "new-no-predictor": lambda chute: NEW | {"stokes_predictor": "none"},
    # 'new' before 2026-12-17: dolfinx's block assembly of the operator on every step.
    "new-dolfinx-assembly": lambda chute: NEW | SOLVES_BEFORE_STEP_TOLERANCES
    | {"operator_assembly": "dolfinx", "stokes_krylov": "gmres"},
    # 'new' and 'iterative-warm' with right-preconditioned GMRES (before 2026-12-18), which
    # applies the preconditioner once more per solve to build its solution: the lever alone.
    "new-gmres": lambda chute: NEW | {"stokes_krylov": "gmres"},
    "iterative-warm": lambda chute: dict(ITERATIVE_WARM),
    "iterative-warm-gmres": lambda chute: ITERATIVE_WARM | {"stokes_krylov": "gmres"},
    "iterative-warm-no-predictor": lambda chute: ITERATIVE_WARM | {"stokes_predictor": "none"},
    # The guess projected on the last steps' changes (Fischer 1998), not extrapolated.
    "iterative-warm-projection": lambda chute: ITERATIVE_WARM | {"stokes_predictor":
                                                                "projection"},
    "new-projection": lambda chute: NEW | {"stokes_predictor": "projection"},
    "iterative-warm-projection6": lambda chute: ITERATIVE_WARM | {
        "stokes_predictor": "projection", "stokes_predictor_depth": 6},
    "new-projection6": lambda chute: NEW | {"stokes_predictor": "projection",
                                            "stokes_predictor_depth": 6},
    # (depth 3, the default, with the inlet split: 'new-projection-inlet' below)
    "new-projection2": lambda chute: NEW | {"stokes_predictor": "projection",
                                            "stokes_predictor_depth": 2,
                                            "stokes_inlet_responses": True},
    # The same as before 2026-12-17's last changes: the velocity block's systems AMG and
    # dolfinx's assembly of the nest on every step; and with the component AMG alone.
    "iterative-warm-nodal": lambda chute: ITERATIVE_WARM | {
        "stokes_velocity_amg": "nodal", "operator_assembly": "dolfinx",
        "newton_step_rtol": 0.0, "stokes_predictor": "none",
        "stokes_block_preconditioner": "diagonal", "stokes_krylov": "gmres"},
    # 'iterative-warm' with GMRES's block-diagonal preconditioner (what its "upper" one
    # amounted to before the night of 2026-12-17): the lever alone.
    "iterative-warm-diagonal": lambda chute: ITERATIVE_WARM | {
        "stokes_block_preconditioner": "diagonal"},
    "iterative-warm-dolfinx-assembly": lambda chute: ITERATIVE_WARM | {
        "operator_assembly": "dolfinx"},
    # 'iterative-warm' with the column multigrid cycle as the velocity block's
    # preconditioner (fullmodel/solvers/column_multigrid.py) instead of the component AMGs.
    "iterative-warm-columns": lambda chute: ITERATIVE_WARM | {"stokes_velocity_amg": "columns"},
    # ... with the finest level's additive pre-smoothing (one fine product less a cycle).
    "iterative-warm-columns-additive": lambda chute: ITERATIVE_WARM | {
        "stokes_velocity_amg": "columns", "stokes_column_pre_smoothing": "additive"},
    # ... both with the velocity block's products in BAIJ storage (a copy refilled every
    # step, fullmodel/solvers/blocked_copy.py).
    "iterative-warm-columns-blocked": lambda chute: ITERATIVE_WARM | {
        "stokes_velocity_amg": "columns", "stokes_velocity_matrix": "blocked"},
    "iterative-warm-columns-additive-blocked": lambda chute: ITERATIVE_WARM | {
        "stokes_velocity_amg": "columns", "stokes_column_pre_smoothing": "additive",
        "stokes_velocity_matrix": "blocked"},
    # The tolerance lever alone: 'new' with Stokes and Newton tolerances 1e-8, not 1e-10.
    "new-rtol1e-8": lambda chute: NEW | SOLVE_TO_RTOL | {"rtol": 1e-8, "newton_rtol": 1e-8},
    # The kept factorization's rules before 2026-12-16 (iterations > 5, surface 5 % of h0).
    "factored-before-amortized": lambda chute: NEW | FACTORED_BEFORE_AMORTIZED,
    # 'new' with the amortized rule on the last solve alone (before the night of 2026-12-17).
    "new-amortized-last": lambda chute: NEW | {"amortized_window": 0.0},
    "new-projection-amortized-last": lambda chute: NEW | {"stokes_predictor": "projection",
                                                          "amortized_window": 0.0},
    # 'new' with the amortized rule on measured seconds (the default of 2026-12-16).
    "new-amortized-seconds": lambda chute: NEW | {"rebuild_rule": "amortized_seconds"},
    # 'new' with block low-rank factors (a cheaper, inexact preconditioner).
    "new-blr1e-4": lambda chute: NEW | {"blr_tolerance": 1e-4},
    # ... with the projected guess too: the two levers of a warm solve on kept factors.
    "new-blr1e-4-projection": lambda chute: NEW | {"blr_tolerance": 1e-4,
                                                   "stokes_predictor": "projection"},
    # 'new' and 'iterative-warm' with the Stokes step tolerance of before 2026-12-18 (1e-4,
    # ten times tighter), and the same with the projected guess, the inlet forcing split off.
    "new-step_rtol1e-4": lambda chute: NEW | {"step_rtol": 1e-4},
    "new-projection-inlet-step_rtol1e-4": lambda chute: NEW | {
        "step_rtol": 1e-4, "stokes_predictor": "projection", "stokes_inlet_responses": True},
    "iterative-warm-step_rtol1e-4": lambda chute: ITERATIVE_WARM | {"step_rtol": 1e-4},
    # 'new' with MUMPS's LU and with its LDL^T of the symmetric indefinite matrix.
    "new-lu": lambda chute: NEW | {"stokes_factorization": "lu"},
    "new-ldlt": lambda chute: NEW | {"stokes_factorization": "ldlt"},
}
# With and without the inlet forcing modes' flows in the guess (opt-in; the default of
# 2026-12-18's morning, when fullmodel_step_cost_inlet_responses.json was run: its 'new'
# and 'iterative-warm' had them, see each record's solver): the lever alone, with the
# extrapolated guess and with the projected one ('new-inlet', 'new-projection-no-inlet', ...).
for _split, _suffix in ((True, "inlet"), (False, "no-inlet")):
    for _prefix, _base in (("new", NEW), ("iterative-warm", ITERATIVE_WARM)):
        CONFIGS[f"{_prefix}-{_suffix}"] = (
            lambda chute, base=_base, split=_split: base | {"stokes_inlet_responses": split})
        CONFIGS[f"{_prefix}-projection-{_suffix}"] = (
            lambda chute, base=_base, split=_split: base | {
                "stokes_predictor": "projection", "stokes_inlet_responses": split})


def chute_case(name: str) -> Case:
    """The case of a chute name; ``run:DIR`` is a run folder's own case (its checkpoint is
    the initial state: :func:`checkpoint_of`).  ``NAME@section.key=value`` (repeatable)
    overrides keys of that case, e.g. ``report-full@inlet.correlation_time=20``."""
    name, *overrides = name.split("@")
    case = _named_case(name)
    if not overrides:
        return case
    d = case.to_dict()
    for item in overrides:
        key, sep, value = item.partition("=")
        section, dot, field = key.partition(".")
        if not (sep and dot) or section not in d:
            raise ValueError(f"chute override {item!r}: expected section.key=value with a "
                             f"section of {sorted(d)}")
        try:
            parsed = json.loads(value)
        except json.JSONDecodeError:  # a bare word: a string (sides=walls)
            parsed = value
        d[section] = dict(d[section]) | {field: parsed}
    return Case.from_dict(d)


def _named_case(name: str) -> Case:
    if name.startswith("run:"):
        return load_case(pathlib.Path(name[4:]) / "case.toml")
    if name == "default":
        return load_case(ROOT / "fullmodel/cases/default.toml")
    if name.startswith("report-"):
        d = full_chute_case(load_report_config(name.split("-", 1)[1]), "/tmp/step-cost")
        return Case.from_dict(d)
    return load_case(name)


def checkpoint_of(name: str) -> pathlib.Path | None:
    name = name.split("@")[0]
    return pathlib.Path(name[4:]) / "checkpoint.h5" if name.startswith("run:") else None


def _median_or_none(values) -> float | None:
    values = [v for v in values if v is not None]
    return float(np.median(values)) if values else None


def run_config(case: Case, solver: dict, steps: int, warmup: int, comm,
               checkpoint: pathlib.Path | None = None) -> tuple[dict, dict]:
    case = Case.from_dict(case.to_dict() | {"solver": case.solver.to_dict() | solver})
    reset_peak_resident()
    rss_before = comm.allreduce(peak_resident_mb(), op=MPI.MAX)
    t0 = time.perf_counter()
    sim = Simulation(case, comm=comm)
    if checkpoint is not None:
        sim.read_checkpoint(checkpoint)
    setup = time.perf_counter() - t0
    first_setup = 0.0
    for _ in range(warmup):
        r = sim.advance(1e30)
        first_setup += r.stokes_setup_time
    fact0, jac0 = sim.stokes.factorizations, sim.newton.jacobians
    rows, guesses, units = [], [], []  # the step's last Stokes record's info
    for _ in range(steps):
        comm.Barrier()
        t = time.perf_counter()
        r = sim.advance(1e30)
        comm.Barrier()
        rows.append((time.perf_counter() - t, r))
        guesses.append(sim.stokes_record.info)
        # The unit after each step, outside its timing (the best of two windows of five
        # products): the machine's product time drifts within the window's minutes.
        units.append(min(sim.stokes.matvec_time(5) for _ in range(2)))
    spmv = min(sim.stokes.matvec_time(10) for _ in range(3))
    wall = np.array([w for w, _ in rows])
    rec = [r for _, r in rows]
    ss = np.array([r.stokes_setup_time for r in rec])
    so = np.array([r.stokes_time for r in rec])
    nw = np.array([r.newton_time for r in rec])
    dt = np.array([r.dt for r in rec])
    binding = [min(r.limits, key=r.limits.get) for r in rec]
    peak = comm.allreduce(peak_resident_mb(), op=MPI.MAX)
    out = {
        "solver": case.solver.to_dict(),
        "setup_seconds": setup, "first_setup_s": first_setup,
        "seconds_per_step": float(wall.mean()),
        "seconds_per_simulated_time": float(wall.sum() / dt.sum()),
        "simulated_time_per_wall_second": float(dt.sum() / wall.sum()),
        "mean_dt": float(dt.mean()),
        "binding_limit": max(set(binding), key=binding.count),
        "limits_last_step": rec[-1].limits,
        "timers_per_step": {"stokes_setup": float(ss.mean()), "stokes_solve": float(so.mean()),
                            "newton": float(nw.mean()),
                            "other": float((wall - ss - so - nw).mean())},
        "stokes_setup_share": float(ss.sum() / (ss.sum() + so.sum())),
        "stokes_iterations_mean": float(np.mean([r.stokes_iterations for r in rec])),
        "stokes_iterations_max": int(max(r.stokes_iterations for r in rec)),
        "spmv_seconds": spmv,
        "spmv_equivalents_per_solve": float(so.mean() / spmv),
        # each step's solve in the unit timed right after it, the median over the steps
        "spmv_equivalents_per_solve_interleaved": float(np.median(so / np.array(units))),
        "spmv_seconds_after_each_step": units,
        "spmv_equivalents_per_step": float(wall.mean() / spmv),
        # ‖b - A x0‖ after / before the guess's projection (stokes_predictor "projection")
        "guess_residual_reduction": _median_or_none(
            [g.get("guess_residual_reduction") for g in guesses]),
        "guess_seconds_per_solve": float(np.mean([g.get("guess_seconds", 0.0)
                                                  for g in guesses])),
        "factorizations_in_window": sim.stokes.factorizations - fact0,
        # the inlet modes' flows (stokes_inlet_responses), warm-up steps included
        "inlet_responses": None if sim.inlet_responses is None else {
            "computations": sim.inlet_responses.computations,
            "iterations": sim.inlet_responses.iterations,
            "seconds": sim.inlet_responses.seconds},
        "rebuild_reasons": dict(sim.stokes.rebuild_reasons),
        "newton_iterations_mean": float(np.mean([r.newton_iterations for r in rec])),
        "jacobians_per_step": (sim.newton.jacobians - jac0) / steps,
        "peak_rss_MB_per_rank": peak,
        "rss_before_MB_per_rank": rss_before,
        "kb_per_stokes_dof": peak * comm.size * 1024 / sim.stokes.dofs,
        "kb_per_stokes_dof_solver": (peak - rss_before) * comm.size * 1024 / sim.stokes.dofs,
        "mass_error_max": sim.mass_error_max,
        "t_end": sim.t,
    }
    cost = sim.stokes.factor_cost
    its = sum(r.stokes_iterations for r in rec)
    if cost is not None and its > 0:
        factor_s = comm.allreduce(sim.stokes.pc_setup_seconds, op=MPI.MAX)
        per_iteration = float(so.sum() / its)
        out["factor_cost_model"] = {
            "flops": cost.flops, "entries": cost.entries, "nnz": cost.nnz,
            "effective_flops": cost.effective_flops,
            "effective_entries": cost.effective_entries,
            "factorization_seconds": factor_s, "seconds_per_iteration": per_iteration,
            "factorization_in_iterations_measured": factor_s / per_iteration,
            "factorization_in_iterations_model": cost.in_iterations,
            "solve_to_factor_flop_rate": (cost.iteration_flops / per_iteration)
            / (cost.flops / factor_s),
            "solve_to_factor_flop_rate_used": cost.solve_to_factor_flop_rate,
            "ldlt": cost.symmetric}
    keys, rho = sim.rho_by_key()
    state = {"h": sim.surface.h.copy(), "rho": rho, "h0": sim.h0, "t": sim.t}
    info = {"stokes_dofs": sim.stokes.dofs, "rho_dofs": sim.Vrho.dofmap.index_map.size_global,
            "mesh": case.mesh.to_dict()}
    sim.close()
    del sim
    reset_peak_resident()
    return out | {"_info": info}, state


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--chutes", default="default,report-full",
                    help="comma-separated: default, report-full, report-coarse, a case file, "
                         "or run:DIR (a run folder: its case, from its checkpoint)")
    ap.add_argument("--configs", default="baseline,iterative-warm,new",
                    help="comma-separated, the first is the reference (a name given twice "
                    f"runs twice): {', '.join(CONFIGS)}")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--short", action="store_true", help="CI: the default chute, 4 + 2 steps")
    ap.add_argument("--note", default="", help="what else ran on the machine (recorded)")
    add_output_option(ap, "write the JSON here (default: stdout only)",
                      old=("--out", "--json"))
    args = ap.parse_args(argv)
    if args.short:
        args.chutes, args.steps, args.warmup = "default", 4, 2
    logging.getLogger("fullmodel").setLevel(logging.WARNING)
    logging.getLogger("geometry").setLevel(logging.WARNING)
    comm = MPI.COMM_WORLD
    configs = args.configs.split(",")
    unknown = [c for c in configs if c not in CONFIGS]
    if unknown:
        ap.error(f"unknown configuration(s) {unknown}; choose from {list(CONFIGS)}")
    result = {
        "schema": SCHEMA, "ranks": comm.size, "steps": args.steps, "warmup": args.warmup,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": {"node": platform.node(), "cpus": os.cpu_count(),
                    "load_before": os.getloadavg()},
        "note": args.note, "chutes": {},
    }
    wall0 = time.perf_counter()
    for chute in args.chutes.split(","):
        case = chute_case(chute)
        entry, states = {"configs": {}}, {}
        runs, seen = [], collections.Counter()  # a configuration named twice runs twice
        for config in configs:  # (the machine's drift between them)
            seen[config] += 1
            runs.append(config if seen[config] == 1 else f"{config} (run {seen[config]})")
        for name, config in zip(runs, configs, strict=True):
            if comm.rank == 0:
                print(f"[step-cost] {chute}: {name} ...", file=sys.stderr, flush=True)
            out, states[name] = run_config(case, CONFIGS[config](chute), args.steps,
                                           args.warmup, comm, checkpoint_of(chute))
            entry |= out.pop("_info")
            entry["configs"][name] = out
        ref = runs[0]
        entry["simulated_time_speedup"] = {
            name: entry["configs"][name]["simulated_time_per_wall_second"]
            / entry["configs"][ref]["simulated_time_per_wall_second"] for name in runs}
        entry["state_difference"] = {
            name: {"max_dh_over_h0": float(np.max(np.abs(states[name]["h"] - states[ref]["h"]))
                                           / states[ref]["h0"]),
                   "max_drho": float(np.max(np.abs(states[name]["rho"] - states[ref]["rho"]))),
                   "dt_end": states[name]["t"] - states[ref]["t"]}
            for name in runs}
        result["chutes"][chute] = entry
    result["machine"]["load_after"] = os.getloadavg()
    result["wall_s"] = time.perf_counter() - wall0
    if comm.rank == 0:
        emit_json(result, args.output)  # NaN as null: valid JSON
    return 0


if __name__ == "__main__":
    sys.exit(main())
