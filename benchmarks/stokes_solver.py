r"""Benchmark of the Stokes linear solvers of the full model (``fullmodel.solvers``).

The problem: Taylor–Hood P2–P1 Stokes on the layered chute mesh
(:func:`geometry.build_chute`, a flat layer ``Lx × Ly × h``, cells ``aspect`` times
wider than high), ``v = 0`` on the bottom, ``v_y = 0`` on the side walls, traction-free
elsewhere, a smooth body force:

.. math:: \int 2\eta D(v):D(w) - p\nabla\cdot w - q\nabla\cdot v \,dx = \int f\cdot w\,dx .

For every size (``--sizes``: numbers of layers ``nz``; ``nx = Lx nz / (aspect h)``,
``ny = Ly nz / (aspect h)``, about ``200 nz³`` DOFs with the defaults; ``--dx-over-h``
fixes the cell width instead, ``aspect = dx/h · nz``, so the sizes refine the depth
only) and method
(``--methods``: ``gmres``, ``minres``, the same two with the velocity AMG before
2026-12-17 (``gmres_nodal_amg``, ``minres_nodal_amg``), ``gmres`` with the
block-diagonal preconditioner it amounted to before the night of 2026-12-17 (``gmres_diagonal``) and
with dolfinx's assembly instead of the refill (``gmres_dolfinx_assembly``: the solver's
own memory), ``mumps`` (LU), ``mumps_ldlt``,
``factored`` (GMRES on the MUMPS factors of a 3 %-moved mesh, the time loop's solver);
by name also the levers of issue #11, ``LEVERS``) it records, in named timer regions,
``mesh``, ``assemble`` (matrices), ``setup`` (preconditioner or factorization) and
``solve`` (the best of ``--repeats`` solves with the set-up reused), plus the
iterations, the cost of the solve in units of one product with the full block
operator (in time: ``solve_matvec_units``, the best solve over the best product;
``solve_matvec_units_interleaved``, each solve over the product timed just before and
after it, the median; ``ksp_solve_matvec_units``, the same for the Krylov solve alone,
without the region's right-hand-side assembly and residual check; for the column
multigrid also in PETSc's flop count, ``solve_flop_products``, which does not drift with
the machine), DOF/s, DOFs
per rank and the peak resident memory per rank
(``VmHWM``, ``common.memory``; the peak is reset before each case through
``/proc/self/clear_refs``).  A warm-up of every method on a tiny mesh comes first
and is not recorded.  MUMPS is skipped above ``--mumps-max-dofs`` (memory: 5.8 GB
at 2.3e5 DOFs on this 24 GB machine), and the reason is recorded.  ``bandwidth`` records
the memory bandwidth of ``VecAXPY`` with all ranks at once: the JSONs of 1 and 2 ranks
give the speed-up a bandwidth-bound solve can reach on the machine.

Run (rank 0 writes the JSON; takes minutes at the default sizes)::

    flock /tmp/heavy.lock python benchmarks/stokes_solver.py
    flock /tmp/heavy.lock mpirun -n 2 python benchmarks/stokes_solver.py
    python benchmarks/stokes_solver.py --short --output /tmp/s.json   # CI: seconds
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import pathlib
import platform
import sys
import time

import numpy as np
import ufl
from dolfinx import fem
from dolfinx import mesh as dmesh
from mpi4py import MPI
from petsc4py import PETSc

from common.cli import add_output_option
from common.logs import get_logger
from common.memory import peak_resident_mb, release_memory, reset_peak_resident, resident_mb
from fullmodel.solvers import StokesSolver
from fullmodel.solvers.stokes_solver import component_options
from fullmodel.stokes import stokes_block_forms

ROOT = pathlib.Path(__file__).resolve().parents[1]

log = get_logger("benchmarks.stokes_solver")

SCHEMA = "stokes_solver/1"


class Regions:
    """Named timer regions (wall seconds, ranks synchronized), also PETSc log stages."""

    def __init__(self, comm):
        self.comm = comm
        self.times: dict[str, float] = {}
        self._stages: dict[str, PETSc.Log.Stage] = {}

    @contextlib.contextmanager
    def __call__(self, name: str):
        stage = self._stages.setdefault(name, PETSc.Log.Stage(name))
        self.comm.Barrier()
        stage.push()
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.comm.Barrier()
            self.times[name] = time.perf_counter() - t0
            stage.pop()


def chute_problem(comm, nz: int, Lx: float, Ly: float, h: float, aspect: float, mesh_kind: str,
                  partition: str = "graph"):
    """Mesh, spaces, block forms and conditions of the benchmark problem (``partition``:
    :func:`geometry.build_chute`'s, for the chute mesh)."""
    nx = max(1, round(Lx * nz / (aspect * h)))
    ny = max(1, round(Ly * nz / (aspect * h)))
    if mesh_kind == "chute":
        from geometry import Tags, build_chute

        chute = build_chute(Lx, Ly, h, nx, ny, nz, comm=comm, partition=partition)
        msh, facet_tags = chute.msh, chute.facet_tags
        bottom = facet_tags.indices[facet_tags.values == Tags.BOTTOM]
        sides = facet_tags.indices[np.isin(facet_tags.values, (Tags.SIDE_Y0, Tags.SIDE_Y1))]
    else:
        msh = dmesh.create_box(comm, [np.zeros(3), np.array([Lx, Ly, h])], [nx, ny, nz],
                               dmesh.CellType.tetrahedron)
        fdim = 2
        bottom = dmesh.locate_entities_boundary(msh, fdim, lambda x: np.isclose(x[2], 0.0))
        sides = dmesh.locate_entities_boundary(
            msh, fdim, lambda x: np.isclose(x[1], 0.0) | np.isclose(x[1], Ly))
    V = fem.FunctionSpace(msh, ufl.VectorElement("Lagrange", msh.ufl_cell(), 2))
    Q = fem.FunctionSpace(msh, ufl.FiniteElement("Lagrange", msh.ufl_cell(), 1))
    eta = fem.Constant(msh, PETSc.ScalarType(1.0))
    x = ufl.SpatialCoordinate(msh)
    f = ufl.as_vector((0.5 + 0.3 * ufl.sin(np.pi * x[0] / Lx) * ufl.cos(np.pi * x[1] / Ly),
                       0.2 * ufl.sin(2 * np.pi * x[1] / Ly), -1.0))
    a, L = stokes_block_forms(V, Q, eta, lambda w: ufl.inner(f, w) * ufl.dx)
    fdim = msh.topology.dim - 1
    zero = np.zeros(3, dtype=PETSc.ScalarType)
    bcs = [
        fem.dirichletbc(zero, fem.locate_dofs_topological(V, fdim, bottom), V),
        fem.dirichletbc(PETSc.ScalarType(0), fem.locate_dofs_topological(V.sub(1), fdim, sides),
                        V.sub(1)),
    ]
    return msh, V, Q, a, L, bcs, eta, (nx, ny, nz)


# Benchmark variants: name -> (StokesSolver method, options over its defaults, other
# StokesSolver keywords).
VARIANTS = {
    "gmres": ("gmres", {}, {}),
    # The velocity block's systems AMG, the default before 2026-12-17 ("gmres", "minres"
    # now apply a scalar AMG to each velocity component).
    "gmres_nodal_amg": ("gmres", {}, {"velocity_amg": "nodal"}),
    # The block-diagonal preconditioner that "gmres" amounted to before the night of
    # 2026-12-17 (PETSc took the Schur factorization's B^T from the preconditioning
    # matrix, which has none).
    "gmres_diagonal": ("gmres", {}, {"block_preconditioner": "diagonal"}),
    # "gmres" with dolfinx's assembly of the nest instead of the vectorized refill (the
    # default since 2026-12-17's evening, which keeps its element values and PETSc's COO
    # maps for the time loop's reassembly): the memory of the solver alone.
    "gmres_dolfinx_assembly": ("gmres", {}, {"operator_assembly": "dolfinx"}),
    "minres": ("minres", {}, {}),
    "minres_nodal_amg": ("minres", {}, {"velocity_amg": "nodal"}),
    "mumps": ("mumps", {}, {}),
    # LDL^T of the symmetric indefinite matrix: the strongest direct baseline.
    "mumps_ldlt": ("mumps", {"pc_type": "cholesky"}, {}),
    # GMRES preconditioned by the MUMPS factorization of the operator of another mesh
    # (the time loop's solver): factorized with the surface moved by 3 % of h (z stretched
    # by 1 + 0.03 cos(πx/Lx) cos(πy/Ly)), then timed on the benchmark's flat layer with
    # that factorization, from a zero guess ("iterations", the same problem as the other
    # methods) and from the moved mesh's solution ("warm_iterations": a time step).
    "factored": ("factored", {}, {}),
    # The same with dolfinx's block assembly of the operator (before 2026-12-17) instead
    # of the vectorized refill (fullmodel/solvers/stokes_refill.py).
    "factored_dolfinx_assembly": ("factored", {}, {"operator_assembly": "dolfinx"}),
}
MOVED_SURFACE = 0.03


def _component_amgs(**options) -> dict:
    """BoomerAMG options for each velocity component's AMG (the "components" velocity
    AMG's prefixes; the single "fieldsplit_u_pc_hypre_boomeramg_" prefix is the systems
    AMG's and does not reach them)."""
    return component_options({f"pc_hypre_boomeramg_{key}": value
                              for key, value in options.items()})


# Levers of issue #11, run beside the default by name (``--methods``), not by default;
# each on top of "gmres" (before 2026-12-17's component AMG they were measured on top
# of "gmres_nodal_amg": benchmarks/results/stokes_solver_np2_levers*.json).
LEVERS = {
    # GMRES basis of 30 vectors instead of 100: the solver's memory.
    "gmres_restart30": ("gmres", {"ksp_gmres_restart": 30}, {}),
    # A weaker AMG strength threshold (0.4 instead of 0.7): a cheaper V-cycle on cells of
    # aspect 2, but the coarsening no longer follows the thin direction at aspect 8.
    # (Until the night of 2026-12-17 this lever set the systems AMG's prefix, which the
    # component AMGs do not read: its runs since the component AMG were "gmres" itself.)
    "gmres_strong0.4": ("gmres", _component_amgs(strong_threshold=0.4), {}),
    # Aggressive coarsening on the first level of each component AMG: cheaper V-cycles.
    "gmres_aggressive1": ("gmres", _component_amgs(agg_nl=1), {}),
    # The full Schur factorization (lower and upper: a second velocity V-cycle per
    # iteration) instead of the upper one.
    "gmres_full": ("gmres", {"pc_fieldsplit_schur_fact_type": "full"}, {}),
    # The three component V-cycles one after the other (block Gauss-Seidel over the
    # components: the couplings of the strain rate in the preconditioner) instead of added.
    "gmres_components_multiplicative": ("gmres", {
        "fieldsplit_u_pc_fieldsplit_type": "multiplicative"}, {}),
    # Two Chebyshev steps with the pressure mass matrix instead of four.
    "gmres_mass_chebyshev2": ("gmres", {"fieldsplit_p_ksp_ksp_max_it": 2}, {}),
    # Right-preconditioned GMRES, the Krylov method before 2026-12-18 (flexible GMRES
    # since): one more application of the preconditioner per solve, to build the solution.
    "gmres_plain": ("gmres", {}, {"krylov": "gmres"}),
    "factored_plain": ("factored", {}, {"krylov": "gmres"}),
    # The column multigrid cycle (fullmodel/solvers/column_multigrid.py): exact column
    # solves, horizontal coarsening while the columns are closer than half the depth, and
    # a depth-integrated coarse space.
    "gmres_columns": ("gmres", {}, {"velocity_amg": "columns"}),
    # ... with the finest level's coarse correction of the residual itself, added to the
    # smoothing (pre_smoothing "additive"): one product with the fine operator less a cycle.
    "gmres_columns_additive": ("gmres", {}, {
        "velocity_amg": "columns", "column_options": {"pre_smoothing": "additive"}}),
    # ... with dolfinx's assembly instead of the refill: the memory of the solver alone.
    "gmres_columns_dolfinx_assembly": ("gmres", {}, {"velocity_amg": "columns",
                                                     "operator_assembly": "dolfinx"}),
    # ... and both with the velocity block's products in BAIJ storage (a copy refilled
    # from the AIJ matrix, fullmodel/solvers/blocked_copy.py).
    "gmres_columns_additive_blocked": ("gmres", {}, {
        "velocity_amg": "columns", "column_options": {"pre_smoothing": "additive"},
        "velocity_matrix": "blocked"}),
    "gmres_blocked": ("gmres", {}, {"velocity_matrix": "blocked"}),
    # ... and the column multigrid's memory with the copy (dolfinx's assembly: no refill).
    "gmres_columns_blocked_dolfinx_assembly": ("gmres", {}, {
        "velocity_amg": "columns", "operator_assembly": "dolfinx",
        "velocity_matrix": "blocked"}),
    # The velocity block solved exactly (MUMPS): the iterations that are the Schur
    # complement approximation's alone.
    "gmres_exact_velocity": ("gmres", {"fieldsplit_u_pc_type": "lu",
                                       "fieldsplit_u_pc_factor_mat_solver_type": "mumps"}, {}),
}
DEFAULT_METHODS = list(VARIANTS)
VARIANTS |= LEVERS


def _factorizes(variant: str) -> bool:
    """Whether a variant factorizes a matrix (memory: skipped above --mumps-max-dofs)."""
    kind, options, _ = VARIANTS[variant]
    return kind in ("mumps", "factored") or options.get("fieldsplit_u_pc_type") == "lu"


def vector_bandwidth(comm, doubles: int, sweeps: int = 20, repeats: int = 5) -> dict:
    """Memory bandwidth of ``VecAXPY`` (24 bytes per entry) with every rank working at once
    on its own vectors: the ceiling of a bandwidth-bound solver's speed-up with ranks.
    Timed over windows of ``sweeps`` products (the slowest rank's), the best of
    ``repeats``: single products between barriers measured 64-111 GB/s on 2 ranks."""
    x = PETSc.Vec().createSeq(doubles, comm=PETSc.COMM_SELF)
    y = x.duplicate()
    x.set(1.0)
    y.set(2.0)
    y.axpy(0.5, x)  # first touch
    best = np.inf
    for _ in range(repeats):
        comm.Barrier()
        t0 = time.perf_counter()
        for _ in range(sweeps):
            y.axpy(0.5, x)
        best = min(best, comm.allreduce(time.perf_counter() - t0, op=MPI.MAX))
    x.destroy()
    y.destroy()
    total = comm.size * 24 * doubles * sweeps / best / 1e9
    return {"kernel": f"VecAXPY, all ranks at once, windows of {sweeps}, best of {repeats}",
            "doubles_per_rank": doubles, "gb_per_s_total": total,
            "gb_per_s_per_rank": total / comm.size}


def run_case(comm, V, Q, a, L, bcs, eta, variant: str, repeats: int, regions: Regions) -> dict:
    method, options, keywords = VARIANTS[variant]
    rss_before = comm.allreduce(resident_mb(), op=MPI.MAX)
    reset = reset_peak_resident()
    solver = StokesSolver(V, Q, a, L, bcs, eta, method=method, options=options,
                          prefix=f"bench_{variant}_", **keywords)
    z_flat = None
    if method == "factored":  # factorize on the moved mesh, solve on the benchmark's
        x = V.mesh.geometry.x
        Lx = comm.allreduce(x[:, 0].max(), op=MPI.MAX)
        Ly = comm.allreduce(x[:, 1].max(), op=MPI.MAX)
        z_flat = x[:, 2].copy()
        x[:, 2] *= 1 + MOVED_SURFACE * np.cos(np.pi * x[:, 0] / Lx) * np.cos(np.pi * x[:, 1] / Ly)
    with regions("setup_total"):
        solver.assemble_operator()
    u, p = fem.Function(V), fem.Function(Q)
    warm = None
    if z_flat is not None:
        timings = dict(solver.timings)
        solver.solve(u, p)  # on the moved mesh: the previous step's solution
        V.mesh.geometry.x[:, 2] = z_flat
        with regions("update_operator"):
            solver.update_operator()
        assert solver.factorizations == 1
        solver.ksp.setInitialGuessNonzero(True)
        with regions("warm_solve"):
            warm = solver.solve(u, p)
        warm = (warm, regions.times["warm_solve"], regions.times["update_operator"])
        solver.ksp.setInitialGuessNonzero(False)
        solver.timings = timings
    records, flops, units = [], [], []
    for _ in range(repeats):
        # The unit just before and just after each solve, the best of four windows of
        # five products: this machine's product time drifts by up to 50 % within an hour
        # and jumps by more for seconds, so a ratio of figures minutes apart does not hold.
        before_unit = min(solver.matvec_time(5) for _ in range(2))
        before = PETSc.Log.getFlops()
        with regions("solve"):
            records.append(solver.solve(u, p))
        flops.append(comm.allreduce(PETSc.Log.getFlops() - before, op=MPI.SUM))
        records[-1] = (records[-1], regions.times["solve"])
        units.append(min([before_unit] + [solver.matvec_time(5) for _ in range(2)]))
    record, solve_time = min(records, key=lambda r: r[1])
    # The Krylov solve alone (the slowest rank's): the region also assembles the
    # right-hand side and checks the true residual, the same work for every method.
    ksp_times = [comm.allreduce(r.solve_time, op=MPI.MAX) for r, _ in records]
    matvec = min(solver.matvec_time(10) for _ in range(3))
    before = PETSc.Log.getFlops()
    solver.matvec_time(1)  # a warm-up product and one timed
    product_flops = comm.allreduce(PETSc.Log.getFlops() - before, op=MPI.SUM) / 2
    peak = comm.allreduce(peak_resident_mb(), op=MPI.MAX)
    n_local = (V.dofmap.index_map.size_local * V.dofmap.index_map_bs
               + Q.dofmap.index_map.size_local)
    per_rank = comm.allgather(n_local)
    assemble = comm.allreduce(solver.timings["assemble"], op=MPI.MAX)
    setup = comm.allreduce(solver.timings["setup"], op=MPI.MAX)
    result = {
        "method": variant,
        "dofs": solver.dofs,
        "dofs_per_rank": per_rank,
        "converged": record.converged,
        "reason": record.reason_name,
        "iterations": record.iterations,
        "true_relative_residual": record.info["true_relative_residual"],
        "rtol": record.rtol,
        "time_assemble": assemble,
        "time_setup": setup,
        "time_solve": solve_time,
        "time_solve_all": [t for _, t in records],
        "time_total": assemble + setup + solve_time,
        "time_matvec": matvec,
        "solve_matvec_units": solve_time / matvec,
        "time_ksp_solve_all": ksp_times,
        "time_matvec_around_solve": units,
        # Each solve in the unit measured around it, the median over the repeats (the
        # range is in the two lists): of the region (RHS assembly, Krylov solve, residual
        # check) and of the Krylov solve alone.
        "solve_matvec_units_interleaved": float(np.median(
            [t / unit for (_, t), unit in zip(records, units, strict=True)])),
        "ksp_solve_matvec_units": float(np.median(
            [t / unit for t, unit in zip(ksp_times, units, strict=True)])),
        # PETSc's own flop count, which does not drift with the machine; hypre's and MUMPS's
        # work is not in it, so only where PETSc does all but a small coarsest solve.
        "solve_flop_products": (float(np.median(flops)) / product_flops
                                if solver.velocity_amg == "columns" and method == "gmres"
                                else None),
        "dofs_per_second_solve": solver.dofs / solve_time,
        "dofs_per_second_setup_and_solve": solver.dofs / (setup + solve_time),
        "peak_rss_mb_per_rank": peak,
        "rss_before_mb_per_rank": rss_before,
        "peak_reset": reset,
        "kb_per_dof_total": peak * comm.size * 1024 / solver.dofs,
        "kb_per_dof_solver": (peak - rss_before) * comm.size * 1024 / solver.dofs,
        "u_norm": float(u.vector.norm()),
        "p_norm": float(p.vector.norm()),
        "velocity_amg": solver.velocity_amg,
        "columns": solver._columns.stats if solver._columns is not None else None,
        "block_preconditioner": solver.block_preconditioner,
        "krylov": solver.ksp.getType(),
        "options": {k: str(v) for k, v in solver.options.items()},
    }
    if warm is not None:
        record_w, time_w, update = warm
        result |= {"moved_surface": MOVED_SURFACE, "warm_iterations": record_w.iterations,
                   "warm_true_relative_residual": record_w.info["true_relative_residual"],
                   "time_warm_solve": time_w, "warm_solve_matvec_units": time_w / matvec,
                   "time_update_operator": update}
    solver.destroy()
    del solver, u, p
    release_memory()
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[6, 10, 14],
                    help="numbers of layers nz (about 200 nz^3 DOFs with the defaults)")
    ap.add_argument("--methods", nargs="+", default=DEFAULT_METHODS, choices=list(VARIANTS),
                    help="variants (default: %(default)s; levers of #11: " + ", ".join(LEVERS)
                    + ")")
    add_output_option(ap, "JSON output (default benchmarks/results/stokes_solver_np{ranks}"
                      ".json)", type=pathlib.Path, default=None)
    ap.add_argument("--short", action="store_true", help="tiny sizes, one repeat (CI)")
    ap.add_argument("--note", default="", help="what else ran on the machine (recorded)")
    ap.add_argument("--repeats", type=int, default=2, help="timed solves per case (best kept)")
    ap.add_argument("--mumps-max-dofs", type=float, default=2.5e5)
    ap.add_argument("--Lx", type=float, default=8.0)
    ap.add_argument("--Ly", type=float, default=4.0)
    ap.add_argument("--h", type=float, default=1.0)
    ap.add_argument("--aspect", type=float, default=2.0, help="cell width / cell height")
    ap.add_argument("--dx-over-h", type=float, default=None,
                    help="instead of --aspect: cell width / layer depth, the same at every "
                         "size (aspect = this x nz): refinement in depth at a fixed "
                         "horizontal resolution")
    ap.add_argument("--mesh", choices=["chute", "box"], default="chute")
    ap.add_argument("--partition", choices=["graph", "columns"], default="graph",
                    help="the chute's cells over the ranks: dolfinx's graph partitioner, or "
                         "every column of cells on one rank (geometry.build_chute)")
    args = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    if args.short:
        args.sizes, args.repeats = [2, 3], 1
    out = args.output or ROOT / "benchmarks" / "results" / f"stokes_solver_np{comm.size}.json"

    # Warm-up (JIT, libraries, first touch): every method on a tiny mesh, not recorded.
    warm = chute_problem(comm, 2, args.Lx, args.Ly, args.h, args.aspect, args.mesh,
                         args.partition)
    for method in args.methods:
        run_case(comm, *warm[1:7], method, 1, Regions(comm))
    del warm

    bandwidth = vector_bandwidth(comm, 2 * 10**7)  # 320 MB per rank: past the caches
    log.info("VecAXPY bandwidth, %d rank(s) at once: %.1f GB/s in all", comm.size,
             bandwidth["gb_per_s_total"])
    # Methods outer, sizes inner, iterative before direct: a method's peak memory is
    # not inflated by what an earlier (bigger) factorization left in the heap.
    cases = []
    factored = {m for m in VARIANTS if _factorizes(m)}
    order = sorted(args.methods, key=lambda m: m in factored)
    for method in order:
        for nz in args.sizes:
            aspect = args.aspect if args.dx_over_h is None else args.dx_over_h * nz
            regions = Regions(comm)
            with regions("mesh"):
                msh, V, Q, a, L, bcs, eta, cells = chute_problem(
                    comm, nz, args.Lx, args.Ly, args.h, aspect, args.mesh, args.partition)
            with regions("forms"):
                a = [[fem.form(b) if b is not None else None for b in row] for row in a]
                L = [fem.form(b) for b in L]
            dofs = (V.dofmap.index_map.size_global * V.dofmap.index_map_bs
                    + Q.dofmap.index_map.size_global)
            base = {"nz": nz, "cells": list(cells), "aspect": aspect,
                    "dx_over_h": aspect / nz, "ranks": comm.size,
                    "time_mesh": regions.times["mesh"]}
            if method in factored and dofs > args.mumps_max_dofs:
                reason = (f"skipped: {dofs} DOFs > {args.mumps_max_dofs:.3g} "
                          "(MUMPS LU needed 5.7 GB at 2.2e5 DOFs; fill grows ~N^(4/3) in 3D)")
                cases.append(base | {"method": method, "dofs": dofs, "skipped": reason})
                log.info("nz=%d %s: %s", nz, method, reason)
            else:
                result = base | run_case(comm, V, Q, a, L, bcs, eta, method, args.repeats,
                                         regions)
                cases.append(result)
                log.info("nz=%d %-6s %8d DOFs: %3d its, assemble %.2f s, setup %.2f s, "
                         "solve %.2f s (%.0f mat-vecs), %.0f DOF/s, peak %.0f MB/rank",
                         nz, method, result["dofs"], result["iterations"],
                         result["time_assemble"], result["time_setup"], result["time_solve"],
                         result["solve_matvec_units"], result["dofs_per_second_solve"],
                         result["peak_rss_mb_per_rank"])
            del msh, V, Q, a, L, bcs, eta
            release_memory()

    if comm.rank == 0:
        doc = {
            "schema": SCHEMA,
            "benchmark": "stokes_solver",
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "host": platform.node(),
            "ranks": comm.size,
            "short": args.short,
            "mesh": args.mesh,
            "partition": args.partition,
            "domain": {"Lx": args.Lx, "Ly": args.Ly, "h": args.h, "aspect": args.aspect,
                       "dx_over_h": args.dx_over_h},
            "petsc": ".".join(map(str, PETSc.Sys.getVersion())),
            "bandwidth": bandwidth,
            "note": args.note,
            "cases": cases,
        }
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(doc, indent=1) + "\n")
        log.info("wrote %s", out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
