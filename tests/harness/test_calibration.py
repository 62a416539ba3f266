"""The calibration a run's controller catches with: the cell's own (measured once and cached),
nominal, the world's truth written to a file of the calibration format, or a file; checked before
any process starts; compare's calibration dimension."""

import numpy as np
import pytest

from harness.calibration import (
    CACHE_ENV,
    TRUTH_FILE,
    camera_options,
    check_calibration_file,
    controller_calibration,
    kinematic_error,
    measured_calibration,
    true_calibration,
    world_cameras,
)
from harness.compare import CompareSettings, conditions
from harness.settings import WORLD, RunSettings
from vision_controller.cameras.calibration_file import CalibrationFileError, read_calibration, write_calibration
from world_server.cell.as_built import build_cell
from world_server.cell.layout import CAMERA_IDS, CAMERA_SIZE
from world_server.cell.profile import Profile
from world_server.cell.throws import Window
from world_server.imaging.camera_model import CameraMode, CameraModelConfig, ShutterMode
from world_server.imaging.shutter import ShutterConfig, draw_clocks


def test_the_truth_file_holds_the_built_cameras_relative_to_the_true_base():
    calibration = true_calibration(CameraModelConfig(mode=CameraMode.REAL, cell_seed=3))
    cell = build_cell(3)
    clocks = draw_clocks(ShutterConfig(), run_seed=11, cell_seed=3)
    for cam in CAMERA_IDS:
        c = calibration.camera(cam)
        model = c.model()
        np.testing.assert_allclose(cell.T_world_base @ model.T_base_camera, cell.T_world_camera[cam], atol=1e-12)
        np.testing.assert_array_equal(model.K, cell.K[cam])
        np.testing.assert_array_equal(model.dist, cell.dist_coeffs[cam])
        assert c.time_offset_s == clocks[cam].delay_s  # the cell's delay, whatever the run's seed
        assert (c.image_width, c.image_height) == CAMERA_SIZE


def test_synced_shutters_have_no_time_offset():
    calibration = true_calibration(CameraModelConfig(mode=CameraMode.REAL, shutters=ShutterMode.SYNCED))
    assert [c.time_offset_s for c in calibration.cameras] == [0.0, 0.0]


def test_the_worlds_cameras_are_read_from_its_options():
    settings = RunSettings(cameras=CameraMode.REAL, shutters=ShutterMode.SYNCED, cell_seed=3, calibration="truth")
    cameras = world_cameras(settings.process_args(WORLD))
    assert cameras == CameraModelConfig(mode=CameraMode.REAL, shutters=ShutterMode.SYNCED, cell_seed=3)


def test_the_controller_gets_the_file_it_catches_with(tmp_path, monkeypatch):
    assert controller_calibration("nominal", [], tmp_path) == []
    args = controller_calibration("truth", ["--cameras", "real", "--cell-seed", "2"], tmp_path)
    assert args == ["--calibration", str((tmp_path / TRUTH_FILE).resolve())]
    written = read_calibration(args[1])
    expected = true_calibration(CameraModelConfig(mode=CameraMode.REAL, cell_seed=2))
    assert written.cameras == expected.cameras
    monkeypatch.chdir(tmp_path)  # a file is handed over by its full path: the controller runs elsewhere
    assert controller_calibration("cell.yaml", [], tmp_path) == ["--calibration", str(tmp_path.resolve() / "cell.yaml")]


def test_a_bad_calibration_is_refused_before_any_process_starts(tmp_path):
    with pytest.raises(ValueError, match="calibration truth: needs cameras real"):
        RunSettings(cameras=CameraMode.IDEAL, calibration="truth")
    with pytest.raises(ValueError, match="calibration: expected measured, nominal, truth or a file's path"):
        RunSettings(calibration="")
    with pytest.raises(CalibrationFileError, match="no such calibration file"):
        check_calibration_file(str(tmp_path / "none.yaml"))
    (tmp_path / "bad.yaml").write_text("version: [1\n")
    with pytest.raises(CalibrationFileError, match="bad.yaml: not valid YAML"):
        check_calibration_file(str(tmp_path / "bad.yaml"))
    check_calibration_file("nominal")


