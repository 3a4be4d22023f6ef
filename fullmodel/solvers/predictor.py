"""Initial guesses of a time loop's linear solves from the solutions of earlier steps.

:class:`LinearExtrapolation` keeps the last two solutions (a rank's owned values, and
the times they were solved for) and predicts the change to the next time by linear
extrapolation, x(t) ≈ x₁ + (t - t₁)/(t₁ - t₀) (x₁ - x₀).  The Stokes solver adds that
change to its warm start after it has set the step tolerance from the last solution
(:meth:`fullmodel.solvers.StokesSolver.solve`, ``increment``), so the tolerance stays a
fraction of the flow's change over the step while the Krylov solve starts closer to
the answer.  The flow is smooth in time except where the inlet noise's coefficients
turn (they are piecewise linear in time, knots τ apart); there the prediction can be
worse than none, which costs iterations but not accuracy.

A time at or before the last one (a step redone after a rollback, a restart) clears the
history: the next two solves are not predicted.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["LinearExtrapolation"]


class LinearExtrapolation:
    """The change from the last solution to time ``t`` predicted by the last two."""

    def __init__(self):
        self._history: list[tuple[float, tuple[np.ndarray, ...]]] = []
        self.predictions = 0  # increments handed out so far

    def reset(self) -> None:
        self._history.clear()

    def increment(self, t: float) -> tuple[np.ndarray, ...] | None:
        """(x₁ - x₀) (t - t₁)/(t₁ - t₀) for each part, or None without two earlier
        solutions before ``t`` (a time not after the last clears the history)."""
        if self._history and t <= self._history[-1][0]:
            self.reset()
        if len(self._history) < 2:
            return None
        (t0, x0), (t1, x1) = self._history
        weight = (t - t1) / (t1 - t0)
        self.predictions += 1
        return tuple(weight * (b - a) for a, b in zip(x0, x1, strict=True))

    def record(self, t: float, parts: Sequence[np.ndarray]) -> None:
        """Keep the solution at ``t`` (copies); parts of another size clear the history."""
        parts = tuple(np.array(p, copy=True) for p in parts)
        if self._history and (t <= self._history[-1][0] or [p.shape for p in parts]
                              != [p.shape for p in self._history[-1][1]]):
            self.reset()
        self._history = (self._history + [(float(t), parts)])[-2:]
