r"""How good are a warm Stokes solve's initial guesses, and where is what they miss?

    mpirun -n 2 python benchmarks/warm_start_guesses.py [--chute report-full] \
        [--steps 25] [--inlet-x 4] [--output FILE] [--note TEXT] [--short]

Runs a chute (``benchmarks/fullmodel_step_cost.py``'s chute names, overrides included:
``report-full@inlet.correlation_time=20``) with the iterative Stokes solver and, before
every solve, measures the true residual ‖b - A x0‖ of each guess x0, relative to that of
the last step's flow (the reference the step tolerance is a fraction of):

- ``linear``: the last two flows extrapolated (``stokes_predictor = "linear"``);
- ``projection{k}``: the last flow plus the combination of the last k flows' changes
  that minimizes the residual (``"projection"`` with ``stokes_predictor_depth = k``);
- ``linear_inlet``, ``projection{k}_inlet``: the same with the inlet forcing's part of the
  flow split off (``stokes_inlet_responses``): its change from the inlet modes' flows,
  computed at the first solve and after each set-up of the kept preconditioner
  (as in the time loop), the history's guess for the rest;

and how the residual splits for the last flow, ``projection4`` and ``projection4_inlet``:
the Dirichlet rows (the inlet's noisy velocity, the no-slip bottom, the walls), the
pressure rows, the other velocity rows within ``--inlet-x`` of the inlet and beyond.
Every step is flagged when a knot of the inlet noise (t_k = k τ) lies between the step
and the one before.
The solves themselves are the run's (``stokes_predictor = "none"``: from the last flow),
so the guesses do not change the run.  Writes JSON: per step, and the medians over the
steps after the first four, with and without a knot.
"""

from __future__ import annotations

import argparse
import datetime
import logging
import math
import os
import pathlib
import platform
import sys

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from fullmodel_step_cost import ITERATIVE_WARM, chute_case  # noqa: E402

from common.cli import add_output_option  # noqa: E402
from common.serialize import json_dumps  # noqa: E402
from fullmodel.case import Case  # noqa: E402
from fullmodel.inlet_response import InletResponses  # noqa: E402
from fullmodel.output import write_atomic  # noqa: E402
from fullmodel.simulation import Simulation  # noqa: E402
from fullmodel.solvers.predictor import (  # noqa: E402
    KnownForcing,
    LinearExtrapolation,
    SolutionProjection,
)

SCHEMA = "warm_start_guesses/2"  # 2: the guesses with the inlet forcing split off
DEPTHS = (2, 3, 4, 6, 8)


def _norm(comm, values: np.ndarray) -> float:
    return math.sqrt(comm.allreduce(float(values @ values)))


class GuessProbe:
    """Wraps ``sim.stokes.solve``: measures the guesses before each solve, keeps the flows."""

    def __init__(self, sim: Simulation, inlet_x: float):
        self.sim, self.stokes, self.comm = sim, sim.stokes, sim.comm
        self.n_u, self.n_p = self.stokes.owned_sizes
        V = self.stokes.V
        x_nodes = V.tabulate_dof_coordinates()[:, 0]
        x_u = np.repeat(x_nodes, V.dofmap.index_map_bs)[: self.n_u]
        self.dirichlet = np.zeros(self.n_u, dtype=bool)
        for bc in self.stokes.bcs:
            if V._cpp_object.contains(bc.function_space):
                dofs, first_ghost = bc.dof_indices()
                owned = dofs[:first_ghost]
                self.dirichlet[owned[owned < self.n_u]] = True
        self.inlet = (~self.dirichlet) & (x_u < inlet_x)
        self.rest = (~self.dirichlet) & (x_u >= inlet_x)
        # The time loop's own predictors, fed with every solve's flow.
        self.linear = LinearExtrapolation()
        self.changes = SolutionProjection(depth=max(DEPTHS))
        # ... and with the inlet forcing's part split off (a noisy inlet only)
        self.responses = self.split_linear = self.split_changes = None
        if sim.inlet is not None and sim.inlet.forcing_modes:
            self.responses = InletResponses(sim.inlet, sim.rho, self.stokes)
            a = sim.inlet.forcing_coefficients
            self.split_linear = KnownForcing(LinearExtrapolation(), a)
            self.split_changes = KnownForcing(SolutionProjection(depth=max(DEPTHS)), a)
        self.t_last: float | None = None
        self.rows: list[dict] = []
        self._solve = self.stokes.solve
        self.stokes.solve = self.solve

    def _split(self, r: PETSc.Vec, n0: float) -> dict:
        ru, rp = (v.array_r for v in r.getNestSubVecs())
        return {"dirichlet": _norm(self.comm, ru[self.dirichlet]) / n0,
                "pressure": _norm(self.comm, rp) / n0,
                "velocity_inlet": _norm(self.comm, ru[self.inlet]) / n0,
                "velocity_rest": _norm(self.comm, ru[self.rest]) / n0}

    def measure(self, u, p, increment, changes) -> dict:
        S, t = self.stokes, self.sim.t
        b = S._assemble_rhs()
        x = PETSc.Vec().createNest([u.vector.copy(), p.vector.copy()], comm=self.comm)
        r0 = S._residual(b, x)
        n0 = r0.norm()
        row = {"t": t, "t_last": self.t_last, "last_flow": self._split(r0, n0)}
        row["linear"] = self._guess_residual(b, x, increment) / n0
        self._projections(row, b, x, None, changes, n0, "")
        if self.split_linear is not None:  # the inlet forcing's part split off
            split_increment = self.split_linear.guess(t)["increment"]
            if split_increment is not None:
                row["linear_inlet"] = self._guess_residual(b, x, split_increment) / n0
            split = self.split_changes.guess(t)
            if split.get("increment") is not None:
                self._projections(row, b, x, split["increment"],
                                  split.get("directions") or [], n0, "_inlet")
        for vec in (x, r0):
            vec.destroy()
        return row

    def _guess_residual(self, b: PETSc.Vec, x: PETSc.Vec, increment) -> float:
        """‖b - A (x + increment)‖."""
        guess = x.copy()
        self.stokes._add_owned(guess, *increment)
        r = self.stokes._residual(b, guess)
        norm = r.norm()
        for vec in (guess, r):
            vec.destroy()
        return norm

    def _projections(self, row: dict, b: PETSc.Vec, x: PETSc.Vec, increment, changes,
                     n0: float, suffix: str) -> None:
        """row["projection{depth}{suffix}"]: the residual of x (+ increment) projected on
        the first depth - 1 changes, relative to n0; at depth 4 also its split."""
        S = self.stokes
        for depth in DEPTHS:
            if len(changes) < depth - 1:
                continue
            guess = x.copy()
            if increment is not None:
                S._add_owned(guess, *increment)
            r = S._residual(b, guess)
            start = r.norm()
            S._project_guess(guess, r, changes[: depth - 1])
            row[f"projection{depth}{suffix}"] = S.guess_residual_reduction * start / n0
            if depth == 4:
                projected = S._residual(b, guess)
                row[f"projection4{suffix}_split"] = self._split(projected, n0)
                projected.destroy()
            for vec in (guess, r):
                vec.destroy()

    def solve(self, u, p, increment=None, directions=None):
        t = self.sim.t
        # (a step redone from an earlier time clears both histories)
        if self.responses is not None and self.responses.due():
            responses = self.responses.compute()
            for split in (self.split_linear, self.split_changes):
                split.set_responses(responses)
        predicted, changes = self.linear.increment(t), self.changes.directions(t)
        row = None if predicted is None else self.measure(u, p, predicted, changes)
        record = self._solve(u, p, increment=increment, directions=directions)
        if row is not None:
            row["iterations"] = record.iterations
            self.rows.append(row)
        flow = (u.x.array[: self.n_u], p.x.array[: self.n_p])
        self.linear.record(t, flow)
        self.changes.record(t, flow)
        if self.split_linear is not None:
            self.split_linear.record(t, flow)
            self.split_changes.record(t, flow)
        self.t_last = t
        return record


