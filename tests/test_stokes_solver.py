r"""Tests of the Stokes linear-solver layer (``fullmodel.solvers``).

The problem: find :math:`(v, p)`, :math:`v = 0` on the bottom :math:`z = 0`,
natural (traction) conditions elsewhere, with
:math:`-\nabla\cdot\sigma = f`, :math:`\nabla\cdot v = 0`,
:math:`\sigma = -pI + 2\eta D(v)`, so

.. math:: \int 2\eta D(v):D(w) - p\nabla\cdot w - q\nabla\cdot v\,dx
          = \int f\cdot w\,dx + \int_{\Gamma_N} (\sigma n)\cdot w\,ds .

Manufactured solutions are written once in UFL (``f`` and the traction
``σ n`` follow from them symbolically).
"""

from __future__ import annotations

import dolfinx.fem.petsc  # noqa: F401  (fem.petsc)
import numpy as np
import pytest
import ufl
from dolfinx import fem, mesh
from mpi4py import MPI
from petsc4py import PETSc

from fullmodel.solvers import (
    SolveRecord,
    SolverError,
    StokesSolver,
    default_options,
)
from fullmodel.stokes import stokes_block_forms  # the model's own viscous and pressure terms

BOTTOM, SIDES = 1, 2


def _box(comm, lengths, cells):
    return mesh.create_box(
        comm, [np.zeros(3), np.array(lengths, dtype=float)], list(cells), mesh.CellType.tetrahedron
    )


def _spaces(msh):
    V = fem.FunctionSpace(msh, ufl.VectorElement("Lagrange", msh.ufl_cell(), 2))
    Q = fem.FunctionSpace(msh, ufl.FiniteElement("Lagrange", msh.ufl_cell(), 1))
    return V, Q


def _bcs(V, Ly=None):
    """v = 0 on z = 0; with ``Ly``, also v_y = 0 on the side walls y = 0 and y = Ly."""
    msh = V.mesh
    fdim = msh.topology.dim - 1
    bottom = mesh.locate_entities_boundary(msh, fdim, lambda x: np.isclose(x[2], 0.0))
    zero = np.zeros(3, dtype=PETSc.ScalarType)
    bcs = [fem.dirichletbc(zero, fem.locate_dofs_topological(V, fdim, bottom), V)]
    if Ly is not None:
        sides = mesh.locate_entities_boundary(
            msh, fdim, lambda x: np.isclose(x[1], 0.0) | np.isclose(x[1], Ly)
        )
        dofs = fem.locate_dofs_topological(V.sub(1), fdim, sides)
        bcs.append(fem.dirichletbc(PETSc.ScalarType(0), dofs, V.sub(1)))
    return bcs


def _manufactured_problem(V, Q, eta, v_exact, p_exact):
    """Block forms whose solution is (v_exact, p_exact) (UFL expressions of x)."""
    msh = V.mesh
    σ = -p_exact * ufl.Identity(3) + 2 * eta * ufl.sym(ufl.grad(v_exact))
    f = -ufl.div(σ)
    n = ufl.FacetNormal(msh)
    # Traction on every facet; on the Dirichlet parts the test function vanishes.
    return stokes_block_forms(
        V, Q, eta, lambda w: ufl.inner(f, w) * ufl.dx + ufl.inner(σ * n, w) * ufl.ds
    )


def _l2_error(uh, u_exact, degree_raise=3):
    """‖uh − u_exact‖_L2, both interpolated into a space of degree + degree_raise."""
    msh = uh.function_space.mesh
    element = uh.function_space.ufl_element()
    shape = uh.ufl_shape
    family, degree = element.family(), element.degree()
    if shape:
        W = fem.FunctionSpace(msh, ufl.VectorElement(family, msh.ufl_cell(), degree + degree_raise))
    else:
        W = fem.FunctionSpace(msh, ufl.FiniteElement(family, msh.ufl_cell(), degree + degree_raise))
    u_W = fem.Function(W)
    u_W.interpolate(fem.Expression(u_exact, W.element.interpolation_points()))
    uh_W = fem.Function(W)
    uh_W.interpolate(uh)
    e = uh_W - u_W
    local = fem.assemble_scalar(fem.form(ufl.inner(e, e) * ufl.dx))
    ref = fem.assemble_scalar(fem.form(ufl.inner(u_W, u_W) * ufl.dx))
    err, nrm = msh.comm.allreduce(np.array([local, ref]), op=MPI.SUM)
    return float(np.sqrt(err)), float(np.sqrt(nrm))


def _quadratic_solution(msh):
    """A quadratic, divergence-free velocity vanishing on z = 0, and a linear pressure."""
    x, y, z = ufl.SpatialCoordinate(msh)
    v = ufl.as_vector(
        (z * (z + 0.5 * x + 0.3 * y), z * (0.4 * z - 0.2 * x + 0.6 * y), -(0.5 + 0.6) * z**2 / 2)
    )
    p = 1.0 + 0.3 * x - 0.2 * y + 0.5 * z
    return v, p


