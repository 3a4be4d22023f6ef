"""Newton's method (PETSc SNES) for the nonlinear scalar problems F(u; φ) = 0.

Used by the order-parameter equation, steady and per time step.  The linear
solves are direct (MUMPS): the scalar problems are small next to Stokes, and
their Jacobians (reaction with either sign) are indefinite near folds, where
AMG is not safe.  Every solve returns a :class:`SolveRecord` and raises
:class:`SolverError` when SNES did not converge.

With periodic sides (``periodic=`` a :class:`~fullmodel.solvers.periodic.PeriodicMap`)
SNES iterates on the reduced unknowns û: residual Pᵀ F(P û), Jacobian Pᵀ J P.

``jacobian="reuse"`` makes it a chord method across iterations and solves: the
Jacobian is assembled and factorized once and kept while Newton converges within
``reuse_iterations``; a slower or failed solve marks it stale, and a failed solve
is retried once with a fresh Jacobian before :class:`SolverError` is raised.  In
the time loop (Jacobian M/Δt + K + advection − R'(ρ)M, changing little from step
to step) this replaces three factorizations per step by one every few steps; the
tolerance is the same, so only the number of (cheap) iterations changes.
"""

from __future__ import annotations

import dataclasses
import time

import ufl
from dolfinx import fem
from petsc4py import PETSc

from .records import SolveRecord, SolverError, snes_reason_name

_DEFAULTS = {
    "snes_type": "newtonls",
    "snes_linesearch_type": "bt",
    "ksp_type": "preonly",
    "pc_type": "lu",
    "pc_factor_mat_solver_type": "mumps",
}

_counter = 0


