"""``catchlab calibrate`` end to end on a short plan: the calibration-task world and ``vision-controller
calibrate`` as processes, the file they write loaded, and its errors against the world's truth within
loose bounds (a short plan measures the cell roughly; docs/calibration.md has the full plan's figures)."""

from __future__ import annotations

import json

import pytest
from conftest import endpoint, free_port, start_module, stop_process

from harness.__main__ import cli
from harness.calibration_judge import validate_calibration_report
from vision_controller.cameras.calibration_file import read_calibration

pytestmark = pytest.mark.slow  # starts the real processes

SHORT = ("--stops", "12", "--moves", "3", "--board-views", "12", "--frames-per-stop", "2")


def test_a_short_calibration_on_loopback_writes_a_file_near_the_truth(tmp_path, capsys):
    out, report_path = tmp_path / "cell.yaml", tmp_path / "report.json"
    code = cli(
        ["calibrate", "--out", str(out), "--report", str(report_path), "--cell-seed", "2", "--seed", "3", *SHORT]
        + ["--log-dir", str(tmp_path / "logs"), "--views", str(tmp_path / "views")]
    )
    printed = capsys.readouterr().out
    assert code == 0, printed
    calibration = read_calibration(out)
    assert [c.camera_name for c in calibration.cameras] == ["cam2", "cam3"]
    assert all(c.views >= 6 for c in calibration.cameras)
    report = json.loads(report_path.read_text())
    validate_calibration_report(report)
    assert report["settings"]["stops"] == 12
    for cam, error in report["cameras"].items():
        assert error["reprojection_rms_px"] < 0.3, (cam, error)
        assert error["focal_error_rel"] < 0.02, (cam, error)
        assert error["principal_point_error_px"] < 8.0, (cam, error)
        assert error["time_offset_error_s"] < 3e-3, (cam, error)
        assert error["position_error_m"] < 0.1, (cam, error)
    assert report["catch_region"]["catch_region_rms_error_m"] < 0.05, report["catch_region"]
    assert "catch_region_rms_error_m" in printed and "time offset" in printed
    assert sorted(p.name for p in (tmp_path / "views").iterdir())[:1] == ["cam2_board_00.png"]


def test_a_calibrating_controller_that_meets_a_catch_world_says_so_and_exits_2(tmp_path, process_log):
    port, world_id = free_port(), "catch1"
    world = start_module(
        "world_server", "--world", world_id, "--profile", "thesis", "--throws", "1", "--listen", endpoint(port),
        log_path=process_log("world"),
    )  # fmt: skip
    try:
        log_path = process_log("calibrate")
        controller = start_module(
            "vision_controller", "calibrate", "--out", str(tmp_path / "cell.yaml"), "--world", world_id,
            "--connect", endpoint(port), "--no-progress", log_path=log_path,
        )  # fmt: skip
        assert controller.wait(60) == 2
        assert f"world {world_id!r} serves the catch task, not calibration" in log_path.read_text()
        assert not (tmp_path / "cell.yaml").exists()
    finally:
        stop_process(world)
