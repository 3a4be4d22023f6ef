r"""The time-dependent full model on a chute: ρ, Stokes flow and the free surface h.

Equations (MODEL.md): on 0 < z < h(x, y, t)

    ∂t ρ + (v - w)·∇ρ = ∇²ρ + ρ(1 - ρ)(ρ - δ),   δ = δ0 - β ∂x h     (fullmodel.order_parameter)
    -∇·(2η D(v) - p I - (1 - ρ) S) = 0,  ∇·v = 0                    (fullmodel.stokes)
    ∂t h = -∇·J,  J = ∫_0^h (vx, vy) dz                              (fullmodel.surface)

with the mesh following h by column stretching z = ζ h, mesh velocity w = ζ ∂t h ẑ.
Boundary conditions: ρ = 1 and v = 0 on the bottom; ∂n ρ = 0 and the closure's
traction condition on the surface; the inlet (``fullmodel.inlet``) or closed ends;
smooth side walls or periodic sides (``fullmodel.solvers.periodic``: ρ, v, p reduced
to the periodic dofs, h folded on the column grid).

Splitting (Lie, explicit in h, implicit in ρ), one Stokes solve per step, from the
state (ρⁿ, hⁿ) on the mesh of hⁿ:

1. Stokes for ρⁿ on the mesh of hⁿ (inlet data at tⁿ) → vⁿ;
2. the column fluxes of vⁿ → ∂t hⁿ; Δt from the limits of vⁿ and ρⁿ (below);
3. hⁿ⁺¹ = hⁿ + Δt AB2(∂t hⁿ, ∂t hⁿ⁻¹) (forward Euler on the first step);
4. the mesh moves to hⁿ⁺¹, w = ζ (hⁿ⁺¹ - hⁿ)/Δt ẑ;
5. one θ-step (backward Euler by default, Newton) of ρ on the new mesh, advected by
   vⁿ - w (ALE: the nodal values move with the mesh), inlet data at tⁿ⁺¹;
6. the mass balance: the 3D mesh volume after the step against the volume before
   plus Δt times the AB2-weighted net flux Q_in - Q_out.

Time step: Δt = min(growth · Δt_prev, dt_max, and the limits of the current state)

- surface CFL: Δt ≤ cfl / (cx/Δx + cy/Δy), c = max(3|J|/h, c0 |J|/J0): 3|J|/h the
  kinematic wave speed of J ∝ h³ at fixed ρ(ζ) (the instantaneous response of the
  Stokes flux), c0 = dJx/dh of the column state at h0 (A following h; 3.27 against
  2.25 for the default case), scaled with the local flux;
- reaction: Δt ≤ reaction_safety / max|∂R/∂ρ| at the ρ dofs;
- lateral surface diffusion (explicit): Δt ≤ diffusion_safety / max(D (Δx⁻² + Δy⁻²)),
  D = |α1| h² A with α1 = (π³ + 8π - 48)/(2π³) |αy - αz|/η (thin-layer estimate; under
  ``traction_free`` α1 is that minus |αy - αz|/2η, negative: anti-diffusion, whose
  explicit step has the same bound for accuracy).

Solvers (``case.solver``, ``fullmodel.params.Solver``).  ρ enters the Stokes problem only
through its right-hand side, so from step to step the Stokes operator changes only with
the mesh motion, and the ρ Jacobian only a little.  By default (``stokes = "factored"``,
``newton_jacobian = "reuse"``) both factorizations are kept across steps: the Stokes
matrix is reassembled in place and solved by GMRES preconditioned with the MUMPS factors
of an earlier mesh (refactorized by ``rebuild_rule``: by default once a step's Stokes
cost reaches the mean per step since the factorization, or once the surface has moved by
``rebuild_surface_change``·h0),
from the previous step's (v, p); Newton becomes a chord iteration.  The tolerances are
unchanged, so the results agree with fresh factorizations to solver tolerance
(``tests/test_fullmodel_step_solvers.py``); the baseline configuration is
``fullmodel.params.BASELINE_SOLVER``.

A step is rejected and retried with Δt/2 when the ρ Newton solve fails, h would leave
[h_min_factor h0, h_max_factor h0], or the mesh motion is refused; a failed Stokes
solve rolls the state back one step and retries that step with half its Δt.  When
Δt would fall below dt_min or the retries run out, :class:`SimulationError` is raised
(after the last checkpoint was written; it is kept).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import pathlib
import sys
import tempfile
import time

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from common.ansatz import ALPHA1 as ALPHA1_FACTOR
from common.ansatz import TRACTION_FREE_ALPHA1_SHIFT
from common.logs import get_logger
from common.records import ConfigError
from common.serialize import json_dumps
from geometry import MeshMotionError, Tags, build_chute, move_to_surface

from . import checkpoint
from .batch import (
    EXIT_BAD_INPUT,
    EXIT_CHECKPOINTED,
    EXIT_DONE,
    EXIT_FAILED,
    OutputError,
    RunStopped,
    StopControl,
    fault_point,
    rank0_io,
)
from .case import Case, load_sweep
from .column import ColumnError, solve_column
from .flow import SOLVERS as STOKES_SOLVERS
from .flow import wall_bcs
from .inlet import Inlet, InletError, InletMode, InletNoise, inflow_column, p2_interpolate
from .order_parameter import control_parameter, solid_bottom_bc, transient_residual
from .output import RunOutput, write_atomic
from .solvers.newton import NewtonSolver
from .solvers.periodic import PeriodicMap
from .solvers.records import SolverError
from .solvers.stokes_solver import StokesSolver
from .stokes import StokesConstants, stokes_forms, taylor_hood_spaces
from .surface import AdamsBashforth2, ColumnGrid, FreeSurface, SurfaceFluxForms

log = get_logger(__name__)


class SimulationError(RuntimeError):
    """The run cannot continue; ``checkpoint`` names the last checkpoint written (or None)."""

    def __init__(self, message: str, checkpoint=None):
        self.checkpoint = checkpoint
        super().__init__(message + (f"; last checkpoint kept: {checkpoint}" if checkpoint
                                    else "; no checkpoint was written"))


class CaseError(ConfigError):
    """A case that is valid input but physically impossible (exit code 2); the message
    names the key."""


class StepRejected(RuntimeError):
    """One attempt of a step failed; the state is as before the attempt."""


@dataclasses.dataclass(frozen=True)
class StepRecord:
    """What one accepted step did."""

    step: int
    t: float
    dt: float
    attempts: int
    stokes_iterations: int
    stokes_time: float
    stokes_setup_time: float
    newton_iterations: int
    newton_time: float
    mass: float  # ∫ h dA after the step (grid)
    volume: float  # 3D mesh volume after the step
    mass_error: float  # |ΔV - Δt·AB2(Q_in - Q_out)| / V
    Q_in: float  # inlet flux (reaction flux of the Dirichlet columns) at tⁿ
    Q_in_face: float  # ∫ vx over the 3D inlet face at tⁿ
    Q_out: float  # ∫ vx over the 3D outlet face at tⁿ
    limits: dict
    wall: float  # seconds of the step (all attempts)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass
class _Snapshot:
    t: float
    step: int
    h: np.ndarray
    rho: np.ndarray
    ab2: tuple | None
    dt_next: float
    last_dt: float
    last_dt_attempted: float = 0.0


class Simulation:
    """A full-model chute run built from a :class:`fullmodel.case.Case`.

    ``run()`` advances to ``case.time.t_end``; ``advance()`` makes one accepted step.
    ``observers`` get ``start(sim)``, ``step(sim, record)`` and ``end(sim)`` calls
    (``fullmodel.output.RunOutput`` writes files that way).
    """

    def __init__(self, case: Case, comm: MPI.Comm = MPI.COMM_WORLD, observers=(),
                 stop: StopControl | None = None):
        self.case, self.comm = case, comm
        self.observers = list(observers)
        self.stop_control = stop
        ph, m = case.physics, case.mesh
        t0 = time.perf_counter()
        n_col = case.inlet.column_cells
        # Physically impossible cases are refused here, before any file is written (a
        # CaseError, the same on every rank: the column is solved on each).
        try:
            if m.ends == "inflow":
                self.column = inflow_column(case.inlet.J0, ph.delta0, G=ph.G, eta=ph.eta,
                                            n=n_col)
            else:
                self.column = solve_column(case.initial.h0, ph.delta0, G=ph.G, eta=ph.eta,
                                           n=n_col)
        except (InletError, ColumnError) as exc:
            if m.ends == "inflow":
                raise CaseError(f"inlet.J0 = {case.inlet.J0:g}: no fluidized inflow state "
                                f"at physics.delta0 = {ph.delta0:g} carries it ({exc}); "
                                f"raise inlet.J0 or lower physics.delta0") from None
            raise CaseError(f"physics.delta0 = {ph.delta0:g}: no fluidized column state of "
                            f"thickness initial.h0 = {case.initial.h0:g} ({exc}); lower "
                            f"physics.delta0 or raise initial.h0") from None
        self.h0 = h0 = self.column.h
        # Kinematic wave speed of the column state, dJx/dh at h0 (with A following h): the
        # CFL limit uses it where it exceeds the frozen-ρ speed 3J/h.
        self.kinematic_speed0 = 0.0
        if self.column.Jx > 0:
            dh = 1e-4 * h0
            J_plus, J_minus = (solve_column(h0 + s * dh, ph.delta0, G=ph.G, eta=ph.eta,
                                            n=n_col).Jx for s in (1, -1))
            self.kinematic_speed0 = max((J_plus - J_minus) / (2 * dh), 0.0)
        self.chute = chute = build_chute(m.Lx, m.Ly, h0, m.nx, m.ny, m.nz, grading=m.grading,
                                         comm=comm, diagonal=m.diagonal)
        msh = chute.msh
        periodic = m.sides == "periodic"
        self.grid = grid = ColumnGrid(chute, periodic=periodic)

        # Fields.
        self.V, self.Q = taylor_hood_spaces(msh)
        self.Vrho = fem.FunctionSpace(msh, ("Lagrange", 2))
        # Periodic sides: the dofs on y = Ly are paired now, on the uniform mesh.
        self.periodic = ((PeriodicMap(self.V, m.Ly), PeriodicMap(self.Q, m.Ly),
                          PeriodicMap(self.Vrho, m.Ly)) if periodic else None)
        self.u = fem.Function(self.V, name="velocity")
        self.p = fem.Function(self.Q, name="pressure")
        self.rho = fem.Function(self.Vrho, name="rho")
        self.rho_old = fem.Function(self.Vrho, name="rho_old")
        self.h_fun = fem.Function(grid.V1, name="h")
        self.w_z = fem.Function(grid.V1, name="mesh_velocity_z")
        self._zeta_p1 = chute.zeta[grid.node_of_dof]

        # Boundary conditions: smooth side walls (unless periodic); closed ends unless the
        # chute has an inlet.
        walls = (() if periodic else ("sides",)) + (() if m.ends == "inflow" else ("ends",))
        v_bcs = wall_bcs(self.V, chute, walls)
        rho_bcs = [solid_bottom_bc(self.Vrho, chute.facets(Tags.BOTTOM))]
        self.inlet = None
        if m.ends == "inflow":
            if case.inlet.forcing == "mode":
                noise = InletMode(m.Ly, case.inlet.forcing_mode)
            else:
                noise = InletNoise(m.Ly, seed=case.inlet.seed, modes=case.inlet.modes,
                                   correlation_time=case.inlet.correlation_time,
                                   periodic=periodic)
            self.inlet = Inlet(chute, self.column, self.Vrho, self.V, eps=case.inlet.eps,
                               noise=noise)
            v_bcs.append(self.inlet.v_bc)
            rho_bcs.append(self.inlet.rho_bc)
            fixed = grid.inlet.copy()
        else:
            fixed = np.zeros(grid.ncol, bool)

        # Stokes.
        self.constants = StokesConstants(msh, ph)
        a, L = stokes_forms(self.V, self.Q, self.rho, self.h_fun, self.constants,
                            chute.ds()(Tags.SURFACE))
        sp = case.solver
        method = STOKES_SOLVERS[sp.stokes]
        opts = {} if method == "mumps" else {"ksp_rtol": sp.rtol}
        if method == "factored" and sp.blr_tolerance > 0:
            opts |= {"mat_mumps_icntl_35": 1, "mat_mumps_cntl_7": sp.blr_tolerance}
        self.stokes = StokesSolver(self.V, self.Q, a, L, v_bcs, self.constants.eta,
                                   method=method, options=opts, prefix="sim_stokes_",
                                   periodic=None if self.periodic is None else self.periodic[:2],
                                   warm_start=sp.warm_start,
                                   reuse_preconditioner=sp.reuse_preconditioner,
                                   rebuild_iterations=sp.rebuild_iterations,
                                   rebuild_rule=sp.rebuild_rule)
        self._h_factorized = None  # the surface of the factorization in use ('factored')

        # Order parameter (ALE θ-step).
        c = lambda value: fem.Constant(msh, PETSc.ScalarType(value))  # noqa: E731
        self.delta0, self.beta, self.dt_c = c(ph.delta0), c(ph.beta), c(1.0)
        delta = control_parameter(self.delta0, self.beta, self.h_fun)
        self.advecting = self.u - ufl.as_vector([0, 0, self.w_z])
        F = transient_residual(self.rho, self.rho_old, ufl.TestFunction(self.Vrho), self.dt_c,
                               delta, self.advecting, theta=case.time.theta)
        self.newton = NewtonSolver(F, self.rho, rho_bcs, rtol=sp.newton_rtol,
                                   atol=1e-13, max_it=sp.newton_max_it,
                                   jacobian=sp.newton_jacobian,
                                   reuse_iterations=sp.newton_reuse_iterations,
                                   prefix="sim_rho_",
                                   periodic=None if self.periodic is None else self.periodic[2])

        # Free surface.
        self.forms = SurfaceFluxForms(grid, self.u, self.rho, self.h_fun)
        self.surface = FreeSurface(grid, np.full(grid.ncol, h0), fixed)
        self.ab2 = AdamsBashforth2(order=2 if case.time.scheme == "ab2" else 1)

        self.rho_keys = checkpoint.rho_dof_keys(self.Vrho, self.chute, self.h0)

        # Initial state: the column profile in ζ, on the (perturbed) surface.
        ini = case.initial
        h_init = h0 * (1 + ini.amplitude * np.cos(ini.mode_x * np.pi * grid.x / m.Lx)
                       * np.cos(ini.mode_y * np.pi * grid.y / m.Ly))
        h_init[fixed] = h0
        tp = case.time
        lo, hi = tp.h_min_factor * h0, tp.h_max_factor * h0
        if not (h_init.min() >= lo and h_init.max() <= hi):
            raise CaseError(f"initial.amplitude = {ini.amplitude:g}: the initial surface "
                            f"spans [{h_init.min():.4g}, {h_init.max():.4g}], outside "
                            f"[time.h_min_factor, time.h_max_factor]·h0 = [{lo:.4g}, "
                            f"{hi:.4g}], where every step would be rejected")
        self.surface.h = h_init
        try:
            self._move_mesh(h_init)
        except MeshMotionError as exc:
            raise CaseError(f"initial.amplitude = {ini.amplitude:g} (mode_x = {ini.mode_x}, "
                            f"mode_y = {ini.mode_y}): the initial surface inverts or "
                            f"collapses the mesh: {exc}") from None
        self._set_rho_from_column()

        self.t, self.step_count, self.last_dt = 0.0, 0, 0.0
        self.dt_next = case.time.dt_initial
        self.flow_current = False
        self.fluxes = None
        self.stokes_record = None
        self._previous: _Snapshot | None = None
        self.volume = self.forms.volume()
        self.last_checkpoint = None
        self.last_checkpoint_step = None
        self.restart_attrs: dict = {}
        self.records: list[StepRecord] = []
        self.mass_error_max = 0.0
        self.setup_time = time.perf_counter() - t0
        log.info("simulation set up in %.2f s: h0 = %.6g, %d Stokes DOFs, %d ρ DOFs, %d ranks",
                 self.setup_time, h0, self.stokes.dofs,
                 self.Vrho.dofmap.index_map.size_global, comm.size)

    # -- state ------------------------------------------------------------------------------
    def _move_mesh(self, h: np.ndarray) -> None:
        """Stretch the columns to h (raises MeshMotionError, mesh unchanged) and update h."""
        move_to_surface(self.chute, h[self.chute.column])
        self.h_fun.x.array[:] = self.grid.at_p1_dofs(h)
        self.h_fun.x.scatter_forward()

    def _set_rho_from_column(self) -> None:
        """ρ at every dof = the column profile at the dof's ζ (stretched to its column).

        ζ is linear on every cell (the P1 interpolant of the nodes' ζ), so its P2
        interpolant gives the exact ζ of every P2 dof.
        """
        zeta = fem.Function(self.grid.V1)
        zeta.x.array[:] = self._zeta_p1
        self.rho.interpolate(zeta)
        self.rho.x.array[:] = p2_interpolate(self.rho.x.array * self.h0, self.column.z,
                                             self.column.rho)
        self.rho.x.scatter_forward()

    def _snapshot(self) -> _Snapshot:
        return _Snapshot(self.t, self.step_count, self.surface.h.copy(), self.rho.x.array.copy(),
                         None if self.ab2.previous is None else
                         tuple(np.copy(v) for v in self.ab2.previous),
                         self.dt_next, self.last_dt)

    def _restore(self, s: _Snapshot) -> None:
        self.t, self.step_count = s.t, s.step
        self.surface.h = s.h.copy()
        self._move_mesh(s.h)
        self.rho.x.array[:] = s.rho
        self.rho.x.scatter_forward()
        self.ab2.previous = None if s.ab2 is None else (s.ab2[0].copy(), float(s.ab2[1]),
                                                        float(s.ab2[2]))
        self.dt_next, self.last_dt = s.dt_next, s.last_dt
        self.volume = self.forms.volume()
        self.flow_current = False

    # -- pieces of a step -----------------------------------------------------------------
    def solve_flow(self):
        """Stokes for the current ρ and h (inlet data at the current time)."""
        if self.inlet is not None:
            self.inlet.set_time(self.t)
        # The mesh has moved since the last solve: a new operator ('factored': the
        # factorization is kept until the surface has moved by rebuild_surface_change·h0).
        h = self.surface.h
        moved = (self._h_factorized is None or float(np.max(np.abs(
            h - self._h_factorized), initial=0.0)) > self.case.solver.rebuild_surface_change
            * self.h0)
        factorizations = self.stokes.factorizations
        self.stokes.update_operator(rebuild="surface" if moved else False)
        if self.stokes.factorizations > factorizations:
            self._h_factorized = h.copy()
        self.stokes_record = self.stokes.solve(self.u, self.p)
        self.fluxes = self.forms.fluxes()
        self.flow_current = True
        for obs in self.observers:
            if hasattr(obs, "flow"):
                obs.flow(self)
        return self.stokes_record

    def limits(self) -> dict:
        """The time-step limits of the current state (needs the current flow)."""
        tp, ph, g = self.case.time, self.case.physics, self.grid
        h = self.surface.h
        Jx, Jy = np.abs(self.fluxes.Jx), np.abs(self.fluxes.Jy)
        scale = self.kinematic_speed0 / self.column.Jx if self.column.Jx > 0 else 0.0
        cx = np.max(np.maximum(3 * Jx / h, scale * Jx))
        cy = np.max(np.maximum(3 * Jy / h, scale * Jy))
        self._speed_x = float(cx)
        rate = cx / g.dx + cy / g.dy
        out = {"cfl": tp.cfl / rate if rate > 0 else math.inf}
        r = self.rho.x.array
        d = ph.delta0
        dR = np.abs((1 - r) * (r - d) - r * (r - d) + r * (1 - r))
        dR_max = self.comm.allreduce(float(dR.max()) if dR.size else 0.0, op=MPI.MAX)
        out["reaction"] = tp.reaction_safety / dR_max if dR_max > 0 else math.inf
        alpha1 = ALPHA1_FACTOR * abs(ph.alpha_y - ph.alpha_z) / ph.eta
        if ph.closure == "traction_free":  # its α1 is the paper's minus αy/2η (measured)
            alpha1 = (abs(ALPHA1_FACTOR + TRACTION_FREE_ALPHA1_SHIFT)
                      * abs(ph.alpha_y - ph.alpha_z) / ph.eta)
        if alpha1 > 0:
            A = np.abs(self.forms.amplitude())
            D = alpha1 * h**2 * A
            out["diffusion"] = tp.diffusion_safety / max(np.max(D) * (g.dx**-2 + g.dy**-2),
                                                         1e-300)
        else:
            out["diffusion"] = math.inf
        return out

    def _attempt(self, dt: float, dhdt: np.ndarray, Q: float):
        """Steps 3-6 of the splitting with step dt; StepRejected leaves the state unchanged."""
        tp = self.case.time
        dh, dM = self.ab2.increment(dt, dhdt, Q)
        h_old = self.surface.h
        h_new = h_old + dh
        lo, hi = tp.h_min_factor * self.h0, tp.h_max_factor * self.h0
        if not (np.all(np.isfinite(h_new)) and h_new.min() >= lo and h_new.max() <= hi):
            raise StepRejected(f"h would leave [{lo:.4g}, {hi:.4g}]: range "
                               f"[{np.nanmin(h_new):.4g}, {np.nanmax(h_new):.4g}]")
        try:
            self._move_mesh(h_new)
        except MeshMotionError as exc:
            raise StepRejected(f"mesh motion refused: {exc}") from None
        self.w_z.x.array[:] = self._zeta_p1 * self.grid.at_p1_dofs(dh / dt)
        self.w_z.x.scatter_forward()
        if self.inlet is not None:
            self.inlet.set_time(self.t + dt)
        self.rho_old.x.array[:] = self.rho.x.array
        self.dt_c.value = dt
        try:
            newton = self.newton.solve()
        except SolverError as exc:
            self.rho.x.array[:] = self.rho_old.x.array
            self.rho.x.scatter_forward()
            self._move_mesh(h_old)
            raise StepRejected(f"order-parameter Newton failed: {exc}") from None
        return h_new, dM, newton

    def advance(self, t_end: float | None = None) -> StepRecord:
        """One accepted step (with retries), not beyond ``t_end`` (default: the case's);
        raises SimulationError when it cannot."""
        tp = self.case.time
        t_end = tp.t_end if t_end is None else t_end
        wall0 = time.perf_counter()
        attempts = 0
        while True:
            if not self.flow_current:
                try:
                    self.solve_flow()
                except SolverError as exc:
                    attempts += 1
                    if self._previous is None or attempts > tp.max_retries:
                        raise SimulationError(f"Stokes failed at t = {self.t:.6g}: {exc}",
                                              self.last_checkpoint) from None
                    log.warning("Stokes failed at t = %.6g (%s); redoing the previous step "
                                "with half its step", self.t, exc)
                    previous = self._previous
                    self._restore(previous)
                    if self.records:
                        self.records.pop()  # that step is redone
                    self.dt_next = 0.5 * previous.last_dt_attempted
                    self._previous = None
                    continue
            limits = self.limits()
            remaining = t_end - self.t
            dt = min(self.dt_next, tp.dt_max, *limits.values(), remaining)
            if 0 < remaining - dt < 0.25 * dt:  # no sliver of a last step
                dt = remaining / 2
            fault_point("step")
            damping = self.surface.hyperdiffusion(self.surface.h, self._speed_x,
                                                  tp.hyperdiffusion)
            dhdt, Q_in, Q_out = self.surface.rate(self.fluxes, damping)
            Q = Q_in - Q_out
            snapshot = self._snapshot()
            newton = None
            for _ in range(tp.max_retries + 1):
                if dt < tp.dt_min and dt < remaining:  # the final remainder may be short
                    break
                attempts += 1
                try:
                    h_new, dM, newton = self._attempt(dt, dhdt, Q)
                    break
                except StepRejected as exc:
                    log.warning("step %d at t = %.6g rejected with dt = %.4g: %s",
                                self.step_count + 1, self.t, dt, exc)
                    dt *= 0.5
            if newton is None:
                self.checkpoint_now()
                raise SimulationError(f"cannot continue at t = {self.t:.6g} (step "
                                      f"{self.step_count}): the step fell below dt_min = "
                                      f"{tp.dt_min:g} or the retries ran out",
                                      self.last_checkpoint)
            break

        snapshot.last_dt_attempted = dt
        self._previous = snapshot
        volume_before = self.volume
        self.volume = self.forms.volume()
        mass_error = abs(self.volume - volume_before - dM) / self.volume
        self.mass_error_max = max(self.mass_error_max, mass_error)
        if mass_error > tp.mass_tolerance:
            log.warning("mass balance off by %.3e (relative) at step %d", mass_error,
                        self.step_count + 1)
        self.ab2.accept(dt, dhdt, Q)
        self.surface.h = h_new
        self.t += dt
        self.step_count += 1
        self.last_dt = dt
        self.dt_next = min(tp.growth * dt, tp.dt_max)
        self.flow_current = False
        s = self.stokes_record
        record = StepRecord(
            step=self.step_count, t=self.t, dt=dt, attempts=attempts,
            stokes_iterations=s.iterations, stokes_time=s.solve_time,
            stokes_setup_time=s.setup_time, newton_iterations=newton.iterations,
            newton_time=newton.solve_time, mass=self.surface.mass(), volume=self.volume,
            mass_error=mass_error, Q_in=Q_in, Q_in_face=self.fluxes.inlet_face, Q_out=Q_out,
            limits={k: float(v) for k, v in limits.items()},
            wall=time.perf_counter() - wall0)
        self.records.append(record)
        return record

    # -- the run ----------------------------------------------------------------------------
    def checkpoint_now(self) -> None:
        for obs in self.observers:
            if hasattr(obs, "checkpoint"):
                self.last_checkpoint = obs.checkpoint(self)

    def _stop_reason(self) -> str | None:
        """Collective: why the run must stop at this step boundary (a signal or the
        wall-time budget), or None."""
        if self.stop_control is None:
            return None
        cost = max((getattr(obs, "checkpoint_wall", 0.0) for obs in self.observers),
                   default=0.0)
        return self.stop_control.should_stop(self.comm, [r.wall for r in self.records],
                                             cost)

    def remaining_wall(self, t_end: float, window: int = 5) -> float | None:
        """Seconds to t_end at the recent pace (wall per simulated time of the last
        ``window`` steps), or None before the first step."""
        recent = self.records[-window:]
        simulated = sum(r.dt for r in recent)
        if not recent or simulated <= 0:
            return None
        return max(t_end - self.t, 0.0) * sum(r.wall for r in recent) / simulated

    def run(self, t_end: float | None = None) -> dict:
        """Advance to t_end (default: the case's); returns a summary dict.

        Raises SimulationError (cannot continue), OutputError (a file could not be
        written) or RunStopped (a stop request of ``stop_control``: checkpointed at a
        step boundary), on every rank alike."""
        tp = self.case.time
        t_end = tp.t_end if t_end is None else t_end
        wall0 = time.perf_counter()
        every = self.case.output.log_interval
        try:
            for obs in self.observers:
                obs.start(self)
            while self.t < t_end * (1 - 1e-12):
                if self.step_count >= tp.max_steps:
                    self.checkpoint_now()
                    raise SimulationError(f"max_steps = {tp.max_steps} reached at t = "
                                          f"{self.t:.6g}", self.last_checkpoint)
                record = self.advance(t_end)
                for obs in self.observers:
                    obs.step(self, record)
                if record.step % every == 0:
                    left = self.remaining_wall(t_end)
                    log.info("t = %.5g  step %d  dt %.3g  Stokes %d its  Newton %d its  "
                             "mass err %.1e  wall %.1f s  left ~%s", record.t, record.step,
                             record.dt, record.stokes_iterations, record.newton_iterations,
                             record.mass_error, time.perf_counter() - wall0,
                             _duration(left))
                if self.t < t_end * (1 - 1e-12):
                    reason = self._stop_reason()
                    if reason is not None:
                        for obs in self.observers:
                            if hasattr(obs, "stop"):
                                obs.stop(self)
                        if self.last_checkpoint_step != self.step_count:
                            self.checkpoint_now()
                        log.warning("stopping at t = %.6g, step %d: %s; checkpoint %s",
                                    self.t, self.step_count, reason, self.last_checkpoint)
                        raise RunStopped(reason, self.last_checkpoint)
        except (SimulationError, OutputError):
            for obs in self.observers:
                if hasattr(obs, "abort"):
                    obs.abort(self)
            raise
        for obs in self.observers:
            obs.end(self)
        return self.summary(wall=time.perf_counter() - wall0)

    def summary(self, wall: float | None = None) -> dict:
        recs = self.records
        return {
            "t": self.t, "steps": self.step_count, "h0": self.h0, "column_A": self.column.A,
            "column_Jx": self.column.Jx, "mass_error_max": self.mass_error_max,
            "h_min": float(self.surface.h.min()), "h_max": float(self.surface.h.max()),
            "stokes_iterations_mean": float(np.mean([r.stokes_iterations for r in recs]))
            if recs else 0.0,
            "rejected_attempts": int(sum(r.attempts - 1 for r in recs)),
            "stokes_dofs": self.stokes.dofs, "ranks": self.comm.size,
            "stokes_factorizations": self.stokes.factorizations,
            "stokes_rebuilds": dict(self.stokes.rebuild_reasons),
            "setup_time": self.setup_time, "wall": wall,
        }

    # -- checkpoint and restart (fullmodel.checkpoint) ---------------------------------------
    def write_checkpoint(self, path, extra: dict | None = None) -> None:
        """See :func:`fullmodel.checkpoint.write_checkpoint` (collective)."""
        checkpoint.write_checkpoint(self, path, extra)

    def read_checkpoint(self, path) -> None:
        """See :func:`fullmodel.checkpoint.read_checkpoint`."""
        checkpoint.read_checkpoint(self, path)

    def rho_by_key(self) -> tuple[np.ndarray, np.ndarray]:
        """(keys, ρ) of all dofs, sorted by key, on every rank (for comparisons)."""
        n_owned = self.Vrho.dofmap.index_map.size_local
        keys = np.concatenate(self.comm.allgather(self.rho_keys[:n_owned]))
        values = np.concatenate(self.comm.allgather(self.rho.x.array[:n_owned]))
        order = np.argsort(keys)
        return keys[order], values[order]

    # -- diagnostics -------------------------------------------------------------------------
    def column_fields(self) -> dict:
        """h, A, Jx, Jy on the column grid, shape (ny+1, nx+1) each (needs the flow)."""
        if not self.flow_current:
            self.solve_flow()
        g = self.grid
        return {"h": g.as_grid(self.surface.h), "A": g.as_grid(self.forms.amplitude()),
                "Jx": g.as_grid(self.fluxes.Jx), "Jy": g.as_grid(self.fluxes.Jy)}


def run_case(case, *, restart=False, overwrite=False, comm=MPI.COMM_WORLD,
             stop: StopControl | None = None) -> tuple[int, dict | None, str | None]:
    """Run a validated case into ``case.output.directory`` (``fullmodel.output``):
    (exit code, the summary, the error message or None), the same on every rank.

    Exit codes (``fullmodel.batch``): 0 done, 1 failed (SimulationError, or an output
    file that could not be written), 2 a physically impossible case or a checkpoint that
    does not fit it (nothing written), 75 stopped by ``stop`` after a checkpoint."""

    writer = RunOutput(case.output.directory, overwrite=overwrite, restart=restart)
    try:
        sim = Simulation(case, comm=comm, observers=[writer], stop=stop)
        if restart:
            path = pathlib.Path(case.output.directory) / "checkpoint.h5"
            try:
                sim.read_checkpoint(path)
            except (ValueError, KeyError, OSError) as exc:
                raise ConfigError(f"--restart: {path}: {exc}") from None
    except ConfigError as exc:
        return EXIT_BAD_INPUT, None, str(exc)
    try:
        summary = sim.run()
    except (SimulationError, OutputError) as exc:
        return EXIT_FAILED, sim.summary(), str(exc)
    except RunStopped as exc:
        return EXIT_CHECKPOINTED, sim.summary() | {"stopped": exc.reason}, str(exc)
    summary["output"] = str(case.output.directory)
    return EXIT_DONE, summary, None


def _duration(seconds: float | None) -> str:
    if seconds is None or not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}"


def write_sweep_table(base) -> None:
    """``summary.csv`` and ``summary.json`` of every finished run under ``base`` (rank 0)."""
    base = pathlib.Path(base)
    rows = []
    for f in sorted(base.glob("run_*/summary.json")):
        rows.append(json.loads(f.read_text()))
    if not rows:
        return
    columns = list(dict.fromkeys(k for r in rows for k in r))
    tmp = base / "summary.csv.tmp"
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns)
        w.writeheader()
        for r in rows:
            w.writerow(r)
    os.replace(tmp, base / "summary.csv")
    (base / "summary.json.tmp").write_text(json_dumps(rows, indent=1, default=float))
    os.replace(base / "summary.json.tmp", base / "summary.json")


_STATUS = {0: "done", 1: "failed", 2: "invalid", 75: "checkpointed"}


def _writable(directory) -> str | None:
    """Why the output folder cannot be written (None if it can): a file is created and
    removed in its nearest existing ancestor (permission bits do not tell for root)."""
    p = pathlib.Path(directory).absolute()
    while not p.exists():
        p = p.parent
    if not p.is_dir():
        return f"{p} is not a folder"
    try:
        fd, probe = tempfile.mkstemp(prefix=".chuteflow-probe-", dir=p)
    except OSError as exc:
        return f"{p} is not writable (a read-only disk or no permission: {exc})"

    os.close(fd)
    os.unlink(probe)
    return None


def _finished(directory) -> bool:
    try:
        return json.loads((directory / "summary.json").read_text()).get("status") == "done"
    except (OSError, ValueError):
        return False


def run_case_file(path, *, output=None, restart=False, overwrite=False, t_end=None,
                  index=None, wall_time: float | None = None,
                  comm: MPI.Comm = MPI.COMM_WORLD) -> int:
    """``python -m fullmodel run``: validate the case (nothing written on error), run it,
    print a JSON summary on rank 0.  Exit codes (``fullmodel.batch``, the same on every
    rank): 0 done, 1 run failed, 2 bad or impossible case, 75 checkpointed, not finished
    (SIGTERM, SIGUSR1 or ``wall_time`` seconds after the program's start).

    A case file with a ``[sweep]`` table (:func:`fullmodel.case.load_sweep`) runs every
    case of the sweep in turn (``index``: only case ``index``, for independent jobs),
    each into its own folder, and keeps ``summary.csv``/``summary.json`` up to date in
    the sweep's folder; a case that cannot run is recorded there with its message
    (status ``invalid`` or ``failed``) and the next ones run; a stop request ends the
    sweep after the current case's checkpoint (status ``checkpointed``); ``restart``
    then continues the sweep: finished cases are skipped, the stopped one continues
    from its checkpoint, the cases not started yet start.
    """

    def change(case, table, **values):
        return Case.from_dict(case.to_dict() | {table: getattr(case, table).to_dict() | values})

    try:
        runs = load_sweep(path)
        sweep = len(runs) > 1 or bool(runs[0][0])
        base = runs[0][1].output.directory.rsplit("/run_", 1)[0] if sweep else None
        if output is not None:
            runs = [(v, change(c, "output", directory=(
                f"{output}/run_{k:03d}" if sweep else str(output))))
                for k, (v, c) in enumerate(runs)]
            base = str(output) if sweep else None
        if t_end is not None:
            runs = [(v, change(c, "time", t_end=float(t_end))) for v, c in runs]
        if index is not None:
            if not 0 <= index < len(runs):
                raise ConfigError(f"--index {index}: the sweep has {len(runs)} cases")
            selected = [(index, *runs[index])]
        else:
            selected = [(k, v, c) for k, (v, c) in enumerate(runs)]
        fresh = set()  # with --restart in a sweep: the cases not started yet
        for k, _, case in selected:
            d = pathlib.Path(case.output.directory)
            if restart and not (d / "checkpoint.h5").exists():
                if sweep and not (d / "series.h5").exists():
                    fresh.add(k)
                    continue
                raise ConfigError(f"--restart: no checkpoint at {d / 'checkpoint.h5'}")
            if (d / "series.h5").exists() and not (restart or overwrite):
                raise ConfigError(f"{d / 'series.h5'} exists (a previous run): choose "
                                  f"another output.directory, or pass --overwrite or "
                                  f"--restart")
            problem = _writable(d)
            if problem:
                raise ConfigError(f"output.directory = {d}: {problem}")
    except (ConfigError, OSError) as exc:
        if comm.rank == 0:
            print(f"python -m fullmodel run: {path}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    stop = StopControl(wall_time=wall_time).install()
    try:
        codes, summaries = [], []
        for k, values, case in selected:
            d = pathlib.Path(case.output.directory)
            if restart and sweep and _finished(d):
                continue  # a case finished by an earlier job of this sweep
            code, summary, error = run_case(case, restart=restart and k not in fresh,
                                            overwrite=overwrite, comm=comm, stop=stop)
            if error and comm.rank == 0:
                where = f"{path}: " if code == EXIT_BAD_INPUT else ""
                print(f"python -m fullmodel run: {where}{error}", file=sys.stderr)
            codes.append(code)
            row = ({"index": k} | values | {"status": _STATUS.get(code, "failed")}
                   | ({"error": error} if error else {}) | (summary or {}))
            summaries.append(row)
            if sweep:
                d = pathlib.Path(case.output.directory)

                def record(d=d, row=row):
                    d.mkdir(parents=True, exist_ok=True)
                    write_atomic(d / "summary.json", json_dumps(row, indent=1, default=float))
                    write_sweep_table(base)

                try:
                    rank0_io(comm, record, f"the sweep table in {base}")
                except OutputError as exc:
                    if comm.rank == 0:
                        print(f"python -m fullmodel run: {exc}", file=sys.stderr)
                    codes.append(1)
            comm.Barrier()
            if code == EXIT_CHECKPOINTED:
                break  # a stop request ends the job; the other cases wait for the next
    finally:
        stop.uninstall()
    if comm.rank == 0:
        print(json_dumps(summaries if sweep else summaries[0], indent=1, default=float))
    return EXIT_CHECKPOINTED if EXIT_CHECKPOINTED in codes else max(codes, default=0)
