"""The vectorized refill of the monolithic Stokes operator (``fullmodel.solvers.stokes_refill``)
against dolfinx's assembly of the model's forms, on a chute mesh whose columns are
stretched unevenly (a moved surface), with the Dirichlet conditions of the model: the
bottom, the side walls' normal velocity, and (through the time loop) the inlet."""

from __future__ import annotations

import numpy as np
import pytest
import ufl
from dolfinx import fem, mesh
from dolfinx.fem import petsc as fem_petsc
from mpi4py import MPI
from petsc4py import PETSc

from fullmodel.solvers import StokesSolver
from fullmodel.solvers.stokes_refill import OperatorRefill, RefillNotApplicable
from fullmodel.stokes import stokes_block_forms, stokes_operator, taylor_hood_spaces


def _stretched_box(comm, amplitude=0.3):
    msh = mesh.create_box(comm, [np.zeros(3), np.array([12.0, 6.0, 1.5])], [12, 6, 3],
                          mesh.CellType.tetrahedron)
    x = msh.geometry.x
    x[:, 2] *= 1 + amplitude * np.sin(x[:, 0] / 2.1) * np.cos(x[:, 1] / 1.3)
    return msh


def _bcs(V):
    msh = V.mesh
    bottom = mesh.locate_entities_boundary(msh, 2, lambda x: np.isclose(x[2], 0.0))
    sides = mesh.locate_entities_boundary(msh, 2, lambda x: np.isclose(x[1], 0.0)
                                          | np.isclose(x[1], 6.0))
    zero = np.zeros(3, dtype=PETSc.ScalarType)
    return [fem.dirichletbc(zero, fem.locate_dofs_topological(V, 2, bottom), V),
            fem.dirichletbc(PETSc.ScalarType(0),
                            fem.locate_dofs_topological(V.sub(1), 2, sides), V.sub(1))]


def _dolfinx_matrix(a, bcs, layout="block"):
    assemble = {"block": fem_petsc.assemble_matrix_block,
                "nest": fem_petsc.assemble_matrix_nest}[layout]
    A = assemble(a, bcs=bcs)
    A.assemble()
    return A


@pytest.mark.parallel
@pytest.mark.parametrize("layout", ["block", "nest"])
def test_the_refill_is_dolfinx_assembly_to_round_off_and_follows_the_mesh(layout):
    """Both layouts: the monolithic operator, and the Krylov methods' nest of three blocks
    in V's and Q's own numberings (which overlap: a pressure index is no velocity's), the
    Dirichlet rows and columns of A and the matching rows of Bᵀ and columns of B dropped."""
    msh = _stretched_box(MPI.COMM_WORLD)
    V, Q = taylor_hood_spaces(msh)
    eta = fem.Constant(msh, PETSc.ScalarType(1.7))
    a = [[fem.form(f) if f is not None else None for f in row]
         for row in stokes_operator(V, Q, eta)]
    bcs = _bcs(V)
    refill = OperatorRefill(V, Q, eta, bcs, _dolfinx_matrix(a, bcs, layout), layout=layout)
    refill.refill()
    assert refill.difference(_dolfinx_matrix(a, bcs, layout)) < 1e-13
    if layout == "nest":  # as dolfinx's: the component AMG splits by it
        assert refill.matrix.getNestSubMatrix(0, 0).getBlockSize() == 3
    # the mesh moves (columns stretched again) and η changes: the refill follows both
    x = msh.geometry.x
    x[:, 2] *= 1 + 0.2 * np.cos(x[:, 0] / 1.7)
    eta.value = 0.6
    refill.refill()
    reference = _dolfinx_matrix(a, bcs, layout)
    assert refill.difference(reference) < 1e-13
    # and a product with it is the same to round-off
    xv, y0, y1 = reference.createVecRight(), reference.createVecLeft(), reference.createVecLeft()
    xv.setRandom()
    reference.mult(xv, y0)
    refill.matrix.mult(xv, y1)
    y1.axpy(-1.0, y0)
    assert y1.norm() < 1e-13 * y0.norm()