def _smooth_solution(msh, Ly):
    """v = curl ψ (divergence free), v = 0 on z = 0 and v_y = 0 on y = 0, Ly."""
    x, y, z = ufl.SpatialCoordinate(msh)
    s = ufl.sin(np.pi * y / Ly)
    ψ1 = z**2 * s * ufl.cos(x)  # ψ = (ψ1, 0, ψ3)
    ψ3 = z**2 * s * ufl.sin(0.8 * x + 0.5)
    v = ufl.as_vector((ψ3.dx(1), ψ1.dx(2) - ψ3.dx(0), -ψ1.dx(1)))
    p = 10 * ufl.cos(2.1 * x) * ufl.sin(1.7 * y + 0.2) * (1 + z)
    return v, p


def _solve_quadratic(comm, method, cells=(4, 2, 2), lengths=(2.0, 1.0, 0.5), rtol=1e-12):
    msh = _box(comm, lengths, cells)
    V, Q = _spaces(msh)
    eta = fem.Constant(msh, PETSc.ScalarType(1.0))
    v_ex, p_ex = _quadratic_solution(msh)
    a, L = _manufactured_problem(V, Q, eta, v_ex, p_ex)
    options = {} if method == "mumps" else {"ksp_rtol": rtol}
    solver = StokesSolver(
        V, Q, a, L, _bcs(V), eta, method=method, options=options, prefix=f"t_{method}_"
    )
    u, p = fem.Function(V), fem.Function(Q)
    record = solver.solve(u, p)
    return msh, solver, eta, (v_ex, p_ex), (u, p), record


@pytest.mark.parallel
@pytest.mark.parametrize("method", ["gmres", "minres", "mumps"])
def test_quadratic_solution_reproduced(comm, method):
    """The discrete spaces hold a quadratic velocity and a linear pressure: exact up to rtol."""
    msh, solver, eta, (v_ex, p_ex), (u, p), record = _solve_quadratic(comm, method)
    assert isinstance(record, SolveRecord) and record.converged
    assert record.dofs == solver.dofs > 0
    err_u, nrm_u = _l2_error(u, v_ex)
    err_p, nrm_p = _l2_error(p, p_ex)
    assert err_u / nrm_u < 1e-8, (err_u, nrm_u)
    assert err_p / nrm_p < 1e-8, (err_p, nrm_p)
    # The true residual meets the tolerance (iterative) or round-off (direct).
    limit = 1e-11 if method == "gmres" else 1e-9
    assert record.info["true_relative_residual"] < limit


@pytest.mark.parallel
def test_reassemble_after_mesh_motion_and_new_viscosity(comm):
    """assemble_operator() after a vertical stretch of the mesh and a new η: still exact."""
    msh, solver, eta, (v_ex, p_ex), (u, p), _ = _solve_quadratic(comm, "gmres")
    msh.geometry.x[:, 2] *= 1.7  # z = 0 stays put, so the bottom condition holds
    eta.value = 3.5
    solver.assemble_operator()
    record = solver.solve(u, p)
    assert record.setup_time > 0
    err_u, nrm_u = _l2_error(u, v_ex)
    err_p, nrm_p = _l2_error(p, p_ex)
    assert err_u / nrm_u < 1e-8 and err_p / nrm_p < 1e-8, (err_u / nrm_u, err_p / nrm_p)
    # A second solve reuses the preconditioner: no set-up charged.
    assert solver.solve(u, p).setup_time == 0.0


@pytest.mark.parallel
@pytest.mark.parametrize("cap", [1, None])
def test_a_stale_factorization_that_gives_up_is_rebuilt_and_the_solve_made_again(
        comm, cap, monkeypatch):
    """'factored' keeps its factors when the mesh moves; a solve on them that stops at the
    stale cap is made again on factors of the current operator: the exact solution, one
    rebuild counted as "stale", the iterations of both attempts in the record.  Under the
    default cap the same solve converges on the old factors, with no rebuild."""
    import fullmodel.solvers.stokes_solver as module

    if cap is not None:
        monkeypatch.setattr(module, "STALE_MAX_ITERATIONS", cap)
    msh, solver, eta, (v_ex, p_ex), (u, p), first = _solve_quadratic(comm, "factored")
    assert first.converged and solver.factorizations == 1
    msh.geometry.x[:, 2] *= 1.7  # z = 0 stays put
    solver.update_operator()  # refilled in place, the factors of the unstretched mesh kept
    assert solver.factorizations == 1
    record = solver.solve(u, p)
    err_u, nrm_u = _l2_error(u, v_ex)
    err_p, nrm_p = _l2_error(p, p_ex)
    assert err_u / nrm_u < 1e-8 and err_p / nrm_p < 1e-8, (err_u / nrm_u, err_p / nrm_p)
    if cap is None:
        assert solver.rebuild_reasons["stale"] == 0 and solver.factorizations == 1
        assert record.iterations > 1 and "stale_attempt" not in record.info
    else:
        assert solver.rebuild_reasons["stale"] == 1 and solver.factorizations == 2
        assert "DIVERGED_MAX_IT" in record.info["stale_attempt"]
        assert record.iterations >= cap + 1 and record.setup_time > 0


