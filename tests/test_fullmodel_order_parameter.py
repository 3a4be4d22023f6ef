"""The 3D order-parameter equation: the flat steady state is the column, and
manufactured solutions converge at the scheme's orders in space and time."""

import math

import numpy as np
import pytest
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from fullmodel.column import solve_column
from fullmodel.order_parameter import OrderParameterProblem, reaction
from fullmodel.params import Physics
from geometry import build_chute


def l2_error(u, exact_expr, msh):
    dx = ufl.dx(metadata={"quadrature_degree": 8})
    local = fem.assemble_scalar(fem.form((u - exact_expr) ** 2 * dx))
    return math.sqrt(msh.comm.allreduce(local, op=MPI.SUM))


def _flat_steady_state(h, delta, nz, A):
    chute = build_chute(2.0, 1.0, h, 2, 1, nz)
    problem = OrderParameterProblem(chute, Physics(delta0=delta), fem.Constant(chute.msh, h))
    problem.set(lambda x: 1 - A * np.sin(np.pi * x[2] / (2 * h)) * (1 + 0.1 * np.cos(x[0])))
    assert problem.solve_steady().converged
    z = ufl.SpatialCoordinate(chute.msh)[2]
    integral = lambda e: chute.comm.allreduce(fem.assemble_scalar(fem.form(e * ufl.dx)))  # noqa
    A3d = 2 / h * integral((1 - problem.rho) * ufl.sin(math.pi * z / (2 * h))) / (2.0 * 1.0)
    x_variation = math.sqrt(integral(problem.rho.dx(0) ** 2) / integral(problem.rho.dx(2) ** 2))
    return A3d, x_variation


@pytest.mark.parallel
def test_flat_steady_state_is_the_uniform_column():
    h, delta = 4.1, 1.2
    converged = solve_column(h, delta, n=128)
    A8, var8 = _flat_steady_state(h, delta, 8, converged.A)
    A16, var16 = _flat_steady_state(h, delta, 16, converged.A)
    # Both discretize the same problem with the same layers: the 3D amplitude is
    # within the column's own discretization error at nz layers.
    column_error = abs(solve_column(h, delta, n=8).A - converged.A)
    assert column_error < 1e-5
    assert abs(A8 - converged.A) < 2 * column_error
    assert abs(A16 - converged.A) < abs(A8 - converged.A) / 4
    # The initial x-perturbation decays to an x-uniform state; what is left is the
    # tetrahedra's discretization error, and it converges (measured rate 2.5).
    assert var8 < 1e-3 and np.log2(var8 / var16) > 2.0


def _manufactured(msh, h, amplitude, t):
    """ρ = 1 - a(t) ζ(2 - ζ), ζ = z/h: ρ(0) = 1, ∂zρ(h) = 0, and in P2, so the error is
    the time discretization's alone."""
    zeta = ufl.SpatialCoordinate(msh)[2] / h
    return 1 - amplitude(t) * zeta * (2 - zeta)


@pytest.mark.parametrize("theta,order", [(1.0, 1.0), (0.5, 2.0)])
def test_time_steps_converge_at_the_theta_scheme_order(theta, order):
    h, delta = 1.0, 1.3
    chute = build_chute(2.0, 1.0, h, 2, 1, 2)  # ρ is quadratic in z and x-smooth
    msh = chute.msh
    X = ufl.SpatialCoordinate(msh)
    velocity = ufl.as_vector([0.5 * X[2], 0, 0.4])  # vz ∂zρ ≠ 0: advection is exercised
    t_new, t_old = fem.Constant(msh, PETSc.ScalarType(0)), fem.Constant(msh, PETSc.ScalarType(0))
    a = lambda t: 0.3 * ufl.exp(-t)  # noqa: E731
    da = lambda t: -0.3 * ufl.exp(-t)  # noqa: E731

    def source(t):
        rho = _manufactured(msh, h, a, t)
        drho_dt = -da(t) * (X[2] / h) * (2 - X[2] / h)
        return (drho_dt + ufl.dot(velocity, ufl.grad(rho)) - ufl.div(ufl.grad(rho))
                - reaction(rho, delta))

    errors = []
    T = 0.4
    for n_steps in (4, 8, 16):
        problem = OrderParameterProblem(chute, Physics(delta0=delta), fem.Constant(msh, h),
                                        velocity, theta=theta, source=source(t_new),
                                        source_old=source(t_old), rtol=1e-12)
        t_new.value = 0.0
        exact = fem.Expression(_manufactured(msh, h, a, t_new),
                               problem.V.element.interpolation_points())
        problem.set(exact)
        dt = T / n_steps
        for k in range(n_steps):
            t_old.value, t_new.value = k * dt, (k + 1) * dt
            problem.step(dt)
        errors.append(l2_error(problem.rho, _manufactured(msh, h, a, t_new), msh))
    rates = np.log2(np.array(errors[:-1]) / errors[1:])
    assert np.all(np.abs(rates - order) < 0.15), (errors, rates)


