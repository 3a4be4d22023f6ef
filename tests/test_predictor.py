"""The time loop's initial guesses (``fullmodel.solvers.predictor``): the linear
extrapolation of the last two solutions, the changes of the last few that the Stokes
solver projects its guess on, when they forget them, and the split of a known forcing's
part (the inlet noise's modes) from what they predict."""

import numpy as np
import pytest

from fullmodel.solvers.predictor import KnownForcing, LinearExtrapolation, SolutionProjection


def test_linear_extrapolation_is_exact_for_a_linear_history():
    """x(t) = a + b t is predicted exactly from any two earlier times, at uneven steps."""
    a, b = np.array([1.0, -2.0, 0.5]), np.array([0.3, 0.1, -4.0])
    x = lambda t: a + b * t  # noqa: E731
    predictor = LinearExtrapolation()
    assert predictor.increment(0.0) is None  # nothing recorded yet
    predictor.record(0.0, (x(0.0), 2 * x(0.0)))
    assert predictor.increment(0.7) is None  # one solution: no slope
    predictor.record(0.7, (x(0.7), 2 * x(0.7)))
    du, dv = predictor.increment(1.9)
    np.testing.assert_allclose(x(0.7) + du, x(1.9), rtol=1e-14)
    np.testing.assert_allclose(2 * x(0.7) + dv, 2 * x(1.9), rtol=1e-14)
    predictor.record(1.9, (x(1.9), 2 * x(1.9)))
    np.testing.assert_allclose(x(1.9) + predictor.increment(2.0)[0], x(2.0), rtol=1e-14)
    assert predictor.predictions == 2


def test_the_history_keeps_copies_and_forgets_on_a_step_back_or_a_new_size():
    predictor = LinearExtrapolation()
    values = np.zeros(3)
    predictor.record(0.0, (values,))
    values += 1.0  # the caller's array changes after the record: the copy does not
    predictor.record(1.0, (values,))
    np.testing.assert_array_equal(predictor.increment(2.0)[0], np.ones(3))
    # A step redone from an earlier time (rollback, restart): no prediction, history cleared
    assert predictor.increment(1.0) is None
    assert predictor.increment(2.0) is None
    predictor.record(2.0, (np.zeros(3),))
    predictor.record(3.0, (np.zeros(4),))  # another size: the older one is dropped
    assert predictor.increment(4.0) is None
    predictor.record(4.0, (np.ones(4),))
    np.testing.assert_array_equal(predictor.increment(5.0)[0], np.ones(4))


@pytest.mark.parametrize("t", [0.5, 1.0])
def test_a_record_at_or_before_the_last_time_starts_a_new_history(t):
    predictor = LinearExtrapolation()
    predictor.record(0.0, (np.zeros(2),))
    predictor.record(1.0, (np.ones(2),))
    predictor.record(t, (np.full(2, 5.0),))
    assert predictor.increment(2.0) is None


def test_the_projection_hands_out_the_last_changes_newest_first():
    """depth solutions kept, depth - 1 changes handed out; a quadratic history's next
    value is in their span (x_last + c1 d1 + c2 d2 with the quadratic's weights)."""
    x = lambda t: np.array([1.0, t, t * t])  # noqa: E731
    projection = SolutionProjection(depth=3)
    assert projection.directions(0.0) is None
    for t in (0.0, 0.5):
        projection.record(t, (x(t),))
    assert [d[0].tolist() for d in projection.directions(1.0)] == [(x(0.5) - x(0.0)).tolist()]
    for t in (1.0, 2.0):  # the oldest (t = 0) is dropped at depth 3
        projection.record(t, (x(t),))
    (d1,), (d2,) = projection.directions(2.5)
    np.testing.assert_array_equal(d1, x(2.0) - x(1.0))
    np.testing.assert_array_equal(d2, x(1.0) - x(0.5))
    c, *_ = np.linalg.lstsq(np.stack([d1, d2], axis=1), x(2.5) - x(2.0), rcond=None)
    np.testing.assert_allclose(x(2.0) + c[0] * d1 + c[1] * d2, x(2.5), rtol=1e-13)
    assert projection.predictions == 2
    assert projection.directions(2.0) is None  # a step back: the history is cleared
    with pytest.raises(ValueError, match="at least two"):
        SolutionProjection(depth=1)


