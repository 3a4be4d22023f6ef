r"""Parallel efficiency of the Stokes solve from 1 to 2 ranks, both counts in one run,
seconds apart, with the ceiling a solve without parallel overhead would reach.

``benchmarks/stokes_efficiency.py`` pairs separate runs on 1 and 2 ranks, minutes apart;
this machine's memory bandwidth drifts by up to 50 % within the hour, so its pairs
spread by 15-25 points.  Here one ``mpirun -n 2`` builds the problem twice: on rank 0
alone (``COMM_SELF``, the 1-rank run) and on both ranks.  Every round then times, in
alternating order,

- the 1-rank solve on rank 0 while rank 1 sleeps (a non-blocking barrier polled every
  millisecond: its core idles, as in a 1-rank run) and the 2-rank solve;
- one product with the block operator on 1 and on 2 ranks (the solve's unit);
- the **ceiling**: the operator as one AIJ matrix, its product on rank 0 alone against
  each rank's product with its own diagonal block (its owned rows and columns) on both
  ranks at once.  That is a strong-scaled sparse product with no messages, no ghosts and
  no imbalance beyond the rows': what a bandwidth-bound code can reach on the machine
  (the two cores share the memory bus and the 32 MB L3).

and records per round the efficiencies ``t(1) / (2 t(2))`` of the benchmark's solve
region, of the Krylov solve alone, of the product and of the ceiling, with their
medians, minima and maxima.  With several ``--methods`` every method has its solver on
the same mesh and they take turns in each round (their order rotated round by round),
sharing the round's products, so that two solvers' efficiencies compare in the same
minutes (``ksp_solve_efficiency_over_first_method``); ``--operator-assembly dolfinx``
then keeps four solvers at 5.9e5 DOFs to about 9 GB (with the refill's 11 kB per DOF
they would not fit in 24 GB).

    mpirun -n 2 python benchmarks/stokes_efficiency_same_process.py \
        --methods gmres_columns_additive gmres --sizes 10 14 --partition columns \
        --operator-assembly dolfinx \
        --output benchmarks/results/stokes_efficiency_same_process_methods.json
    mpirun -n 2 python benchmarks/stokes_efficiency_same_process.py --short --output /tmp/e.json
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import platform
import statistics
import sys
import time

from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from stokes_solver import VARIANTS, chute_problem  # noqa: E402

from common.cli import add_output_option  # noqa: E402
from common.logs import get_logger  # noqa: E402
from common.memory import release_memory  # noqa: E402
from fullmodel.solvers import StokesSolver  # noqa: E402
from fullmodel.solvers.stokes_solver import product_seconds  # noqa: E402

log = get_logger("benchmarks.stokes_efficiency_same_process")
ROOT = pathlib.Path(__file__).resolve().parents[1]
SCHEMA = "stokes_efficiency_same_process/1"


def on_rank_zero_alone(comm: MPI.Comm, work):
    """``work()`` on rank 0 while the other ranks sleep; its result on rank 0, None
    elsewhere (collective)."""
    result = work() if comm.rank == 0 else None
    request = comm.Ibarrier()
    while not request.Test():
        time.sleep(1e-3)
    return result


def best_product_seconds(comm, A: PETSc.Mat, windows: int = 3, products: int = 5) -> float:
    """The best of ``windows`` windows of ``products`` products ``A x``: seconds per product,
    the slowest rank's (:func:`fullmodel.solvers.stokes_solver.product_seconds`, the
    solver's own unit)."""
    return min(product_seconds(A, comm, products) for _ in range(windows))


def timed_solve(comm, solver: StokesSolver, u, p) -> tuple[float, float, int]:
    """Seconds of the solve region (right-hand side, Krylov solve, residual check), of
    the Krylov solve alone (the slowest rank's), and the iterations; the solve's
    convergence record is checked."""
    comm.Barrier()
    t0 = time.perf_counter()
    record = solver.solve(u, p)
    elapsed = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    if not record.converged:
        raise RuntimeError(f"the Stokes solve did not converge: {record.reason_name}")
    return elapsed, comm.allreduce(record.solve_time, op=MPI.MAX), record.iterations


