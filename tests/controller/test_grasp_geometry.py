"""The gripper's pose against the incoming ball and the grasp timer."""

import numpy as np
import pytest

from vision_controller.arm.grasp import approach_pose_world, close_time
from vision_controller.arm.model import GRIPPER, R_WORLD_TOOL_GRASP


def test_the_approach_axis_points_against_the_ball():
    rng = np.random.default_rng(1)
    for _ in range(200):
        p = rng.uniform(-1, 1, 3)
        v = np.r_[rng.uniform(-7, -3), rng.uniform(-1, 1), rng.uniform(-5, 2)]
        T = approach_pose_world(p, v)
        R = T[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R[:, 2], -v / np.linalg.norm(v), atol=1e-12)  # the ball comes in along -z
        np.testing.assert_array_equal(T[:3, 3], p)
        assert R[2, 0] < 0 and abs(R[2, 1]) < 1e-12  # x_tool down-ish, the fingers (y_tool) level


def test_level_and_straight_it_is_the_thesis_gripper():
    T = approach_pose_world(np.zeros(3), np.array([-6.0, 0.0, 0.0]))
    np.testing.assert_allclose(T[:3, :3], R_WORLD_TOOL_GRASP, atol=1e-12)
    level = approach_pose_world(np.zeros(3), np.array([-6.0, 0.0, -3.0]), tilt_fraction=0.0)
    np.testing.assert_allclose(level[:3, :3], R_WORLD_TOOL_GRASP, atol=1e-12)


def test_tilt_fraction_roll_and_yaw_offset_turn_the_axes_as_documented():
    v = np.array([-5.0, -1.0, -2.0])
    descent = np.arctan2(2.0, np.hypot(5.0, 1.0))
    half = approach_pose_world(np.zeros(3), v, tilt_fraction=0.5)
    assert np.arcsin(half[2, 2]) == pytest.approx(0.5 * descent)
    rolled = approach_pose_world(np.zeros(3), v, roll_rad=0.5 * np.pi)
    straight = approach_pose_world(np.zeros(3), v)
    np.testing.assert_allclose(rolled[:3, 2], straight[:3, 2], atol=1e-12)
    np.testing.assert_allclose(rolled[:3, 0], straight[:3, 1], atol=1e-12)  # x turned onto y
    turned = approach_pose_world(np.zeros(3), v, yaw_offset_rad=0.2)
    heading = lambda T: np.arctan2(T[1, 2], T[0, 2])
    assert heading(turned) - heading(straight) == pytest.approx(0.2)
    assert turned[2, 2] == pytest.approx(straight[2, 2])


@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        ((np.zeros(2), np.ones(3)), {}, r"shape \(3,\)"),
        ((np.zeros(3), np.array([0.0, 0.0, -5.0])), {}, "no horizontal heading"),
        ((np.zeros(3), np.array([-5.0, 0.0, 0.0])), {"tilt_fraction": 1.5}, r"tilt_fraction must be in \[0, 1\]"),
    ],
)
def test_bad_input_raises(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        approach_pose_world(*args, **kwargs)


def test_the_fingers_are_shut_when_asked_after_the_ball_lands():
    for arrival in np.linspace(0.4, 0.8, 9):
        for shut_after in (0.0, 0.02, 0.05):
            t_close = close_time(arrival, t_effect_s=0.1, shut_after_s=shut_after)
            assert t_close + GRIPPER.stroke_s == pytest.approx(arrival + shut_after)


def test_a_closing_under_way_is_kept_and_none_starts_before_the_command_acts():
    # The closing commanded for 0.5 began before this command takes effect at 0.52: kept.
    assert close_time(0.6, t_effect_s=0.52, previous_s=0.5) == 0.5
    # Not yet begun: the newer prediction moves it.
    assert close_time(0.6, t_effect_s=0.45, previous_s=0.5) == pytest.approx(0.6 + 0.02 - GRIPPER.stroke_s)
    # A ball predicted so soon that the fingers should already be closing: at once.
    assert close_time(0.5, t_effect_s=0.49) == 0.49
