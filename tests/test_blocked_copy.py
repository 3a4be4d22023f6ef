"""The velocity block's BAIJ copy (``fullmodel/solvers/blocked_copy.py``,
``StokesSolver(velocity_matrix="blocked")``): its products are the AIJ matrix's after
every refill, on 1 and 2 ranks, with Dirichlet rows and columns of one component (blocks
with missing entries); a solve and the time loop with it are the ones without it."""

import numpy as np
import pytest
from dolfinx import fem
from dolfinx.fem import petsc as fem_petsc
from mpi4py import MPI
from petsc4py import PETSc

from benchmarks.stokes_solver import chute_problem
from common.records import ConfigError
from fullmodel.case import Case
from fullmodel.params import SOLVE_TO_RTOL
from fullmodel.simulation import Simulation
from fullmodel.solvers import StokesSolver
from fullmodel.solvers.blocked_copy import BlockedCopy


def _products_differ(A, B, seed):
    """Largest relative difference of ``B x`` from ``A x`` over three random vectors."""
    x, y, z = A.createVecRight(), A.createVecLeft(), A.createVecLeft()
    rng = np.random.default_rng(seed + x.getOwnershipRange()[0])
    worst = 0.0
    for _ in range(3):
        x.array[:] = rng.normal(size=x.getLocalSize())
        A.mult(x, y)
        B.mult(x, z)
        z.axpy(-1.0, y)
        worst = max(worst, z.norm() / y.norm())
    return worst


@pytest.mark.parallel
def test_the_copy_is_the_matrix_in_every_product_after_every_refill(comm):
    """dolfinx's velocity block (bottom rows Dirichlet in every component, side rows in
    one): the BAIJ copy's products are the AIJ matrix's to round-off, and again after the
    matrix's values change and the copy is refilled (not before); it stores whole 3 × 3
    blocks."""
    _, V, Q, a, L, bcs, eta, _ = chute_problem(comm, 3, 4.0, 2.0, 1.0, 2.0, "chute")
    A = fem_petsc.assemble_matrix(fem.form(a[0][0]), bcs=[b for b in bcs])
    A.assemble()
    copy = BlockedCopy(A)
    B = copy.matrix
    assert B.getType() == ("seqbaij" if comm.size == 1 else "mpibaij")
    assert B.getBlockSize() == 3 and B.getSizes() == A.getSizes()
    info = PETSc.Mat.InfoType.GLOBAL_SUM
    assert B.getInfo(info)["nz_used"] >= A.getInfo(info)["nz_used"]
    assert B.getInfo(info)["nz_used"] % 9 == 0
    assert _products_differ(A, B, 1) < 1e-14
    assert copy.difference() < 1e-14
    A.scale(-2.5)
    A.shift(0.75)  # the diagonal: entries of every block row
    assert _products_differ(A, B, 2) > 0.5  # the copy is a copy until refilled
    copy.refill()
    assert _products_differ(A, B, 3) < 1e-14
    assert copy.index_bytes == 4 * A.getInfo(PETSc.Mat.InfoType.LOCAL)["nz_used"]
    copy.destroy()
    A.destroy()


def test_a_copy_needs_an_aij_matrix_with_blocks():
    scalar = PETSc.Mat().createAIJ((6, 6), nnz=1, comm=MPI.COMM_SELF)
    for i in range(6):
        scalar.setValue(i, i, 1.0)
    scalar.assemble()
    with pytest.raises(ValueError, match="block size"):
        BlockedCopy(scalar)
    dense = PETSc.Mat().createDense((6, 6), bsize=3, comm=MPI.COMM_SELF)
    dense.setUp()
    dense.assemble()
    with pytest.raises(ValueError, match="AIJ"):
        BlockedCopy(dense)