class Problem:
    """The benchmark's chute problem on ``comm`` and one solver per method on it, set up."""

    def __init__(self, comm, nz: int, methods: list[str], args):
        self.comm = comm
        msh, V, Q, a, L, bcs, eta, self.cells = chute_problem(
            comm, nz, args.Lx, args.Ly, args.h, args.aspect, "chute", args.partition)
        a = [[fem.form(b) if b is not None else None for b in row] for row in a]
        L = [fem.form(b) for b in L]
        self.solvers, self.setup_s = {}, {}
        for method in methods:
            kind, options, keywords = VARIANTS[method]
            if kind != "gmres":
                raise ValueError(f"{method!r} is not an iterative variant (Krylov solve wanted)")
            if args.operator_assembly is not None:
                keywords = keywords | {"operator_assembly": args.operator_assembly}
            solver = StokesSolver(V, Q, a, L, bcs, eta, method=kind, options=options,
                                  prefix=f"same_{method}_{comm.size}_", **keywords)
            comm.Barrier()
            t0 = time.perf_counter()
            solver.assemble_operator()
            self.setup_s[method] = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
            self.solvers[method] = solver
        self.u, self.p = fem.Function(V), fem.Function(Q)
        # Every solver has the same operator; the first one's is the products' matrix.  A
        # copy: petsc4py's convert() without a target converts in place, which would turn
        # the solver's own operator into the AIJ matrix.
        self.A = self.solvers[methods[0]].A
        operator_type = self.A.getType()
        self.aij = self.A.convert("aij", PETSc.Mat())
        assert self.A.getType() == operator_type
        # The ceiling's matrix: this rank's owned rows and columns (all of it on 1 rank).
        self.own = self.aij.getDiagonalBlock() if comm.size > 1 else self.aij
        self.dofs = self.solvers[methods[0]].dofs
        self.rows = self.aij.getLocalSize()[0]
        self.mesh = msh

    def solve(self, method: str):
        return timed_solve(self.comm, self.solvers[method], self.u, self.p)

    def products(self) -> tuple[float, float]:
        """Seconds of one product with the operator, and with this rank's own rows."""
        return (best_product_seconds(self.comm, self.A),
                best_product_seconds(self.comm, self.own))

    def destroy(self):
        self.aij.destroy()
        for solver in self.solvers.values():
            solver.destroy()


def _spread(values: list[float]) -> dict:
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def round_order(k: int, methods: list[str]) -> tuple[list[int], list[str]]:
    """Round ``k``'s order of the rank counts (1, 2 and 2, 1 in turn) and of the methods
    (rotated by one each round), so that a drift favours none of them."""
    shift = k % len(methods)
    return ([1, 2] if k % 2 == 0 else [2, 1]), methods[shift:] + methods[:shift]