@pytest.mark.parallel
def test_a_warm_solve_stops_at_step_rtol_of_the_flows_change(comm):
    """With step_rtol, a warm solve stops once its residual is step_rtol times its initial
    residual (the change of the flow since the last solve), never below rtol: the first
    solve (no previous solution) is made to rtol, the next one after a mesh motion stops
    early with an error that is a fraction ~step_rtol of the change; step_rtol = 0 solves
    that one to rtol."""
    step_rtol, rtol = 1e-3, 1e-12
    results = {}
    for s in (step_rtol, 0.0):
        msh = _box(comm, (2.0, 1.0, 0.5), (4, 2, 2))
        V, Q = _spaces(msh)
        eta = fem.Constant(msh, PETSc.ScalarType(1.0))
        v_ex, p_ex = _quadratic_solution(msh)
        a, L = _manufactured_problem(V, Q, eta, v_ex, p_ex)
        solver = StokesSolver(V, Q, a, L, _bcs(V), eta, method="factored",
                              options={"ksp_rtol": rtol}, prefix=f"t_step_{s:g}_",
                              warm_start=True, step_rtol=s)
        u, p = fem.Function(V), fem.Function(Q)
        first = solver.solve(u, p)
        assert first.rtol == pytest.approx(rtol)  # no previous solution: rtol
        assert _l2_error(u, v_ex)[0] / _l2_error(u, v_ex)[1] < 1e-9
        msh.geometry.x[:, 2] *= 1.1  # the exact solution's nodal values change by ~10 %
        solver.update_operator()
        record = solver.solve(u, p)
        err, nrm = _l2_error(u, v_ex)
        results[s] = (record, err / nrm)
        solver.destroy()
    loose, strict = results[step_rtol][0], results[0.0][0]
    assert loose.converged and strict.converged
    assert loose.rtol > 100 * rtol and strict.rtol == pytest.approx(rtol)
    assert loose.info["true_relative_residual"] <= loose.rtol
    assert loose.iterations < strict.iterations
    assert results[0.0][1] < 1e-9
    # measured: 3 iterations against 10, an error of 2.8e-5 against 3.5e-13
    assert 1e-9 < results[step_rtol][1] < step_rtol


def _owned(f: fem.Function) -> np.ndarray:
    return f.x.array[: f.function_space.dofmap.index_map.size_local
                     * f.function_space.dofmap.index_map_bs].copy()


def _warm_solve_after_a_motion(comm, method, name, step_rtol, rtol, **solver_kwargs):
    """The quadratic solution solved once, then the mesh stretched in z: the solver (warm,
    with step_rtol and ``solver_kwargs``), u and p, the exact velocity, the last solution's
    owned values and the exact change since (the quadratic solution is exact in P2-P1)."""
    msh = _box(comm, (2.0, 1.0, 0.5), (4, 2, 2))
    V, Q = _spaces(msh)
    eta = fem.Constant(msh, PETSc.ScalarType(1.0))
    v_ex, p_ex = _quadratic_solution(msh)
    a, L = _manufactured_problem(V, Q, eta, v_ex, p_ex)
    solver = StokesSolver(V, Q, a, L, _bcs(V), eta, method=method,
                          options={"ksp_rtol": rtol}, prefix=f"t_{name}_{method}_",
                          warm_start=True, step_rtol=step_rtol, **solver_kwargs)
    u, p = fem.Function(V), fem.Function(Q)
    solver.solve(u, p)
    last = (_owned(u), _owned(p))
    msh.geometry.x[:, 2] *= 1.1  # the exact solution's nodal values change by ~10 %
    solver.update_operator()
    exact_u, exact_p = fem.Function(V), fem.Function(Q)
    exact_u.interpolate(fem.Expression(v_ex, V.element.interpolation_points()))
    exact_p.interpolate(fem.Expression(p_ex, Q.element.interpolation_points()))
    change = (_owned(exact_u) - last[0], _owned(exact_p) - last[1])
    return solver, u, p, v_ex, last, change


