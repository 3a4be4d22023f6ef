"""The time loop's initial guesses (``fullmodel.solvers.predictor``): the linear
extrapolation of the last two solutions, the changes of the last few that the Stokes
solver projects its guess on, and when they forget them."""

import numpy as np
import pytest

from fullmodel.solvers.predictor import LinearExtrapolation, SolutionProjection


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
