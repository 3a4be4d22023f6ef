"""The time loop's initial guesses (``fullmodel.solvers.predictor``): the linear
extrapolation of the last two solutions, and when it forgets them."""

import numpy as np
import pytest

from fullmodel.solvers.predictor import LinearExtrapolation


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
