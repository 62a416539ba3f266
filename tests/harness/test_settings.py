"""The harness's real-cell settings reach the processes, and the world's verdicts reach the report."""

import math

import pytest

import protocol
from harness import RunData
from harness.report import build_report
from harness.report_schema import validate_report
from harness.settings import CONTROLLER, WORLD, RunSettings
from vision_controller.config import CatchAt, Detector, Estimator, Planner, catching_at
from world_server.cell.profile import Profile
from world_server.cell.throws import Window
from world_server.imaging.camera_model import CameraMode


def test_by_default_a_run_is_the_real_cell_with_the_drag_catcher():
    settings = RunSettings()
    world, controller = settings.process_args(WORLD), settings.process_args(CONTROLLER)
    assert world[world.index("--profile") + 1] == "real"
    assert [controller[controller.index(o) + 1] for o in ("--estimator", "--planner", "--catch-at")] == [
        "drag",
        "intercept",
        "region",
    ]
    assert (settings.report_settings()["estimator"], settings.report_settings()["planner"]) == ("drag", "intercept")


def test_the_detector_is_the_cameras_unless_given():
    settings = RunSettings(cameras=CameraMode.IDEAL)
    controller = settings.process_args(CONTROLLER)
    assert controller[controller.index("--detector") + 1] == "color"  # the thesis's, for ideal cameras
    assert settings.report_settings()["detector"] == "color"
    scene = RunSettings(cameras=CameraMode.IDEAL, detector=Detector.SCENE)
    controller = scene.process_args(CONTROLLER)
    assert controller[controller.index("--detector") + 1] == "scene"
    assert scene.report_settings()["detector"] == "scene"
    with pytest.raises(ValueError, match="detector: expected a Detector"):
        RunSettings(detector="scene")


def test_the_thesis_profile_is_the_thesis_lab_and_pipeline_with_no_real_cell_option():
    settings = RunSettings(profile=Profile.THESIS)
    world = settings.process_args(WORLD)
    assert world[world.index("--profile") + 1] == "thesis"
    assert "--window" not in world and "--latency-ms" not in world  # the profile's own defaults
    controller = settings.process_args(CONTROLLER)
    assert controller[controller.index("--latency-ms") + 1] == "0.0"
    assert [controller[controller.index(o) + 1] for o in ("--estimator", "--planner")] == ["thesis", "plane"]
    assert settings.report_settings()["estimator"] == "thesis"


def test_a_pipeline_given_is_the_one_used_in_either_profile():
    settings = RunSettings(profile=Profile.THESIS, estimator=Estimator.DRAG, planner=Planner.INTERCEPT)
    controller = settings.process_args(CONTROLLER)
    assert controller.count("--estimator") == 1 and controller[controller.index("--estimator") + 1] == "drag"
    assert controller[controller.index("--catch-at") + 1] == "plane"
    rays = RunSettings(estimator=Estimator.RAYS, planner=Planner.PLANE).process_args(CONTROLLER)
    assert (rays[rays.index("--estimator") + 1], rays.count("--planner")) == ("rays", 1)


def test_the_real_profile_gives_the_controller_its_nominal_latency():
    settings = RunSettings(profile=Profile.REAL, estimator=Estimator.DRAG, planner=Planner.INTERCEPT)
    assert settings.nominal_latency_ms == pytest.approx(60.0)
    controller = settings.process_args(CONTROLLER)
    assert controller[controller.index("--planner") + 1] == "intercept"
    assert controller[controller.index("--latency-ms") + 1] == "60.0"
    explicit = RunSettings(profile=Profile.REAL, window=Window.STANDARD, latency_ms=90.0)
    world = explicit.process_args(WORLD)
    assert world[world.index("--window") + 1] == "standard" and world[world.index("--latency-ms") + 1] == "90.0"
    controller = explicit.process_args(CONTROLLER)
    assert controller[controller.index("--latency-ms") + 1] == "90.0"
    assert controller[-2:] == ["--catch-at", "region"]


def test_the_controller_catches_where_the_profile_counts_a_catch_unless_told():
    def catch_at(settings):
        args = settings.process_args(CONTROLLER)
        assert args.count("--catch-at") == 1
        return args[args.index("--catch-at") + 1]

    assert catch_at(RunSettings(profile=Profile.THESIS)) == "plane"
    assert catch_at(RunSettings(profile=Profile.REAL)) == "region"
    assert catch_at(RunSettings(profile=Profile.THESIS, catch_at=CatchAt.REGION)) == "region"
    assert catching_at(CatchAt.PLANE).planes_x_m.tolist() == [-3.0]
    assert len(catching_at(CatchAt.REGION).planes_x_m) > 1


def test_a_wrong_kind_of_setting_is_refused():
    with pytest.raises(ValueError, match="window: expected a Window"):
        RunSettings(window="extended")


def _throw(throw_id: int, **end) -> list[protocol.Message]:
    params = dict(x0=0.0, y0=0.0, z0=1.0, v0=6.0, theta=0.4, phi=math.radians(91.0))
    return [
        protocol.ThrowEvent(throw_id=throw_id, event="start", t_s=0.0, **params),
        protocol.ThrowEvent(throw_id=throw_id, event="end", t_s=0.6, frames=18, **params, **end),
    ]


def test_physical_and_geometric_verdicts_and_miss_reasons_reach_the_report():
    data = RunData(settings={"throws": 3})
    messages = [
        *_throw(0, reason="crossed", caught=True, caught_geometric=False, contact_link="palm", contact_t_s=0.55),
        *_throw(1, reason="crossed", caught=False, caught_geometric=True, miss_reason="bounced_out"),
        *_throw(2, reason="crossed", caught=False, caught_geometric=False, miss_reason="passed"),
    ]
    for message in messages:
        data.add(message)
    report = build_report(data)
    validate_report(report)
    summary = report["summary"]
    assert (summary["caught"], summary["caught_geometric"]) == (1, 1)
    assert summary["catch_rate_geometric"] == pytest.approx(1 / 3)
    assert summary["miss_reasons"] == {"bounced_out": 1, "passed": 1}
    first = report["throws"][0]
    assert first["contact_link"] == "palm" and first["contact_t_s"] == pytest.approx(0.55)
    assert first["miss_reason"] is None and first["caught_geometric"] is False


def test_a_thesis_run_reports_no_real_cell_verdicts():
    data = RunData(settings={"throws": 1})
    for message in _throw(0, reason="ground", caught=False):
        data.add(message)
    summary = build_report(data)["summary"]
    assert summary["caught_geometric"] is None and summary["miss_reasons"] is None
