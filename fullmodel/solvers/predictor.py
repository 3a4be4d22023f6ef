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

:class:`SolutionProjection` keeps the last ``depth`` solutions and hands the solver
their successive changes as directions; the solver adds the combination of them that
minimizes the true residual on the current operator (Fischer 1998), one product with
the operator per direction.  Linear extrapolation is one point of that span (and
quadratic, with three changes), so the projected guess's residual is never larger than
theirs or than the last solution's, at the inlet noise's turns too.

A time at or before the last one (a step redone after a rollback, a restart) clears the
history: the next two solves are not predicted.

:class:`KnownForcing` wraps either of them for a solution that is, in part, a known
combination x = x_free + Σ_k a_k(t) R_k of fixed responses R_k with known coefficients
a(t) (the inlet's forcing modes, :mod:`fullmodel.inlet_response`): the history keeps
x_free, and the guess adds the forced part's exact change, R (a(t) - a(t_last)), to the
prediction of x_free's; kinks of a(t) then cost nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

__all__ = ["KnownForcing", "LinearExtrapolation", "SolutionProjection"]


class _SolutionHistory:
    """The last ``depth`` solutions (copies of a rank's owned values) and their times."""

    depth = 2

    def __init__(self):
        self._history: list[tuple[float, tuple[np.ndarray, ...]]] = []
        self.predictions = 0  # predictions handed out so far

    def reset(self) -> None:
        self._history.clear()

    def _before(self, t: float) -> list[tuple[float, tuple[np.ndarray, ...]]] | None:
        """The kept solutions, oldest first, if at least two are before ``t`` (a time
        not after the last clears the history); counts a prediction."""
        if self._history and t <= self._history[-1][0]:
            self.reset()
        if len(self._history) < 2:
            return None
        self.predictions += 1
        return self._history

    def record(self, t: float, parts: Sequence[np.ndarray]) -> None:
        """Keep the solution at ``t`` (copies); parts of another size clear the history."""
        parts = tuple(np.array(p, copy=True) for p in parts)
        if self._history and (t <= self._history[-1][0] or [p.shape for p in parts]
                              != [p.shape for p in self._history[-1][1]]):
            self.reset()
        self._history = (self._history + [(float(t), parts)])[-self.depth:]


class LinearExtrapolation(_SolutionHistory):
    """The change from the last solution to time ``t`` predicted by the last two."""

    def increment(self, t: float) -> tuple[np.ndarray, ...] | None:
        """(x₁ - x₀) (t - t₁)/(t₁ - t₀) for each part, or None without two earlier
        solutions before ``t`` (a time not after the last clears the history)."""
        history = self._before(t)
        if history is None:
            return None
        (t0, x0), (t1, x1) = history[-2:]
        weight = (t - t1) / (t1 - t0)
        return tuple(weight * (b - a) for a, b in zip(x0, x1, strict=True))

    def guess(self, t: float) -> dict:
        """The Stokes solve's keyword for time ``t`` (:meth:`StokesSolver.solve`)."""
        return {"increment": self.increment(t)}


class SolutionProjection(_SolutionHistory):
    """The changes between the last ``depth`` solutions, newest first: the directions
    the Stokes solver projects its guess on (:meth:`StokesSolver.solve`, ``directions``)."""

    def __init__(self, depth: int = 4):
        if depth < 2:
            raise ValueError(f"a projection needs at least two solutions, got depth={depth}")
        super().__init__()
        self.depth = int(depth)

    def directions(self, t: float) -> list[tuple[np.ndarray, ...]] | None:
        """[x_n - x_(n-1), x_(n-1) - x_(n-2), ...] from the kept solutions before ``t``, or
        None with fewer than two (a time not after the last clears the history)."""
        history = self._before(t)
        if history is None:
            return None
        newest_first = [x for _, x in reversed(history)]
        return [tuple(b - a for a, b in zip(older, newer, strict=True))
                for newer, older in zip(newest_first[:-1], newest_first[1:], strict=True)]

    def guess(self, t: float) -> dict:
        """The Stokes solve's keyword for time ``t`` (:meth:`StokesSolver.solve`)."""
        return {"directions": self.directions(t)}


class KnownForcing:
    """A history predictor for x = x_free + Σ_k a_k(t) R_k, with a(t) given by
    ``coefficients`` and the responses R_k (tuples of parts, like the solutions) set
    by :meth:`set_responses`; until then, ``predictor`` alone."""

    def __init__(self, predictor: _SolutionHistory,
                 coefficients: Callable[[float], np.ndarray]):
        self.predictor = predictor
        self.coefficients = coefficients
        self.responses: list[tuple[np.ndarray, ...]] | None = None
        self._last: tuple[float, np.ndarray] | None = None  # (t, a(t)) of the last solve

    @property
    def predictions(self) -> int:
        return self.predictor.predictions

    def set_responses(self, responses: Sequence[Sequence[np.ndarray]]) -> None:
        """New R_k (another mesh's): the kept solutions are split again with them (their
        x_free had the old ones'); the first set, or one of other shapes, starts the
        history again."""
        new = [tuple(np.array(part, copy=True) for part in r) for r in responses]
        old, self.responses = self.responses, new
        shapes = [[part.shape for part in r] for r in new]
        if not old or [[part.shape for part in r] for r in old] != shapes:
            self.predictor.reset()
            return
        history = self.predictor._history
        for i, (t, parts) in enumerate(history):
            a = np.asarray(self.coefficients(t), dtype=float)
            history[i] = (t, tuple(x + f_old - f_new for x, f_old, f_new in zip(
                parts, _combination(old, a), _combination(new, a), strict=True)))

    def reset(self) -> None:
        self.predictor.reset()
        self._last = None

    def _forced(self, a: np.ndarray) -> tuple[np.ndarray, ...]:
        return _combination(self.responses, a)

    def record(self, t: float, parts: Sequence[np.ndarray]) -> None:
        if not self.responses:
            self.predictor.record(t, parts)
            self._last = None
            return
        a = np.asarray(self.coefficients(t), dtype=float)
        self.predictor.record(t, [x - f for x, f in zip(parts, self._forced(a), strict=True)])
        self._last = (float(t), a)

    def guess(self, t: float) -> dict:
        """The wrapped predictor's guess for x_free, with the forced part's change since
        the last solve added to its ``increment``."""
        guess = self.predictor.guess(t)  # (a time not after the last clears its history)
        if not self.responses or self._last is None or t <= self._last[0]:
            return guess
        forced = self._forced(np.asarray(self.coefficients(t), dtype=float) - self._last[1])
        increment = guess.get("increment")
        if increment is not None:
            forced = tuple(f + i for f, i in zip(forced, increment, strict=True))
        return guess | {"increment": forced}


def _combination(responses: Sequence[Sequence[np.ndarray]], a: np.ndarray
                 ) -> tuple[np.ndarray, ...]:
    """Σ_k a_k R_k for each part."""
    return tuple(sum(a_k * r[i] for a_k, r in zip(a, responses, strict=True))
                 for i in range(len(responses[0])))