def _kinked(t):
    """Two coefficients, piecewise linear in t with knots at 1, 2, 3 (the inlet noise's
    shape): values drawn at the knots, linear in between."""
    knots = np.array([[0.3, -1.2], [1.5, 0.4], [-0.8, 2.0], [0.6, -0.5], [1.1, 0.9]])
    k = min(int(np.floor(t)), len(knots) - 2)
    w = t - k
    return (1 - w) * knots[k] + w * knots[k + 1]


RESPONSES = [(np.array([1.0, 0.0, 2.0]), np.array([0.5])),
             (np.array([0.0, -3.0, 1.0]), np.array([-1.0]))]


NONE = [(0 * u, 0 * p) for u, p in RESPONSES]  # x_free alone


def _solution(t, responses=RESPONSES):
    """x(t) = x_free(t) + Σ_k a_k(t) R_k, x_free linear in t, a(t) kinked."""
    a = _kinked(t)
    u = np.array([1.0, 2.0, -1.0]) + t * np.array([0.2, -0.1, 0.05])
    p = np.array([3.0]) - 0.4 * t
    return (u + sum(a_k * r[0] for a_k, r in zip(a, responses, strict=True)),
            p + sum(a_k * r[1] for a_k, r in zip(a, responses, strict=True)))


def test_a_known_forcing_makes_the_extrapolation_exact_across_the_kinks():
    """With the forced part split off, the linear extrapolation of x_free is exact at every
    step, across the coefficients' knots too, where the extrapolation of x alone is not."""
    times = [0.0, 0.4, 0.9, 1.3, 1.8, 2.5, 2.7, 3.4]
    split = KnownForcing(LinearExtrapolation(), _kinked)
    plain = LinearExtrapolation()
    assert split.guess(0.0) == {"increment": None}  # nothing known yet
    split.set_responses(RESPONSES)
    errors_plain = []
    for i, t in enumerate(times):
        x = _solution(t)
        if i >= 1:  # x_free predicted from the third solve on; the forced part from the second
            increment = split.guess(t)["increment"]
            last = _solution(times[i - 1])
            unpredicted = (_solution(t, NONE), _solution(times[i - 1], NONE)) if i == 1 \
                else (_solution(t, NONE),) * 2  # x_free's change, if not predicted
            for part, inc, exact, free, free_last in zip(last, increment, x, *unpredicted,
                                                         strict=True):
                np.testing.assert_allclose(part + inc, exact - (free - free_last), rtol=0,
                                           atol=1e-13)
        if i >= 2:
            du, _ = plain.increment(t)
            errors_plain.append(np.max(np.abs(_solution(times[i - 1])[0] + du - x[0])))
        split.record(t, x)
        plain.record(t, x)
    # the plain extrapolation misses where a knot lies within its three times
    assert max(errors_plain) > 0.1
    assert split.predictions == len(times) - 2


def test_new_responses_split_the_kept_history_again():
    """Responses set mid-run (another mesh's) re-split the kept solutions: the next guess
    is the one of a predictor that had the new responses from the start."""
    other = [(2 * r[0] + 0.1, r[1] - 0.3) for r in RESPONSES]
    late, early = (KnownForcing(SolutionProjection(depth=3), _kinked) for _ in range(2))
    late.set_responses(RESPONSES)
    early.set_responses(other)
    for t in (0.0, 0.6, 1.4):
        x = _solution(t)
        late.record(t, x)
        early.record(t, x)
    late.set_responses(other)
    a, b = late.guess(2.2), early.guess(2.2)
    for key in ("increment", "directions"):
        assert a[key] is not None
    for part_a, part_b in zip(a["increment"], b["increment"], strict=True):
        np.testing.assert_allclose(part_a, part_b, rtol=0, atol=1e-13)
    for da, db in zip(a["directions"], b["directions"], strict=True):
        for part_a, part_b in zip(da, db, strict=True):
            np.testing.assert_allclose(part_a, part_b, rtol=0, atol=1e-13)
    # a set of another shape starts the history again; a step back forgets the last time
    late.set_responses([(np.ones(4), np.ones(1))] * 2)
    assert late.guess(2.2)["directions"] is None
    late.reset()
    assert late.guess(2.5) == {"directions": None}
