r"""One time step of the full model (:class:`fullmodel.simulation.Simulation`): the
splitting, the step size and the rule that accepts or rejects an attempt.

Splitting (Lie, explicit in h, implicit in ρ), one Stokes solve per step, from the
state (ρⁿ, hⁿ) on the mesh of hⁿ:

1. Stokes for ρⁿ on the mesh of hⁿ (inlet data at tⁿ) → vⁿ (``Simulation.solve_flow``);
2. the column fluxes of vⁿ → ∂t hⁿ; Δt from the limits of vⁿ and ρⁿ (:func:`limits`);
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
- with ``time.hyperdiffusion_y`` > 0, the explicit damping: Δt ≤ 1/(4 c (ξ/Δx + ξ_y/Δy))
  (without it not checked: the x-damping's own bound, Δx/(4 c ξ), is the CFL limit's
  0.5 Δx/c at the defaults ξ = cfl = 0.5, and the CFL limit is the smaller one beyond);
- lateral surface diffusion (explicit): Δt ≤ diffusion_safety / max(D (Δx⁻² + Δy⁻²)),
  D = |α1| h² A with α1 = (π³ + 8π - 48)/(2π³) |αy - αz|/η (thin-layer estimate; under
  ``traction_free`` α1 is that minus |αy - αz|/2η, negative: anti-diffusion, whose
  explicit step has the same bound for accuracy).

Acceptance: an attempt is rejected (:class:`StepRejected`, the state as before it) and
retried with Δt/2 when the ρ Newton solve fails, h would leave [h_min_factor h0,
h_max_factor h0], or the mesh motion is refused; a failed Stokes solve rolls the state
back one step and retries that step with half its Δt.  When Δt would fall below dt_min
or the retries run out, :class:`SimulationError` is raised (after the last checkpoint
was written; it is kept).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
from mpi4py import MPI

from common.ansatz import ALPHA1 as ALPHA1_FACTOR
from common.ansatz import TRACTION_FREE_ALPHA1_SHIFT
from common.logs import get_logger
from geometry import MeshMotionError

from .batch import fault_point
from .solvers.records import SolverError
from .solvers.stokes_solver import FactorizationMemoryError

log = get_logger("fullmodel.simulation")  # the run's log lines keep their source name


class SimulationError(RuntimeError):
    """The run cannot continue; ``checkpoint`` names the last checkpoint written (or None)."""

    def __init__(self, message: str, checkpoint=None):
        self.checkpoint = checkpoint
        super().__init__(message + (f"; last checkpoint kept: {checkpoint}" if checkpoint
                                    else "; no checkpoint was written"))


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
class Snapshot:
    """The state at a step boundary, to redo a step (a failed Stokes solve after it)."""

    t: float
    step: int
    h: np.ndarray
    rho: np.ndarray
    ab2: tuple | None
    dt_next: float
    last_dt: float
    last_dt_attempted: float = 0.0


def snapshot(sim) -> Snapshot:
    return Snapshot(sim.t, sim.step_count, sim.surface.h.copy(), sim.rho.x.array.copy(),
                    None if sim.ab2.previous is None else
                    tuple(np.copy(v) for v in sim.ab2.previous),
                    sim.dt_next, sim.last_dt)


def restore(sim, s: Snapshot) -> None:
    sim.t, sim.step_count = s.t, s.step
    sim.surface.h = s.h.copy()
    sim.move_mesh(s.h)
    sim.rho.x.array[:] = s.rho
    sim.rho.x.scatter_forward()
    sim.ab2.previous = None if s.ab2 is None else (s.ab2[0].copy(), float(s.ab2[1]),
                                                   float(s.ab2[2]))
    sim.dt_next, sim.last_dt = s.dt_next, s.last_dt
    sim.volume = sim.forms.volume()
    sim.flow_current = False


def lateral_diffusivity_factor(physics) -> float:
    """|α1| of the thin-layer estimate of the lateral surface diffusion D = |α1| h² A
    (the explicit step's limit)."""
    alpha1 = ALPHA1_FACTOR * abs(physics.alpha_y - physics.alpha_z) / physics.eta
    if physics.closure == "traction_free":  # its α1 is the paper's minus αy/2η (measured)
        alpha1 = (abs(ALPHA1_FACTOR + TRACTION_FREE_ALPHA1_SHIFT)
                  * abs(physics.alpha_y - physics.alpha_z) / physics.eta)
    return alpha1


def limits(sim) -> tuple[dict, float]:
    """The time-step limits of the current state (needs the current flow), and the
    largest downhill surface speed cx (the hyperdiffusion's scale)."""
    tp, ph, g = sim.case.time, sim.case.physics, sim.grid
    h = sim.surface.h
    Jx, Jy = np.abs(sim.fluxes.Jx), np.abs(sim.fluxes.Jy)
    scale = sim.kinematic_speed0 / sim.column.Jx if sim.column.Jx > 0 else 0.0
    cx = np.max(np.maximum(3 * Jx / h, scale * Jx))
    cy = np.max(np.maximum(3 * Jy / h, scale * Jy))
    rate = cx / g.dx + cy / g.dy
    out = {"cfl": tp.cfl / rate if rate > 0 else math.inf}
    r = sim.rho.x.array
    d = ph.delta0
    dR = np.abs((1 - r) * (r - d) - r * (r - d) + r * (1 - r))
    dR_max = sim.comm.allreduce(float(dR.max()) if dR.size else 0.0, op=MPI.MAX)
    out["reaction"] = tp.reaction_safety / dR_max if dR_max > 0 else math.inf
    alpha1 = lateral_diffusivity_factor(ph)
    if alpha1 > 0:
        A = np.abs(sim.forms.amplitude())
        D = alpha1 * h**2 * A
        out["diffusion"] = tp.diffusion_safety / max(np.max(D) * (g.dx**-2 + g.dy**-2),
                                                     1e-300)
    else:
        out["diffusion"] = math.inf
    if tp.hyperdiffusion_y > 0:
        # The explicit damping's fastest mode, the (π, π) checkerboard, decays at up to 4 times
        # its lumped rate ξ c/Δx + ξ_y c/Δy under the consistent mass matrix (P1: λ_min of
        # M_lumped⁻¹ M ≥ 1/4); AB2 is stable for λΔt in (-1, 0).
        rate = 4 * cx * (tp.hyperdiffusion / g.dx + tp.hyperdiffusion_y / g.dy)
        out["damping"] = 1.0 / rate if rate > 0 else math.inf
    return out, float(cx)


def attempt(sim, dt: float, dhdt: np.ndarray, Q: float):
    """Steps 3-6 of the splitting with step dt: (h after it, the AB2 mass increment, the
    Newton record); StepRejected leaves the state unchanged."""
    tp = sim.case.time
    dh, dM = sim.ab2.increment(dt, dhdt, Q)
    h_old = sim.surface.h
    h_new = h_old + dh
    lo, hi = tp.h_min_factor * sim.h0, tp.h_max_factor * sim.h0
    if not (np.all(np.isfinite(h_new)) and h_new.min() >= lo and h_new.max() <= hi):
        raise StepRejected(f"h would leave [{lo:.4g}, {hi:.4g}]: range "
                           f"[{np.nanmin(h_new):.4g}, {np.nanmax(h_new):.4g}]")
    try:
        sim.move_mesh(h_new)
    except MeshMotionError as exc:
        raise StepRejected(f"mesh motion refused: {exc}") from None
    sim.w_z.x.array[:] = sim.zeta_p1 * sim.grid.at_p1_dofs(dh / dt)
    sim.w_z.x.scatter_forward()
    if sim.inlet is not None:
        sim.inlet.set_time(sim.t + dt)
    try:
        newton = sim.order_parameter.step(dt)  # ρ restored if it fails
    except SolverError as exc:
        sim.move_mesh(h_old)
        raise StepRejected(f"order-parameter Newton failed: {exc}") from None
    return h_new, dM, newton


def advance(sim, t_end: float) -> StepRecord:
    """One accepted step of ``sim`` (with retries), not beyond ``t_end``; raises
    SimulationError when it cannot."""
    tp = sim.case.time
    wall0 = time.perf_counter()
    attempts = 0
    while True:
        if not sim.flow_current:
            try:
                sim.solve_flow()
            except FactorizationMemoryError as exc:  # a smaller step would not fit either
                sim.checkpoint_now()
                raise SimulationError(f"Stokes factorization refused at t = {sim.t:.6g} "
                                      f"(step {sim.step_count}): {exc}",
                                      sim.last_checkpoint) from None
            except SolverError as exc:
                attempts += 1
                if sim.previous is None or attempts > tp.max_retries:
                    raise SimulationError(f"Stokes failed at t = {sim.t:.6g}: {exc}",
                                          sim.last_checkpoint) from None
                log.warning("Stokes failed at t = %.6g (%s); redoing the previous step "
                            "with half its step", sim.t, exc)
                previous = sim.previous
                restore(sim, previous)
                if sim.records:
                    sim.records.pop()  # that step is redone
                sim.dt_next = 0.5 * previous.last_dt_attempted
                sim.previous = None
                continue
        step_limits, speed_x = limits(sim)
        remaining = t_end - sim.t
        dt = min(sim.dt_next, tp.dt_max, *step_limits.values(), remaining)
        if 0 < remaining - dt < 0.25 * dt:  # no sliver of a last step
            dt = remaining / 2
        fault_point("step")
        damping = sim.surface.hyperdiffusion(sim.surface.h, speed_x, tp.hyperdiffusion)
        if tp.hyperdiffusion_y:
            damping = damping + sim.surface.hyperdiffusion_y(sim.surface.h, speed_x,
                                                             tp.hyperdiffusion_y)
        dhdt, Q_in, Q_out = sim.surface.rate(sim.fluxes, damping)
        Q = Q_in - Q_out
        before = snapshot(sim)
        newton = None
        for _ in range(tp.max_retries + 1):
            if dt < tp.dt_min and dt < remaining:  # the final remainder may be short
                break
            attempts += 1
            try:
                h_new, dM, newton = attempt(sim, dt, dhdt, Q)
                break
            except StepRejected as exc:
                log.warning("step %d at t = %.6g rejected with dt = %.4g: %s",
                            sim.step_count + 1, sim.t, dt, exc)
                dt *= 0.5
        if newton is None:
            sim.checkpoint_now()
            raise SimulationError(f"cannot continue at t = {sim.t:.6g} (step "
                                  f"{sim.step_count}): the step fell below dt_min = "
                                  f"{tp.dt_min:g} or the retries ran out",
                                  sim.last_checkpoint)
        break

    before.last_dt_attempted = dt
    sim.previous = before
    volume_before = sim.volume
    sim.volume = sim.forms.volume()
    mass_error = abs(sim.volume - volume_before - dM) / sim.volume
    sim.mass_error_max = max(sim.mass_error_max, mass_error)
    if mass_error > tp.mass_tolerance:
        log.warning("mass balance off by %.3e (relative) at step %d", mass_error,
                    sim.step_count + 1)
    sim.ab2.accept(dt, dhdt, Q)
    sim.surface.h = h_new
    sim.t += dt
    sim.step_count += 1
    sim.last_dt = dt
    sim.dt_next = min(tp.growth * dt, tp.dt_max)
    sim.flow_current = False
    s = sim.stokes_record
    record = StepRecord(
        step=sim.step_count, t=sim.t, dt=dt, attempts=attempts,
        stokes_iterations=s.iterations, stokes_time=s.solve_time,
        stokes_setup_time=s.setup_time, newton_iterations=newton.iterations,
        newton_time=newton.solve_time, mass=sim.surface.mass(), volume=sim.volume,
        mass_error=mass_error, Q_in=Q_in, Q_in_face=sim.fluxes.inlet_face, Q_out=Q_out,
        limits={k: float(v) for k, v in step_limits.items()},
        wall=time.perf_counter() - wall0)
    sim.records.append(record)
    return record
