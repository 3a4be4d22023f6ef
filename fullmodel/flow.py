"""Stokes flow on a chute for a given order parameter (the frozen-ρ mode).

``FlowProblem`` binds the physics of :mod:`fullmodel.stokes` to a chute mesh,
its boundary conditions and a :class:`fullmodel.solvers.StokesSolver`.  ρ may
be any UFL expression (of ``ufl.SpatialCoordinate``), a dolfinx Function, or
a vectorized callable ``rho(x) -> array`` (interpolated into P2), so tests and
users can isolate the flow problem from the order-parameter equation.

Boundary conditions: v = 0 on the bottom; ``walls`` names the boundaries that
are smooth walls (zero normal velocity, zero tangential traction):
``"sides"`` (y = 0, Ly: vy = 0) and ``"ends"`` (x = 0, Lx: vx = 0).  Every
other boundary carries the natural condition of the closure.
"""

from __future__ import annotations

import ufl
from dolfinx import fem
from petsc4py import PETSc

from geometry import Chute, Tags

from .params import Physics, Solver
from .solvers.stokes_solver import StokesSolver, block_low_rank_options
from .stokes import StokesConstants, stokes_forms, taylor_hood_spaces

WALLS = ("sides", "ends")
# A case's solver.stokes (and the StokesSolver method names themselves) -> the method.
SOLVERS = {"iterative": "gmres", "direct": "mumps", "factored": "factored", "gmres": "gmres",
           "minres": "minres", "mumps": "mumps"}


def _as_ufl(msh, field):
    if callable(field) and not isinstance(field, (ufl.core.expr.Expr, fem.Function)):
        f = fem.Function(fem.FunctionSpace(msh, ("Lagrange", 2)))
        f.interpolate(field)
        return f
    return field


def solver_settings(solver: Solver) -> dict:
    """A case's ``[solver]`` table (:class:`fullmodel.params.Solver`) as the keyword
    arguments of :class:`FlowProblem` that choose and configure its Stokes solver."""
    options = {}
    if SOLVERS[solver.stokes] == "factored" and solver.blr_tolerance > 0:
        options = block_low_rank_options(solver.blr_tolerance)
    if SOLVERS[solver.stokes] in ("factored", "mumps") and solver.stokes_factorization == "ldlt":
        options["pc_type"] = "cholesky"  # MUMPS's LDL^T (SYM = 2: the matrix is indefinite)
    return {"solver": solver.stokes, "rtol": solver.rtol, "options": options,
            "warm_start": solver.warm_start,
            "reuse_preconditioner": solver.reuse_preconditioner,
            "rebuild_iterations": solver.rebuild_iterations,
            "rebuild_rule": solver.rebuild_rule,
            "solve_to_factor_flop_rate": solver.solve_to_factor_flop_rate,
            "amortized_window": solver.amortized_window,
            "memory_fraction": solver.memory_fraction,
            "memory_limit_mb": solver.memory_limit_mb,
            "blr_fallback": solver.blr_fallback,
            "operator_assembly": solver.operator_assembly,
            "step_rtol": solver.step_rtol,
            "velocity_amg": solver.stokes_velocity_amg,
            "column_options": {"pre_smoothing": solver.stokes_column_pre_smoothing},
            "velocity_matrix": solver.stokes_velocity_matrix,
            "block_preconditioner": solver.stokes_block_preconditioner,
            "krylov": solver.stokes_krylov}


def wall_bcs(V, chute: Chute, walls=("sides",)):
    """v = 0 on the bottom; the normal velocity zero on each named smooth wall."""
    unknown = set(walls) - set(WALLS)
    if unknown:
        raise ValueError(f"unknown wall(s) {sorted(unknown)}; choose from {WALLS}")
    fdim = chute.msh.topology.dim - 1
    zero3 = fem.Constant(chute.msh, PETSc.ScalarType((0.0, 0.0, 0.0)))
    bcs = [fem.dirichletbc(zero3, fem.locate_dofs_topological(
        V, fdim, chute.facets(Tags.BOTTOM)), V)]
    for wall, tag_pair, component in (("sides", (Tags.SIDE_Y0, Tags.SIDE_Y1), 1),
                                      ("ends", (Tags.INLET, Tags.OUTLET), 0)):
        if wall in walls:
            Vc = V.sub(component)
            dofs = fem.locate_dofs_topological(Vc, fdim, chute.facets(*tag_pair))
            bcs.append(fem.dirichletbc(PETSc.ScalarType(0), dofs, Vc))
    return bcs


class FlowProblem:
    """Stokes flow driven by (1 - ρ) S on a chute; ``solve()`` returns (u, p, record).

    The time-dependent model (:class:`fullmodel.simulation.Simulation`) builds its flow
    here too, with ``spaces`` (its own Taylor–Hood pair, which its inlet condition was
    built on), ``extra_bcs`` (the inlet velocity), ``periodic`` (the periodic maps of V
    and Q), ``u`` (the velocity Function to solve into, which its ρ is advected by)
    and the kept-preconditioner keywords of :class:`StokesSolver`
    (``solver_kwargs``: ``warm_start``, ``reuse_preconditioner``, ``rebuild_iterations``,
    ``rebuild_rule``; :func:`solver_settings` makes all of them from a case).
    """

    def __init__(self, chute: Chute, rho, h, physics: Physics, *, walls=("sides",),
                 solver: str = "iterative", rtol: float = 1e-10, options=None,
                 prefix: str = "flow_", spaces=None, extra_bcs=(), periodic=None, u=None,
                 **solver_kwargs):
        if solver not in SOLVERS:
            raise ValueError(f"unknown solver {solver!r}; choose from {sorted(SOLVERS)}")
        msh = chute.msh
        self.chute = chute
        self.V, self.Q = spaces if spaces is not None else taylor_hood_spaces(msh)
        self.rho = _as_ufl(msh, rho)
        self.h = h
        self.constants = StokesConstants(msh, physics)
        self.bcs = bcs = wall_bcs(self.V, chute, walls) + list(extra_bcs)
        a, L = stokes_forms(self.V, self.Q, self.rho, h, self.constants,
                            chute.ds()(Tags.SURFACE))
        method = SOLVERS[solver]
        opts = {"ksp_rtol": rtol} if method != "mumps" else {}
        self.solver = StokesSolver(self.V, self.Q, a, L, bcs, self.constants.eta, method=method,
                                   options=opts | dict(options or {}), prefix=prefix,
                                   periodic=periodic, **solver_kwargs)
        self.u = u if u is not None else fem.Function(self.V, name="velocity")
        self.p = fem.Function(self.Q, name="pressure")

    def solve(self):
        record = self.solver.solve(self.u, self.p)
        return self.u, self.p, record

    def integrate(self, expr) -> float:
        """∫ expr dx over the chute (global)."""
        msh = self.chute.msh
        local = fem.assemble_scalar(fem.form(expr * ufl.dx(domain=msh)))
        return msh.comm.allreduce(local)
