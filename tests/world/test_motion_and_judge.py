import numpy as np
import pytest

from world_server.robot.servo import check_target, step_toward
from world_server.task.judge import find_crossing

LIMITS = np.deg2rad(np.array([[-180, 180], [-100, 100], [-60, 60], [-200, 200], [-120, 120], [-200, 200]]))
SPEED = np.deg2rad(np.array([150, 150, 150, 360, 360, 450.0]))


def test_step_toward_respects_each_axis_speed_and_arrives():
    rng = np.random.default_rng(0)
    dt = 1 / 240
    for _ in range(200):
        q = rng.uniform(LIMITS[:, 0], LIMITS[:, 1])
        target = rng.uniform(LIMITS[:, 0], LIMITS[:, 1])
        for _ in range(5000):
            q_next = step_toward(q, target, SPEED, dt)
            assert np.all(np.abs(q_next - q) <= SPEED * dt + 1e-15)
            q = q_next
            if np.array_equal(q, target):
                break
        np.testing.assert_array_equal(q, target)


def test_check_target_accepts_in_range():
    assert check_target(np.zeros(6), LIMITS) is None


@pytest.mark.parametrize(
    "q_deg, match",
    [
        (np.zeros(5), "expected 6 joint angles"),
        (np.array([0, 0, np.nan, 0, 0, 0]), "non-finite"),
        (np.array([0, 0, 61.0, 0, 0, 0]), r"joint 3 at 61.000 deg is outside \[-60.0, 60.0\]"),
        (np.array([-180.5, 0, 0, 0, 0, 0]), "joint 1"),
    ],
)
def test_check_target_rejects(q_deg, match):
    reason = check_target(q_deg, LIMITS)
    assert reason is not None
    assert __import__("re").search(match, reason)


def test_crossing_interpolates_ball_and_tcp_to_the_same_instant():
    c = find_crossing(
        0.0,
        0.1,
        np.array([-2.9, 0.0, 1.0]),
        np.array([-3.1, 0.2, 0.8]),
        np.array([-3.0, 0.0, 0.0]),
        np.array([-3.0, 1.0, 0.0]),
        -3.0,
    )
    assert c.t_s == pytest.approx(0.05)
    np.testing.assert_allclose(c.ball_world, [-3.0, 0.1, 0.9])
    np.testing.assert_allclose(c.tcp_world, [-3.0, 0.5, 0.0])
    assert c.miss_m == pytest.approx(np.linalg.norm([0, 0.4, 0.9]))


def test_no_crossing_when_the_step_stays_on_one_side():
    a, b = np.array([-2.0, 0, 1]), np.array([-2.5, 0, 1])
    assert find_crossing(0, 1, a, b, a, b, -3.0) is None
    assert find_crossing(0, 1, b, a, b, a, -3.0) is None  # moving away
