r"""The Stokes flow's response to each of the inlet forcing's modes (a warm solve's guess).

For a fixed mesh the flow is linear in its data: the driving (1 - ρ) S and the inlet
velocity.  The inlet data are the column state plus Σ_k a_k(t) times mode k's data
(:meth:`fullmodel.inlet.Inlet.write_mode`), with coefficients a(t) known at every time
(:meth:`~fullmodel.inlet.Inlet.forcing_coefficients`: piecewise linear, knots τ apart).
So the flow splits into

    x(t) = x_free(t) + Σ_k a_k(t) R_k,

R_k the flow of mode k alone: v = mode k's velocity at the inlet, 1 - ρ = mode k's at
the inlet's dofs and 0 elsewhere.  The part a time history cannot predict, the kinks of
a(t) at the knots, is then exact, and the history extrapolates x_free, which carries
the inlet's kinks only through ρ's response inside the chute
(:class:`fullmodel.solvers.predictor.KnownForcing`).

The responses belong to one mesh.  They are computed at the first solve and again after
each preconditioner set-up of a solver that keeps its preconditioner across steps (then
the solves are cheap: one or two iterations on fresh factors), each started from the
last response of its mode; between set-ups the mesh moves, but little at the inlet,
where h = h0 is held.  Measured on the report's full chute (2 ranks, 20 steps, τ = 2;
a scratch probe):
responses kept from the first step and recomputed at every step gave guesses whose
residuals agree to 3 digits.
"""

from __future__ import annotations

import time

import numpy as np
from dolfinx import fem

from common.logs import get_logger

from .inlet import Inlet
from .solvers.stokes_solver import StokesSolver

log = get_logger(__name__)


# The responses' relative tolerance: they only build a guess, whose error a warm solve's
# stop (STOKES_STEP_RTOL = 1e-3 of the flow's change, which a knot's forcing change
# dominates) leaves a thousand times room for; the block AMG needs 42 iterations a mode
# to 1e-10 from zero on the report's full chute (19 s for 9 modes), about 25 to this.
RESPONSE_RTOL = 1e-6


class InletResponses:
    """R_k of every inlet forcing mode on the current mesh (owned values of u and p)."""

    def __init__(self, inlet: Inlet, rho: fem.Function, stokes: StokesSolver,
                 rtol: float = RESPONSE_RTOL):
        if not inlet.forcing_modes:
            raise ValueError("a steady inlet (eps = 0, or a single steady mode) has no "
                             "forcing modes")
        self.inlet, self.rho, self.stokes = inlet, rho, stokes
        self.rtol = float(rtol)
        self.responses: list[tuple[np.ndarray, np.ndarray]] | None = None
        self.setups_at_compute: int | None = None  # the solver's set-ups when computed
        self.computations = 0
        self.iterations = 0  # Krylov iterations of all response solves so far
        self.seconds = 0.0
        self._u = fem.Function(stokes.V)
        self._p = fem.Function(stokes.Q)

    def due(self) -> bool:
        """Not yet computed, or the solver has set up a kept preconditioner since."""
        return self.responses is None or (
            self.stokes.reuse and self.stokes.factorizations != self.setups_at_compute)

    def compute(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Solve for every mode's flow on the current operator and preconditioner (each
        from its last response); leaves ρ and the inlet data as they were.  Raises
        :class:`~fullmodel.solvers.records.SolverError` if a solve fails."""
        t0 = time.perf_counter()
        S, inlet = self.stokes, self.inlet
        n_u, n_p = S.owned_sizes
        rho_saved = self.rho.x.array.copy()
        responses, iterations = [], 0
        try:
            for k in range(inlet.forcing_modes):
                inlet.write_mode(k, self.rho)
                if self.responses is None:
                    self._u.x.array[:] = 0.0
                    self._p.x.array[:] = 0.0
                else:
                    self._u.x.array[:n_u], self._p.x.array[:n_p] = self.responses[k]
                    self._u.x.scatter_forward()
                    self._p.x.scatter_forward()
                record = S.solve_detached(self._u, self._p, rtol=self.rtol)
                iterations += record.iterations
                responses.append((self._u.x.array[:n_u].copy(), self._p.x.array[:n_p].copy()))
        finally:
            self.rho.x.array[:] = rho_saved
            self.rho.x.scatter_forward()
            inlet.set_time(inlet.time)
        self.responses = responses
        self.setups_at_compute = S.factorizations
        self.computations += 1
        self.iterations += iterations
        seconds = time.perf_counter() - t0
        self.seconds += seconds
        log.info("inlet responses: %d modes, %d Krylov iterations, %.2f s", len(responses),
                 iterations, seconds)
        return responses
