"""The calibration task's pure parts: the held ball, the robot's reports, the board views, and a
session that is the same bit for bit for the same commands."""

from __future__ import annotations

import numpy as np
import pytest

from vision_controller.arm.kinematics import forward
from vision_controller.arm.model import IRB2000
from vision_controller.cameras.intrinsics import detect_charuco
from world_server.cell.as_built import build_cell
from world_server.cell.layout import BALL_RADIUS_M, CAMERA_IDS, CAMERA_SIZE, T_WORLD_BASE
from world_server.cell.profile import CellConfig, Profile
from world_server.imaging.board import board_corners_px
from world_server.imaging.board_views import BoardViews
from world_server.imaging.camera_model import CameraMode, CameraModelConfig
from world_server.imaging.distortion import distort_pixels
from world_server.lab import Lab
from world_server.node.calibration_offer import calibration_task
from world_server.node.config import Task, WorldConfig
from world_server.real_cameras import RealCameras
from world_server.robot.command_schedule import Command
from world_server.task.calibration import (
    ENCODER_RESOLUTION_DEG,
    MOUNT_TOLERANCE_M,
    ROBOT_STATE_HZ,
    TARGET_TOOL_M,
    CalibrationSession,
    HeldBall,
    encoder_q_deg,
    mount_error_m,
)

CELL = CellConfig.for_profile(Profile.REAL)
REAL = CameraModelConfig(mode=CameraMode.REAL)
STATE_EVERY = round(CELL.rate_hz / ROBOT_STATE_HZ)


def _session(lab: Lab, cell_seed: int = 1) -> tuple[CalibrationSession, RealCameras]:
    rig = RealCameras(lab, REAL, seed=3)  # moves the arm's base where the build put it
    session = CalibrationSession(
        lab,
        CELL,
        p_tool_ball=TARGET_TOOL_M + mount_error_m(cell_seed),
        state_every=STATE_EVERY,
    )
    held = session.held
    rig.follow(held, throw_id=0, pose_arm=lambda t: lab.set_joints(held.q_at(t)))
    return session, rig


def _run(session: CalibrationSession, frames: int, on_frame=None) -> None:
    """Lockstep by hand: each frame answered at once with a scripted command."""
    q0 = CELL.home_q_rad
    for k in range(frames):
        if on_frame is not None:
            on_frame(k)
        q = q0 + np.deg2rad([8.0, 4.0, -3.0, 5.0, 6.0, -7.0]) * (k >= 3) - np.deg2rad([8.0, 0, 0, 0, 0, 0]) * (k >= 14)
        session.submit(Command(0, k, q))
        for _ in range(CELL.steps_per_frame):
            session.step()


def test_the_offer_is_the_worlds_board_and_target():
    task = calibration_task("lab")
    assert (task.board_views, task.board_squares_x, task.board_squares_y) == (40, 12, 9)
    assert (task.board_square_m, task.board_marker_m, task.board_dictionary) == (0.04, 0.026, "DICT_4X4_100")
    np.testing.assert_array_equal(task.target_tool_m, np.zeros(3))  # the TCP: where a caught ball sits
    assert task.target_radius_m == BALL_RADIUS_M
    assert (task.robot_state_hz, task.encoder_resolution_deg) == (240.0, 0.001)


def test_the_mount_error_is_the_cells_and_within_a_millimetre():
    errors = np.array([mount_error_m(seed) for seed in range(200)])
    assert np.all(np.abs(errors) <= MOUNT_TOLERANCE_M)
    assert np.abs(errors).max() > 0.9 * MOUNT_TOLERANCE_M  # uniform over the whole range
    np.testing.assert_array_equal(mount_error_m(5), mount_error_m(5))
    assert not np.array_equal(mount_error_m(5), mount_error_m(6))


def test_encoders_round_to_their_resolution():
    rng = np.random.default_rng(1)
    q_rad = rng.uniform(-2.0, 2.0, (100, 6))
    q_deg = encoder_q_deg(q_rad)
    np.testing.assert_allclose(q_deg / ENCODER_RESOLUTION_DEG, np.round(q_deg / ENCODER_RESOLUTION_DEG), atol=1e-6)
    assert np.abs(q_deg - np.rad2deg(q_rad)).max() <= 0.5 * ENCODER_RESOLUTION_DEG + 1e-9
    np.testing.assert_array_equal(encoder_q_deg(q_rad, 0.0), np.rad2deg(q_rad))