def _solve(comm, velocity_amg, velocity_matrix, operator_assembly):
    _, V, Q, a, L, bcs, eta, _ = chute_problem(comm, 4, 4.0, 2.0, 1.0, 2.0, "chute")
    solver = StokesSolver(V, Q, a, L, bcs, eta, method="gmres", options={"ksp_rtol": 1e-10},
                          velocity_amg=velocity_amg, velocity_matrix=velocity_matrix,
                          operator_assembly=operator_assembly,
                          column_options={"pre_smoothing": "additive"},
                          prefix=f"blocked_{velocity_amg}_{velocity_matrix}_")
    u, p = fem.Function(V), fem.Function(Q)
    record = solver.solve(u, p)
    kinds = {"krylov": solver.krylov_operator.getNestSubMatrix(0, 0).getType()}
    if solver._columns is not None:
        finest = solver._columns.levels[0] if solver._columns.levels else \
            solver._columns._bottom
        kinds["finest_product"] = finest.product.getType()
        kinds["finest_setup"] = finest.A.getType()
    solver.destroy()
    return record, u, p, kinds


@pytest.mark.parallel
@pytest.mark.parametrize("velocity_amg", ["columns", "components"])
@pytest.mark.parametrize("operator_assembly", ["vectorized", "dolfinx"])
def test_a_solve_with_the_blocked_velocity_matrix_is_the_same_solve(comm, velocity_amg,
                                                                    operator_assembly):
    """GMRES with the copy in the operator's (and the column multigrid's finest level's)
    products: the same iterations within 1 and the same solution to 1e-8; the
    preconditioner is still set up on the AIJ matrix."""
    ref, u_ref, p_ref, kinds_ref = _solve(comm, velocity_amg, "aij", operator_assembly)
    rec, u, p, kinds = _solve(comm, velocity_amg, "blocked", operator_assembly)
    assert ref.converged and rec.converged
    assert abs(rec.iterations - ref.iterations) <= 1, (rec.iterations, ref.iterations)
    assert (u.vector - u_ref.vector).norm() < 1e-8 * u_ref.vector.norm()
    assert (p.vector - p_ref.vector).norm() < 1e-8 * p_ref.vector.norm()
    assert kinds["krylov"].endswith("baij") and kinds_ref["krylov"].endswith("aij") \
        and not kinds_ref["krylov"].endswith("baij")
    if velocity_amg == "columns":
        assert kinds["finest_product"].endswith("baij")
        assert not kinds["finest_setup"].endswith("baij")
        assert not kinds_ref["finest_product"].endswith("baij")


def _case(velocity_matrix, sides="walls"):
    return Case.from_dict({
        "mesh": {"Lx": 6.0, "Ly": 3.0, "nx": 12, "ny": 6, "nz": 3, "sides": sides},
        "inlet": {"J0": 2.0, "eps": 0.05, "seed": 3, "column_cells": 48},
        "initial": {"amplitude": 0.05, "mode_y": 2},
        "time": {"t_end": 0.6, "dt_initial": 0.2},
        "solver": SOLVE_TO_RTOL | {"stokes": "iterative", "stokes_velocity_amg": "columns",
                                   "reuse_preconditioner": True,
                                   "stokes_velocity_matrix": velocity_matrix}})


@pytest.mark.parallel
def test_the_time_loop_with_the_blocked_velocity_matrix_is_the_same_run(comm):
    """The iterative time loop (the operator refilled every step on a kept column
    multigrid): the same run to solver tolerance with the copy, which is refilled on
    every step (a stale copy would solve the first step's operator)."""
    runs = {}
    for kind in ("aij", "blocked"):
        sim = Simulation(_case(kind), comm=comm)
        sim.run()
        runs[kind] = sim
    a, b = runs["aij"], runs["blocked"]
    assert a.step_count == b.step_count >= 3
    assert np.max(np.abs(a.surface.h - b.surface.h)) < 1e-8 * a.h0
    assert np.max(np.abs(a.rho_by_key()[1] - b.rho_by_key()[1])) < 1e-8
    assert b.stokes.krylov_operator.getNestSubMatrix(0, 0).getType().endswith("baij")
    assert b.stokes.factorizations < b.step_count  # the preconditioner was kept
    for sim in runs.values():
        sim.close()


def test_the_blocked_velocity_matrix_is_refused_with_periodic_sides():
    with pytest.raises(ConfigError, match="stokes_velocity_matrix"):
        _case("blocked", sides="periodic")
    _, V, Q, a, L, bcs, eta, _ = chute_problem(MPI.COMM_SELF, 2, 4.0, 2.0, 1.0, 2.0, "chute")
    with pytest.raises(ValueError, match="velocity matrix"):
        StokesSolver(V, Q, a, L, bcs, eta, method="gmres", velocity_matrix="csr")
