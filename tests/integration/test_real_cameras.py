"""A short run with real cameras end to end: the controller is told the drawing (nominal CameraInfo),
the truth goes out on its own keys, and the report judges detection from it; handed the truth as a
calibration file, the controller catches."""

import numpy as np
import pytest

from harness import RunSettings
from harness.calibration import TRUTH_FILE
from harness.compare import CompareSettings, Pipeline, compare, conditions
from harness.evaluation import evaluate
from vision_controller.cameras.calibration_file import read_calibration
from vision_controller.config import Detector, Estimator, Learning, Planner
from world_server.cell.as_built import build_cell
from world_server.cell.layout import CAMERA_IDS, CAMERA_K, T_WORLD_CAMERA
from world_server.cell.profile import Profile
from world_server.cell.throws import Window
from world_server.imaging.camera_model import CameraMode

pytestmark = pytest.mark.slow


def test_a_real_camera_run_tells_the_controller_the_drawing_and_judges_detection(tmp_path):
    settings = RunSettings(
        throws=2,
        seed=3,
        cameras=CameraMode.REAL,
        calibration="nominal",
        learning=Learning.PER_THROW,
        log_dir=tmp_path,
        report=None,
    )
    evaluation = evaluate(settings)
    data, summary = evaluation.data, evaluation.summary
    assert summary["throws"] == 2
    built = build_cell(1)
    for cam in CAMERA_IDS:
        info, true = data.cameras[cam], data.true_cameras[cam]
        assert info.nominal is True
        np.testing.assert_array_equal(info.K, CAMERA_K[cam])
        np.testing.assert_array_equal(info.T_world_camera, T_WORLD_CAMERA[cam])
        np.testing.assert_array_equal(true.K, built.K[cam])
        np.testing.assert_array_equal(true.T_world_camera, built.T_world_camera[cam])
        np.testing.assert_array_equal(true.dist_coeffs, built.dist_coeffs[cam])
    for record in data.throws.values():
        stamps = {t.frame: t for t in record.camera_truth if t.camera_id == "cam2"}
        assert len(stamps) >= record.end.frames
    detection = summary["detection"]
    assert detection["frames"] > 0 and detection["visible"] > 0
    assert evaluation.report["settings"]["cameras"] == "real"


def test_compare_has_a_cameras_dimension(tmp_path):
    run = RunSettings(throws=1, seed=4, learning=Learning.PER_THROW, log_dir=tmp_path)
    grid = conditions(
        profiles=[Profile.REAL],
        windows=[Window.STANDARD],
        noise_px=[0.0],
        drops=[0.0],
        cameras=[CameraMode.IDEAL, CameraMode.REAL],
        calibrations=["nominal"],
    )
    result = compare(CompareSettings(run, grid, (Pipeline(Estimator.DRAG, Planner.INTERCEPT),)))
    ideal, real = result.cells
    assert (ideal.condition.cameras, real.condition.cameras) == (CameraMode.IDEAL, CameraMode.REAL)
    assert ideal.figures["detection"] is None and real.figures["detection"]["frames"] > 0
    assert real.as_dict()["condition"]["cameras"] == "real"


def test_a_truth_calibration_run_catches_with_the_file_the_harness_wrote(tmp_path):
    settings = RunSettings(
        throws=3, seed=31, cameras=CameraMode.REAL, calibration="truth", learning=Learning.PER_THROW, log_dir=tmp_path
    )
    evaluation = evaluate(settings)
    data, summary = evaluation.data, evaluation.summary
    # The file holds what the world says is true: each camera relative to the true base, its delay.
    calibration = read_calibration(tmp_path / TRUTH_FILE)
    for cam in CAMERA_IDS:
        true, measured = data.true_cameras[cam], calibration.camera(cam)
        np.testing.assert_allclose(true.T_world_base @ measured.model().T_base_camera, true.T_world_camera, atol=1e-12)
        np.testing.assert_array_equal(measured.model().K, true.K)
        np.testing.assert_array_equal(measured.model().dist, true.dist_coeffs)
        assert measured.time_offset_s == true.time_offset_s
    assert "catching with the calibration" in (tmp_path / "controller.log").read_text()
    assert evaluation.report["settings"]["calibration"] == "truth"
    assert summary["caught"] >= 2, summary["miss_reasons"]
    assert summary["catch_prediction_error_m"]["median"] < 0.02


def test_compare_runs_the_scene_detector_beside_the_colour_one(tmp_path):
    """With the green mug in view the colour detector often takes it for the ball; the scene
    detector, judged from the same camera truth it never sees, does not."""
    run = RunSettings(throws=2, seed=3, learning=Learning.PER_THROW, log_dir=tmp_path)
    grid = conditions(
        profiles=[Profile.REAL],
        windows=[Window.STANDARD],
        noise_px=[0.0],
        drops=[0.0],
        cameras=[CameraMode.REAL],
        calibrations=["truth"],
        detectors=[Detector.COLOR, Detector.SCENE],
    )
    result = compare(CompareSettings(run, grid, (Pipeline(Estimator.DRAG, Planner.INTERCEPT),)))
    color, scene = (cell.figures["detection"] for cell in result.cells)
    assert color["false"] > 0 and scene["false"] == 0
    # The scene detector's first frames are lost while its backgrounds learn the room.
    assert scene["recall"] > max(0.9, color["recall"]), (scene, color)
    assert result.cells[1].as_dict()["condition"]["detector"] == "scene"
