"""``catchlab compare``: pipelines side by side on the same throws, condition by condition."""

from __future__ import annotations

import json
import math

import pytest

from harness.__main__ import cli
from harness.compare import (
    CATCHER,
    THESIS_PIPELINE,
    CompareSettings,
    Condition,
    Pipeline,
    compare,
    conditions,
    disturbance_settings,
    error_by_time_to_catch,
)
from harness.console import compare_tables
from harness.evaluation import evaluate
from harness.settings import CONTROLLER, WORLD, RunSettings
from vision_controller.config import Detector, Estimator, Planner, Servo
from world_server.cell.profile import Profile
from world_server.cell.throws import Window
from world_server.imaging.camera_model import CameraMode


def test_pipelines_are_named_estimator_plus_planner():
    assert Pipeline.parse("drag+intercept") == CATCHER
    assert Pipeline.parse(" thesis+plane ") == THESIS_PIPELINE
    assert Pipeline.parse("rays+plane") == Pipeline(Estimator.RAYS, Planner.PLANE)
    for bad in ("drag", "drag+", "kalman+plane", "drag+intercept+x"):
        with pytest.raises(ValueError, match="expected thesis|rays|drag"):
            Pipeline.parse(bad)


def test_conditions_are_every_combination_in_order():
    grid = conditions(
        profiles=[Profile.THESIS, Profile.REAL], windows=[Window.STANDARD], noise_px=[0, 2], drops=[0, 0.2]
    )
    assert len(grid) == 8
    assert grid[0] == Condition(Profile.THESIS, Window.STANDARD, 0.0, 0.0)
    assert grid[3].label == "thesis, standard, 2 px, 20 % lost"
    assert grid[4].label == "real, standard"


def test_the_detector_is_a_condition_each_cell_runs_with():
    grid = conditions(
        profiles=[Profile.REAL],
        windows=[Window.STANDARD],
        noise_px=[0],
        drops=[0],
        cameras=[CameraMode.REAL],
        detectors=[Detector.COLOR, Detector.SCENE],
    )
    assert [c.detector for c in grid] == [Detector.COLOR, Detector.SCENE]
    assert [c.label for c in grid] == [
        "real, standard, real cameras, measured calibration",
        "real, standard, real cameras, measured calibration, scene detector",
    ]
    settings = CompareSettings(RunSettings(cameras=CameraMode.REAL), grid)
    runs = [settings.cell_run(c, CATCHER) for c in grid]
    assert [r.run_detector for r in runs] == [Detector.COLOR, Detector.SCENE]
    controller = runs[1].process_args(CONTROLLER)
    assert controller[controller.index("--detector") + 1] == "scene"
    assert all(r.report_settings()["detector"] == c.detector.value for r, c in zip(runs, grid))


def test_the_servo_is_a_pipeline_part_and_a_disturbance_a_condition():
    closed = Pipeline.parse("drag+intercept+closed")
    assert closed == Pipeline(Estimator.DRAG, Planner.INTERCEPT, Servo.CLOSED)
    assert closed.name == "drag+intercept+closed" and CATCHER.name == "drag+intercept"
    assert disturbance_settings("none") == {}
    assert disturbance_settings("knock-camera=cam3:10:10:0.5") == {"knock_camera": "cam3:10:10:0.5"}
    assert disturbance_settings("base-shift=5") == {"base_shift_mm": 5.0}
    for bad, match in (("knock-camera=cam3:10", "CAM:THROW:MM:DEG"), ("base-shift=x", "number"), ("shake", "none")):
        with pytest.raises(ValueError, match=match):
            disturbance_settings(bad)
    grid = conditions(
        profiles=[Profile.REAL],
        windows=[Window.STANDARD],
        noise_px=[0],
        drops=[0],
        cameras=[CameraMode.REAL],
        calibrations=["truth"],
        disturbances=["none", "knock-camera=cam3:10:10:0.5", "kinematic-error"],
    )
    assert [c.label for c in grid][1:] == [
        "real, standard, real cameras, truth calibration, knock-camera=cam3:10:10:0.5",
        "real, standard, real cameras, truth calibration, kinematic-error",
    ]
    settings = CompareSettings(RunSettings(cameras=CameraMode.REAL), grid, (CATCHER, closed))
    world = settings.cell_run(grid[1], closed).process_args(WORLD)
    assert world[world.index("--knock-camera") + 1] == "cam3:10:10:0.5"
    assert "--knock-camera" not in settings.cell_run(grid[0], closed).process_args(WORLD)
    assert "--servo" not in settings.cell_run(grid[0], CATCHER).process_args(CONTROLLER)
    controller = settings.cell_run(grid[2], closed).process_args(CONTROLLER)
    assert controller[controller.index("--servo") + 1] == "closed"
    assert "--kinematic-error" in settings.cell_run(grid[2], closed).process_args(WORLD)


