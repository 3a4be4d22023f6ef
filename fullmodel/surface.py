r"""The free surface z = h(x, y, t): depth-integrated fluxes and the kinematic equation.

    ∂t h = -∇·J,   J = ∫_0^h (vx, vy) dz                  (MODEL.md, paper eq. 15)

``h`` lives on the chute's structured column grid, the (nx+1)×(ny+1) vertices of the
base triangulation (column ``i + (nx+1) j``), replicated on every rank: it is 2D and
small.  Its discretization is the P1 Galerkin method on the base triangulation with
the consistent P1 mass matrix, its fluxes computed *exactly* from the 3D velocity:

Column integrals.  The chute mesh is column-structured (every tetrahedron lies in
the prism over one base triangle), so the 3D P1 hat functions φ_n of the nodes of
column i sum to the extruded 2D hat ψ_i(x, y).  Hence, for any 3D field f,

    Σ_{n ∈ column i} ∫_Ω f φ_n dV = ∫_Ω f ψ_i dV = ∫_A (∫_0^h f dz) ψ_i dA ,

and with ∇ψ_i (no z-component) likewise ∫_Ω v·∇ψ_i dV = ∫_A J·∇ψ_i dA, exactly
(the quadrature is exact for P2 × P1 on the affine cells; no projection of v).

Weak form.  For every column i (test function ψ_i)

    Σ_j M_ij ∂t h_j = R_i := ∫_A J·∇ψ_i dA - ∫_outlet Jx ψ_i dy ,   M_ij = ∫_A ψ_i ψ_j dA,

(the side walls carry no flux, vy = 0).  With periodic sides the columns of the line
y = Ly are the images of those of y = 0: every column vector (R, M) is folded onto the
sources (ψ_i + ψ_image is the periodic hat) and the images take their sources'
values; Σ_i R_i and the mass balance below are unchanged.  The inlet columns are
Dirichlet (h = h0, the inflowing column state), so their equation is replaced by
∂t h_i = 0 and their residuals are the inlet flux, Q_in = Σ_{i ∈ inlet} ((M ∂t h)_i - R_i)
(the reaction flux).  Because Σ_i ψ_i = 1, Σ_i R_i = -Q_out exactly, so

    d/dt ∫ h dA = Σ_ij M_ij ∂t h_j = Q_in - Q_out ,     Q_out = ∫_outlet Jx dy ,

to round-off: the scheme conserves mass by construction.  The time loop checks it
every step against the *3D mesh volume* (which equals ∫ h dA of the P1 interpolant
of h) and against the outlet flux integrated over the 3D outlet face, independent
computations of the same numbers.

Damping.  The central fluxes leave the odd-even (2Δx) mode of the kinematic wave
undamped (a forced inlet excites it); :meth:`FreeSurface.hyperdiffusion` adds a
conservative fourth-difference term along x, scaled with the kinematic wave speed
(``time.hyperdiffusion`` ξ; 0 switches it off).  It sums to zero over the grid, so
the mass balance stays exact.

Why this and not a finite-volume scheme: it needs no reconstruction of J at faces
(the column integrals are exact weak fluxes), it is second order on the grid on
which the mesh moves, and the same column sums give the diagnostic fields J and
A(x, y) as lumped L2 projections.  Its weakness is that of central differences for
the kinematic wave ∂t h + c ∂x h: no numerical damping; forward Euler would amplify
each mode by (1 + ν² sin²)^(1/2) per step, so the time loop uses second-order
Adams–Bashforth (growth O(ν⁴) per step) and a CFL limit on ν = c Δt/Δx.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.sparse as sp
import ufl
from dolfinx import fem
from dolfinx.fem import petsc as fem_petsc
from mpi4py import MPI
from petsc4py import PETSc
from scipy.sparse.linalg import splu

from geometry import Chute, Tags


@dataclasses.dataclass(frozen=True)
class SurfaceFluxes:
    """The fluxes of one velocity field, per column (replicated arrays of length ncol)."""

    residual: np.ndarray  # R_i (Dirichlet inlet columns included), length²·velocity
    Jx: np.ndarray  # lumped projection of J = ∫ vx dz on the column grid
    Jy: np.ndarray
    outlet: float  # Q_out = ∫_outlet ∫ vx dz dy, through the 3D outlet face
    inlet_face: float  # ∫_inlet ∫ vx dz dy through the 3D inlet face (the prescribed flux)


class ColumnGrid:
    """The structured column grid of a chute and exact column sums of 3D P1 forms.

    ``column_sum(form)`` assembles a linear form with the 3D P1 test function
    ``self.phi`` and adds up the entries of each column's nodes, on every rank
    (owned dofs only, then an allreduce): the value for column i is the form with
    the extruded hat ψ_i as test function.
    """

    def __init__(self, chute: Chute, periodic: bool = False, periodic_x: bool = False):
        self.chute = chute
        self.nx, self.ny, self.Lx, self.Ly = chute.nx, chute.ny, chute.Lx, chute.Ly
        self.ncol = (self.nx + 1) * (self.ny + 1)
        self.dx, self.dy = self.Lx / self.nx, self.Ly / self.ny
        col = np.arange(self.ncol)
        self.i, self.j = col % (self.nx + 1), col // (self.nx + 1)
        self.x, self.y = self.i * self.dx, self.j * self.dy
        msh = chute.msh
        self.V1 = fem.FunctionSpace(msh, ("Lagrange", 1))
        self.phi = ufl.TestFunction(self.V1)
        self.node_of_dof = chute.node_of_p1_dof(self.V1)
        n_owned = self.V1.dofmap.index_map.size_local
        self._owned_columns = chute.column[self.node_of_dof[:n_owned]]
        self._n_owned = n_owned
        self.ds = chute.ds()
        self.mass = self.column_sum(fem.form(self.phi * self.ds(Tags.BOTTOM)))  # m_i = ∫ ψ_i dA
        self.inlet = self.i == 0
        self.outlet = self.i == self.nx
        # Periodic sides (and ends): source_of[i] is column i itself, or for an image on
        # y = Ly (x = Lx) the column it wraps to on y = 0 (x = 0).
        self.periodic_x, self.periodic_y = bool(periodic_x), bool(periodic)
        self.periodic = self.periodic_y or self.periodic_x
        wrap_j = (self.j == self.ny) & bool(periodic)
        wrap_i = (self.i == self.nx) & self.periodic_x
        self.image = wrap_i | wrap_j
        self.source_of = np.where(wrap_i, 0, self.i) + (self.nx + 1) * np.where(wrap_j, 0, self.j)
        # The lumped masses of the unknowns (the images' set to 1: they are not divided).
        self.folded_mass = np.where(self.image, 1.0, self.fold(self.mass))

    def fold(self, values: np.ndarray) -> np.ndarray:
        """Pᵀ v: column sums of the images added onto their sources (images 0)."""
        if not self.periodic:
            return values
        return np.bincount(self.source_of, weights=values, minlength=self.ncol)

    def expand(self, values: np.ndarray) -> np.ndarray:
        """P v: the images take their sources' values."""
        return values[self.source_of] if self.periodic else values

    def lumped(self, sums: np.ndarray) -> np.ndarray:
        """The lumped projection of column sums, Σ/m (folded with periodic sides)."""
        return self.expand(self.fold(sums) / self.folded_mass)

    @property
    def comm(self) -> MPI.Comm:
        return self.chute.comm

    def column_sum(self, form) -> np.ndarray:
        """Σ over each column's nodes of the assembled P1 vector of ``form`` (collective)."""
        b = fem_petsc.assemble_vector(form)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        local = np.bincount(self._owned_columns, weights=b.array_r[: self._n_owned],
                            minlength=self.ncol)
        b.destroy()
        return self.comm.allreduce(local, op=MPI.SUM)

    def integral(self, values: np.ndarray) -> float:
        """∫ f dA of the P1 interpolant of column values (lumped = consistent for ∫)."""
        return float(self.mass @ values)

    def at_p1_dofs(self, values: np.ndarray) -> np.ndarray:
        """Column values spread to the local dofs of the 3D P1 space (constant in z)."""
        return values[self.chute.column[self.node_of_dof]]

    def as_grid(self, values: np.ndarray) -> np.ndarray:
        """Column values as an array of shape (ny+1, nx+1), [j, i]."""
        return np.asarray(values).reshape(self.ny + 1, self.nx + 1)