@pytest.mark.parallel
@pytest.mark.parametrize("method", ["gmres", "factored"])  # the nest and the monolithic layout
def test_an_increment_moves_the_warm_start_but_not_the_tolerance(comm, method):
    """``solve(increment=...)`` adds a predicted change to the warm start after the step
    tolerance is set from the last solution: the exact change (the quadratic solution is
    exact in P2-P1) leaves nothing to iterate, a wrong one costs iterations, and all three
    solves keep the tolerance of the change since the last solution and meet it."""
    step_rtol, rtol = 1e-3, 1e-12
    solver, u, p, v_ex, last, change = _warm_solve_after_a_motion(
        comm, method, "increment", step_rtol, rtol)
    records = {}
    for name, increment in [("none", None), ("exact", change),
                            ("wrong", (-change[0], -change[1]))]:
        u.x.array[: last[0].size], p.x.array[: last[1].size] = last  # from the last solution
        u.x.scatter_forward()
        p.x.scatter_forward()
        records[name] = solver.solve(u, p, increment=increment)
        err, nrm = _l2_error(u, v_ex)
        assert records[name].converged and err / nrm < step_rtol
    none, exact, wrong = records["none"], records["exact"], records["wrong"]
    assert none.rtol > 100 * rtol  # the step tolerance applies
    assert exact.rtol == pytest.approx(none.rtol) and wrong.rtol == pytest.approx(none.rtol)
    assert exact.iterations <= 1 < none.iterations <= wrong.iterations
    with pytest.raises(ValueError, match="increment of shapes"):
        solver.solve(u, p, increment=(change[0][:-1], change[1]))
    solver.destroy()


@pytest.mark.parallel
@pytest.mark.parametrize("method", ["gmres", "factored"])  # the nest and the monolithic layout
def test_directions_project_the_warm_start_on_their_best_combination(comm, method):
    """``solve(directions=...)`` adds the combination of the directions that minimizes
    the true residual: with the exact change hidden among random directions (scaled, and
    given twice: the parallel copy is dropped) the guess is the solution (nothing left
    to iterate), random directions alone never make the residual larger than the last
    solution's, and the step tolerance stays that of the change since the last
    solution."""
    step_rtol, rtol = 1e-3, 1e-12
    solver, u, p, v_ex, last, change = _warm_solve_after_a_motion(
        comm, method, "directions", step_rtol, rtol)
    rng = np.random.default_rng(comm.rank)
    noise = [(rng.standard_normal(change[0].size), rng.standard_normal(change[1].size))
             for _ in range(2)]
    records, reductions = {}, {}
    for name, directions in [("none", None),
                             ("hidden", [noise[0], (0.37 * change[0], 0.37 * change[1]),
                                         (-2 * change[0], -2 * change[1]), noise[1]]),
                             ("random", noise)]:
        u.x.array[: last[0].size], p.x.array[: last[1].size] = last  # from the last solution
        u.x.scatter_forward()
        p.x.scatter_forward()
        records[name] = solver.solve(u, p, directions=directions)
        reductions[name] = records[name].info["guess_residual_reduction"]
        err, nrm = _l2_error(u, v_ex)
        assert records[name].converged and err / nrm < step_rtol
    none, hidden, random = records["none"], records["hidden"], records["random"]
    assert none.rtol > 100 * rtol  # the step tolerance applies
    assert hidden.rtol == pytest.approx(none.rtol) and random.rtol == pytest.approx(none.rtol)
    assert reductions["none"] is None
    assert reductions["hidden"] < 1e-8  # measured 1e-14-1e-13
    assert hidden.iterations == 0 < none.iterations <= random.iterations
    assert reductions["random"] <= 1.0
    # An increment and directions together (the inlet forcing's exact change and the
    # history's): the projection starts from the guess with the increment, here half the
    # change, and finds the other half along the direction.
    u.x.array[: last[0].size], p.x.array[: last[1].size] = last
    u.x.scatter_forward()
    p.x.scatter_forward()
    both = solver.solve(u, p, increment=(0.5 * change[0], 0.5 * change[1]),
                        directions=[change, noise[0]])
    assert both.info["guess_residual_reduction"] < 1e-8 and both.iterations == 0
    assert both.rtol == pytest.approx(none.rtol)
    solver.destroy()


