"""The harness's camera settings: passed to the world, recorded only with real cameras, checked before
any process starts; compare's cameras dimension."""

import pytest

from harness.compare import CompareSettings, conditions
from harness.settings import CONTROLLER, WORLD, RunSettings
from vision_controller.config import Detector
from world_server.cell.profile import Profile
from world_server.cell.throws import Window
from world_server.imaging.camera_model import CameraMode, ShutterMode, Switch


def test_real_cameras_and_their_parts_go_to_the_world_and_into_the_report():
    settings = RunSettings(cameras=CameraMode.REAL, sensor=Switch.OFF, shutters=ShutterMode.SYNCED, cell_seed=3)
    args = settings.process_args(WORLD)
    for option, value in (("--cameras", "real"), ("--sensor", "off"), ("--shutters", "synced"), ("--cell-seed", "3")):
        assert args[args.index(option) + 1] == value
    recorded = settings.report_settings()
    assert (recorded["cameras"], recorded["sensor"], recorded["blur"], recorded["cell_seed"]) == (
        "real",
        "off",
        None,
        3,
    )


def test_the_real_cell_has_real_cameras_and_the_scene_detector_unless_told_otherwise():
    real, thesis = RunSettings(), RunSettings(profile=Profile.THESIS)
    assert (real.cameras, real.run_detector, real.calibration) == (CameraMode.REAL, Detector.SCENE, "measured")
    assert (thesis.cameras, thesis.run_detector) == (CameraMode.IDEAL, Detector.COLOR)
    world, controller = real.process_args(WORLD), real.process_args(CONTROLLER)
    assert world[world.index("--cameras") + 1] == "real"
    assert controller[controller.index("--detector") + 1] == "scene"
    ideal = RunSettings(cameras=CameraMode.IDEAL)
    assert ideal.run_detector is Detector.COLOR
    assert RunSettings(profile=Profile.THESIS, cameras=CameraMode.REAL).run_detector is Detector.SCENE
    # An ideal camera's noises ask for ideal cameras; with real ones the world would refuse them.
    assert RunSettings(centroid_noise_px=1.0).cameras is CameraMode.IDEAL
    assert RunSettings(pixel_noise=2.0).cameras is CameraMode.IDEAL
    assert RunSettings(drop_frames=0.1).cameras is CameraMode.REAL
    with pytest.raises(ValueError, match="centroid noise shifts an ideal camera's ball"):
        RunSettings(cameras=CameraMode.REAL, centroid_noise_px=1.0)


def test_an_ideal_run_records_no_camera_setting():
    recorded = RunSettings(cameras=CameraMode.IDEAL).report_settings()
    assert not {"cameras", "sensor", "distractors", "exposure_ms"} & recorded.keys()


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(cameras=CameraMode.IDEAL, sensor=Switch.OFF), "sensor: a part of the real cameras, needs cameras real"),
        (dict(cameras=CameraMode.IDEAL, cell_seed=2), "cell_seed: a part of the real cameras"),
        (dict(cameras=CameraMode.REAL, cell_seed=-1), "cell seed must be an integer >= 0"),
        (dict(cameras=CameraMode.REAL, exposure_ms=40.0), "exposure must be in"),
        (dict(cameras="real"), "cameras: expected a CameraMode"),
    ],
)
def test_bad_camera_settings_are_refused_before_any_process_starts(kwargs, message):
    with pytest.raises(ValueError, match=message):
        RunSettings(**kwargs)


def test_compare_gives_the_parts_to_the_real_camera_conditions_only():
    run = RunSettings(throws=1, cameras=CameraMode.REAL, blur=Switch.OFF)
    grid = conditions(
        profiles=[Profile.REAL],
        windows=[Window.STANDARD],
        noise_px=[0.0],
        drops=[0.0],
        cameras=[CameraMode.IDEAL, CameraMode.REAL],
    )
    settings = CompareSettings(run, grid)
    ideal, real = (settings.cell_run(c, settings.pipelines[0]) for c in grid)
    assert (ideal.cameras, ideal.blur) == (CameraMode.IDEAL, None)
    assert (real.cameras, real.blur) == (CameraMode.REAL, Switch.OFF)
    assert [c.label for c in grid] == ["real, standard", "real, standard, real cameras, measured calibration"]
    with pytest.raises(ValueError, match="real cameras take no centroid noise"):
        CompareSettings(
            run,
            conditions(
                profiles=[Profile.REAL],
                windows=[Window.STANDARD],
                noise_px=[1.0],
                drops=[0.0],
                cameras=[CameraMode.REAL],
            ),
        )