def test_the_report_records_the_calibration():
    assert RunSettings().report_settings()["calibration"] == "measured"
    assert RunSettings(cameras=CameraMode.REAL, calibration="truth").report_settings()["calibration"] == "truth"


def test_compare_has_a_calibration_dimension_for_real_cameras():
    grid = conditions(
        profiles=[Profile.REAL],
        windows=[Window.STANDARD],
        noise_px=[0.0],
        drops=[0.0],
        cameras=[CameraMode.IDEAL, CameraMode.REAL],
        calibrations=["nominal", "truth"],
    )
    assert [c.label for c in grid] == [
        "real, standard",
        "real, standard, real cameras, nominal calibration",
        "real, standard, real cameras, truth calibration",
    ]
    settings = CompareSettings(RunSettings(throws=1, cameras=CameraMode.REAL), grid)
    assert [settings.cell_run(c, settings.pipelines[1]).calibration for c in grid] == ["nominal", "nominal", "truth"]


def test_camera_options_make_the_same_cameras_again():
    for cameras in (
        CameraModelConfig(mode=CameraMode.REAL, cell_seed=4),
        CameraModelConfig(mode=CameraMode.REAL, shutters=ShutterMode.SYNCED, distractors=False, exposure_s=0.002),
    ):
        assert world_cameras(camera_options(cameras)) == cameras


def test_a_cell_is_calibrated_once_and_its_file_cached(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    calls = []

    def calibrate(out, cameras, world_args):
        calls.append(cameras.cell_seed)
        write_calibration(out, true_calibration(cameras))

    real = ["--cameras", "real", "--cell-seed", "3"]
    path = measured_calibration(world_cameras(real), calibrate=calibrate)
    assert calls == [3] and path.parent == tmp_path / "cache" / "calibration" and path.name.startswith("cell3-")
    assert measured_calibration(world_cameras(real), calibrate=calibrate) == path and calls == [3]
    # The run's controller is handed the cached file: no calibration runs again.
    assert controller_calibration("measured", real, tmp_path) == ["--calibration", str(path.resolve())]
    other = measured_calibration(world_cameras([*real, "--distortion", "off"]), calibrate=calibrate)
    assert other != path and calls == [3, 3]
    measured_calibration(world_cameras(real), calibrate=calibrate, refresh=True)
    assert calls == [3, 3, 3]
    assert controller_calibration("measured", ["--cameras", "ideal"], tmp_path) == []


def test_the_arm_error_is_calibrated_with_but_a_knock_or_a_base_shift_is_not(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path))
    worlds = []

    def calibrate(out, cameras, world_args):
        worlds.append(list(world_args))
        write_calibration(out, true_calibration(cameras))

    real = ["--cameras", "real", "--cell-seed", "2"]
    after = [*real, "--knock-camera", "cam2:3:10:0.5", "--base-shift", "4"]
    assert not kinematic_error(after) and kinematic_error([*after, "--kinematic-error"])
    assert not kinematic_error([*real, "--kinematic-error", "off"])
    plain = measured_calibration(world_cameras(after), arm_error=kinematic_error(after), calibrate=calibrate)
    arm = measured_calibration(world_cameras(real), arm_error=True, calibrate=calibrate)
    assert arm != plain and worlds == [camera_options(world_cameras(real)), [*worlds[0], "--kinematic-error", "on"]]
    # A run is handed the calibration of its arm, whatever happened to the cell after it.
    assert controller_calibration("measured", after, tmp_path) == ["--calibration", str(plain.resolve())]
    arm_run = [*after, "--kinematic-error", "on"]
    assert controller_calibration("measured", arm_run, tmp_path) == ["--calibration", str(arm.resolve())]


def test_a_calibration_that_writes_no_usable_file_is_not_cached(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path))

    def broken(out, cameras, world_args):
        out.write_text("version: 1\n")

    cameras = world_cameras(["--cameras", "real"])
    with pytest.raises(CalibrationFileError, match="partial.yaml"):
        measured_calibration(cameras, calibrate=broken)
    assert not list((tmp_path / "calibration").glob("*[0-9a-f].yaml"))
