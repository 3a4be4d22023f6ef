r"""Cost of one full-model time step against one Stokes solve, and steps per hour.

A step (``fullmodel.simulation``) is one Stokes solve (operator assembly and
preconditioner set-up, because the mesh moved, plus the solve), the column fluxes,
the h update and mesh motion, one Newton solve of ρ, and the mass check.  The unit
is the Stokes solve *as the step makes it* (set-up + solve); the goal is a whole step
within 1.5 of them.  Timer regions per step: ``stokes_setup``, ``stokes_solve``,
``newton``, ``other`` (= step - the three).  Warm-up steps (JIT, first factorization)
are excluded.

    python benchmarks/fullmodel_step_cost.py [case.toml] --steps 20 --json out.json
    mpirun -n 2 python benchmarks/fullmodel_step_cost.py ...
"""

from __future__ import annotations

import argparse
import json
import logging
import pathlib
import sys
import time

import numpy as np
from mpi4py import MPI


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("case", nargs="?",
                    default=str(pathlib.Path(__file__).parents[1] / "fullmodel/cases/default.toml"))
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--stokes", choices=["direct", "iterative"], help="override solver.stokes")
    ap.add_argument("--json", help="write the JSON here (default: stdout)")
    args = ap.parse_args(argv)
    logging.getLogger("fullmodel").setLevel(logging.WARNING)

    from fullmodel.case import Case, load_case
    from fullmodel.simulation import Simulation

    comm = MPI.COMM_WORLD
    case = load_case(args.case)
    if args.stokes:
        case = Case.from_dict(case.to_dict() | {"solver": case.solver.to_dict()
                                                | {"stokes": args.stokes}})
    t0 = time.perf_counter()
    sim = Simulation(case, comm=comm)
    setup = time.perf_counter() - t0
    for _ in range(args.warmup):
        sim.advance(1e30)
    walls, stokes_setup, stokes_solve, newton, dts, its = [], [], [], [], [], []
    for _ in range(args.steps):
        comm.Barrier()
        t = time.perf_counter()
        r = sim.advance(1e30)
        comm.Barrier()
        walls.append(time.perf_counter() - t)
        stokes_setup.append(r.stokes_setup_time)
        stokes_solve.append(r.stokes_time)
        newton.append(r.newton_time)
        dts.append(r.dt)
        its.append(r.stokes_iterations)
    walls, ss, so, nw = map(np.array, (walls, stokes_setup, stokes_solve, newton))
    stokes = ss + so
    m = case.mesh
    result = {
        "case": args.case, "ranks": comm.size, "stokes_method": case.solver.stokes,
        "mesh": {"Lx": m.Lx, "Ly": m.Ly, "nx": m.nx, "ny": m.ny, "nz": m.nz, "sides": m.sides},
        "stokes_dofs": sim.stokes.dofs, "rho_dofs": sim.Vrho.dofmap.index_map.size_global,
        "stokes_dofs_per_rank": sim.stokes.dofs / comm.size,
        "setup_seconds": setup, "steps": args.steps, "warmup": args.warmup,
        "seconds_per_step": float(walls.mean()),
        "timers_per_step": {"stokes_setup": float(ss.mean()), "stokes_solve": float(so.mean()),
                            "newton": float(nw.mean()),
                            "other": float((walls - stokes - nw).mean())},
        "step_over_stokes_solve": float(walls.mean() / stokes.mean()),
        "stokes_iterations_mean": float(np.mean(its)),
        "mean_dt": float(np.mean(dts)),
        "steps_per_hour": float(3600.0 / walls.mean()),
        "simulated_time_per_hour": float(3600.0 / walls.mean() * np.mean(dts)),
        "mass_error_max": sim.mass_error_max,
    }
    if comm.rank == 0:
        text = json.dumps(result, indent=1)
        if args.json:
            pathlib.Path(args.json).write_text(text + "\n")
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