def measure(comm, nz: int, args) -> list[dict]:
    """One case per method at ``nz`` layers, the methods' solves interleaved in every
    round and the round's products shared by them."""
    methods = args.methods
    serial = on_rank_zero_alone(comm, lambda: Problem(MPI.COMM_SELF, nz, methods, args))
    both = Problem(comm, nz, methods, args)
    for method in methods:  # warm-up solves, not recorded
        on_rank_zero_alone(comm, lambda m=method: serial.solve(m))
        both.solve(method)
    rounds = {method: [] for method in methods}
    for k in range(args.rounds):
        counts, order = round_order(k, methods)
        solves, products = {}, {}
        for count in counts:
            if count == 1:
                one = on_rank_zero_alone(comm, lambda order=order: (
                    {m: serial.solve(m) for m in order}, serial.products()))
                solves[1], products[1] = comm.bcast(one, root=0)
            else:
                solves[2] = {m: both.solve(m) for m in order}
                products[2] = both.products()
        product_eff = products[1][0] / (2 * products[2][0])
        ceiling_eff = products[1][1] / (2 * products[2][1])
        for method in methods:
            one, two = solves[1][method], solves[2][method]
            rounds[method].append({
                "order": counts, "methods_order": order,
                "solve_s": [one[0], two[0]], "ksp_solve_s": [one[1], two[1]],
                "iterations": [one[2], two[2]],
                "product_s": [products[1][0], products[2][0]],
                "own_rows_product_s": [products[1][1], products[2][1]],
                "efficiency_solve": one[0] / (2 * two[0]),
                "efficiency_ksp_solve": one[1] / (2 * two[1]),
                "efficiency_product": product_eff, "efficiency_ceiling": ceiling_eff,
            })
            log.info("nz=%d round %d %s: solve %.3f/%.3f s (%d/%d its), efficiency solve %.3f,"
                     " Krylov %.3f; product %.3f, ceiling %.3f", nz, k, method, one[0], two[0],
                     one[2], two[2], one[0] / (2 * two[0]), one[1] / (2 * two[1]),
                     product_eff, ceiling_eff)
    setup_one = comm.bcast(serial.setup_s if serial is not None else None, root=0)
    rows_one = comm.bcast(serial.rows if serial is not None else None, root=0)
    cases = []
    for method in methods:
        solver, runs = both.solvers[method], rounds[method]
        case = {
            "method": method, "nz": nz, "cells": list(both.cells), "dofs": both.dofs,
            "rows_per_rank": comm.allgather(both.rows), "rows_one_rank": rows_one,
            "setup_s": [setup_one[method], both.setup_s[method]],
            "efficiency_setup": setup_one[method] / (2 * both.setup_s[method]),
            "operator_type": solver.A.getType(),
            "operator_assembly": solver.operator_assembly,
            "options": {k: str(v) for k, v in solver.options.items()},
            "columns": solver._columns.stats if solver._columns is not None else None,
            "rounds": runs,
            "summary": {key: _spread([r[key] for r in runs])
                        for key in ("efficiency_solve", "efficiency_ksp_solve",
                                    "efficiency_product", "efficiency_ceiling")},
        }
        # The solve relative to its round's ceiling: what the solver's own parallel
        # overheads leave of the machine's.
        case["summary"]["solve_over_ceiling"] = _spread(
            [r["efficiency_ksp_solve"] / r["efficiency_ceiling"] for r in runs])
        cases.append(case)
    if len(methods) > 1:  # each method against the first in the same rounds
        first = rounds[methods[0]]
        for case in cases[1:]:
            case["summary"]["ksp_solve_efficiency_over_first_method"] = _spread(
                [r["efficiency_ksp_solve"] / f["efficiency_ksp_solve"]
                 for r, f in zip(case["rounds"], first, strict=True)])
    on_rank_zero_alone(comm, lambda: serial.destroy())
    both.destroy()
    serial = both = None
    release_memory()
    return cases


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--methods", nargs="+", default=["gmres_columns_additive", "gmres"],
                    choices=[m for m, v in VARIANTS.items() if v[0] == "gmres"])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 14],
                    help="numbers of layers nz (stokes_solver.py's sizes: 2.2e5 and 5.9e5 "
                         "DOFs with the defaults)")
    ap.add_argument("--rounds", type=int, default=7, help="interleaved rounds per case")
    ap.add_argument("--aspect", type=float, default=2.0, help="cell width / cell height")
    ap.add_argument("--partition", choices=["graph", "columns"], default="columns")
    ap.add_argument("--Lx", type=float, default=8.0)
    ap.add_argument("--Ly", type=float, default=4.0)
    ap.add_argument("--h", type=float, default=1.0)
    ap.add_argument("--operator-assembly", choices=["vectorized", "dolfinx"], default=None,
                    help="over every variant's own: 'dolfinx' holds the solver's memory "
                         "alone (several methods' solvers are set up at once)")
    ap.add_argument("--short", action="store_true", help="tiny sizes, two rounds (CI)")
    ap.add_argument("--note", default="", help="what else ran on the machine (recorded)")
    add_output_option(ap, "JSON output", type=pathlib.Path,
                      default=ROOT / "benchmarks" / "results"
                      / "stokes_efficiency_same_process.json")
    args = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    if comm.size != 2:
        ap.error(f"runs on exactly 2 ranks (mpirun -n 2), not {comm.size}")
    if args.rounds < 1:
        ap.error(f"--rounds must be >= 1, got {args.rounds}")
    if len(set(args.methods)) != len(args.methods):
        ap.error(f"--methods names a method twice: {args.methods}")
    if args.short:
        args.sizes, args.rounds = [3], 2
    t0 = time.perf_counter()
    cases = [case for nz in args.sizes for case in measure(comm, nz, args)]
    if comm.rank == 0:
        doc = {
            "schema": SCHEMA,
            "benchmark": "stokes_efficiency_same_process",
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "host": platform.node(),
            "cpus": os.cpu_count(),
            "petsc": ".".join(map(str, PETSc.Sys.getVersion())),
            "short": args.short,
            "note": args.note,
            "aspect": args.aspect,
            "partition": args.partition,
            "rounds": args.rounds,
            "methods": args.methods,
            "operator_assembly": args.operator_assembly,
            "cases": cases,
            "wall_s": time.perf_counter() - t0,
        }
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(doc, indent=1) + "\n")
        log.info("wrote %s", args.output)
    return 0


if __name__ == "__main__":
    sys.exit(main())