class SurfaceFluxForms:
    """Compiled column-sum forms of a velocity ``u`` and order parameter ``rho``.

    ``h`` is the 3D P1 function holding the surface height (constant along columns).
    The amplitude is the projection on the thin-layer ansatz,
    A = (2/h) ∫_0^h (1 - ρ) sin(πz/2h) dz, column by column.
    """

    def __init__(self, grid: ColumnGrid, u, rho, h):
        self.grid = grid
        phi, ds = grid.phi, grid.ds
        z = ufl.SpatialCoordinate(grid.chute.msh)[2]
        self._residual = fem.form((u[0] * phi.dx(0) + u[1] * phi.dx(1)) * ufl.dx)
        self._outlet_weighted = fem.form(u[0] * phi * ds(Tags.OUTLET))
        self._Jx = fem.form(u[0] * phi * ufl.dx)
        self._Jy = fem.form(u[1] * phi * ufl.dx)
        self._outlet = fem.form(u[0] * ds(Tags.OUTLET))
        self._inlet = fem.form(u[0] * ds(Tags.INLET))
        md = {"quadrature_degree": 6}
        self._amplitude = fem.form(2 / h * (1 - rho) * ufl.sin(math.pi * z / (2 * h)) * phi
                                   * ufl.dx(metadata=md))
        self._volume = fem.form(fem.Constant(grid.chute.msh, PETSc.ScalarType(1.0)) * ufl.dx)

    def _scalar(self, form) -> float:
        return self.grid.comm.allreduce(fem.assemble_scalar(form), op=MPI.SUM)

    def fluxes(self) -> SurfaceFluxes:
        g = self.grid
        residual = g.column_sum(self._residual)
        outlet = inlet_face = 0.0  # periodic ends: x = Lx is a seam, nothing leaves
        if not g.periodic_x:
            residual -= g.column_sum(self._outlet_weighted)
            outlet, inlet_face = self._scalar(self._outlet), self._scalar(self._inlet)
        return SurfaceFluxes(residual=residual, Jx=g.lumped(g.column_sum(self._Jx)),
                             Jy=g.lumped(g.column_sum(self._Jy)), outlet=outlet,
                             inlet_face=inlet_face)

    def amplitude(self) -> np.ndarray:
        """A(x, y) at the columns (lumped projection of the per-column ansatz amplitude)."""
        return self.grid.lumped(self.grid.column_sum(self._amplitude))

    def volume(self) -> float:
        """The 3D mesh volume ∫_Ω dV (= ∫ h dA of the P1 interpolant of h)."""
        return self._scalar(self._volume)


