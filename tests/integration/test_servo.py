"""A short closed-loop run with real cameras: the controller finds the gripper's markers, learns
a camera knocked after calibration, and the report carries each throw's correction."""

import pytest

from harness import RunSettings
from harness.evaluation import evaluate
from vision_controller.config import Detector, Servo
from world_server.imaging.camera_model import CameraMode

pytestmark = pytest.mark.slow


def test_a_knocked_camera_is_corrected_within_a_throw(tmp_path):
    settings = RunSettings(
        throws=3,
        seed=31,
        cameras=CameraMode.REAL,
        calibration="truth",
        detector=Detector.SCENE,
        servo=Servo.CLOSED,
        world_args=("--knock-camera=cam3:1:10:0.5",),
        log_dir=tmp_path,
    )
    evaluation = evaluate(settings)
    throws = evaluation.report["throws"]
    assert evaluation.report["settings"]["servo"] == "closed"
    assert [sorted(t["servo_correction"]) for t in throws] == [["cam2", "cam3"]] * 3
    # Before the knock the truth needs little correction; one throw after it, cam3 has most of it.
    assert throws[0]["servo_correction"]["cam3"]["rotation_deg"] < 0.15
    assert 0.2 < throws[2]["servo_correction"]["cam3"]["rotation_deg"] < 0.7
    assert throws[2]["servo_correction"]["cam2"]["rotation_deg"] < 0.2
    # judged against the truth: the knock's throw saw through the old cameras, the next one through the corrected
    knocked, corrected = (throws[k]["rig_error"] for k in (1, 2))
    assert knocked["cameras"]["cam3"]["rotation_error_deg"] > 0.45
    assert corrected["catch_region_rms_error_m"] < 0.6 * knocked["catch_region_rms_error_m"]
    log = (tmp_path / "controller.log").read_text()
    assert "servo closed: looking for 4 gripper markers" in log
