r"""The order-parameter equation (paper eq. 4, MODEL.md).

    ∂t ρ + (v - w)·∇ρ = ∇²ρ + ρ (1 - ρ)(ρ - δ),   δ = δ0 - β ∂x h,

ρ = 1 on the bottom (solid at the rough plane), ∂n ρ = 0 on the free surface
(natural), w the mesh velocity.  ∂x h is the surface slope, constant along
each column when h is.

Weak residuals (test function φ):

    steady:     F(ρ; φ) = ∫ (v - w)·∇ρ φ + ∇ρ·∇φ - R(ρ, δ) φ dx
    transient:  ∫ (ρ - ρⁿ)/Δt φ dx + θ F(ρ; φ) + (1 - θ) F(ρⁿ; φ)

θ = 1 (backward Euler) is implicit in diffusion and reaction; θ = 1/2 is
Crank–Nicolson.  The same residual works on a 1D column (``fullmodel.column``)
with no velocity.

Stabilization: optional SUPG with τ the doubly asymptotic form of the classical
(h_u / 2|u|)(coth Pe - 1/Pe), Pe = |u| h_u / 2, h_u the cell length along u.  In the
thin-layer regime the cell Péclet number |u| h_K / 2 is O(μ h² A h_K) ≪ 1, so the default
is off; ``cell_peclet`` reports the largest value (with the cell diameter, an upper bound)
for a run to check.
"""

from __future__ import annotations

import numpy as np
import ufl
import ufl.algorithms
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from geometry import Tags

from .solvers.newton import NewtonSolver


def reaction(rho, delta):
    """R(ρ, δ) = ρ (1 - ρ)(ρ - δ)."""
    return rho * (1 - rho) * (rho - delta)


def control_parameter(delta0, beta, h=None):
    """δ = δ0 - β ∂x h (eq. 12); δ0 for a flat layer or when ``h`` is None."""
    if h is None:
        return delta0
    return delta0 - beta * h.dx(0)


def exact_dx(integrand):
    """``integrand * dx`` at the integrand's own polynomial degree (UFL's estimate, the one
    FFCx would take for it alone): exact on the affine cells, as the one rule of the sum
    was, so the answer is the same to round-off; but the cubic reaction's degree-8 rule
    no longer serves the terms of degree 2 to 5."""
    degree = ufl.algorithms.estimate_total_polynomial_degree(integrand)
    return integrand * ufl.dx(metadata={"quadrature_degree": degree})


def steady_residual(rho, phi, delta, velocity=None, source=None):
    """∫ u·∇ρ φ + ∇ρ·∇φ - R(ρ, δ) φ - f φ dx, u = v - w the advecting velocity.

    ``source`` f is zero in the model; manufactured-solution tests set it.  Each term is
    integrated at its own degree (:func:`exact_dx`).
    """
    F = exact_dx(ufl.inner(ufl.grad(rho), ufl.grad(phi))) - exact_dx(reaction(rho, delta) * phi)
    if velocity is not None:
        F += exact_dx(ufl.dot(velocity, ufl.grad(rho)) * phi)
    if source is not None:
        F -= source * phi * ufl.dx
    return F


def supg_term(rho, rho_old, phi, delta, velocity, dt=None, theta=1.0, source=None,
              source_old=None):
    """SUPG: τ (u·∇φ) × strong residual (sources included, so it is consistent)."""
    msh = phi.ufl_function_space().mesh
    speed = ufl.sqrt(ufl.dot(velocity, velocity) + 1e-30)
    # The cell's length along the streamline, |u| / |J⁻¹u|: the cells of a chute are
    # much longer than high, and the cell diameter would not shrink under z-refinement.
    K_u = ufl.dot(ufl.JacobianInverse(msh), velocity)
    h_u = speed / ufl.sqrt(ufl.dot(K_u, K_u) + 1e-30)
    Pe = speed * h_u / 2
    # The doubly asymptotic form of (h/2|u|)(coth Pe - 1/Pe): h²/12 for Pe < 3, h/2|u|
    # above.  The exact form cancels catastrophically where u → 0 (at the bottom).
    tau = ufl.conditional(ufl.lt(Pe, 3), h_u**2 / 12, h_u / (2 * speed))

    def strong(r, f):  # cellwise: the second derivatives of P1 vanish there
        out = ufl.dot(velocity, ufl.grad(r)) - ufl.div(ufl.grad(r)) - reaction(r, delta)
        return out if f is None else out - f

    res = theta * strong(rho, source)
    if dt is not None:
        res = (rho - rho_old) / dt + res + (1 - theta) * strong(rho_old, source_old)
    return tau * ufl.dot(velocity, ufl.grad(phi)) * res * ufl.dx


def transient_residual(rho, rho_old, phi, dt, delta, velocity=None, theta=1.0,
                       source=None, source_old=None):
    """θ-scheme residual of one step Δt from ρⁿ = ``rho_old`` (sources at tⁿ⁺¹ and tⁿ)."""
    F = exact_dx((rho - rho_old) / dt * phi)
    F += theta * steady_residual(rho, phi, delta, velocity, source)
    if theta != 1.0:
        F += (1 - theta) * steady_residual(rho_old, phi, delta, velocity, source_old)
    return F


