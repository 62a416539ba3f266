"""The cell's home pose: where the arm waits for a throw, the same in the world and the controller."""

import numpy as np
import pytest

from harness.settings import CONTROLLER, RunSettings
from vision_controller.__main__ import cli
from vision_controller.config import READY_Q_DEG, PlannerConfig
from world_server.cell.profile import HOME_Q_DEG, CellConfig, Profile
from world_server.cell.throws import WINDOWS, Window, generate_throws
from world_server.lab import Lab
from world_server.robot import urdf as robot
from world_server.task.episode import Episode


@pytest.mark.parametrize("window", list(Window))
def test_each_throw_starts_with_the_arm_at_rest_in_its_windows_home_pose(window):
    cell = CellConfig.for_profile(Profile.REAL, window=window)
    throws = generate_throws(2, 3, WINDOWS[window])
    with Lab(cell) as lab:
        T_world_tool = lab.T_world_tool()  # the lab is built with the arm at home
        lab.set_joints(np.deg2rad(HOME_Q_DEG[window]))
        np.testing.assert_array_equal(lab.T_world_tool(), T_world_tool)
        for throw_id, throw in enumerate(throws):
            lab.set_joints(np.zeros(6))  # wherever the last throw left it
            episode = Episode(lab, cell, throw_id, throw)
            np.testing.assert_array_equal(episode.q_rad, np.deg2rad(HOME_Q_DEG[window]))
            np.testing.assert_array_equal(episode.qd_rad_s, np.zeros(6))
            np.testing.assert_array_equal(lab.T_world_tool(), T_world_tool)


def test_the_standard_window_and_the_thesis_lab_wait_in_the_thesis_ready_pose():
    for profile in Profile:
        cell = CellConfig.for_profile(profile, window=Window.STANDARD)
        np.testing.assert_array_equal(cell.home_q_rad, robot.READY_Q_RAD)
    for window in Window:  # the thesis's lab starts every throw from the thesis's start pose
        np.testing.assert_array_equal(
            CellConfig.for_profile(Profile.THESIS, window=window).home_q_rad, robot.READY_Q_RAD
        )
    np.testing.assert_array_equal(robot.READY_Q_DEG, READY_Q_DEG)  # the world's and the controller's
    assert not np.array_equal(HOME_Q_DEG[Window.EXTENDED], READY_Q_DEG)


@pytest.mark.parametrize(
    ("settings", "window"),
    [
        (RunSettings(), Window.EXTENDED),
        (RunSettings(window=Window.STANDARD), Window.STANDARD),
        (RunSettings(profile=Profile.THESIS), Window.STANDARD),
        (RunSettings(profile=Profile.THESIS, window=Window.EXTENDED), Window.STANDARD),  # the thesis's start pose
    ],
)
def test_the_harness_tells_the_controller_the_worlds_home_pose(settings, window):
    args = settings.process_args(CONTROLLER)
    given = [float(q) for q in args[args.index("--ready-pose") + 1].split(",")]
    np.testing.assert_array_equal(given, HOME_Q_DEG[window])  # to the bit
    config = PlannerConfig(ready_q_deg=tuple(given))
    np.testing.assert_array_equal(config.ready_q_deg, HOME_Q_DEG[window])


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("1,2,3", "expected 6 comma-separated angles in degrees, got 3"),
        ("1,2,3,4,5,x", "expected 6 comma-separated angles in degrees, got '1,2,3,4,5,x'"),
    ],
)
def test_a_malformed_ready_pose_is_refused_by_argparse(value, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli(["--ready-pose", value])
    assert exit_info.value.code == 2 and message in capsys.readouterr().err


@pytest.mark.parametrize("value", ["0,0,0,0,0,nan", "0,170,0,0,0,0"])
def test_a_ready_pose_outside_the_arms_ranges_is_a_one_line_error(value, capsys):
    assert cli(["--ready-pose", value, "--calibration-timeout", "0.1"]) == 2
    assert capsys.readouterr().err.startswith("vision-controller: ready pose must be 6 joint angles (deg) in the arm")
    with pytest.raises(ValueError, match="ready pose must be 6 joint angles"):
        PlannerConfig(ready_q_deg=(0.0,) * 5)
