"""The per-step history the cameras draw a moving arm from: exact where the part stood still, linear
between steps, a tick's summed time on its step, and refusals of what it does not hold."""

from __future__ import annotations

import numpy as np
import pytest

from world_server.task.step_history import StepHistory


def test_a_still_value_comes_back_bit_for_bit_and_a_moving_one_linearly():
    rng = np.random.default_rng(3)
    history = StepHistory(1.0 / 960.0, 0.2)
    still = rng.uniform(-3.0, 3.0, 8)
    for _ in range(50):
        history.record(still)
    moving = [still + rng.normal(0.0, 0.01, 8) for _ in range(50)]
    for value in moving:
        history.record(value)
    for t in rng.uniform(0.0, 49.0 / 960.0, 200):  # between equal records: the record itself
        np.testing.assert_array_equal(history.at(t), still)
    for i, f in zip(rng.integers(50, 99, 200), rng.uniform(0.0, 1.0, 200)):
        expected = (1.0 - f) * moving[i - 50] + f * moving[i - 49]
        np.testing.assert_allclose(history.at((i + f) / 960.0), expected, atol=1e-12)


def test_a_time_summed_step_by_step_is_that_step():
    dt = 1.0 / 960.0
    history = StepHistory(dt, 0.2)
    t = 0.0
    for i in range(100):
        history.record(np.full(2, float(i)))
        if i < 99:
            t += dt
    assert t != 99 * dt  # rounding: the sum is not the product
    np.testing.assert_array_equal(history.at(t), [99.0, 99.0])
    assert history.last_t_s == 99 * dt


def test_what_it_does_not_hold_is_refused():
    with pytest.raises(ValueError, match="need dt_s > 0"):
        StepHistory(0.0, 1.0)
    history = StepHistory(0.01, 0.1)
    with pytest.raises(ValueError, match="nothing recorded"):
        _ = history.last_t_s
    for i in range(30):
        history.record([float(i)])
    with pytest.raises(ValueError, match="older than the 0.1 s kept"):
        history.at(0.1)
    with pytest.raises(ValueError, match="after the last step"):
        history.at(0.3)
