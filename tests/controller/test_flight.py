"""The drag ODE's RK4 integration and its sensitivities, against independent references."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vision_controller.estimation.flight import crossing_times, integrate
from vision_controller.estimation.regression import GRAVITY_M_S2
from world_server.cell.throws import generate_throws, position, velocity


def _reference(state, t_end_s):
    """A tight solve_ivp solution of the same ODE, from t = 0."""

    def f(_, y):
        v = y[3:]
        return np.r_[v, -state[6] * np.linalg.norm(v) * v - [0.0, 0.0, GRAVITY_M_S2]]

    return solve_ivp(f, (0.0, t_end_s), state[:6], rtol=1e-12, atol=1e-12, dense_output=True).sol


def _states(n, seed):
    rng = np.random.default_rng(seed)
    for throw in generate_throws(n, seed):
        yield np.r_[throw.p0, velocity(throw), rng.uniform(0.0, 0.03)]


def test_rk4_and_its_interpolant_agree_with_solve_ivp_over_a_throw():
    for state in _states(20, seed=1):
        solution = integrate(state, 0.0, 0.8)
        reference = _reference(state, 0.8)
        t = np.linspace(0.0, 0.8, 161)  # nodes and the points between them
        p, v, _, _ = solution.at(t)
        np.testing.assert_allclose(p, reference(t)[:3].T, atol=1e-7)
        np.testing.assert_allclose(v, reference(t)[3:].T, atol=1e-6)


def test_without_drag_it_is_eq_1_to_3():
    throw = generate_throws(1, seed=2)[0]
    solution = integrate(np.r_[throw.p0, velocity(throw), 0.0], 0.0, 0.6)
    t = np.linspace(0.0, 0.6, 37)
    np.testing.assert_allclose(solution.at(t)[0], position(throw, t), atol=1e-12)


def test_sensitivities_match_central_differences():
    h = 1e-6
    t = np.array([0.13, 0.4, 0.71])
    for state in _states(5, seed=3):
        _, _, dp, dv = integrate(state, 0.0, 0.8).at(t)
        for j in range(7):
            step = np.zeros(7)
            step[j] = h
            plus = integrate(state + step, 0.0, 0.8).at(t)
            minus = integrate(state - step, 0.0, 0.8).at(t)
            np.testing.assert_allclose((plus[0] - minus[0]) / (2 * h), dp[:, :, j], atol=1e-6)
            np.testing.assert_allclose((plus[1] - minus[1]) / (2 * h), dv[:, :, j], atol=1e-6)


def test_crossing_times_are_where_the_reference_crosses():
    for state in _states(10, seed=4):
        solution = integrate(state, 0.0, 1.0)
        reference = _reference(state, 1.0)
        planes = np.array([-2.5, -3.0, -3.4])
        t = crossing_times(solution, planes)
        np.testing.assert_allclose(reference(t)[0], planes, atol=1e-7)
    assert np.isnan(crossing_times(integrate(state, 0.0, 0.1), [-3.0])[0])  # not within the span


def test_nodes_integrated_on_demand_or_shared_are_those_of_a_whole_integration():
    """Read in any order, over any span, shared with another span: bit for bit a fresh one read whole."""
    rng = np.random.default_rng(5)
    for state in _states(10, seed=5):
        t_ref, step = float(rng.uniform(0.0, 0.1)), 1.0 / 30.0
        whole = integrate(state, t_ref, t_ref + 1.2, step)
        y, dy = whole.y.copy(), whole.dy.copy()
        short = integrate(state, t_ref, t_ref + 0.31, step)
        t = np.sort(rng.uniform(t_ref, t_ref + 0.31, 9))
        expected = [a.copy() for a in integrate(state, t_ref, t_ref + 0.31, step).at(t)]
        assert all(np.array_equal(a, b) for a, b in zip(short.at(t), expected))
        planes = np.array([-2.5, -3.0, -3.4, 5.0])  # the last one never crossed
        fresh = integrate(state, t_ref, t_ref + 1.2, step)
        long = integrate(state, t_ref, t_ref + 1.2, step, like=short)  # continues short's nodes
        assert np.array_equal(crossing_times(long, planes), crossing_times(fresh, planes), equal_nan=True)
        assert np.array_equal(long.y, y) and np.array_equal(long.dy, dy)
        assert np.array_equal(short.y, y[: len(short.t_s)]) and len(short.t_s) == 11
        other = integrate(state + 1e-3, t_ref, t_ref + 1.2, step, like=short)  # another flight: its own nodes
        assert not np.array_equal(other.y, y)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: integrate(np.zeros(6), 0.0, 1.0), r"shape \(7,\)"),
        (lambda: integrate(np.r_[np.zeros(6), -0.1], 0.0, 1.0), "k must be >= 0"),
        (lambda: integrate(np.zeros(7), 1.0, 0.0), "t_ref_s <= t_end_s"),
        (lambda: integrate(np.zeros(7), 0.0, 1.0, step_s=0.0), "step_s must be > 0"),
        (lambda: integrate(np.r_[np.zeros(6), 0.01], 0.0, 0.5).at([0.6]), r"must lie in \[0.000000, 0.500000\]"),
    ],
)
def test_bad_input_raises(call, match):
    with pytest.raises(ValueError, match=match):
        call()