def _medians(rows: list[dict]) -> dict:
    keys = ["linear"] + [f"projection{d}" for d in DEPTHS] + ["linear_inlet"] + [
        f"projection{d}_inlet" for d in DEPTHS]
    out = {"steps": len(rows)}
    for k in keys:
        values = [r[k] for r in rows if k in r]
        out[k] = float(np.median(values)) if values else None
    for part in ("last_flow", "projection4_split", "projection4_inlet_split"):
        values = [r[part] for r in rows if part in r]
        if values:
            out[part] = {k: float(np.median([v[k] for v in values])) for k in values[0]}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--chute", default="report-full")
    ap.add_argument("--steps", type=int, default=25)
    ap.add_argument("--inlet-x", type=float, default=4.0,
                    help="the inlet region's length, for the residual's split")
    ap.add_argument("--short", action="store_true", help="CI: the default chute, 8 steps")
    ap.add_argument("--note", default="", help="what else ran on the machine (recorded)")
    add_output_option(ap, "write the JSON here (default: stdout only)")
    args = ap.parse_args(argv)
    if args.short:
        args.chute, args.steps = "default", 8
    if args.steps < 1:
        ap.error("--steps must be at least 1")
    logging.getLogger("fullmodel").setLevel(logging.WARNING)
    logging.getLogger("geometry").setLevel(logging.WARNING)
    comm = MPI.COMM_WORLD
    case = chute_case(args.chute)
    if case.mesh.sides == "periodic" or case.mesh.ends == "periodic":
        ap.error(f"{args.chute}: periodic sides or ends fold the Stokes system; the probe "
                 "measures chutes with walls and an inflow")
    case = Case.from_dict(case.to_dict() | {"solver": case.solver.to_dict() | ITERATIVE_WARM
                                            | {"stokes_predictor": "none"}})
    sim = Simulation(case, comm=comm)
    probe = GuessProbe(sim, args.inlet_x)
    tau = case.inlet.correlation_time
    for _ in range(args.steps):
        record = sim.advance(1e30)
        if comm.rank == 0:
            print(f"[guesses] t = {sim.t:.3f}  GMRES {record.stokes_iterations}",
                  file=sys.stderr, flush=True)
    for row in probe.rows:  # a knot since the last solve: the noise's slope changed
        row["knot_since_last_solve"] = bool(math.floor(row["t"] / tau)
                                            != math.floor(row["t_last"] / tau))
    settled = probe.rows[4:]
    result = {
        "schema": SCHEMA, "ranks": comm.size, "chute": args.chute, "steps": args.steps,
        "inlet_x": args.inlet_x, "correlation_time": tau, "stokes_dofs": sim.stokes.dofs,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": {"node": platform.node(), "cpus": os.cpu_count()}, "note": args.note,
        "medians": {"all": _medians(settled),
                    "knot": _medians([r for r in settled if r["knot_since_last_solve"]]),
                    "no_knot": _medians([r for r in settled
                                         if not r["knot_since_last_solve"]])},
        "per_step": probe.rows,
    }
    text = json_dumps(result, indent=1)
    if comm.rank == 0:
        if args.output:
            write_atomic(pathlib.Path(args.output), text)
        print(text if not args.output else f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
