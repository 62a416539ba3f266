"""``world-server --cameras ideal|real`` and each real part's switch: defaults, overrides, bad values."""

import pytest

from world_server.__main__ import _parser, cli
from world_server.imaging.camera_model import CameraMode, CameraModelConfig, ShutterMode
from world_server.node.camera_options import cameras_from_args


def _cameras(*argv):
    return cameras_from_args(_parser().parse_args(list(argv)))


def test_ideal_is_the_default_and_real_turns_every_part_on():
    assert _cameras() == CameraModelConfig()
    real = _cameras("--cameras", "real")
    assert real.mode is CameraMode.REAL
    assert (real.sensor, real.blur, real.distortion, real.cell_as_built, real.distractors) == (True,) * 5
    assert real.shutters is ShutterMode.FREE


def test_each_switch_turns_one_part_off():
    cameras = _cameras("--cameras", "real", "--sensor", "off", "--shutters", "synced", "--cell-seed", "4")
    assert (cameras.sensor, cameras.shutters, cameras.cell_seed) == (False, ShutterMode.SYNCED, 4)
    assert cameras.blur and cameras.distortion and cameras.distractors
    assert _cameras("--cameras", "real", "--exposure-ms", "5").exposure_s == pytest.approx(0.005)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--sensor", "off"], "--sensor needs --cameras real"),
        (["--distractors", "on"], "--distractors needs --cameras real"),
        (["--cameras", "real", "--cell-seed", "-1"], "--cell-seed: cell seed must be an integer >= 0"),
        (["--cameras", "real", "--exposure-ms", "50"], "--exposure-ms: exposure must be in"),
        (["--cameras", "real", "--centroid-noise", "1"], "--centroid-noise shifts an ideal camera's ball"),
        (["--cameras", "fisheye"], "invalid choice: 'fisheye'"),
        (["--cameras", "real", "--blur", "maybe"], "invalid choice: 'maybe'"),
    ],
)
def test_bad_values_are_one_line_errors_before_a_session_opens(argv, message, capsys):
    try:
        code = cli(argv)
    except SystemExit as exc:  # argparse's own refusals
        code = exc.code
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert message in err and len(err.splitlines()) == 1