def base_mass_matrix(grid: ColumnGrid):
    """The consistent P1 mass matrix M_ij = ∫ ψ_i ψ_j dA of the base triangulation (scipy
    CSR, replicated); its row sums are the lumped masses m_i."""
    # Every tetrahedron lies in the prism over one base triangle: its nodes' columns are
    # that triangle's three columns.
    chute = grid.chute
    cell_dofs = grid.V1.dofmap.list.array.reshape(-1, 4)
    cols = np.sort(chute.column[grid.node_of_dof[cell_dofs]], axis=1)
    three = np.column_stack([cols[:, 0], np.where(cols[:, 1] == cols[:, 0], cols[:, 2],
                                                  cols[:, 1]), cols[:, 3]])
    local = np.unique(three, axis=0)
    tri = np.unique(np.concatenate(grid.comm.allgather(local)), axis=0)
    p = np.column_stack([grid.x, grid.y])
    e1, e2 = p[tri[:, 1]] - p[tri[:, 0]], p[tri[:, 2]] - p[tri[:, 0]]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    local = (np.ones((3, 3)) + np.eye(3)) / 12.0
    rows = np.broadcast_to(tri[:, :, None], (len(tri), 3, 3)).ravel()
    cols = np.broadcast_to(tri[:, None, :], (len(tri), 3, 3)).ravel()
    vals = (area[:, None, None] * local).ravel()
    M = sp.csr_matrix((vals, (rows, cols)), shape=(grid.ncol, grid.ncol))
    if not np.allclose(np.asarray(M.sum(axis=1)).ravel(), grid.mass, rtol=1e-12, atol=0):
        raise RuntimeError("the base triangulation does not match the chute's columns")
    return M


