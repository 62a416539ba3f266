"""The figures: every file of a real run is a PNG, in the thesis and the real profile; runs with
missing parts still draw what they have; the sweep plot; the projection the figures use against
the controller's; the joint-motion figure plots the robot's own numbers; fig. 16's gripper is where
the world's contact says it was."""

from __future__ import annotations

import copy
import dataclasses
import logging
import struct
import subprocess
import sys

import numpy as np
import pytest

import protocol
from harness import RunData, RunSettings, ThrowRecord, run_loopback
from harness.catch import ball_at
from harness.figures import draw_figures, draw_sweep, project_world
from harness.figures.gripper import (
    closed_at,
    gripper_boxes_tool,
    gripper_moment,
    tool_pose_at,
)
from harness.figures.joints import joint_motion, joint_motion_figure
from harness.report import build_report
from vision_controller.config import Estimator, Planner
from world_server.cell.layout import BALL_RADIUS_M
from world_server.cell.profile import Profile
from world_server.imaging.camera_model import CameraMode
from world_server.robot import urdf as robot

THROW_FIGURES = [
    "fig11_image_trajectories.png",
    "fig12_segmentation.png",
    "fig13_trajectory_xy.png",
    "fig14_trajectory_xz.png",
    "fig15_identification.png",
    "fig16_catch_plane.png",
    "fig17_prediction_error.png",
    "fig18_noise_cam2.png",
    "fig19_noise_cam3.png",
    "joint_speed_acceleration.png",
]
RUN_FIGURES = ["miss_histogram.png"]


@pytest.fixture(scope="module")
def run3(tmp_path_factory) -> RunData:
    return run_loopback(RunSettings(throws=3, seed=1, profile=Profile.THESIS, log_dir=tmp_path_factory.mktemp("run3")))


@pytest.fixture(scope="module")
def real2(tmp_path_factory) -> RunData:
    """Two throws in the real cell, with the catcher: drag, latency, the interpolator, the gripper."""
    settings = RunSettings(
        profile=Profile.REAL,
        cameras=CameraMode.IDEAL,  # the figures' geometry checks are of the ideal cameras' throws
        estimator=Estimator.DRAG,
        planner=Planner.INTERCEPT,
        throws=2,
        seed=1,
        log_dir=tmp_path_factory.mktemp("real2"),
    )
    return run_loopback(settings)


def _png_size(path) -> tuple[int, int]:
    """(width, height) from the PNG's IHDR chunk, after checking the signature."""
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path.name} is not a PNG"
    return struct.unpack(">II", head[16:24])


def _assert_pngs(paths, names):
    assert sorted(p.name for p in paths) == sorted(names)
    for path in paths:
        assert path.exists() and path.stat().st_size > 10_000, path.name
        width, height = _png_size(path)
        assert width >= 800 and height >= 400, f"{path.name}: {width}x{height} px is too small to read"


@pytest.mark.slow
def test_every_figure_of_a_real_run_is_a_png(run3, tmp_path):
    paths = draw_figures(run3, tmp_path / "figs")
    _assert_pngs(paths, THROW_FIGURES + RUN_FIGURES)
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == sorted(THROW_FIGURES + RUN_FIGURES)


@pytest.mark.slow
def test_a_throw_without_kept_images_skips_fig12_and_says_so(run3, tmp_path, caplog):
    throw_id = next(r.throw_id for r in run3.finished if not r.images)
    with caplog.at_level(logging.INFO, logger="harness.figures"):
        paths = draw_figures(run3, tmp_path, throw_id=throw_id)
    _assert_pngs(paths, [n for n in THROW_FIGURES if n != "fig12_segmentation.png"] + RUN_FIGURES)
    assert f"throw {throw_id} has no kept camera image: fig12_segmentation.png not drawn" in caplog.text


def _stripped(data: RunData) -> RunData:
    """The real run with its first throw emptied (no traces, commands, images, ground truth) and
    ending on the ground, and its second throw never ending."""
    data = copy.deepcopy(data)
    first, second = data.finished[0], data.finished[1]
    first.traces, first.commands, first.images, first.truth = [], [], {}, []
    first.end = dataclasses.replace(
        first.end, reason="ground", caught=False, miss_m=None, crossing_world=None, tcp_world=None, t_cross_s=None
    )
    second.end = None
    return data


@pytest.mark.slow
def test_a_throw_with_nothing_recorded_still_draws(run3, tmp_path):
    data = _stripped(run3)
    paths = draw_figures(data, tmp_path, throw_id=data.finished[0].throw_id)
    _assert_pngs(paths, [n for n in THROW_FIGURES if n != "fig12_segmentation.png"] + RUN_FIGURES)