class NewtonSolver:
    """Solve ``F(u; φ) = 0`` for the dolfinx Function ``u`` (its value is the initial guess)."""

    def __init__(self, F, u, bcs, *, rtol=1e-10, atol=1e-12, max_it=50, options=None,
                 prefix=None, periodic=None, jacobian="every", reuse_iterations=6):
        global _counter
        if jacobian not in ("every", "reuse"):
            raise ValueError(f"jacobian must be 'every' or 'reuse', got {jacobian!r}")
        self.jacobian_mode = jacobian
        self.reuse_iterations = int(reuse_iterations)
        self._jacobian_stale = True  # 'reuse': assemble at the next Jacobian request
        self.jacobians = 0  # Jacobian assemblies (factorizations) so far
        _counter += 1
        self.prefix = prefix or f"newton{_counter}_"
        V = u.function_space
        self.u, self.bcs = u, list(bcs)
        self._F = fem.form(F)
        self._J = fem.form(ufl.derivative(F, u, ufl.TrialFunction(V)))
        self._b = fem.petsc.create_vector(self._F)
        self._A = fem.petsc.create_matrix(self._J)
        self._x = u.vector.duplicate()
        self.periodic = periodic
        if periodic is None:
            residual, jacobian = self._b, self._A
            self._x_solve = self._x
        else:  # SNES works on the reduced unknowns; Pᵀ J P takes J's full sparsity now
            fem.petsc.assemble_matrix(self._A, self._J, bcs=self.bcs)
            self._A.assemble()
            residual, jacobian = periodic.create_vector(), periodic.reduce(self._A)
            self._x_solve = periodic.create_vector()
        self._b_solve, self._A_solve = residual, jacobian
        snes = PETSc.SNES().create(V.mesh.comm)
        snes.setOptionsPrefix(self.prefix)
        snes.setFunction(self._residual, residual)
        snes.setJacobian(self._jacobian, jacobian)
        # A chord iteration converges linearly: SNES's default step test (‖Δx‖ < 1e-8 ‖x‖)
        # would stop it at ~1e-10 errors before rtol is reached, so only rtol/atol decide.
        snes.setTolerances(rtol=rtol, atol=atol, max_it=max_it,
                           stol=0.0 if jacobian == "reuse" else 1e-8)
        opts = PETSc.Options()
        merged = _DEFAULTS | dict(options or {})
        for key, value in merged.items():
            opts[f"{self.prefix}{key}"] = value
        snes.setFromOptions()
        for key in merged:  # leave nothing behind in PETSc's global options database
            opts.delValue(f"{self.prefix}{key}")
        self.snes = snes

    def _residual(self, snes, x, b):
        if self.periodic is not None:
            self.periodic.expand(x, self.u)
            x, b_reduced, b = self.u.vector, b, self._b
        else:
            x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
            x.copy(self.u.vector)
            self.u.x.scatter_forward()
        with b.localForm() as b_local:
            b_local.set(0.0)
        fem.petsc.assemble_vector(b, self._F)
        fem.petsc.apply_lifting(b, [self._J], bcs=[self.bcs], x0=[x], scale=-1.0)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fem.petsc.set_bc(b, self.bcs, x, -1.0)
        if self.periodic is not None:
            self.periodic.fold(b, b_reduced)

    def _jacobian(self, snes, x, J, P):
        # 'reuse': an unchanged matrix is not refactorized (PCSetUp sees its state).
        # A chord iteration that converges slowly gets a fresh Jacobian mid-solve.
        slow = snes.getIterationNumber() >= self.reuse_iterations
        if self.jacobian_mode == "reuse" and not (self._jacobian_stale or slow):
            return
        self._jacobian_stale = False
        self.jacobians += 1
        # The Jacobian's form reads u: SNES has evaluated the residual (which sets u) at x.
        full = self._A
        full.zeroEntries()
        fem.petsc.assemble_matrix(full, self._J, bcs=self.bcs)
        full.assemble()
        if self.periodic is not None:
            self.periodic.reduce(full, result=J)

    def solve(self) -> SolveRecord:
        """Run Newton from the current value of ``u``; raise SolverError on failure."""
        t0 = time.perf_counter()
        jacobians = self.jacobians
        start = self.u.vector.copy()
        try:
            record = self._solve_once(t0)
        except SolverError:
            if self.jacobian_mode != "reuse" or self.jacobians > jacobians:
                raise
            # The kept Jacobian was too far off: once more from the start, fresh.
            start.copy(self.u.vector)
            self.u.x.scatter_forward()
            self._jacobian_stale = True
            record = self._solve_once(t0)
        finally:
            start.destroy()
        if record.iterations > self.reuse_iterations:
            self._jacobian_stale = True
        return dataclasses.replace(record, info=dict(record.info)
                                   | {"jacobians": self.jacobians - jacobians})

    def _solve_once(self, t0) -> SolveRecord:
        self.u.vector.copy(self._x)
        # Dirichlet values in the initial guess, so every update keeps them.
        fem.petsc.set_bc(self._x, self.bcs)
        if self.periodic is not None:
            self.periodic.restrict(self._x, self._x_solve)
        self.snes.solve(None, self._x_solve)
        if self.periodic is not None:
            self.periodic.expand(self._x_solve, self.u)
        else:
            self._x.copy(self.u.vector)
            self.u.x.scatter_forward()
        reason = int(self.snes.getConvergedReason())
        record = SolveRecord(
            solver="newton",
            converged=reason > 0,
            reason=reason,
            reason_name=snes_reason_name(reason),
            iterations=int(self.snes.getIterationNumber()),
            residual_norm=float(self.snes.getFunctionNorm()),
            rtol=float(self.snes.getTolerances()[0]),
            setup_time=0.0,
            solve_time=time.perf_counter() - t0,
            dofs=int(self.u.function_space.dofmap.index_map.size_global
                     * self.u.function_space.dofmap.index_map_bs),
            info={"linear_iterations": int(self.snes.getLinearSolveIterations())},
        )
        if not record.converged:
            raise SolverError(record)
        return record

    def destroy(self):
        for obj in {id(o): o for o in (self.snes, self._A, self._b, self._x, self._A_solve,
                                       self._b_solve, self._x_solve)}.values():
            obj.destroy()
