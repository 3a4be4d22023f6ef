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

The step (``fullmodel.time_step``): a Lie splitting, explicit in h and implicit in ρ,
one Stokes solve per step; its size from the CFL, reaction and lateral-diffusion limits;
rejected attempts retried with half the step.  The pieces are the tested problems:
:class:`fullmodel.flow.FlowProblem` (Stokes) and
:class:`fullmodel.order_parameter.OrderParameterProblem` (ρ), with the inlet's conditions
and the periodic maps added; the surface is ``fullmodel.surface``; checkpoints are
``fullmodel.checkpoint``; running a case file is ``fullmodel.runner``.

Solvers (``case.solver``, ``fullmodel.params.Solver``).  ρ enters the Stokes problem only
through its right-hand side, so from step to step the Stokes operator changes only with
the mesh motion, and the ρ Jacobian only a little.  By default (``stokes = "factored"``,
``newton_jacobian = "reuse"``) both factorizations are kept across steps: the Stokes
matrix is reassembled in place and solved by GMRES preconditioned with the MUMPS factors
of an earlier mesh (refactorized by ``rebuild_rule``: by default once the recent steps'
Stokes cost reaches the mean per step since the factorization — costs counted in Krylov
iterations, the factorization priced from MUMPS's flop count, so every run of a case
refactorizes at the same steps — or once the surface has moved by
``rebuild_surface_change``·h0),
from the previous step's (v, p) (``stokes_predictor = "linear"``: plus the change the last
two steps extrapolate to; ``"projection"``: plus the combination of the last steps' changes
that minimizes the residual; with a noisy inlet, ``stokes_inlet_responses``, the inlet
forcing's part of that change exactly, from each forcing mode's flow); Newton becomes a
chord iteration.  The tolerances are unchanged, so the results agree with fresh
factorizations to solver tolerance (``tests/test_fullmodel_step_solvers.py``); the
baseline configuration is ``fullmodel.params.BASELINE_SOLVER``.
"""

from __future__ import annotations

import math
import time

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from common.logs import get_logger
from common.records import ConfigError
from geometry import MeshMotionError, build_chute, move_to_surface

from . import checkpoint, time_step
from .batch import OutputError, RunStopped, StopControl
from .case import Case
from .column import ColumnError, solve_column
from .flow import FlowProblem, solver_settings
from .inlet import Inlet, InletError, InletMode, InletNoise, inflow_column, p2_interpolate
from .inlet_response import InletResponses
from .order_parameter import OrderParameterProblem, cell_peclet
from .solvers.periodic import PeriodicMap
from .solvers.predictor import KnownForcing, LinearExtrapolation, SolutionProjection
from .solvers.records import SolverError
from .solvers.stokes_solver import FactorizationMemoryError
from .stokes import taylor_hood_spaces
from .surface import AdamsBashforth2, ColumnGrid, FreeSurface, SurfaceFluxForms
from .time_step import SimulationError, StepRecord, StepRejected  # noqa: F401 (re-exported)

log = get_logger(__name__)


class CaseError(ConfigError):
    """A case that is valid input but physically impossible (exit code 2); the message
    names the key."""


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
            from_flux = m.ends == "inflow" or (m.ends == "periodic" and case.initial.h0 <= 0)
            if from_flux:
                self.column = inflow_column(case.inlet.J0, ph.delta0, G=ph.G, eta=ph.eta,
                                            n=n_col)
            else:
                self.column = solve_column(case.initial.h0, ph.delta0, G=ph.G, eta=ph.eta,
                                           n=n_col)
        except (InletError, ColumnError) as exc:
            if from_flux:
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
                                         comm=comm, diagonal=m.diagonal,
                                         partition=m.partition)
        msh = chute.msh
        periodic = m.sides == "periodic"
        periodic_x = m.ends == "periodic"
        self.grid = grid = ColumnGrid(chute, periodic=periodic, periodic_x=periodic_x)

        # Spaces first: the inlet's conditions are built on them.
        V, Q = taylor_hood_spaces(msh)
        Vrho = fem.FunctionSpace(msh, ("Lagrange", 2))
        # Periodic sides (ends): the dofs on y = Ly (x = Lx) are paired now, on the uniform
        # mesh.
        self.periodic = None
        if periodic or periodic_x:
            self.periodic = tuple(PeriodicMap(S, m.Ly if periodic else None,
                                              Lx=m.Lx if periodic_x else None)
                                  for S in (V, Q, Vrho))
        self.h_fun = fem.Function(grid.V1, name="h")
        self.w_z = fem.Function(grid.V1, name="mesh_velocity_z")
        self.zeta_p1 = chute.zeta[grid.node_of_dof]

        # The inlet (Dirichlet data for v and ρ); the side walls (unless periodic) and the
        # ends (unless there is an inlet) are smooth walls of the flow problem.
        self.inlet = None
        if m.ends == "inflow":
            if case.inlet.forcing == "mode":
                noise = InletMode(m.Ly, case.inlet.forcing_mode)
            else:
                noise = InletNoise(m.Ly, seed=case.inlet.seed, modes=case.inlet.modes,
                                   correlation_time=case.inlet.correlation_time,
                                   periodic=periodic)
            self.inlet = Inlet(chute, self.column, Vrho, V, eps=case.inlet.eps, noise=noise)
            fixed = grid.inlet.copy()
        else:
            fixed = np.zeros(grid.ncol, bool)
        walls = ((() if periodic else ("sides",))
                 + (("ends",) if m.ends == "walls" else ()))
        sp = case.solver

        # ρ: the ALE θ-step, advected by v - w (v is the flow's velocity, made below: the
        # velocity is a Function of V, set by each Stokes solve).
        self.u = fem.Function(V, name="velocity")
        self.advecting = self.u - ufl.as_vector([0, 0, self.w_z])
        self.order_parameter = OrderParameterProblem(
            chute, ph, self.h_fun, self.advecting, theta=case.time.theta, supg=sp.supg,
            rtol=sp.newton_rtol, max_it=sp.newton_max_it, prefix="sim_rho_", space=Vrho,
            extra_bcs=[] if self.inlet is None else [self.inlet.rho_bc],
            periodic=None if self.periodic is None else self.periodic[2],
            jacobian=sp.newton_jacobian, reuse_iterations=sp.newton_reuse_iterations,
            step_rtol=sp.newton_step_rtol)
        self.rho = self.order_parameter.rho
        self.newton = self.order_parameter.newton

        # Stokes for the current ρ and h.
        self.flow = FlowProblem(chute, self.rho, self.h_fun, ph, walls=walls,
                                prefix="sim_stokes_", spaces=(V, Q), u=self.u,
                                extra_bcs=[] if self.inlet is None else [self.inlet.v_bc],
                                periodic=None if self.periodic is None else self.periodic[:2],
                                **solver_settings(sp))
        self.V, self.Q, self.Vrho = V, Q, Vrho
        self.p = self.flow.p
        self.stokes, self.constants = self.flow.solver, self.flow.constants
        self._h_factorized = None  # the surface of the factorization in use ('factored')
        # The Krylov solve's initial guess: the last two flows extrapolated to this step,
        # or the last one plus the last changes' best combination ('direct' factorizes
        # every step and takes no guess).
        self.flow_predictor = None
        self.inlet_responses = None  # the inlet forcing modes' flows (with the predictor)
        if sp.warm_start and sp.stokes != "direct" and sp.stokes_predictor != "none":
            self.flow_predictor = (LinearExtrapolation() if sp.stokes_predictor == "linear"
                                   else SolutionProjection(sp.stokes_predictor_depth))
            if sp.stokes_inlet_responses and self.inlet is not None \
                    and self.inlet.forcing_modes:
                self.inlet_responses = InletResponses(self.inlet, self.rho, self.stokes)
                self.flow_predictor = KnownForcing(self.flow_predictor,
                                                   self.inlet.forcing_coefficients)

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
            self.move_mesh(h_init)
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
        self.previous: time_step.Snapshot | None = None  # redo point
        self.volume = self.forms.volume()
        self.last_checkpoint = None
        self.last_checkpoint_step = None
        self.restart_attrs: dict = {}
        self.started_from: dict | None = None  # fullmodel.remesh.start_from_checkpoint
        self._run_started: float | None = None  # perf_counter at the start of run()
        self.records: list[StepRecord] = []
        self.mass_error_max = 0.0
        self.setup_time = time.perf_counter() - t0
        log.info("simulation set up in %.2f s: h0 = %.6g, %d Stokes DOFs, %d ρ DOFs, %d ranks",
                 self.setup_time, h0, self.stokes.dofs,
                 self.Vrho.dofmap.index_map.size_global, comm.size)

    # -- state ------------------------------------------------------------------------------
    def move_mesh(self, h: np.ndarray) -> None:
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
        zeta.x.array[:] = self.zeta_p1
        self.rho.interpolate(zeta)
        self.rho.x.array[:] = p2_interpolate(self.rho.x.array * self.h0, self.column.z,
                                             self.column.rho)
        self.rho.x.scatter_forward()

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
        if self.inlet_responses is not None and self.inlet_responses.due():
            self.flow_predictor.set_responses(self.inlet_responses.compute())
        predictor = self.flow_predictor
        guess = {} if predictor is None else predictor.guess(self.t)
        # may refactorize (stale)
        self.stokes_record = self.stokes.solve(self.u, self.p, **guess)
        if predictor is not None:
            n_u, n_p = self.stokes.owned_sizes
            predictor.record(self.t, (self.u.x.array[:n_u], self.p.x.array[:n_p]))
        if self.stokes.factorizations > factorizations:
            self._h_factorized = h.copy()
        self.fluxes = self.forms.fluxes()
        self.flow_current = True
        for obs in self.observers:
            if hasattr(obs, "flow"):
                obs.flow(self)
        return self.stokes_record

    def limits(self) -> dict:
        """The time-step limits of the current state (needs the current flow)."""
        return time_step.limits(self)[0]

    def advance(self, t_end: float | None = None) -> StepRecord:
        """One accepted step (with retries), not beyond ``t_end`` (default: the case's);
        raises SimulationError when it cannot (``fullmodel.time_step``)."""
        return time_step.advance(self, self.case.time.t_end if t_end is None else t_end)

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
        wall0 = self._run_started = time.perf_counter()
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
            self._abort_observers()
            raise
        try:
            for obs in self.observers:
                obs.end(self)  # the output solves the final state's flow if it has none
        except (FactorizationMemoryError, SolverError) as exc:
            self.checkpoint_now()
            self._abort_observers()
            raise SimulationError(f"Stokes failed at the end, t = {self.t:.6g} (step "
                                  f"{self.step_count}): {exc}", self.last_checkpoint) from None
        return self.summary(wall=time.perf_counter() - wall0)

    def _abort_observers(self) -> None:
        for obs in self.observers:
            if hasattr(obs, "abort"):
                obs.abort(self)

    def close(self) -> None:
        """Free the solvers' PETSc objects (collective): a process that builds many
        simulations (a sweep, the report, the tests) calls it for each one it is done
        with; dropping the object alone leaves them behind."""
        self.stokes.destroy()
        self.newton.destroy()

    def summary(self, wall: float | None = None) -> dict:
        """The run's figures; ``wall``: the seconds of :meth:`run` (by default, since the
        last one started, so that a failed or stopped run's summary has them too)."""
        recs = self.records
        if wall is None and self._run_started is not None:
            wall = time.perf_counter() - self._run_started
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
            "stokes_memory_fallbacks": self.stokes.memory_fallbacks,
            "cell_peclet": cell_peclet(self.u),  # > 1: switch on solver.supg
            "setup_time": self.setup_time, "wall": wall,
        } | ({"started_from": self.started_from} if self.started_from else {})

    # -- checkpoint and restart (fullmodel.checkpoint) ---------------------------------------
    def write_checkpoint(self, path, extra: dict | None = None) -> None:
        """See :func:`fullmodel.checkpoint.write_checkpoint` (collective)."""
        checkpoint.write_checkpoint(self, path, extra)

    def read_checkpoint(self, path) -> None:
        """See :func:`fullmodel.checkpoint.read_checkpoint`."""
        checkpoint.read_checkpoint(self, path)
        if self.flow_predictor is not None:
            self.flow_predictor.reset()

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


def _duration(seconds: float | None) -> str:
    if seconds is None or not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}"
