"""The Rerun view's path ahead (harness.view.trajectory) against independent references: the
world's own throw model, SciPy's ODE solver and the controller's own integrator.

Every test runs with HOME and the XDG directories in a temporary folder (view_helpers.quiet_home).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

pytest.importorskip("rerun")

from view_helpers import quiet_home as quiet_home  # noqa: E402 (autouse: every test here runs in its own quiet HOME)

from harness.view import trajectory  # noqa: E402
from world_server.cell.layout import BALL_RADIUS_M, GRAVITY_M_S2  # noqa: E402
from world_server.cell.throws import generate_throws, position, velocity  # noqa: E402

# -- the path ahead -----------------------------------------------------------------------------


def _estimate(throw) -> np.ndarray:
    return np.array([throw.x0, throw.y0, throw.z0, throw.v0, throw.theta, throw.phi])


def test_the_vacuum_path_is_the_worlds_throw():
    t_s = np.linspace(0.0, 0.7, 71)
    for throw in generate_throws(50, seed=11):
        np.testing.assert_allclose(trajectory.positions(_estimate(throw), t_s), position(throw, t_s), atol=1e-12)


def test_the_drag_path_agrees_with_an_independent_ode_solver():
    k = 0.014  # 1/m, the real cell's nominal ball
    t_s = np.array([0.0, 0.013, 0.2, 0.2, 0.41, 0.6])  # uneven, with a repeat
    for throw in generate_throws(10, seed=12):
        p0, v0 = trajectory.release_state(_estimate(throw))

        def rhs(_, y):
            v = y[3:]
            return np.concatenate([v, [0.0, 0.0, -GRAVITY_M_S2] - k * np.linalg.norm(v) * v])

        times, back = np.unique(t_s, return_inverse=True)  # the solver wants strictly increasing times
        ref = solve_ivp(rhs, (0.0, t_s[-1]), np.concatenate([p0, v0]), t_eval=times, rtol=1e-11, atol=1e-12)
        expected = ref.y[:3].T[back]
        np.testing.assert_allclose(trajectory.positions(_estimate(throw), t_s, drag_k_per_m=k), expected, atol=1e-9)
        # Drag shortens the throw by centimetres, so the check above is not one of vacuum.
        assert np.linalg.norm(expected[-1] - position(throw, t_s[-1])) > 0.01


def test_a_drag_estimate_is_drawn_along_the_controllers_own_flight():
    """The drag estimator states its throw at its first observation (``t0_s``), in eq. 1-3's
    symbols; its own integrator (vision_controller.estimation.flight) from that state is the reference."""
    from vision_controller.estimation.flight import integrate

    rng = np.random.default_rng(14)
    for throw in generate_throws(10, seed=14):
        t0_s, k = rng.uniform(0.02, 0.12), rng.uniform(0.005, 0.03)
        p0, v0 = position(throw, t0_s), velocity(throw, t0_s)
        horizontal = np.hypot(v0[0], v0[1])
        estimate = [*p0, np.linalg.norm(v0), np.arctan2(v0[2], horizontal), np.arctan2(-v0[0], -v0[1])]
        t_s = np.linspace(t0_s, t0_s + 0.5, 11)
        reference = integrate([*p0, *v0, k], t0_s, t_s[-1], step_s=1e-3).at(t_s)[0]
        drawn = trajectory.positions(np.array(estimate), t_s, t0_s=t0_s, drag_k_per_m=k)
        np.testing.assert_allclose(drawn, reference, atol=1e-7)


def test_the_path_ahead_ends_at_the_grasp_or_at_the_floor():
    throw = generate_throws(1, seed=13)[0]
    path = trajectory.path_ahead(_estimate(throw), 0.1, t_to_s=0.45)
    np.testing.assert_allclose(path[0], position(throw, 0.1), atol=1e-12)
    np.testing.assert_allclose(path[-1], position(throw, 0.45), atol=1e-12)
    assert np.all(np.linalg.norm(np.diff(path, axis=0), axis=1) < 0.2)
    falling = trajectory.path_ahead(_estimate(throw), 0.1, horizon_s=5.0)
    assert falling[-1, 2] < BALL_RADIUS_M < falling[-2, 2]


@pytest.mark.parametrize(
    "estimate, t_s, kwargs, message",
    [
        (np.zeros(5), [0.0], {}, r"estimate: expected shape \(6,\)"),
        (np.zeros(6), [[0.0]], {}, r"t_s: expected shape \(N,\)"),
        (np.zeros(6), [0.2, 0.1], {}, "t_s: expected non-decreasing times"),
        (np.zeros(6), [-0.1, 0.1], {"drag_k_per_m": 0.01}, "the drag model starts at t0 = 0.000 s"),
    ],
)
def test_bad_paths_are_refused(estimate, t_s, kwargs, message):
    with pytest.raises(ValueError, match=message):
        trajectory.positions(estimate, np.array(t_s), **kwargs)
