"""``world-server --profile thesis|real`` and the per-part switches: defaults, overrides, bad values."""

import pytest

from world_server.__main__ import _parser, cell_from_args, cli
from world_server.cell.profile import REAL_LATENCY_S, CellConfig, Profile
from world_server.cell.throws import Window
from world_server.robot.interpolator import JointLimits


def _cell(*argv):
    return cell_from_args(_parser().parse_args(list(argv)))


def test_the_default_is_the_real_cell():
    assert _cell() == _cell("--profile", "real") == CellConfig.for_profile(Profile.REAL)


def test_the_thesis_profile_is_the_thesis_lab():
    cell = _cell("--profile", "thesis")
    assert cell == CellConfig() == CellConfig.for_profile(Profile.THESIS)
    assert cell.rate_hz == 240 and cell.steps_per_frame == 8


def test_the_real_profile_turns_every_part_on():
    cell = _cell()
    assert (cell.drag, cell.interpolator, cell.gripper) == (True, True, True)
    assert cell.latency_s == REAL_LATENCY_S and cell.window is Window.EXTENDED
    assert cell.rate_hz == 960 and cell.steps_per_frame == 32


def test_each_switch_overrides_one_part_of_either_profile():
    cell = _cell("--profile", "real", "--drag", "off", "--latency-ms", "100", "--window", "standard")
    assert (cell.drag, cell.latency_s, cell.window) == (False, 0.1, Window.STANDARD)
    assert cell.interpolator and cell.gripper
    cell = _cell("--profile", "thesis", "--gripper", "on", "--physics-hz", "1920")
    assert cell.gripper and not cell.drag and cell.latency_s == 0.0 and cell.rate_hz == 1920
    assert _cell("--profile", "real", "--gripper", "off").rate_hz == 240
    cell = _cell("--profile", "thesis", "--interpolator", "on", "--joint-acc", "1,2,3,4,5,6")
    assert cell.limits == JointLimits(acceleration_rad_s2=(1, 2, 3, 4, 5, 6), jerk_rad_s3=(10, 20, 30, 40, 50, 60))
    cell = _cell("--joint-jerk", "7,7,7,7,7,7")
    assert (
        cell.limits.jerk_rad_s3 == (7.0,) * 6 and cell.limits.acceleration_rad_s2 == JointLimits().acceleration_rad_s2
    )
    assert _cell("--profile", "real", "--drag-spread", "0").drag_spread == 0.0


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--latency-ms", "nan"], "latency must be in [0, 1000] ms, got nan ms"),
        (["--latency-ms", "-1"], "latency must be in [0, 1000] ms, got -1.0 ms"),
        (["--latency-ms", "inf"], "latency must be in [0, 1000] ms, got inf ms"),
        (["--drag-spread", "1.5"], "drag spread must be in [0, 1), got 1.5"),
        (["--drag-spread", "-0.1"], "drag spread must be in [0, 1), got -0.1"),
        (["--joint-acc", "1,2,3"], "--joint-acc must be 6 finite numbers > 0, got '1,2,3'"),
        (["--joint-acc", "1,1,1,1,1,0"], "--joint-acc must be 6 finite numbers > 0"),
        (["--joint-jerk", "a,b,c,d,e,f"], "--joint-jerk must be 6 comma-separated numbers, got 'a,b,c,d,e,f'"),
        (["--joint-jerk", "1,1,1,1,1,nan"], "--joint-jerk must be 6 finite numbers > 0"),
        (["--physics-hz", "100"], "physics rate must be a whole multiple of the 30 Hz camera rate, got 100"),
        (["--physics-hz", "-30"], "physics rate must be a whole multiple of the 30 Hz camera rate, got -30"),
    ],
)
def test_bad_values_exit_2_with_one_line_before_any_session(argv, message, capsys):
    # The listen endpoint is unusable: had a session been opened, the failure would be Zenoh's.
    assert cli([*argv, "--listen", "tcp/256.0.0.1:1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"world-server: {message}" or (err.startswith(f"world-server: {message}") and "\n" not in err)


def test_the_calibration_task_without_real_cameras_is_refused(capsys):
    assert cli(["--task", "calibration"]) == 2
    assert "the calibration task needs real cameras (--cameras real)" in capsys.readouterr().err
    assert cli(["--task", "calibration", "--cameras", "real", "--session-limit", "-1"]) == 2
    assert "session_limit_s must be a finite number > 0" in capsys.readouterr().err