@pytest.mark.slow
def test_an_unfinished_throw_and_missing_calibration_still_draw(run3, tmp_path):
    data = _stripped(run3)
    data.cameras = {}
    unfinished = next(r.throw_id for r in data.throws.values() if r.end is None)
    paths = draw_figures(data, tmp_path, throw_id=unfinished)
    _assert_pngs(paths, [n for n in THROW_FIGURES if n != "fig12_segmentation.png"] + RUN_FIGURES)


def test_a_hand_made_throw_without_predictions_draws(tmp_path):
    data = RunData()
    record = ThrowRecord(0, protocol.ThrowEvent(0, "start", 0.0, 0.0, 0.0, 1.0, 6.0, 0.4, 1.6))
    record.traces = [
        protocol.ControllerTrace(0, f, f / 30.0, 0, "sample lost", np.zeros(6), uv_cam2=np.array([100.0 + f, 80.0]))
        for f in range(4)
    ]
    data.throws[0] = record
    paths = draw_figures(data, tmp_path)  # no calibration, no ground truth, no end, no prediction
    _assert_pngs(paths, [n for n in THROW_FIGURES if n != "fig12_segmentation.png"] + RUN_FIGURES)


def test_a_run_without_throws_draws_only_the_histogram(tmp_path):
    paths = draw_figures(RunData(), tmp_path)
    assert [p.name for p in paths] == RUN_FIGURES
    assert paths[0].read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_an_unknown_throw_is_refused(run3, tmp_path):
    with pytest.raises(ValueError, match=r"throw_id 99 is not in the run \(throws \[0, 1, 2\]\)"):
        draw_figures(run3, tmp_path, throw_id=99)


@pytest.mark.slow
def test_draw_sweep_writes_a_png(run3, tmp_path):
    summary = build_report(run3)["summary"]
    rng = np.random.default_rng(3)
    rows = []
    for level in (0.0, 0.5, 1.0, 2.0, 4.0):
        row = copy.deepcopy(summary)
        row["catch_rate"] = max(0.0, 1.0 - 0.2 * level + rng.normal(0, 0.02))
        row["miss_m"] = {"median": 0.004 * level, "p95": 0.009 * level, "max": 0.012 * level}
        rows.append(row)
    rows[-1]["catch_rate"] = None  # a level without finished throws
    path = draw_sweep(
        "centroid_noise_px", levels=[0.0, 0.5, 1.0, 2.0, 4.0], rows=rows, path=tmp_path / "sweep" / "noise.png"
    )
    assert path == tmp_path / "sweep" / "noise.png"
    assert _png_size(path)[0] >= 800


def test_draw_sweep_with_nothing_measured_still_draws(tmp_path):
    path = draw_sweep(
        "pixel_noise", levels=[1.0], rows=[build_report(RunData())["summary"]], path=tmp_path / "empty.png"
    )
    assert path.read_bytes()[:4] == b"\x89PNG"


def test_draw_sweep_needs_one_summary_per_level(tmp_path):
    with pytest.raises(ValueError, match=r"expected one summary per level, got 2 levels and 1 summaries"):
        draw_sweep("pixel_noise", levels=[0.0, 1.0], rows=[{}], path=tmp_path / "x.png")


@pytest.mark.slow
def test_project_world_matches_the_controllers_projection(run3):
    from protocol.conventions import projection

    rng = np.random.default_rng(5)
    p_world = np.column_stack([rng.uniform(-3.0, 0.0, 200), rng.uniform(-0.5, 0.5, 200), rng.uniform(0.3, 1.5, 200)])
    for camera in run3.cameras.values():
        P = projection(camera.K, camera.T_world_camera)
        uvw = np.hstack([p_world, np.ones((200, 1))]) @ P.T
        in_front = uvw[:, 2] > 0
        np.testing.assert_allclose(project_world(camera, p_world), uvw[in_front, :2] / uvw[in_front, 2:], atol=1e-9)


@pytest.mark.slow
def test_project_world_drops_points_behind_the_camera_and_checks_shapes(run3):
    camera = run3.cameras["cam2"]
    centre = camera.T_world_camera[:3, 3]
    behind = centre - camera.T_world_camera[:3, 2]  # one metre against the optical axis
    assert project_world(camera, behind[None]).shape == (0, 2)
    with pytest.raises(ValueError, match=r"expected world points of shape \(N, 3\), got \(3,\)"):
        project_world(camera, behind)