def solid_bottom_bc(V, bottom_facets):
    """ρ = 1 on the bottom facets."""
    msh = V.mesh
    dofs = fem.locate_dofs_topological(V, msh.topology.dim - 1, bottom_facets)
    return fem.dirichletbc(PETSc.ScalarType(1), dofs, V)


def cell_peclet(velocity_function) -> float:
    """Largest |u| h_K / 2 over the mesh (global), the check for SUPG."""
    msh = velocity_function.function_space.mesh
    DG0 = fem.FunctionSpace(msh, ("DG", 0))
    pe = fem.Function(DG0)
    hK = ufl.CellDiameter(msh)
    expr = fem.Expression(ufl.sqrt(ufl.dot(velocity_function, velocity_function)) * hK / 2,
                          DG0.element.interpolation_points())
    pe.interpolate(expr)
    local = float(np.max(pe.x.array)) if pe.x.array.size else 0.0
    return msh.comm.allreduce(local, op=MPI.MAX)


class OrderParameterProblem:
    """ρ on a chute: the steady problem and θ-scheme time steps, each a Newton solve.

    ``h`` is the surface height (UFL expression or Function, constant along
    columns), ``velocity`` the advecting velocity v - w (or None).  Physical
    constants are ``fem.Constant`` (``delta0``, ``beta``, ``dt``), so changing
    them compiles nothing.  Every solve returns its :class:`SolveRecord`; a
    failed time step restores ρ to its value before the step and raises.

    The time-dependent model (:class:`fullmodel.simulation.Simulation`) builds its ρ
    here too, with ``space`` (its P2 space, which its inlet condition was built on),
    ``extra_bcs`` (the inlet profile), ``periodic`` (the space's periodic map) and the
    Newton keywords ``jacobian`` and ``reuse_iterations`` of :class:`NewtonSolver`, and
    ``step_rtol``: a time step's Newton stops at max(rtol, step_rtol) of its initial
    residual (the steady solve at ``rtol``).  The steady solver is set up at its first use.
    """

    def __init__(self, chute, physics, h, velocity=None, *, degree=2, theta=1.0, supg=False,
                 source=None, source_old=None, rtol=1e-10, max_it=50, prefix="rho_",
                 space=None, extra_bcs=(), periodic=None, jacobian="every",
                 reuse_iterations=6, step_rtol=0.0):
        msh = chute.msh
        self.V = space if space is not None else fem.FunctionSpace(msh, ("Lagrange", degree))
        self.rho = fem.Function(self.V, name="rho")
        self.rho_old = fem.Function(self.V, name="rho_old")
        self.rho.x.array[:] = 1.0
        c = lambda value: fem.Constant(msh, PETSc.ScalarType(value))  # noqa: E731
        self.delta0, self.beta, self.dt = c(physics.delta0), c(physics.beta), c(1.0)
        delta = control_parameter(self.delta0, self.beta, h)
        self.bcs = [solid_bottom_bc(self.V, chute.facets(Tags.BOTTOM))] + list(extra_bcs)
        phi = ufl.TestFunction(self.V)
        self._F_steady = steady_residual(self.rho, phi, delta, velocity, source)
        F_step = transient_residual(self.rho, self.rho_old, phi, self.dt, delta, velocity,
                                    theta, source, source_old)
        if supg:
            if velocity is None:
                raise ValueError("SUPG needs a velocity")
            self._F_steady += supg_term(self.rho, None, phi, delta, velocity, source=source)
            F_step += supg_term(self.rho, self.rho_old, phi, delta, velocity, self.dt, theta,
                                source, source_old)
        self.step_residual = F_step
        self._newton = dict(rtol=rtol, atol=1e-13, max_it=max_it, periodic=periodic)
        self._prefix = prefix
        self._steady = None
        # A time step's Newton starts from ρⁿ: its initial residual is the rate of change
        # over the step, and step_rtol of it leaves an error step_rtol of the step's change.
        self.newton = NewtonSolver(F_step, self.rho, self.bcs, prefix=prefix + "step_",
                                   jacobian=jacobian, reuse_iterations=reuse_iterations,
                                   **self._newton | {"rtol": max(rtol, step_rtol)})

    def set(self, values) -> None:
        """Set ρ from a callable ``f(x) -> array`` or a Function/Expression."""
        self.rho.interpolate(values)
        self.rho.x.scatter_forward()

    def solve_steady(self):
        if self._steady is None:
            self._steady = NewtonSolver(self._F_steady, self.rho, self.bcs,
                                        prefix=self._prefix + "steady_", **self._newton)
        return self._steady.solve()

    def step(self, dt: float):
        """One θ-step of length ``dt`` from the current ρ (restored if the solve fails)."""
        self.rho_old.x.array[:] = self.rho.x.array
        self.dt.value = dt
        try:
            return self.newton.solve()
        except Exception:
            self.rho.x.array[:] = self.rho_old.x.array
            self.rho.x.scatter_forward()
            raise