def test_the_held_path_interpolates_its_steps_and_refuses_what_it_has_not():
    held = HeldBall(0.01)
    with pytest.raises(ValueError, match="nothing recorded"):
        held.at(0.0)
    for i in range(100):  # 1 s of 10 ms steps: all kept
        held.record(np.array([i, 2.0 * i, 0.0]), np.full(6, float(i)))
    np.testing.assert_allclose(held.at(0.234), [23.4, 46.8, 0.0], atol=1e-9)
    np.testing.assert_allclose(held.q_at(0.5), np.full(6, 50.0), atol=1e-9)
    np.testing.assert_array_equal(held.at(-0.5), [0.0, 0.0, 0.0])  # before the start: where it started
    with pytest.raises(ValueError, match="after the last step"):
        held.at(1.0)
    for i in range(100, 300):
        held.record(np.array([i, 2.0 * i, 0.0]), np.full(6, float(i)))
    with pytest.raises(ValueError, match="older than"):
        held.at(0.5)
    np.testing.assert_allclose(held.at(2.985), [298.5, 597.0, 0.0], atol=1e-9)


def test_the_ball_follows_the_tcp_and_its_mount_and_the_robot_reports_by_its_drawing():
    built = build_cell(1)
    with Lab(CELL) as lab:
        session, _ = _session(lab)
        checked = []

        def check(k: int) -> None:
            T_world_tool = session.T_world_tool()
            p_expected = T_world_tool[:3, :3] @ (TARGET_TOOL_M + mount_error_m(1)) + T_world_tool[:3, 3]
            np.testing.assert_allclose(session.ball_world, p_expected, atol=1e-12)
            # The same by the controller's kinematics (not Bullet's) from the true base.
            T_true = built.T_world_base @ forward(IRB2000, session.q_rad)
            np.testing.assert_allclose(T_true[:3, :3] @ mount_error_m(1) + T_true[:3, 3], p_expected, atol=1e-6)
            for report in session.take_reports():
                checked.append(report)
                q_deg = report.q_deg
                np.testing.assert_allclose(q_deg / 1e-3, np.round(q_deg / 1e-3), atol=1e-6)
                # The robot's controller: its own kinematics from its encoders, hung from the drawing's base.
                T_reported = T_WORLD_BASE @ forward(IRB2000, np.deg2rad(q_deg))
                np.testing.assert_allclose(report.T_world_tool, T_reported, atol=1e-6)
                T_true = built.T_world_base @ np.linalg.inv(T_WORLD_BASE) @ report.T_world_tool
                assert np.linalg.norm(T_true[:3, 3] - report.T_world_tool[:3, 3]) > 1e-3  # the base is off

        _run(session, 20, check)
        times = np.array([r.t_s for r in checked])
        # Every 4th 960 Hz step from t = 0 up to the last tick: 240 Hz, none skipped or repeated.
        np.testing.assert_allclose(times, np.arange(len(times)) / ROBOT_STATE_HZ, atol=1e-12)
        assert len(times) == 1 + 19 * CELL.steps_per_frame // STATE_EVERY
        moved = np.abs(checked[-1].q_deg - np.rad2deg(CELL.home_q_rad))
        assert moved.max() > 1.0  # the commands were followed


def test_the_arm_follows_commands_through_the_latency():
    with Lab(CELL) as lab:
        session, _ = _session(lab)
        q_target = CELL.home_q_rad + np.deg2rad([5.0, 0, 0, 0, 0, 0])
        session.submit(Command(0, 0, q_target))
        effect = session.schedule.effect_step(0)
        for _ in range(effect):
            session.step()
        np.testing.assert_array_equal(session.q_rad, CELL.home_q_rad)  # not before capture + latency
        for _ in range(2000):
            session.step()
        np.testing.assert_allclose(session.q_rad, q_target, atol=1e-9)


def _session_record(frames: int) -> tuple[list, list]:
    states, images = [], []
    with Lab(CELL) as lab:
        session, rig = _session(lab)

        def shoot(k: int) -> None:
            states.extend((r.t_s, r.q_deg, r.T_world_tool) for r in session.take_reports())
            for cam in CAMERA_IDS:
                shot = rig.render(cam, k, session.t_s)
                images.append((shot.stamp_s, shot.t_exposure_s, shot.uv, shot.pixels))

        _run(session, frames, shoot)
    return states, images


def test_two_sessions_with_the_same_seeds_and_commands_are_the_same_bit_for_bit():
    first, second = _session_record(12), _session_record(12)
    for (states_a, images_a), name in ((first, "a"), (second, "b")):
        assert len(states_a) == 1 + 11 * CELL.steps_per_frame // STATE_EVERY, name
        assert len(images_a) == 24, name
    for a, b in zip(first[0], second[0], strict=True):
        assert a[0] == b[0]
        np.testing.assert_array_equal(a[1], b[1])
        np.testing.assert_array_equal(a[2], b[2])
    for a, b in zip(first[1], second[1], strict=True):
        assert a[:2] == b[:2]
        np.testing.assert_array_equal(a[2], b[2])
        np.testing.assert_array_equal(a[3], b[3])