def test_a_pipeline_the_planner_refuses_is_refused_before_any_run():
    with pytest.raises(ValueError, match="planner intercept needs estimator drag"):
        cells = conditions(profiles=[Profile.THESIS], windows=[Window.STANDARD], noise_px=[0], drops=[0])
        CompareSettings(RunSettings(), cells, (Pipeline(Estimator.RAYS, Planner.INTERCEPT),))
    with pytest.raises(ValueError, match="frame loss not in"):
        CompareSettings(RunSettings(), (Condition(Profile.REAL, Window.STANDARD, 0.0, 1.0),))


def test_prediction_errors_are_binned_by_the_time_left_at_their_frame():
    throws = [
        # frames 3 and 9 of a throw crossing at 0.5 s: 0.4 and 0.2 s left
        {"t_cross_s": 0.5, "predictions": [{"frame": 3, "error_m": 0.03}, {"frame": 9, "error_m": 0.01}]},
        {"t_cross_s": 0.5, "predictions": [{"frame": 10, "error_m": 0.02}]},  # 0.1667 s left
        {"t_cross_s": None, "predictions": [{"frame": 1, "error_m": 9.0}]},  # never crossed: left out
    ]
    rows = error_by_time_to_catch(throws)
    assert [r["count"] for r in rows] == [0, 1, 1, 0, 1]
    assert rows[1]["median_m"] == 0.02 and rows[2]["median_m"] == 0.01 and rows[4]["median_m"] == 0.03
    assert rows[0]["median_m"] is None and rows[-1]["to_s"] is None and not math.isinf(rows[-2]["to_s"])


@pytest.mark.slow
def test_both_pipelines_run_every_condition_on_the_same_throws(tmp_path):
    run = RunSettings(throws=2, seed=4)
    grid = conditions(profiles=[Profile.THESIS], windows=[Window.STANDARD], noise_px=[0.0, 1.0], drops=[0.0])
    result = compare(CompareSettings(run, grid, report=tmp_path / "c.json"))
    assert [(c.condition.centroid_noise_px, c.pipeline) for c in result.cells] == [
        (0.0, THESIS_PIPELINE),
        (0.0, CATCHER),
        (1.0, THESIS_PIPELINE),
        (1.0, CATCHER),
    ]
    # A cell is the ordinary run of its settings: the same as evaluating them alone.
    alone = evaluate(RunSettings(throws=2, seed=4, centroid_noise_px=1.0, profile=Profile.THESIS)).summary
    assert result.cell(grid[1], THESIS_PIPELINE).figures["catch_rate"] == alone["catch_rate"]
    assert result.cell(grid[1], THESIS_PIPELINE).figures["miss_m"] == alone["miss_m"]
    document = json.loads((tmp_path / "c.json").read_text())
    assert document["pipelines"] == ["thesis+plane", "drag+intercept"]
    assert len(document["cells"]) == 4 and not {"estimator", "detector"} & document["settings"].keys()
    assert document["cells"][3]["condition"] == {
        "profile": "thesis",
        "window": "standard",
        "centroid_noise_px": 1.0,
        "drop_frames": 0.0,
        "cameras": "ideal",
        "calibration": "measured",
        "detector": "color",
    }
    tables = compare_tables(result)
    assert "| thesis, standard, 1 px |" in tables and "drag+intercept: caught" in tables


def test_the_command_line_refuses_an_unknown_pipeline_or_profile(capsys):
    with pytest.raises(SystemExit):
        cli(["compare", "--pipelines", "drag+fixed"])
    assert "pipeline 'drag+fixed'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli(["compare", "--profiles", "lab"])
    assert "comma-separated list of thesis|real" in capsys.readouterr().err
