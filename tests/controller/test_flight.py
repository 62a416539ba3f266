"""The drag ODE's RK4 integration and its sensitivities, against independent references."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vision_controller.estimation.flight import _AS_RETURNED, _divide, crossing_times, integrate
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


def _numpy_rk4(state, steps, step_s):
    """The integration in numpy's elementwise form, all 48 numbers of a node at once: p, v,
    dp/dstate (3 x 7), dv/dstate (3 x 7) (the form ``flight`` integrated before it went to floats)."""
    k, g = float(state[6]), GRAVITY_M_S2

    def derivative(y):
        v = y[3:6]
        speed = np.sqrt(v.dot(v))
        out = np.multiply(y, -k * speed)
        out[0:3] = v
        out[5] -= g
        out[6:27] = y[27:]
        if speed > 0.0:
            along = np.multiply.outer(v, v @ y[27:].reshape(3, 7))
            along *= k / speed
            out[27:] -= along.ravel()
        out[33::7] -= speed * v
        return out

    y = np.zeros((steps + 1, 48))
    y[0, :6] = state[:6]
    S0 = np.zeros((6, 7))
    S0[:, :6] = np.eye(6)
    y[0, 6:27], y[0, 27:] = S0[:3].ravel(), S0[3:].ravel()
    for n in range(steps):
        k1 = derivative(y[n])
        k2 = derivative(y[n] + 0.5 * step_s * k1)
        k3 = derivative(y[n] + 0.5 * step_s * k2)
        k4 = derivative(y[n] + step_s * k3)
        y[n + 1] = y[n] + step_s / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return y


def test_the_nodes_are_those_of_the_elementwise_numpy_form_bit_for_bit():
    """Float by float, in the same order: every node and every interpolated value the same numbers,
    and ``at``'s arrays laid out as before (C order: the fit's einsums round by their strides)."""
    rng = np.random.default_rng(6)
    for i, state in enumerate(_states(30, seed=6)):
        if i == 0:
            state[3:6] = 0.0  # at rest: no drag direction
        step = (1.0 / 30.0, 1.0 / 60.0)[i % 2]
        solution = integrate(state, 0.0, 0.9, step)
        at = solution.at(np.sort(rng.uniform(0.0, 0.9, 11)))
        assert all(a.base is None or a.base.flags.c_contiguous for a in at)
        assert at[2].strides == (48 * 8, 7 * 8, 8)
        reference = _numpy_rk4(state, len(solution.t_s) - 1, step)
        p, v, dp, dv = solution.at(solution.t_s)
        assert np.array_equal(np.c_[p, v, dp.reshape(-1, 21), dv.reshape(-1, 21)], reference)


def _numpy_crossing_times(flight, planes_x_m):
    """The crossings in numpy's elementwise form, every plane at once: the first crossing node of
    each plane on the whole span, the linear guess, 3 Newton steps on ``at``'s x and vx."""
    planes_x_m = np.asarray(planes_x_m, dtype=float)
    p, v, _, _ = flight.at(flight.t_s)
    x_nodes, vx_nodes = p[:, 0], v[:, 0]
    crosses = (x_nodes[None, :-1] > planes_x_m[:, None]) & (x_nodes[None, 1:] <= planes_x_m[:, None])
    crosses &= vx_nodes[None, 1:] < 0
    j = np.where(crosses.any(axis=1), np.argmax(crosses, axis=1), -1)
    t = np.full(len(planes_x_m), np.nan)
    found = j >= 0
    jf = j[found]
    s = (x_nodes[jf] - planes_x_m[found]) / (x_nodes[jf] - x_nodes[jf + 1])
    t[found] = flight.t_s[jf] + s * (flight.t_s[jf + 1] - flight.t_s[jf])
    for _ in range(3 if found.any() else 0):
        p, v, _, _ = flight.at(t[found])
        x, vx = p[:, 0], v[:, 0]
        t[found] = np.minimum(np.maximum(t[found] - (x - planes_x_m[found]) / vx, flight.t_s[0]), flight.t_end_s)
    return t


def test_crossing_times_are_those_of_the_elementwise_numpy_form_bit_for_bit():
    """Each plane's Newton steps in floats: the numbers of the vectorised form, planes crossed or
    not, read on a fresh flight or one integrated whole."""
    rng = np.random.default_rng(7)
    crossed = 0
    for i, state in enumerate(_states(40, seed=7)):
        step = (1.0 / 30.0, 1.0 / 60.0)[i % 2]
        t_ref = float(rng.uniform(0.0, 0.2))
        planes = np.sort(rng.uniform(-3.6, -2.3, int(rng.integers(1, 20))))
        if i % 3 == 0:
            planes = np.r_[planes, 5.0]  # never crossed
        fresh = integrate(state, t_ref, t_ref + float(rng.uniform(0.3, 1.2)), step)
        t = crossing_times(fresh, planes)
        reference = _numpy_crossing_times(integrate(state, t_ref, fresh.t_end_s, step), planes)
        assert np.array_equal(t, reference, equal_nan=True)
        crossed += int(np.isfinite(t).sum())
    assert crossed > 200


def test_one_time_is_the_numbers_of_the_same_time_among_others():
    """``at`` of a single time, interpolated in floats: its row of a vectorised call, laid out alike."""
    rng = np.random.default_rng(8)
    for i, state in enumerate(_states(20, seed=8)):
        step = (1.0 / 30.0, 1.0 / 60.0)[i % 2]
        fresh = integrate(state, 0.0, 0.7, step)
        times = np.r_[rng.uniform(0.0, 0.7, 10), fresh.t_s[[0, 3, -1]]]
        whole = integrate(state, 0.0, 0.7, step).at(times)
        for k, t in enumerate(times):
            one = fresh.at([t])
            assert all(np.array_equal(a, b[k : k + 1]) for a, b in zip(one, whole))
            y = np.ascontiguousarray(fresh._interpolate(np.array([t]))[:, _AS_RETURNED])  # the vectorised form
            vectorised = (y[:, 0:3], y[:, 3:6], y[:, 6:27].reshape(1, 3, 7), y[:, 27:].reshape(1, 3, 7))
            assert all(np.array_equal(a, b) and a.strides == b.strides for a, b in zip(one, vectorised))
    with pytest.raises(ValueError, match=r"must lie in \[0.000000, 0.700000\]"):
        fresh.at([np.nan])


def test_a_newton_step_divides_by_zero_as_numpy_does():
    pairs = [(1.0, 0.0), (-1.0, 0.0), (1.0, -0.0), (0.0, 0.0), (np.nan, 0.0), (np.inf, -0.0), (3.0, 2.0), (-0.0, 5.0)]
    with np.errstate(divide="ignore", invalid="ignore"):
        for a, b in pairs:
            assert np.array_equal(_divide(a, b), np.divide(a, b), equal_nan=True), (a, b)
            assert np.signbit(_divide(a, b)) == np.signbit(np.divide(a, b)) or np.isnan(np.divide(a, b))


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