@pytest.mark.parallel
@pytest.mark.parametrize("method", ["gmres", "factored"])  # the nest and the monolithic layout
def test_a_detached_solve_leaves_the_next_warm_solve_as_it_was(comm, method):
    """``solve_detached`` (the inlet modes' flows, fullmodel.inlet_response) solves from
    the values it is given to rtol, and the next warm solve does not see it: the same
    step tolerance, iterations and solution as without it, and its set-up time still
    reported."""
    step_rtol, rtol = 1e-3, 1e-12
    results = []
    for detached in (False, True):
        solver, u, p, v_ex, last, change = _warm_solve_after_a_motion(
            comm, method, f"detached{int(detached)}", step_rtol, rtol)
        if detached:
            u2, p2 = fem.Function(u.function_space), fem.Function(p.function_space)
            record = solver.solve_detached(u2, p2)  # from zero, on the moved mesh
            err, nrm = _l2_error(u2, v_ex)
            assert record.converged and record.rtol == pytest.approx(rtol)
            assert record.iterations > 0 and err / nrm < 1e-8
        record = solver.solve(u, p)
        results.append((record, _owned(u), _owned(p)))
        solver.destroy()
    (a, ua, pa), (b, ub, pb) = results
    assert a.rtol > 100 * rtol and b.rtol == pytest.approx(a.rtol, rel=1e-12)
    assert b.iterations == a.iterations and (b.setup_time > 0) == (a.setup_time > 0)
    for x, y in ((ua, ub), (pa, pb)):
        np.testing.assert_allclose(y, x, rtol=0, atol=1e-10 * np.max(np.abs(x)))


@pytest.mark.parallel
@pytest.mark.parametrize("method", ["gmres", "factored"])  # the nest and the monolithic layout
def test_flexible_gmres_builds_its_solution_without_the_preconditioner(comm, method):
    """Flexible GMRES (the default Krylov method) and right-preconditioned GMRES minimize
    the same residual over the same space: the same iterations and the same solution to
    round-off, from zero and warm after a mesh motion; GMRES applies the preconditioner
    once more per solve, to build its solution from the Krylov basis, and flexible GMRES
    does not (PETSc's PCApply events, which count the outer applications alone: the
    splits' own nest inside them)."""
    PETSc.Log.begin()
    event = PETSc.Log.Event("PCApply")
    step_rtol, rtol = 1e-3, 1e-12
    results = {}
    for krylov in ("fgmres", "gmres"):
        solver, u, p, v_ex, last, _ = _warm_solve_after_a_motion(
            comm, method, f"krylov_{krylov}", step_rtol, rtol, krylov=krylov)
        assert solver.ksp.getType() == krylov
        runs = []
        for warm in (False, True):  # from zero; from the last solution (a time step)
            if warm:
                u.x.array[: last[0].size], p.x.array[: last[1].size] = last
            else:
                u.x.array[:] = p.x.array[:] = 0.0
                solver._solution = None  # no last solution to stop relative to: to rtol
            u.x.scatter_forward()
            p.x.scatter_forward()
            before = event.getPerfInfo()["count"]
            record = solver.solve(u, p)
            runs.append((record.iterations, event.getPerfInfo()["count"] - before,
                         _owned(u), _owned(p), record))
            assert record.converged
        results[krylov] = runs
        solver.destroy()
    for (its_f, apply_f, u_f, p_f, rec_f), (its_g, apply_g, u_g, p_g, rec_g) in zip(
            results["fgmres"], results["gmres"], strict=True):
        # measured: 43 and 10 iterations ("gmres"), 11 and 3 ("factored", stale factors)
        assert its_f == its_g >= 1
        assert rec_f.rtol == pytest.approx(rec_g.rtol)
        assert apply_f == its_f and apply_g == its_g + 1
        for flexible, plain in ((u_f, u_g), (p_f, p_g)):
            scale = comm.allreduce(float(np.max(np.abs(plain))), op=MPI.MAX)
            gap = comm.allreduce(float(np.max(np.abs(flexible - plain))), op=MPI.MAX)
            assert gap <= 10 * max(rec_g.rtol, 1e-12) * scale, (gap, scale)
    with pytest.raises(ValueError, match="unknown Krylov method"):
        default_options("gmres", krylov="cg")


@pytest.mark.parametrize("method", ["gmres", "mumps"])
def test_reassembling_the_operator_does_not_grow_memory(comm, method):
    """petsc4py 3.18 queues dropped objects for a collective clean-up instead of freeing
    them; before the solver ran it, each gmres assemble_operator() kept 7 MB more."""
    _, solver, *_ = _solve_quadratic(comm, method, cells=(8, 4, 4))

    def resident_mb():
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * 4096 / 2**20

    for _ in range(3):  # warm-up: allocator pools, MUMPS work arrays
        solver.assemble_operator()
    before = resident_mb()
    for _ in range(10):
        solver.assemble_operator()
    per_call = (resident_mb() - before) / 10
    assert per_call < 0.5, f"{per_call:.2f} MB kept per assemble_operator()"


