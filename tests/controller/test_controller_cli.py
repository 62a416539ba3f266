"""vision-controller's options and settings: the profiles, the options over them, one-line errors before any network."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from vision_controller.__main__ import _parser, cli, pipeline_from_args
from vision_controller.cameras.calibration_file import CellCalibration
from vision_controller.config import (
    READY_Q_DEG,
    REAL_CELL_LATENCY_S,
    REAL_CELL_READY_Q_DEG,
    REAL_CELL_THROW_PRIOR_BROADEN,
    REAL_CELL_THROWER,
    CatchAt,
    Detector,
    Estimator,
    Learning,
    Planner,
    PlannerConfig,
    Profile,
    catching_at,
    pipeline_for,
)
from vision_controller.estimation.throw_prior import throw_prior
from vision_controller.node.config import ControllerConfig
from vision_controller.node.controller_info import controller_info


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--profile", "thesis", "--planner", "intercept"], "planner intercept needs estimator drag"),
        (["--estimator", "thesis"], "planner intercept needs estimator drag"),
        (["--ready-pose", "0,0,90,0,0,0"], "ready pose must be 6 joint angles (deg) in the arm's ranges"),
        (["--estimator", "drag", "--planner", "intercept", "--latency-ms", "-5"], "latency must be in [0, 1000] ms"),
        (["--latency-ms", "nan"], "latency must be in [0, 1000] ms, got nan ms"),
        (["--latency-ms", "1500"], "latency must be in [0, 1000] ms, got 1500 ms"),
        (["--profile", "thesis", "--servo", "closed"], "servo closed needs planner intercept"),
    ],
)
def test_bad_catcher_options_are_one_line_errors(argv, message, capsys):
    assert cli([*argv, "--calibration-timeout", "0.1"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and err.startswith("vision-controller: ")


@pytest.mark.parametrize(
    ("option", "value"), [("--estimator", "kalman"), ("--planner", "fixed"), ("--detector", "blob")]
)
def test_unknown_choices_are_refused_by_argparse(option, value, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli([option, value])
    assert exit_info.value.code == 2
    assert f"argument {option}: invalid choice: '{value}'" in capsys.readouterr().err


def _pipeline(*argv: str) -> PlannerConfig:
    return pipeline_from_args(_parser().parse_args(list(argv)))


def test_the_default_is_the_real_cell_and_its_catcher():
    assert _pipeline() == pipeline_for(Profile.REAL) == ControllerConfig().pipeline
    real = pipeline_for(Profile.REAL)
    assert (real.estimator, real.planner, real.latency_s) == (Estimator.DRAG, Planner.INTERCEPT, 0.060)
    assert len(real.intercept.planes_x_m) > 1  # the whole catch region


def test_the_thesis_profile_is_the_thesis_pipeline():
    thesis = _pipeline("--profile", "thesis")
    assert thesis == PlannerConfig()
    assert (thesis.estimator, thesis.planner, thesis.latency_s) == (Estimator.THESIS, Planner.PLANE, 0.0)
    assert thesis.ready_q_deg == tuple(READY_Q_DEG.tolist())


def test_the_options_given_override_the_profile():
    given = _pipeline(
        "--profile", "thesis", "--estimator", "drag", "--planner", "intercept", "--latency-ms", "40",
        "--catch-at", "plane", "--learning", "per-throw", "--ready-pose", "1,2,3,4,5,6",
    )  # fmt: skip
    assert (given.estimator, given.planner, given.latency_s) == (Estimator.DRAG, Planner.INTERCEPT, 0.04)
    assert given.intercept == catching_at(CatchAt.PLANE) and len(given.intercept.planes_x_m) == 1
    assert (given.learning, given.ready_q_deg) == (Learning.PER_THROW, (1.0, 2.0, 3.0, 4.0, 5.0, 6.0))


def test_the_late_arms_pass_through_is_an_option_kept_with_the_catch_region():
    assert _pipeline().intercept.pass_through == 0.5
    assert _pipeline("--pass-through", "0").intercept == replace(pipeline_for(Profile.REAL).intercept, pass_through=0.0)
    given = _pipeline("--catch-at", "plane", "--pass-through", "1")
    assert given.intercept == replace(catching_at(CatchAt.PLANE), pass_through=1.0)
    with pytest.raises(ValueError, match=r"pass_through must be in \[0, 1\], got 1.5"):
        _pipeline("--pass-through", "1.5")


def test_the_throw_prior_is_the_real_cells_unless_switched_off_or_broadened():
    real = pipeline_for(Profile.REAL)
    assert real.drag.prior == throw_prior(REAL_CELL_THROWER, REAL_CELL_THROW_PRIOR_BROADEN)
    assert pipeline_for(Profile.THESIS).drag.prior is None
    assert _pipeline("--throw-prior", "0").drag == replace(real.drag, prior=None)
    assert _pipeline("--throw-prior", "2").drag.prior == throw_prior(REAL_CELL_THROWER, 2.0)
    given = _pipeline("--prior-first-in-flight", "2", "--first-command-sigma-mm", "150")
    assert (given.prior_first_in_flight, given.first_command_sigma_m) == (2, 0.15)
    with pytest.raises(ValueError, match="--throw-prior must be >= 0, got -1"):
        _pipeline("--throw-prior", "-1")


def test_the_detector_is_the_colour_one_unless_scene_is_chosen():
    assert _pipeline().detector is _pipeline("--profile", "thesis").detector is Detector.COLOR
    assert _pipeline("--detector", "scene").detector is Detector.SCENE


def test_configs_are_hashable_and_compare_by_value():
    assert hash(pipeline_for(Profile.REAL)) == hash(pipeline_for(Profile.REAL))
    assert {ControllerConfig(), ControllerConfig()} == {ControllerConfig()}
    assert pipeline_for(Profile.REAL) != pipeline_for(Profile.THESIS)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"world_id": "a/b"}, "world id"),
        ({"calibration_timeout_s": 0.0}, "calibration timeout must be"),
        ({"state_wait_s": -1.0}, "state_wait_s must be >= 0"),
        ({"pipeline": "thesis"}, "pipeline must be a PlannerConfig"),
    ],
)
def test_bad_process_settings_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ControllerConfig(**kwargs)


def test_the_real_profile_is_the_real_cell_the_world_simulates():
    from world_server.cell.profile import HOME_Q_DEG, REAL_LATENCY_S, CellConfig

    cell = CellConfig.for_profile(Profile.REAL)
    real = pipeline_for(Profile.REAL)
    np.testing.assert_array_equal(real.ready_q_deg, cell.home_q_deg)  # to the bit
    np.testing.assert_array_equal(REAL_CELL_READY_Q_DEG, HOME_Q_DEG[cell.window])
    assert real.latency_s == REAL_CELL_LATENCY_S == REAL_LATENCY_S == cell.latency_s


def test_a_missing_or_malformed_calibration_file_exits_2_before_any_network(tmp_path, caplog):
    missing = tmp_path / "none.yaml"
    assert cli(["--calibration", str(missing), "--calibration-timeout", "0.1"]) == 2
    assert f"{missing}: no such calibration file" in caplog.text
    malformed = tmp_path / "cell.yaml"
    malformed.write_text("version: 1\ndate: '2026-12-22'\ncameras: [{camera_name: cam2}]\n")
    assert cli(["--calibration", str(malformed), "--calibration-timeout", "0.1"]) == 2
    assert f"{malformed}: Object missing required field" in caplog.text


def test_the_controller_info_says_which_calibration_ran():
    assert json.loads(controller_info(ControllerConfig()).settings_json)["calibration"] == "nominal"
    config = ControllerConfig(calibration=Path("cell.yaml"))
    calibration = CellCalibration((), "2026-12-22T03:00:00+00:00")
    settings = json.loads(controller_info(config, calibration).settings_json)
    assert settings["calibration"] == {"path": "cell.yaml", "date": "2026-12-22T03:00:00+00:00"}