@pytest.mark.parametrize("jacobian", ["every", "reuse"])
def test_a_time_steps_newton_stops_at_step_rtol_of_its_initial_residual(jacobian):
    """With step_rtol, a θ-step's Newton (started from ρⁿ) stops at step_rtol of its
    initial residual, with fewer iterations, and the ρ it leaves differs from the one
    solved to rtol by a fraction ≲ step_rtol of the step's change ρⁿ⁺¹ - ρⁿ; the
    steady solve keeps rtol."""
    h, delta, step_rtol, rtol = 1.0, 1.3, 1e-4, 1e-12
    chute = build_chute(2.0, 1.0, h, 4, 2, 3)
    msh = chute.msh
    X = ufl.SpatialCoordinate(msh)
    velocity = ufl.as_vector([0.5 * X[2], 0, 0.1])
    results = {}
    for s in (step_rtol, 0.0):
        problem = OrderParameterProblem(chute, Physics(delta0=delta), fem.Constant(msh, h),
                                        velocity, rtol=rtol, step_rtol=s, jacobian=jacobian,
                                        prefix=f"op_step_rtol_{jacobian}_{s:g}_")
        problem.set(lambda x: 1 - 0.4 * x[2] * (2 - x[2]) * (1 + 0.3 * np.cos(np.pi * x[0])))
        start = problem.rho.x.array.copy()
        record = problem.step(0.2)
        results[s] = (record, problem.rho.x.array.copy(), start)
        assert problem._steady is None
        steady = problem.solve_steady()
        assert steady.rtol == pytest.approx(rtol)
    (loose, rho_loose, start), (strict, rho_strict, _) = results[step_rtol], results[0.0]
    assert loose.converged and strict.converged
    assert loose.rtol == pytest.approx(step_rtol) and strict.rtol == pytest.approx(rtol)
    assert loose.iterations < strict.iterations
    change = np.linalg.norm(rho_strict - start)
    assert change > 1e-2  # the step changes ρ
    assert np.linalg.norm(rho_loose - rho_strict) / change < step_rtol


@pytest.mark.parametrize("supg", [False, True])
@pytest.mark.slow  # 6-50 s: out of the quick subset
def test_steady_manufactured_solution_converges_at_third_order_in_space(supg):
    delta, h = 1.3, 1.0
    errors, sizes = [], []
    for n in (2, 4, 8):
        chute = build_chute(2.0, 1.0, h, n, 1, n)
        msh = chute.msh
        X = ufl.SpatialCoordinate(msh)
        exact = 1 - 0.4 * ufl.sin(math.pi * X[2] / 2) * (1 + 0.3 * ufl.cos(math.pi * X[0] / 2))
        velocity = ufl.as_vector([X[2], 0, 0.5 * X[2]])
        f = ufl.dot(velocity, ufl.grad(exact)) - ufl.div(ufl.grad(exact)) - reaction(exact, delta)
        problem = OrderParameterProblem(chute, Physics(delta0=delta), fem.Constant(msh, h),
                                        velocity, source=f, supg=supg)
        problem.set(lambda x: 1 - 0.4 * np.sin(np.pi * x[2] / 2))
        problem.solve_steady()
        errors.append(l2_error(problem.rho, exact, msh))
        sizes.append(1.0 / n)
    rates = np.log(np.array(errors[:-1]) / errors[1:]) / np.log(np.array(sizes[:-1]) / sizes[1:])
    assert rates[-1] > 2.7, (errors, rates)


@pytest.mark.parallel
def test_each_term_at_its_own_degree_gives_the_one_rules_residual():
    """The step residual integrates each term at its own exact degree (fewer points for
    the terms of degree 2-5 than the cubic reaction's degree 8): on affine cells that is
    the one degree-8 rule's residual to round-off, and its Jacobian too."""
    from fullmodel.order_parameter import control_parameter, transient_residual

    chute = build_chute(4.0, 2.0, 1.3, 4, 2, 3)
    msh = chute.msh
    V = fem.FunctionSpace(msh, ("Lagrange", 2))
    rho, rho_old = fem.Function(V), fem.Function(V)
    rho.interpolate(lambda x: 1 - 0.6 * np.sin(x[2]) * (1 + 0.2 * np.cos(x[0] + x[1])))
    rho_old.interpolate(lambda x: 1 - 0.5 * np.sin(x[2]) * (1 + 0.1 * np.sin(x[0])))
    W = fem.VectorFunctionSpace(msh, ("Lagrange", 2))
    u = fem.Function(W)
    u.interpolate(lambda x: np.stack([x[2] * (2 - x[2]), 0.1 * x[2] * np.sin(x[1]), 0 * x[0]]))
    H = fem.FunctionSpace(msh, ("Lagrange", 1))
    h = fem.Function(H)
    h.interpolate(lambda x: 1.3 + 0.05 * np.cos(x[0]))
    delta = control_parameter(fem.Constant(msh, 1.5), fem.Constant(msh, 3.14), h)
    phi = ufl.TestFunction(V)
    dt = fem.Constant(msh, 0.7)
    split = transient_residual(rho, rho_old, phi, dt, delta, u)
    one = ((rho - rho_old) / dt * phi + ufl.inner(ufl.grad(rho), ufl.grad(phi))
           - reaction(rho, delta) * phi + ufl.dot(u, ufl.grad(rho)) * phi) * ufl.dx(
               metadata={"quadrature_degree": 8})
    degrees = {i.metadata()["quadrature_degree"] for i in split.integrals()}
    assert max(degrees) == 8 and min(degrees) <= 5, degrees
    vectors = [fem.petsc.assemble_vector(fem.form(F)) for F in (split, one)]
    for b in vectors:
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    diff = vectors[0].copy()
    diff.axpy(-1.0, vectors[1])
    assert diff.norm() < 1e-12 * vectors[1].norm()  # 7.5e-14; degree 4 for all: 9e-6
    mats = [fem.petsc.assemble_matrix(fem.form(ufl.derivative(F, rho))) for F in (split, one)]
    for A in mats:
        A.assemble()
    mats[0].axpy(-1.0, mats[1])
    assert mats[0].norm() < 1e-12 * mats[1].norm()