@pytest.mark.slow
def test_manufactured_convergence_rates(comm):
    """Smooth solution, side-wall condition v_y = 0: L2 rates ≈ 3 (velocity) and 2 (pressure)."""
    lengths = (2.0, 1.0, 0.5)
    errors_u, errors_p, hs = [], [], []
    for k in (2, 3, 4):
        cells = (4 * k, 2 * k, 1 * k)
        msh = _box(comm, lengths, cells)
        V, Q = _spaces(msh)
        eta = fem.Constant(msh, PETSc.ScalarType(0.7))
        v_ex, p_ex = _smooth_solution(msh, lengths[1])
        a, L = _manufactured_problem(V, Q, eta, v_ex, p_ex)
        solver = StokesSolver(V, Q, a, L, _bcs(V, Ly=lengths[1]), eta, options={"ksp_rtol": 1e-11})
        u, p = fem.Function(V), fem.Function(Q)
        solver.solve(u, p)
        errors_u.append(_l2_error(u, v_ex)[0])
        errors_p.append(_l2_error(p, p_ex)[0])
        hs.append(lengths[0] / cells[0])
    rate_u = np.polyfit(np.log(hs), np.log(errors_u), 1)[0]
    rate_p = np.polyfit(np.log(hs), np.log(errors_p), 1)[0]
    assert rate_u == pytest.approx(3.0, abs=0.3), (rate_u, errors_u)
    assert rate_p == pytest.approx(2.0, abs=0.3), (rate_p, errors_p)


def _thin_box_problem(comm, m, side_walls=True):
    """The benchmark's thin box (8 × 4 × 1, cells 2:2:1 wide:deep:high) with a body force."""
    lengths = (8.0, 4.0, 1.0)
    msh = _box(comm, lengths, (4 * m, 2 * m, m))
    V, Q = _spaces(msh)
    eta = fem.Constant(msh, PETSc.ScalarType(1.0))
    x = ufl.SpatialCoordinate(msh)
    f = ufl.as_vector(
        (
            0.5 + 0.3 * ufl.sin(np.pi * x[0] / 8) * ufl.cos(np.pi * x[1] / 4),
            0.2 * ufl.sin(x[1]),
            -1.0,
        )
    )
    a, L = stokes_block_forms(V, Q, eta, lambda w: ufl.inner(f, w) * ufl.dx)
    return V, Q, a, L, _bcs(V, Ly=lengths[1] if side_walls else None), eta


@pytest.mark.slow
def test_iterations_bounded_under_refinement(comm):
    """Default (GMRES, block upper-triangular) iterations to rtol 1e-8 do not grow with
    refinement."""
    iterations = []
    for m in (2, 3, 4):
        V, Q, a, L, bcs, eta = _thin_box_problem(comm, m)
        solver = StokesSolver(V, Q, a, L, bcs, eta)
        record = solver.solve(fem.Function(V), fem.Function(Q))
        assert record.rtol == 1e-8
        iterations.append(record.iterations)
    # measured (one rank): 28, 29, 29; the block-diagonal preconditioner that "upper"
    # amounted to before the night of 2026-12-17 needed 43, 45, 46
    assert max(iterations) <= 40, iterations
    assert max(iterations) / min(iterations) < 1.35, iterations


@pytest.mark.parallel
@pytest.mark.parametrize("block_preconditioner", ["upper", "diagonal"])
def test_gmres_preconditioner_is_the_block_triangular_one_it_is_named(
        comm, block_preconditioner):
    """With the velocity block solved exactly, one application y = P⁻¹x of "gmres"'s
    preconditioner satisfies A y_u + Bᵀ y_p = x_u ("upper") or A y_u = x_u ("diagonal"),
    and y_p = Ŝ⁻¹ x_p in both (the same pressure part).  Until the night of 2026-12-17
    "upper" gave A y_u = x_u: PETSc took Bᵀ from the preconditioning matrix, which has no
    such block."""
    V, Q, a, L, bcs, eta = _thin_box_problem(comm, 2)
    pressures = []
    for kind in (block_preconditioner, "upper"):
        solver = StokesSolver(V, Q, a, L, bcs, eta, block_preconditioner=kind,
                              options={"fieldsplit_u_pc_type": "lu",
                                       "fieldsplit_u_pc_factor_mat_solver_type": "mumps"},
                              prefix=f"tri_{kind}_")
        solver.assemble_operator()
        x = fem.petsc.create_vector_nest(solver.L)
        for block in x.getNestSubVecs():
            block.setRandom()  # PETSc's default generator: the same x for both solvers
        y = x.duplicate()
        solver.ksp.getPC().apply(x, y)
        (x_u, _), (y_u, y_p) = x.getNestSubVecs(), y.getNestSubVecs()
        A, Bt = solver.A.getNestSubMatrix(0, 0), solver.A.getNestSubMatrix(0, 1)
        residual = x_u.duplicate()
        A.mult(y_u, residual)
        coupled = x_u.duplicate()
        Bt.mult(y_p, coupled)
        if kind == "upper":
            residual.axpy(1.0, coupled)
        residual.axpy(-1.0, x_u)
        assert residual.norm() < 1e-10 * x_u.norm(), kind
        # the coupling is not negligible: the two preconditioners do differ
        assert coupled.norm() > 0.1 * x_u.norm()
        pressures.append(y_p.copy())
        solver.destroy()
    assert (pressures[0] - pressures[1]).norm() < 1e-12 * pressures[1].norm()