@pytest.mark.slow
def test_importing_the_figures_leaves_matplotlib_state_alone():
    code = "import sys, harness.figures; print('matplotlib.pyplot' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.slow
def test_every_figure_of_a_real_profile_run_is_a_png(real2, tmp_path):
    for record in real2.finished:
        paths = draw_figures(real2, tmp_path / str(record.throw_id), throw_id=record.throw_id)
        _assert_pngs(paths, [n for n in THROW_FIGURES if n != "fig12_segmentation.png" or record.images] + RUN_FIGURES)
        # The gripper's two views under the catch plane: fig. 16 is two rows high in the real cell.
        assert _png_size(tmp_path / str(record.throw_id) / "fig16_catch_plane.png")[1] >= 1200


@pytest.mark.slow
def test_a_real_throw_without_an_end_or_ground_truth_still_draws_its_gripper(real2, tmp_path):
    data = copy.deepcopy(real2)
    record = data.finished[0]
    record.end, record.truth, record.commands = None, [], []
    paths = draw_figures(data, tmp_path, throw_id=record.throw_id)
    _assert_pngs(paths, [n for n in THROW_FIGURES if n != "fig12_segmentation.png" or record.images] + RUN_FIGURES)
    moment = gripper_moment(record)
    assert moment.what == "last frame" and moment.ball_world is None
    assert moment.T_world_tool == pytest.approx(record.states[-1].T_world_tool)


def _joint_lines(ax) -> list:
    return [line for line in ax.get_lines() if line.get_label().startswith("joint ")]


@pytest.mark.slow
def test_the_joint_figure_plots_the_robots_reported_speeds_and_their_differences(real2):
    record = real2.finished[0]
    fig = joint_motion_figure(record, "test")
    speed_ax, acc_ax = fig.axes[:2]
    t_s = np.array([s.t_s for s in record.states])
    qd_rad_s = np.deg2rad(np.array([s.qd_deg_s for s in record.states]))
    speed_lines, acc_lines = _joint_lines(speed_ax), _joint_lines(acc_ax)
    assert len(speed_lines) == len(acc_lines) == 6
    for j in range(6):
        np.testing.assert_allclose(speed_lines[j].get_xdata(), t_s)
        np.testing.assert_allclose(speed_lines[j].get_ydata(), 100.0 * qd_rad_s[:, j] / robot.JOINT_SPEED_RAD_S[j])
        acc = [(qd_rad_s[k, j] - qd_rad_s[k - 1, j]) / (t_s[k] - t_s[k - 1]) for k in range(1, len(t_s))]
        np.testing.assert_allclose(acc_lines[j].get_xdata(), 0.5 * (t_s[1:] + t_s[:-1]))
        np.testing.assert_allclose(acc_lines[j].get_ydata(), 100.0 * np.array(acc) / robot.JOINT_ACC_RAD_S2[j])


@pytest.mark.slow
def test_the_real_cells_arm_keeps_to_its_limits_and_the_catcher_uses_them(real2):
    peaks = []
    for record in real2.finished:
        motion = joint_motion(record.states)
        assert motion.reported
        speed = np.abs(motion.speed_rad_s) / robot.JOINT_SPEED_RAD_S
        acc = np.abs(motion.acc_rad_s2) / robot.JOINT_ACC_RAD_S2
        assert speed.max() <= 1.0 + 1e-6 and acc.max() <= 1.0 + 1e-6, (speed.max(), acc.max())
        peaks.append(max(speed.max(), acc.max()))
    # Not a still arm: some axis reaches at least half of a limit.
    assert max(peaks) > 0.5


def test_without_reported_speeds_the_joint_speeds_are_differences_of_the_angles():
    rng = np.random.default_rng(11)
    t_s = np.cumsum(rng.uniform(0.02, 0.05, 8))
    q_deg = np.cumsum(rng.normal(0.0, 3.0, (8, 6)), axis=0)
    states = [protocol.RobotState(0, k, t_s[k], q_deg[k], np.eye(4)) for k in range(8)]
    states.insert(3, states[3])  # a repeated state adds no interval
    motion = joint_motion(states)
    assert not motion.reported
    speed = np.deg2rad(np.diff(q_deg, axis=0)) / np.diff(t_s)[:, None]
    np.testing.assert_allclose(motion.t_speed_s, 0.5 * (t_s[1:] + t_s[:-1]))
    np.testing.assert_allclose(motion.speed_rad_s, speed)
    t_mid = 0.5 * (t_s[1:] + t_s[:-1])
    np.testing.assert_allclose(motion.acc_rad_s2, np.diff(speed, axis=0) / np.diff(t_mid)[:, None])
    one = joint_motion(states[:1])
    assert one.speed_rad_s.shape == (0, 6) and one.acc_rad_s2.shape == (0, 6)


