"""catchlab calibrate's judge: the world's true calibrations as base-frame cameras, a calibration
against them, the report's layout and the table."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import protocol
from harness.__main__ import cli
from harness.calibrate import CalibrateSettings
from harness.calibration_judge import (
    TARGETS,
    calibration_report,
    judge_calibration,
    judgement_table,
    true_cameras,
    validate_calibration_report,
    write_calibration_report,
)
from vision_controller.cameras.calibration_file import CameraCalibration, CellCalibration
from vision_controller.cameras.extrinsics import CameraModel
from world_server.cell.as_built import build_cell
from world_server.cell.layout import CAMERA_IDS, CAMERA_SIZE


def _truths(cell_seed: int = 3) -> dict[str, protocol.TrueCalibration]:
    cell = build_cell(cell_seed)
    return {
        cam: protocol.TrueCalibration(
            world_id="lab",
            camera_id=cam,
            cell_seed=cell_seed,
            width=CAMERA_SIZE[0],
            height=CAMERA_SIZE[1],
            K=cell.K[cam],
            T_world_camera=cell.T_world_camera[cam],
            dist_coeffs=cell.dist_coeffs[cam],
            T_world_base=cell.T_world_base,
            time_offset_s=0.03 + 0.01 * k,
        )
        for k, cam in enumerate(CAMERA_IDS)
    }


def _measured(truths, *, dx_m=0.0, dt_s=0.0, df=0.0) -> CellCalibration:
    true, _ = true_cameras(truths)
    cameras = []
    for camera in true:
        model = camera.model()
        K, T = model.K.copy(), model.T_base_camera.copy()
        K[0, 0] *= 1.0 + df
        T[0, 3] += dx_m
        moved = CameraModel(K, model.dist, T)
        cameras.append(
            CameraCalibration.from_model(camera.camera_name, moved, CAMERA_SIZE, camera.time_offset_s + dt_s, 0.1, 30)
        )
    return CellCalibration(tuple(cameras), "2026-12-22T05:00:00+00:00")


def test_the_truth_judged_against_itself_has_no_error():
    truths = _truths()
    true, T_world_base = true_cameras(truths)
    cell = build_cell(3)
    np.testing.assert_allclose(T_world_base, cell.T_world_base)
    np.testing.assert_allclose(
        true[0].model().T_base_camera, np.linalg.inv(cell.T_world_base) @ cell.T_world_camera["cam2"], atol=1e-12
    )
    judgement = judge_calibration(_measured(truths), truths)
    for error in judgement.cameras.values():
        assert error.focal_error_rel < 1e-12 and error.position_error_m < 1e-12 and error.time_offset_error_s < 1e-12
    assert judgement.catch_region.catch_region_max_error_m < 1e-9 and judgement.catch_region.points > 100


def test_errors_show_where_the_calibration_is_off_and_the_report_says_which_targets_it_met(tmp_path):
    truths = _truths()
    judgement = judge_calibration(_measured(truths, dx_m=0.004, dt_s=-0.0008, df=0.002), truths)
    for error in judgement.cameras.values():
        assert error.position_error_m == pytest.approx(0.004)
        assert error.time_offset_error_s == pytest.approx(0.0008)
        assert error.focal_error_rel == pytest.approx(0.002)
    report = calibration_report(judgement, settings={"cell_seed": 3}, calibration_file="cell.yaml", wall_s=80.0)
    assert report["met"]["focal_error_rel"] and not report["met"]["time_offset_error_s"]
    assert report["met"]["wall_s"] and set(report["met"]) == set(TARGETS)
    write_calibration_report(report, tmp_path / "r.json")
    again = json.loads((tmp_path / "r.json").read_text())
    validate_calibration_report(again)
    assert again["cameras"]["cam3"]["position_error_m"] == pytest.approx(0.004)
    table = judgement_table(judgement, 80.0)
    assert "time_offset_error_s" in table and "MISSED" in table and "catch_region_rms_error_m" in table


def test_bad_truths_and_reports_are_refused():
    truths = _truths()
    with pytest.raises(ValueError, match="no true calibration of cam3"):
        true_cameras({"cam2": truths["cam2"]})
    synced = dict(truths, cam3=dataclasses.replace(truths["cam3"], time_offset_s=None))
    with pytest.raises(ValueError, match="cam3's true calibration has no time offset"):
        true_cameras(synced)
    one = _measured(truths)
    with pytest.raises(ValueError, match="no camera 'cam3' in the calibration"):
        judge_calibration(CellCalibration(one.cameras[:1], one.date), truths)
    report = calibration_report(judge_calibration(one, truths), settings={}, calibration_file="cell.yaml", wall_s=1.0)
    report["cameras"]["cam2"]["focal_error_rel"] = "small"
    with pytest.raises(ValueError, match=r"Expected `float`, got `str` - at `\$.cameras\[...\].focal_error_rel`"):
        validate_calibration_report(report)
    del report["cameras"]["cam2"]["focal_error_rel"]
    with pytest.raises(ValueError, match="missing required field `focal_error_rel`"):
        validate_calibration_report(report)


def test_calibrate_settings_pass_only_what_is_given():
    settings = CalibrateSettings(out="cell.yaml", stops=20, board_views=12)
    assert settings.controller_options() == ["--stops", "20", "--board-views", "12"]
    with pytest.raises(ValueError, match="cell seed must be >= 0"):
        CalibrateSettings(out="cell.yaml", cell_seed=-1)
    with pytest.raises(SystemExit):
        cli(["calibrate"])  # --out is required
