"""Disturbances: the switches parse and refuse bad values, a knock moves a camera as drawn and the
ball's image with it, the arm's errors reach the URDF only when asked, and the robot reports its
model's pose, not the disturbed arm's."""

import argparse
import math

import numpy as np
import pytest

import world_server.robot.urdf as robot
from vision_controller.arm.kinematics import forward
from vision_controller.arm.model import IRB2000
from world_server.cell.disturbances import CameraKnock, Disturbances, arm_error, base_shift_m, knock_transform
from world_server.cell.layout import CAMERA_K, T_WORLD_BASE, T_WORLD_CAMERA
from world_server.cell.profile import CellConfig, Profile
from world_server.imaging.cameras import PinholeCamera
from world_server.lab import Lab
from world_server.node.disturbance_options import (
    add_disturbance_arguments,
    disturbance_options,
    disturbances_from_args,
)
from world_server.robot.markers import MARKER_MOUNT_TOLERANCE_M, MARKERS, marker_mount_errors_m


def _parse(argv):
    parser = argparse.ArgumentParser()
    add_disturbance_arguments(parser)
    return disturbances_from_args(parser.parse_args(argv))


def test_switches_parse_and_round_trip():
    d = _parse(["--knock-camera", "cam2:10:10:0.5", "--base-shift", "4", "--kinematic-error"])
    assert d.knocks == (CameraKnock("cam2", 10, 10.0, 0.5),) and d.base_shift_mm == 4.0 and d.kinematic_error
    assert _parse(disturbance_options(d)) == d
    assert _parse([]) == Disturbances() and not Disturbances().any


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--knock-camera", "cam2:10:10"], r"--knock-camera: knock: expected CAM:THROW:MM:DEG"),
        (["--knock-camera", "cam9:10:10:0.5"], r"camera must be one of cam2, cam3, got 'cam9'"),
        (["--knock-camera", "cam2:x:10:0.5"], r"THROW must be an int >= 0, got 'x'"),
        (["--knock-camera", "cam2:-1:10:0.5"], r"throw must be an int >= 0, got -1"),
        (["--knock-camera", "cam2:1:ten:0.5"], r"MM and DEG must be numbers"),
        (["--knock-camera", "cam2:1:-3:0.5"], r"MM must be in \[0, 200\]"),
        (["--knock-camera", "cam2:1:3:nan"], r"DEG must be in \[0, 10\]"),
        (["--knock-camera", "cam2:1:3:1", "--knock-camera", "cam2:5:3:1"], "at most one knock per camera"),
        (["--base-shift", "-2"], r"--base-shift: base shift must be in \[0, 200\] mm, got -2"),
        (["--base-shift", "inf"], r"--base-shift: base shift must be in"),
    ],
)
def test_malformed_switches_are_refused(argv, match):
    with pytest.raises(ValueError, match=match):
        _parse(argv)


def test_knock_moves_and_turns_the_camera_by_what_was_asked():
    for seed in range(20):
        T = knock_transform(CameraKnock("cam3", 0, 10.0, 0.5), seed)
        assert np.linalg.norm(T[:3, 3]) == pytest.approx(0.010, abs=1e-12)
        angle = math.degrees(math.acos(np.clip((np.trace(T[:3, :3]) - 1) / 2, -1, 1)))
        assert angle == pytest.approx(0.5, abs=1e-9)
    assert not np.allclose(
        knock_transform(CameraKnock("cam3", 0, 10, 0.5), 1), knock_transform(CameraKnock("cam3", 0, 10, 0.5), 2)
    )


def test_a_knocked_camera_sees_the_ball_where_the_geometry_says():
    # A turn by a moves the image of a point on the optical axis by at most f tan(a).
    p_world = T_WORLD_CAMERA["cam2"][:3, :3] @ np.array([0.0, 0.0, 4.0]) + T_WORLD_CAMERA["cam2"][:3, 3]
    before = PinholeCamera("cam2", CAMERA_K["cam2"], T_WORLD_CAMERA["cam2"], 320, 240)
    knock = CameraKnock("cam2", 0, 0.0, 0.5)
    T = knock_transform(knock, 3)
    after = PinholeCamera("cam2", CAMERA_K["cam2"], T_WORLD_CAMERA["cam2"] @ T, 320, 240)
    # The point's image moves as the point expressed in the knocked camera's frame projects.
    p_cam = np.linalg.inv(T) @ np.array([0.0, 0.0, 4.0, 1.0])
    expected = CAMERA_K["cam2"] @ p_cam[:3]
    np.testing.assert_allclose(after.project(p_world), expected[:2] / expected[2], atol=1e-9)
    shift_px = np.linalg.norm(after.project(p_world) - before.project(p_world))
    f_max = CAMERA_K["cam2"][[0, 1], [0, 1]].max()
    assert 0.0 < shift_px <= f_max * math.tan(math.radians(0.5)) * 1.0001


def test_base_shift_lies_in_the_floor_plane_with_its_length():
    for cell in range(10):
        shift = base_shift_m(5.0, cell)
        assert shift[2] == 0.0 and np.linalg.norm(shift) == pytest.approx(0.005)
    assert not base_shift_m(0.0, 1).any()


def test_arm_error_is_a_millimetre_and_a_tenth_of_a_degree():
    for cell in range(10):
        e = arm_error(cell)
        assert abs(e.upper_arm_m) == 0.001
        assert sorted(np.abs(np.rad2deg(e.joint_offsets_rad)))[-1] == pytest.approx(0.1)
        assert np.count_nonzero(e.joint_offsets_rad) == 1


def test_marker_mounts_are_within_a_millimetre_and_the_thesis_urdf_has_none():
    errors = marker_mount_errors_m(1)
    assert errors.shape == (len(MARKERS), 3) and np.abs(errors).max() <= MARKER_MOUNT_TOLERANCE_M
    assert "sphere" not in robot.urdf_text(False) and "sphere" not in robot.urdf_text(True)
    with pytest.raises(ValueError, match="gripper markers need the real gripper"):
        robot.urdf_text(False, markers=[("red", (255, 0, 0), (0.0, 0.0, 0.0))])


def test_the_robot_reports_its_models_pose_and_that_is_the_true_one_when_undisturbed():
    cell, rng = CellConfig.for_profile(Profile.REAL), np.random.default_rng(5)
    samples = [cell.home_q_rad + rng.uniform(-0.4, 0.4, 6) for _ in range(30)]
    with Lab(cell) as lab:
        for q in samples:
            lab.set_joints(q)
            np.testing.assert_array_equal(lab.reported_T_world_tool(q), lab.T_world_tool())
    disturbed = Disturbances(base_shift_mm=5.0, kinematic_error=True)
    with Lab(cell, cell_seed=2, disturbances=disturbed) as lab:
        for q in samples:
            lab.set_joints(q)
            reported = lab.reported_T_world_tool(q)
            # The controller's own kinematics (not Bullet's) on the drawing's base: no truth in it.
            np.testing.assert_allclose(reported, T_WORLD_BASE @ forward(IRB2000, q), atol=1e-6)
            assert np.linalg.norm(lab.T_world_tool()[:3, 3] - reported[:3, 3]) > 0.003