def squared_second_difference(H: np.ndarray, axis: int, periodic: bool) -> np.ndarray:
    """L² H along ``axis`` of a column grid, L = DᵀD with D the differences between
    neighbours: no flux past the two end lines, or (``periodic``) periodic differences on
    the unique lines with the seam line (the last, an image) set to 0."""
    V = np.moveaxis(H, axis, 0)
    out = np.zeros_like(V)
    if periodic:
        U = V[:-1]
        L1 = 2 * U - np.roll(U, 1, axis=0) - np.roll(U, -1, axis=0)
        out[:-1] = 2 * L1 - np.roll(L1, 1, axis=0) - np.roll(L1, -1, axis=0)
        return np.moveaxis(out, 0, axis)

    def Dt(v):
        r = np.zeros((v.shape[0] + 1,) + v.shape[1:])
        r[:-1] -= v
        r[1:] += v
        return r

    out = Dt(np.diff(Dt(np.diff(V, axis=0)), axis=0))
    return np.moveaxis(out, 0, axis)


class FreeSurface:
    """h on the column grid with Dirichlet inlet columns; its rate and its mass balance.

    ``mass="consistent"`` (default) solves M ∂t h = R with the P1 mass matrix on the
    free columns; ``"lumped"`` divides by the row sums m_i.  On the alternating
    ("union-jack") triangulation the lumped masses alternate between 2/3 and 4/3 of
    Δx Δy from node to node, which makes a checkerboard of a smooth flux divergence; the
    consistent matrix does not.
    """

    def __init__(self, grid: ColumnGrid, h: np.ndarray, fixed: np.ndarray | None = None,
                 mass: str = "consistent"):
        self.grid = grid
        self.h = np.array(h, dtype=np.float64)
        if self.h.shape != (grid.ncol,):
            raise ValueError(f"h must have one value per column ({grid.ncol},)")
        self.fixed = grid.inlet.copy() if fixed is None else np.asarray(fixed, bool)
        if mass not in ("consistent", "lumped"):
            raise ValueError(f"mass must be 'consistent' or 'lumped', got {mass!r}")
        self.mass_kind = mass
        self.M = base_mass_matrix(grid)
        # The unknowns: free columns that are not images (periodic sides); M folded.
        free = ~self.fixed & ~grid.image
        self._free = free
        M = self.M
        if grid.periodic:
            P = sp.csr_matrix((np.ones(grid.ncol), (np.arange(grid.ncol), grid.source_of)),
                              shape=(grid.ncol, grid.ncol))
            M = (P.T @ M @ P).tocsr()
        self._lu = splu(M[free][:, free].tocsc()) if mass == "consistent" else None

    def hyperdiffusion(self, h: np.ndarray, speed: float, xi: float) -> np.ndarray:
        """The conservative fourth-order damping along x, -γ ΔxΔy w_j (Lₓ² h)_ij, added to R.

        Lₓ = DᵀD, D the differences between x-neighbours on each grid line (no flux past
        the ends; periodic with periodic ends), so Σ_ij of the term is 0 exactly;
        w_j = 1/2 on the lines y = 0, Ly.  γ = ξ c/(16 Δx): the 2Δx mode decays at the
        rate ξ c/Δx, a long wave k at ξ c k⁴ Δx³/16 (for k Δx = 0.2 that is 1e-4 of the
        2Δx rate).  It removes the odd-even (2Δx) mode that the central Galerkin fluxes
        leave undamped.
        """
        g = self.grid
        if xi == 0.0 or speed == 0.0 or g.nx < 2:
            return np.zeros(g.ncol)
        w = np.ones(g.ny + 1)
        w[[0, -1]] = 0.5
        gamma = xi * speed / (16 * g.dx)
        L2 = squared_second_difference(g.as_grid(h), axis=1, periodic=g.periodic_x)
        return (-gamma * g.dx * g.dy * w[:, None] * L2).ravel()

    def hyperdiffusion_y(self, h: np.ndarray, speed: float, xi: float) -> np.ndarray:
        """The same conservative fourth-difference damping across the chute (along y),
        -γ ΔxΔy w_i (L_y² h)_ij with γ = ξ c/(16 Δy): periodic differences with periodic
        sides, no flux past side walls; w_i = 1/2 on the lines x = 0, Lx (none with
        periodic ends, whose seam column gets 0).  It removes a 2Δy mode at ξ c/Δy and
        damps a resolved wave k at ξ c k⁴ Δy³/16; Σ_ij of the term is 0 exactly.
        The central Galerkin fluxes leave the 2Δy mode undamped too, and at the steep
        rim of an emptying trough it grows (``benchmarks/results/saturation/temporal``)."""
        g = self.grid
        if xi == 0.0 or speed == 0.0 or g.ny < 2:
            return np.zeros(g.ncol)
        w = np.ones(g.nx + 1)
        if g.periodic_x:
            w[-1] = 0.0
        else:
            w[[0, -1]] = 0.5
        gamma = xi * speed / (16 * g.dy)
        L2 = squared_second_difference(g.as_grid(h), axis=0, periodic=g.periodic_y)
        return (-gamma * g.dx * g.dy * w[None, :] * L2).ravel()

    def rate(self, fluxes: SurfaceFluxes, damping: np.ndarray | None = None
             ) -> tuple[np.ndarray, float, float]:
        """(∂t h at the columns, Q_in, Q_out): m_i ∂t h_i = R_i (+ damping) off the inlet,
        0 on it; the inlet columns' residuals make the inlet flux."""
        g = self.grid
        R = fluxes.residual if damping is None else fluxes.residual + damping
        R_folded = g.fold(R)
        dhdt = np.zeros_like(R)
        if self._lu is not None:
            dhdt[self._free] = self._lu.solve(R_folded[self._free])
            dhdt = g.expand(dhdt)
            # The inlet flux is the fixed rows' reaction: Σ_fixed ((M ∂t h)_i - R_i) (the
            # fixed set is the same on every line y, so the images' rows are in it).
            Q_in = float((self.M @ dhdt)[self.fixed].sum() - R[self.fixed].sum())
        else:
            dhdt[self._free] = R_folded[self._free] / g.folded_mass[self._free]
            dhdt = g.expand(dhdt)
            Q_in = -float(R[self.fixed].sum())
        return dhdt, Q_in, fluxes.outlet

    def mass(self, h: np.ndarray | None = None) -> float:
        return self.grid.integral(self.h if h is None else h)