def test_the_solver_keeps_dolfinx_assembly_for_other_forms():
    """A form that is not the model's operator (a different pressure term) fails the
    check: the solver falls back to dolfinx's assembly and still solves its own system."""
    msh = _stretched_box(MPI.COMM_WORLD, amplitude=0.0)
    V, Q = taylor_hood_spaces(msh)
    eta = fem.Constant(msh, PETSc.ScalarType(1.0))
    a, L = stokes_block_forms(V, Q, eta)
    p, w = ufl.TrialFunction(Q), ufl.TestFunction(V)
    a[0][1] = -2.0 * p * ufl.div(w) * ufl.dx  # not the model's
    solver = StokesSolver(V, Q, a, L, _bcs(V), eta, method="mumps")
    solver.assemble_operator()
    assert solver.operator_assembly == "dolfinx"
    assert solver.refill_difference > 1e-3
    # the model's forms pass the check
    a, L = stokes_block_forms(V, Q, eta)
    model = StokesSolver(V, Q, a, L, _bcs(V), eta, method="mumps")
    model.assemble_operator()
    assert model.operator_assembly == "vectorized" and model.refill_difference < 1e-13


def test_the_refill_refuses_other_elements():
    msh = _stretched_box(MPI.COMM_WORLD, amplitude=0.0)
    V = fem.FunctionSpace(msh, ufl.VectorElement("Lagrange", msh.ufl_cell(), 1))
    Q = fem.FunctionSpace(msh, ("Lagrange", 1))
    with pytest.raises(RefillNotApplicable):
        OperatorRefill(V, Q, 1.0, [], None)
    V, Q = taylor_hood_spaces(msh)  # the right elements, a viscosity that varies
    x = ufl.SpatialCoordinate(msh)
    with pytest.raises(RefillNotApplicable, match="constant scalar viscosity"):
        OperatorRefill(V, Q, 1 + x[2], [], None)


def _solve_before_and_after_a_move(method, rtol, **solver_kwargs):
    """For each assembly: solve, move the mesh (the preconditioner is kept), solve again;
    the velocities and the second solves' iterations."""
    msh = _stretched_box(MPI.COMM_WORLD)
    V, Q = taylor_hood_spaces(msh)
    eta = fem.Constant(msh, PETSc.ScalarType(1.0))
    x = ufl.SpatialCoordinate(msh)
    force = ufl.as_vector([ufl.sin(x[0]) * x[2], 0.3 * ufl.cos(x[1]), 0.1 * x[0]])
    results, iterations = [], []
    for assembly in ("vectorized", "dolfinx"):
        a, L = stokes_block_forms(V, Q, eta, lambda w: ufl.inner(force, w) * ufl.dx)
        solver = StokesSolver(V, Q, a, L, _bcs(V), eta, method=method,
                              options={"ksp_rtol": rtol}, operator_assembly=assembly,
                              prefix=f"move_{method}_{assembly}_", **solver_kwargs)
        u, p = fem.Function(V), fem.Function(Q)
        z0 = msh.geometry.x[:, 2].copy()
        solver.update_operator()
        solver.solve(u, p)
        msh.geometry.x[:, 2] *= 1.05  # the mesh moves; the preconditioner is kept
        solver.update_operator()
        record = solver.solve(u, p)
        assert record.converged and solver.factorizations == 1
        assert solver.operator_assembly == assembly
        results.append(u.x.array.copy())
        iterations.append(record.iterations)
        solver.destroy()
        msh.geometry.x[:, 2] = z0  # the same start for the other assembly
    return results, iterations


def test_vectorized_and_dolfinx_assembly_give_the_same_solution():
    """The factored solver (kept factorization, refilled operator) on a moved mesh: the
    two assemblies solve to the same velocity at solver tolerance."""
    results, _ = _solve_before_and_after_a_move("factored", 1e-12, warm_start=True)
    scale = np.max(np.abs(results[1]))
    assert np.max(np.abs(results[0] - results[1])) < 1e-9 * scale


@pytest.mark.parallel
def test_the_iterative_solver_with_the_refilled_nest_and_a_kept_amg():
    """GMRES with the block AMG, its preconditioner kept across a mesh move: the refilled
    nest gives the iterations and the solution of dolfinx's in-place assembly."""
    results, iterations = _solve_before_and_after_a_move("gmres", 1e-11,
                                                         reuse_preconditioner=True)
    assert iterations[0] == iterations[1]
    scale = np.max(np.abs(results[1]))
    assert np.max(np.abs(results[0] - results[1])) < 1e-8 * scale