def test_a_moving_held_ball_is_seen_at_its_exposure_and_blurred():
    with Lab(CELL) as lab:
        session, rig = _session(lab)
        shots = {}

        def shoot(k: int) -> None:
            if k in (0, 12):
                shots[k] = {cam: rig.render(cam, k, session.t_s) for cam in CAMERA_IDS}

        _run(session, 13, shoot)
        for cam in CAMERA_IDS:
            still, moving = shots[0][cam], shots[12][cam]
            # The truth is the ball's at the exposure's middle, 20-60 ms before the stamp.
            assert 0.015 < moving.stamp_s - moving.t_exposure_s < 0.065
            camera = rig.true_cameras[cam]
            p = session.held.at(moving.t_exposure_s)
            uv = distort_pixels(camera.project(p), camera.K, rig.dist_coeffs[cam])
            np.testing.assert_allclose(moving.uv, uv, atol=1e-9)
            assert not np.array_equal(still.pixels, moving.pixels)


@pytest.fixture(scope="module")
def views():
    built = build_cell(1)
    return built, BoardViews(
        K=built.K, dist_coeffs=built.dist_coeffs, views=40, cell_seed=1, seed=0, sensor=True, exposure_s=0.002
    )


def test_board_views_are_detected_where_the_true_camera_puts_the_corners(views):
    built, board_views = views
    errors, used = [], 0
    for cam in CAMERA_IDS:
        poses = board_views.poses(cam)
        for view in range(12):
            found = detect_charuco(board_views.image(cam, view), board_views.board)
            if found.count < 6:
                continue  # far, tilted views of cam2's wide lens lose their markers to the sensor
            used += 1
            truth = board_corners_px(board_views.board, built.K[cam], built.dist_coeffs[cam], CAMERA_SIZE, poses[view])
            errors.extend(np.linalg.norm(found.uv - truth[found.ids], axis=1))
    assert used >= 16
    errors = np.array(errors)
    assert np.sqrt(np.mean(errors**2)) < 0.3
    assert np.percentile(errors, 95) < 0.5


def test_board_views_are_seeded_by_the_cell_and_the_sensor_by_the_run():
    built = build_cell(1)
    kwargs = dict(K=built.K, dist_coeffs=built.dist_coeffs, views=3, cell_seed=1, sensor=True, exposure_s=0.002)
    a, b, c = BoardViews(seed=0, **kwargs), BoardViews(seed=0, **kwargs), BoardViews(seed=1, **kwargs)
    np.testing.assert_array_equal(a.image("cam3", 1), b.image("cam3", 1))
    assert not np.array_equal(a.image("cam3", 1), c.image("cam3", 1))  # other noise
    for pa, pc in zip(a.poses("cam3"), c.poses("cam3"), strict=True):
        np.testing.assert_array_equal(pa, pc)  # the same poses
    other = BoardViews(seed=0, **{**kwargs, "cell_seed": 2})
    assert not np.array_equal(a.poses("cam3")[0], other.poses("cam3")[0])


def test_a_view_out_of_range_or_of_no_camera_is_refused(views):
    _, board_views = views
    assert board_views.check("cam2", 39) is None
    assert board_views.check("cam2", 40) == "cam2 has 40 board views (0..39)"
    assert board_views.check("cam3", -1) == "cam3 has 40 board views (0..39)"
    assert board_views.check("cam9", 0) == "no camera 'cam9': the board views are of cam2, cam3"
    with pytest.raises(ValueError, match=r"cam2 has 40 board views \(0\.\.39\)"):
        board_views.image("cam2", 40)
    with pytest.raises(ValueError, match="views must be >= 1"):
        BoardViews(K={}, dist_coeffs={}, views=0, cell_seed=1, seed=0, sensor=False, exposure_s=0.002)


def test_the_calibration_task_needs_real_cameras():
    with pytest.raises(ValueError, match="the calibration task needs real cameras"):
        WorldConfig(task=Task.CALIBRATION)
    assert WorldConfig(task=Task.CALIBRATION, cameras=REAL).task is Task.CALIBRATION
    with pytest.raises(ValueError, match="session_limit_s must be a finite number > 0"):
        WorldConfig(task=Task.CALIBRATION, cameras=REAL, session_limit_s=0.0)


def test_a_session_refuses_a_lab_of_another_cell():
    with Lab(CellConfig()) as lab, pytest.raises(ValueError, match="another cell configuration"):
        CalibrationSession(lab, CELL, p_tool_ball=np.zeros(3), state_every=4)
    with Lab(CELL) as lab, pytest.raises(ValueError, match="state_every must be >= 1"):
        CalibrationSession(lab, CELL, p_tool_ball=np.zeros(3), state_every=0)
