"""vision-controller's catcher options: each bad value is a one-line error before any network."""

import pytest

from vision_controller.__main__ import cli
from vision_controller.config import ControllerConfig, Estimator, Planner


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--planner", "intercept"], "planner intercept needs estimator drag"),
        (["--estimator", "drag", "--planner", "intercept", "--latency-ms", "-5"], "latency must be in [0, 1000] ms"),
        (["--latency-ms", "nan"], "latency must be in [0, 1000] ms, got nan ms"),
        (["--latency-ms", "1500"], "latency must be in [0, 1000] ms, got 1500 ms"),
    ],
)
def test_bad_catcher_options_are_one_line_errors(argv, message, capsys):
    assert cli([*argv, "--calibration-timeout", "0.1"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and err.startswith("vision-controller: ")


@pytest.mark.parametrize(("option", "value"), [("--estimator", "kalman"), ("--planner", "fixed")])
def test_unknown_choices_are_refused_by_argparse(option, value, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli([option, value])
    assert exit_info.value.code == 2
    assert f"argument {option}: invalid choice: '{value}'" in capsys.readouterr().err


def test_the_options_select_the_pipeline_settings():
    config = ControllerConfig(estimator=Estimator.DRAG, planner=Planner.INTERCEPT, latency_s=0.06)
    planner = config.planner_config()
    assert (planner.estimator, planner.planner, planner.latency_s) == (Estimator.DRAG, Planner.INTERCEPT, 0.06)
    assert ControllerConfig().planner_config().planner is Planner.PLANE  # the thesis's, by default