def _aspect_box_problem(comm, nz, aspect):
    """The thin box 8 × 4 × 1 with nz layers of cells ``aspect`` times wider than high."""
    lengths = (8.0, 4.0, 1.0)
    cells = (max(1, round(8 * nz / aspect)), max(1, round(4 * nz / aspect)), nz)
    msh = _box(comm, lengths, cells)
    V, Q = _spaces(msh)
    eta = fem.Constant(msh, PETSc.ScalarType(1.0))
    x = ufl.SpatialCoordinate(msh)
    f = ufl.as_vector((0.5 + 0.3 * ufl.sin(np.pi * x[0] / 8), 0.2 * ufl.sin(x[1]), -1.0))
    a, L = stokes_block_forms(V, Q, eta, lambda w: ufl.inner(f, w) * ufl.dx)
    return V, Q, a, L, _bcs(V, Ly=lengths[1]), eta


@pytest.mark.slow
@pytest.mark.parametrize("aspect, layers", [(2, (2, 3, 4)), (8, (4, 6, 8))])
def test_component_amg_iterations_bounded_and_close_to_the_systems_amg(comm, aspect, layers):
    """The default velocity AMG (a scalar V-cycle on each component's diagonal block)
    keeps GMRES's iterations bounded under refinement, at cells 2 and 8 times wider than
    high, within a few of the systems AMG's, with the same solution."""
    iterations = []
    for nz in layers:
        V, Q, a, L, bcs, eta = _aspect_box_problem(comm, nz, aspect)
        its, solutions = {}, {}
        for amg in ("components", "nodal"):
            solver = StokesSolver(V, Q, a, L, bcs, eta, velocity_amg=amg,
                                  options={"ksp_rtol": 1e-10}, prefix=f"amg_{amg}_")
            u, p = fem.Function(V), fem.Function(Q)
            its[amg] = solver.solve(u, p).iterations
            solutions[amg] = (u.vector.copy(), p.vector.copy())
            solver.destroy()
        for ref, new in zip(solutions["nodal"], solutions["components"], strict=True):
            assert (new - ref).norm() < 1e-8 * ref.norm()
        # measured to 1e-10 (one rank): aspect 2, 35-37 against 34-38; aspect 8, 30-33
        # against 23-27 (block-diagonal, before the night of 2026-12-17: 53-58 against
        # 58-67, 47-54 against 42-50)
        assert its["components"] <= its["nodal"] + 10, its
        iterations.append(its["components"])
    assert max(iterations) <= 45, iterations
    assert max(iterations) / min(iterations) < 1.35, iterations


@pytest.mark.parallel
def test_iterative_and_direct_agree(comm):
    V, Q, a, L, bcs, eta = _thin_box_problem(comm, 2)
    solutions = {}
    iterative = [(m, amg) for m in ("gmres", "minres") for amg in ("components", "nodal")]
    for method, amg in iterative + [("mumps", "components")]:
        options = {} if method == "mumps" else {"ksp_rtol": 1e-11}
        solver = StokesSolver(V, Q, a, L, bcs, eta, method=method, options=options,
                              velocity_amg=amg, prefix=f"agree_{method}_{amg}_")
        u, p = fem.Function(V), fem.Function(Q)
        solver.solve(u, p)
        solutions[method, amg] = (u, p)
    u_ref, p_ref = solutions["mumps", "components"]
    for key in iterative:
        u, p = solutions[key]
        du = (u.vector - u_ref.vector).norm() / u_ref.vector.norm()
        dp = (p.vector - p_ref.vector).norm() / p_ref.vector.norm()
        assert du < 1e-8 and dp < 1e-8, (key, du, dp)


@pytest.mark.parallel
def test_one_rank_and_all_ranks_agree(comm):
    """The distributed solution has the norms of the one-rank solution (to solver tolerance)."""
    norms = {}
    for name, c in (("self", MPI.COMM_SELF), ("world", comm)):
        V, Q, a, L, bcs, eta = _thin_box_problem(c, 2)
        solver = StokesSolver(V, Q, a, L, bcs, eta, options={"ksp_rtol": 1e-11})
        u, p = fem.Function(V), fem.Function(Q)
        solver.solve(u, p)
        l2 = [c.allreduce(fem.assemble_scalar(fem.form(ufl.inner(f, f) * ufl.dx)), op=MPI.SUM)
              for f in (u, p)]
        norms[name] = np.array([u.vector.norm(), p.vector.norm(), *np.sqrt(l2)])
        del solver
    np.testing.assert_allclose(norms["world"], norms["self"], rtol=1e-8)


