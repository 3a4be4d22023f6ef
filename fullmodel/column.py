r"""The uniform column: the full model's own steady state of a flat layer.

For a flat layer of thickness h the flow is x-uniform, v = (vx(z), 0, 0), so
there is no advection and the full model reduces to two 1D problems on
0 < z < h, solved with the same weak forms (and P2 elements) as in 3D:

    ρ'' + ρ (1 - ρ)(ρ - δ) = 0,   ρ(0) = 1,   ρ'(h) = 0        (Newton)
    ∫ η vx' w' dz = ∫ G (1 - ρ)(h - z) w' dz,   vx(0) = 0       (x-momentum)

The second is the x-component of the Stokes weak form with S_xz = G (h - z);
its natural condition η vx' = G(1-ρ)(h-z) vanishes at z = h under both
closures.  The flux is Jx = ∫ vx dz.  The amplitude of the thin-layer ansatz
is the projection A = (2/h) ∫ (1 - ρ) sin(πz/2h) dz, and the ansatz misfit is
‖(1 - ρ) - A sin(πz/2h)‖ / ‖A sin(πz/2h)‖ (L2 over the column).

ρ ≡ 1 is always a solution; the fluidized branch is found by Newton from the
thin-layer ansatz with the reduced model's amplitude (or a given guess), and a
result that collapses to ρ ≡ 1 is an error, not an answer.  Every rank solves
the same column on COMM_SELF, so all ranks hold the same profile.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import ufl
from dolfinx import fem, mesh
from mpi4py import MPI
from petsc4py import PETSc

from common.ansatz import amplitude_roots

from .order_parameter import steady_residual
from .solvers.newton import NewtonSolver
from .solvers.records import SolveRecord


class ColumnError(RuntimeError):
    """No fluidized column state (Newton failed or collapsed to ρ ≡ 1)."""


@dataclasses.dataclass(frozen=True)
class ColumnState:
    """A steady flat-layer column and its thin-layer measures."""

    h: float
    delta: float
    G: float
    eta: float
    A: float  # projection on sin(πz/2h)
    Jx: float  # ∫ vx dz
    Jx_over_h3A: float  # compare with μ = 2(π²-8)/π³ · G/η
    ansatz_misfit: float  # relative L2 distance of 1-ρ from A sin(πz/2h)
    ansatz_misfit_max: float  # max |ρ - (1 - A sin)| / A
    z: np.ndarray  # the P2 dof coordinates, sorted
    rho: np.ndarray  # ρ at z
    vx: np.ndarray  # vx at z
    newton: SolveRecord

    def summary(self) -> dict:
        return {
            "h": self.h, "delta": self.delta, "G": self.G, "eta": self.eta, "A": self.A,
            "Jx": self.Jx, "Jx_over_h3A": self.Jx_over_h3A,
            "Jx_over_h3A_in_G_over_eta": self.Jx_over_h3A * self.eta / self.G if self.G else None,
            "ansatz_misfit": self.ansatz_misfit, "ansatz_misfit_max": self.ansatz_misfit_max,
            "rho_surface": float(self.rho[-1]), "newton": self.newton.to_dict(),
        }


def graded_points(n: int, grading: float) -> np.ndarray:
    """n+1 points on [0, 1], geometric layers whose top/bottom thickness ratio is ``grading``."""
    if n == 1 or grading == 1.0:
        return np.linspace(0.0, 1.0, n + 1)
    r = grading ** (1.0 / (n - 1))
    widths = r ** np.arange(n)
    return np.concatenate([[0.0], np.cumsum(widths) / widths.sum()])


def column_mesh(h: float, n: int, grading: float = 1.0):
    """An interval mesh of [0, h] on COMM_SELF with graded layers."""
    msh = mesh.create_interval(MPI.COMM_SELF, n, [0.0, h])
    x = msh.geometry.x
    order = np.argsort(x[:, 0])
    x[order, 0] = h * graded_points(n, grading)
    return msh


def reduced_amplitude_guess(h: float, delta: float, branch: str = "upper") -> float:
    """The reduced model's amplitude (a root of its cubic) as Newton's guess.

    ``upper``: the largest root (the stable branch of the amplitude equation);
    ``lower``: the smallest positive root (unstable, A → 0 as Λ → 0⁻).  Falls
    back to 0.5 (upper) or 0.05 (lower) where the cubic has no such root.
    """
    positive = [A for A in amplitude_roots(h, delta) if A > 0]
    if not positive or (branch == "lower" and len(positive) < 2):
        return 0.5 if branch == "upper" else 0.05
    return positive[-1] if branch == "upper" else positive[0]


def _direct_solve(a, L, bcs, V):
    """LU solve of a small linear problem (no options left in PETSc's database)."""
    a, L = fem.form(a), fem.form(L)
    A = fem.petsc.assemble_matrix(a, bcs=bcs)
    A.assemble()
    b = fem.petsc.assemble_vector(L)
    fem.petsc.apply_lifting(b, [a], bcs=[bcs])
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    fem.petsc.set_bc(b, bcs)
    ksp = PETSc.KSP().create(V.mesh.comm)
    ksp.setOperators(A)
    ksp.setType("preonly")
    ksp.getPC().setType("lu")
    u = fem.Function(V)
    ksp.solve(b, u.vector)
    u.x.scatter_forward()
    reason = ksp.getConvergedReason()
    for obj in (ksp, A, b):
        obj.destroy()
    if reason <= 0:
        raise ColumnError(f"column velocity solve failed (KSP reason {reason})")
    return u


def solve_column(h: float, delta: float, *, G: float = 1.0, eta: float = 1.0, n: int = 64,
                 grading: float = 1.0, A_guess: float | None = None, branch: str = "upper",
                 rtol: float = 1e-12, max_it: int = 50) -> ColumnState:
    """The fluidized steady column of thickness ``h`` at control parameter ``delta``.

    Newton starts from the ansatz with amplitude ``A_guess`` (default: the
    reduced model's root on ``branch``).
    """
    if branch not in ("upper", "lower"):
        raise ValueError(f"branch must be 'upper' or 'lower', got {branch!r}")
    if not (h > 0 and math.isfinite(h)):
        raise ValueError(f"column thickness h must be positive, got {h!r}")
    if not 0.0 <= delta < 2.0:
        raise ValueError(f"delta must lie in [0, 2), got {delta!r}")
    if n < 2:
        raise ValueError(f"the column needs at least 2 cells, got n={n}")
    msh = column_mesh(h, n, grading)
    V = fem.FunctionSpace(msh, ("Lagrange", 2))
    z = ufl.SpatialCoordinate(msh)[0]
    h_c = fem.Constant(msh, PETSc.ScalarType(h))  # a Constant: no JIT compile per h
    mode = ufl.sin(math.pi * z / (2 * h_c))
    bottom = mesh.locate_entities_boundary(msh, 0, lambda x: np.isclose(x[0], 0.0))
    bc = fem.dirichletbc(PETSc.ScalarType(1), fem.locate_dofs_topological(V, 0, bottom), V)

    rho = fem.Function(V)
    A0 = reduced_amplitude_guess(h, delta, branch) if A_guess is None else A_guess
    rho.interpolate(lambda x: 1 - A0 * np.sin(np.pi * x[0] / (2 * h)))
    delta_c = fem.Constant(msh, PETSc.ScalarType(delta))
    F = steady_residual(rho, ufl.TestFunction(V), delta_c)
    newton = NewtonSolver(F, rho, [bc], rtol=rtol, atol=1e-14, max_it=max_it,
                          prefix="column_rho_")
    try:
        record = newton.solve()
    except Exception as exc:
        raise ColumnError(f"no steady column at h={h}, delta={delta}: {exc}") from exc
    finally:
        newton.destroy()

    integral = lambda expr: fem.assemble_scalar(fem.form(expr * ufl.dx))  # noqa: E731
    A = 2 / h * integral((1 - rho) * mode)
    if not A > 1e-9:
        raise ColumnError(f"Newton converged to the solid state ρ ≡ 1 (A = {A:.2e}) at h={h}, "
                          f"delta={delta}: no fluidized column from this guess")

    # x-momentum of the Stokes weak form on the column (divided by η).
    G_over_eta = fem.Constant(msh, PETSc.ScalarType(G / eta))
    vx, w = ufl.TrialFunction(V), ufl.TestFunction(V)
    a = vx.dx(0) * w.dx(0) * ufl.dx
    L = G_over_eta * (1 - rho) * (h_c - z) * w.dx(0) * ufl.dx
    bc_v = fem.dirichletbc(PETSc.ScalarType(0), fem.locate_dofs_topological(V, 0, bottom), V)
    u = _direct_solve(a, L, [bc_v], V)

    Jx = integral(u)
    misfit_l2 = math.sqrt(integral(((1 - rho) - A * mode) ** 2) / integral((A * mode) ** 2))
    zc = V.tabulate_dof_coordinates()[:, 0]
    order = np.argsort(zc)
    zs, rhos = zc[order], rho.x.array[order].copy()
    misfit_max = float(np.max(np.abs(rhos - (1 - A * np.sin(np.pi * zs / (2 * h))))) / A)
    return ColumnState(h=h, delta=delta, G=G, eta=eta, A=float(A), Jx=float(Jx),
                       Jx_over_h3A=float(Jx / (h**3 * A)), ansatz_misfit=float(misfit_l2),
                       ansatz_misfit_max=misfit_max, z=zs, rho=rhos,
                       vx=u.x.array[order].copy(), newton=record)