def test_the_drawn_gripper_is_the_worlds():
    open_, closed = gripper_boxes_tool(0.0), gripper_boxes_tool(1.0)
    plus, minus = robot.FINGER_LINKS
    assert open_[plus][0][1] == pytest.approx(robot.FINGER_OPEN_Y_M)
    assert open_[minus][1][1] == pytest.approx(-robot.FINGER_OPEN_Y_M)
    assert closed[plus][0][1] == pytest.approx(robot.FINGER_CLOSED_Y_M)
    assert closed[minus][1][1] == pytest.approx(-robot.FINGER_CLOSED_Y_M)
    # The palm read from the URDF faces the fingers' roots at the palm face; the housing is behind it.
    palm_lo, palm_hi = open_[robot.PALM_LINK]
    assert palm_hi[2] == pytest.approx(robot.PALM_FACE_Z_M) == pytest.approx(open_[plus][0][2])
    assert open_[robot.GRIPPER_LINK][1][2] == pytest.approx(palm_lo[2])
    assert set(open_) == set(robot.GRIPPER_LINKS)
    with pytest.raises(ValueError, match=r"closed must be a stroke in \[0, 1\], got 1.5"):
        gripper_boxes_tool(1.5)


def test_the_fingers_close_at_their_stroke_rate():
    state = protocol.RobotState(0, 3, 0.1, np.zeros(6), np.eye(4), gripper_closed=0.0)
    assert closed_at(state, None, 0.2) == 0.0
    assert closed_at(state, 0.12, 0.12 + 0.5 * robot.GRIPPER_STROKE_S) == pytest.approx(0.5)
    assert closed_at(state, 0.05, 0.1 + 0.25 * robot.GRIPPER_STROKE_S) == pytest.approx(0.25)  # not before the state
    closing = dataclasses.replace(state, gripper_closed=0.4)
    assert closed_at(closing, None, 0.1 + 0.3 * robot.GRIPPER_STROKE_S) == pytest.approx(0.7)
    assert closed_at(closing, None, 1.0) == 1.0


@pytest.mark.slow
def test_carried_forward_one_frame_the_gripper_and_the_ball_meet_the_next_frame(real2):
    for record in real2.finished:
        states, truth = record.states, record.truth
        exact, _ = tool_pose_at(states, states[5].t_s)
        np.testing.assert_array_equal(exact, states[5].T_world_tool)
        for k in range(1, len(states) - 1):
            T, i = tool_pose_at(states[: k + 1], states[k + 1].t_s)
            assert i == k
            assert np.linalg.norm(T[:3, 3] - states[k + 1].T_world_tool[:3, 3]) < 0.006, (record.throw_id, k)
            cos = (np.trace(T[:3, :3].T @ states[k + 1].T_world_tool[:3, :3]) - 1.0) / 2.0
            assert np.degrees(np.arccos(min(1.0, cos))) < 1.0, (record.throw_id, k)
            ball = ball_at(truth[: k + 1], truth[k + 1].t_s)
            assert np.linalg.norm(ball - truth[k + 1].ball_world) < 0.001, (record.throw_id, k)


@pytest.mark.slow
def test_at_the_first_contact_the_ball_touches_the_link_the_world_names(real2):
    contacts = [r for r in real2.finished if r.end.contact_link in robot.GRIPPER_LINKS]
    assert contacts, "no throw touched the gripper"
    for record in contacts:
        moment = gripper_moment(record)
        assert moment.what == "first contact" and moment.t_s == record.end.contact_t_s
        centre = (np.linalg.inv(moment.T_world_tool) @ np.append(moment.ball_world, 1.0))[:3]
        lo, hi = gripper_boxes_tool(moment.closed)[record.end.contact_link]
        gap_m = np.linalg.norm(centre - np.clip(centre, lo, hi)) - BALL_RADIUS_M
        # Bullet lets the ball into a surface by up to one physics step's travel (7 mm at 7 m/s,
        # docs/lab.md) before the contact acts; the carried-forward poses add a few mm at most.
        assert abs(gap_m) < 0.008, (record.throw_id, record.end.contact_link, gap_m)