@pytest.mark.parallel
@pytest.mark.parametrize("method", ["gmres", "minres"])
def test_forced_failure_raises_with_record(comm, method):
    V, Q, a, L, bcs, eta = _thin_box_problem(comm, 1)
    solver = StokesSolver(V, Q, a, L, bcs, eta, method=method, options={"ksp_max_it": 1})
    with pytest.raises(SolverError) as info:
        solver.solve(fem.Function(V), fem.Function(Q))
    record = info.value.record
    assert not record.converged
    assert record.reason == PETSc.KSP.ConvergedReason.DIVERGED_MAX_IT
    assert record.reason_name == "DIVERGED_MAX_IT"
    assert record.iterations == 1
    assert record.residual_norm > record.rtol
    assert record.to_dict()["reason_name"] == "DIVERGED_MAX_IT"


@pytest.mark.parallel
def test_options_are_prefixed_merged_and_removed(comm):
    V, Q, a, L, bcs, eta = _thin_box_problem(comm, 1)
    solver = StokesSolver(V, Q, a, L, bcs, eta, options={"ksp_rtol": 1e-6}, prefix="probe_")
    solver.assemble_operator()
    assert solver.ksp.getOptionsPrefix() == "probe_"
    assert solver.ksp.getTolerances()[0] == 1e-6
    # The defaults survive the merge, and nothing is left in the global database.
    assert solver.options["ksp_type"] == default_options("gmres")["ksp_type"]
    assert not [k for k in PETSc.Options().getAll() if k.startswith("probe_")]
    # The velocity block: a scalar BoomerAMG on each component (set up from the options
    # before they were removed), or one systems AMG ("nodal").
    u_pc = solver.ksp.getPC().getFieldSplitSubKSP()[0].getPC()
    assert u_pc.getType() == "fieldsplit"
    components = u_pc.getFieldSplitSubKSP()
    assert len(components) == 3
    for sub in components:
        assert sub.getPC().getType() == "hypre" and sub.getPC().getHYPREType() == "boomeramg"
        assert sub.getOperators()[0].getSize()[0] == V.dofmap.index_map.size_global  # nodes
    nodal = StokesSolver(V, Q, a, L, bcs, eta, velocity_amg="nodal", prefix="probe_nodal_")
    nodal.assemble_operator()
    assert nodal.ksp.getPC().getFieldSplitSubKSP()[0].getPC().getType() == "hypre"
    with pytest.raises(ValueError):
        StokesSolver(V, Q, a, L, bcs, eta, method="cg")
    with pytest.raises(ValueError, match="velocity AMG"):
        StokesSolver(V, Q, a, L, bcs, eta, velocity_amg="smoothed")


@pytest.mark.parallel
def test_direct_solve_checks_its_true_residual(comm):
    """LDLᵀ declared for a non-symmetric operator is caught by the true-residual check."""
    V, Q, a, L, bcs, eta = _thin_box_problem(comm, 1)
    v, w = ufl.TrialFunction(V), ufl.TestFunction(V)
    drift = ufl.as_vector((3.0, 0.0, 0.0))
    a[0][0] = a[0][0] + ufl.inner(ufl.grad(v) * drift, w) * ufl.dx  # convection: not symmetric
    lu = StokesSolver(V, Q, a, L, bcs, eta, method="mumps")
    assert lu.solve(fem.Function(V), fem.Function(Q)).info["true_relative_residual"] < 1e-12
    ldlt = StokesSolver(V, Q, a, L, bcs, eta, method="mumps", options={"pc_type": "cholesky"})
    with pytest.raises(SolverError) as info:
        ldlt.solve(fem.Function(V), fem.Function(Q))
    assert info.value.record.reason_name == "TRUE_RESIDUAL_TOO_LARGE"
    assert info.value.record.info["true_relative_residual"] > 1e-8


def test_records_are_generic_and_serializable():
    """check() passes a converged record through and raises with any failed one (e.g. Newton)."""
    import json

    from fullmodel.solvers import check
    from fullmodel.solvers.records import snes_reason_name

    fields = dict(iterations=3, residual_norm=1e-11, rtol=1e-10, setup_time=0.0,
                  solve_time=0.1, dofs=10)
    ok = SolveRecord("newton", True, 3, snes_reason_name(3), **fields)
    assert check(None, ok) is ok
    assert json.loads(json.dumps(ok.to_dict()))["reason_name"] == "CONVERGED_FNORM_RELATIVE"
    bad = SolveRecord("newton", False, -6, snes_reason_name(-6), **fields)
    with pytest.raises(SolverError, match="DIVERGED_LINE_SEARCH") as info:
        check(None, bad)
    assert info.value.record is bad