class AdamsBashforth2:
    """Variable-step AB2 for ∂t h = F: h⁺ = h + Δt[(1 + r/2) Fⁿ - (r/2) Fⁿ⁻¹], r = Δt/Δt_prev.

    The first step (no history) is forward Euler.  Applied to the mass balance with
    the same weights, it gives the exact change of ∫ h.
    """

    def __init__(self, order: int = 2):
        if order not in (1, 2):
            raise ValueError(f"order must be 1 (forward Euler) or 2 (AB2), got {order}")
        self.order = order
        self.previous: tuple[np.ndarray, float, float] | None = None  # (F, Q, dt)

    def weights(self, dt: float) -> tuple[float, float]:
        if self.previous is None or self.order == 1:
            return 1.0, 0.0
        r = dt / self.previous[2]
        return 1.0 + r / 2, -r / 2

    def increment(self, dt: float, F: np.ndarray, Q: float) -> tuple[np.ndarray, float]:
        """(Δh, Δ∫h) of a step of length dt with the current rate F and net flux Q."""
        a, b = self.weights(dt)
        if b == 0.0:
            return dt * F, dt * Q
        F_old, Q_old, _ = self.previous
        return dt * (a * F + b * F_old), dt * (a * Q + b * Q_old)

    def accept(self, dt: float, F: np.ndarray, Q: float) -> None:
        self.previous = (F.copy(), float(Q), float(dt))
