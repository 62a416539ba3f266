"""The servo loop's eyes on synthetic frames: markers drawn where a knocked camera sees the arm are
found near the calibrated camera's prediction, and the knock is learnt; the robot's joints at an
exposure between two reports; closed needs the intercept planner; per-throw learning forgets the cameras."""

import dataclasses

import numpy as np
import pytest

import protocol
from protocol.conventions import Profile, projection
from vision_controller.arm.kinematics import forward
from vision_controller.arm.model import ArmModel
from vision_controller.config import REAL_CELL_READY_Q_DEG, Learning, PlannerConfig, Servo, pipeline_for
from vision_controller.node.robot_feedback import RobotFeedback
from vision_controller.pipeline import CatchPlanner, StereoRig
from vision_controller.servo.correction import PoseCorrection, corrected_projection
from vision_controller.servo.gripper_pose import marker_points, project_points
from vision_controller.servo.observer import GripperMarkerModel, MarkerObserver
from world_server.cell.layout import CAMERA_IDS, CAMERA_K, T_WORLD_CAMERA

MARKERS = GripperMarkerModel(
    colors_rgb=np.array([[255, 0, 48], [0, 64, 255], [255, 0, 255], [120, 0, 255]]),
    positions_tool_m=np.array([[-0.085, 0, -0.055], [0.085, 0, -0.055], [0, 0.12, -0.055], [0, -0.12, -0.055]]),
    radius_m=0.025,
)


def _draw(rng, P, fx, p_world, radius_m):
    """A grey noisy frame with each marker a disc (supersampled 4x) where ``P`` sees it."""
    image = np.full((240, 320, 3), 120.0) + 3.0 * rng.standard_normal((240, 320, 3))
    uv = project_points(P, p_world)
    depth = p_world @ P[2, :3] + P[2, 3]
    sub = (np.arange(4) + 0.5) / 4 - 0.5
    for (u, v), z, c in zip(uv, depth, MARKERS.colors_rgb):
        r = fx * radius_m / z  # P's third row is a unit vector: z is the depth
        u0, v0 = int(u) - 6, int(v) - 6
        uu = (u0 + np.arange(13)[:, None] + sub).ravel()
        vv = (v0 + np.arange(13)[:, None] + sub).ravel()
        inside = (uu[None, :] - u) ** 2 + (vv[:, None] - v) ** 2 <= r**2
        cover = inside.reshape(13, 4, 13, 4).mean(axis=(1, 3))[..., None]
        region = image[max(v0, 0) : v0 + 13, max(u0, 0) : u0 + 13]
        if region.shape != (13, 13, 3):
            continue  # at the image's edge: not drawn
        region[:] = region * (1 - cover) + cover * c
    return np.clip(np.round(image), 0, 255).astype(np.uint8)


def test_a_knocked_camera_is_learnt_from_rendered_markers():
    rng = np.random.default_rng(2024)
    arm = ArmModel()
    P = {cam: projection(CAMERA_K[cam], T_WORLD_CAMERA[cam]) for cam in CAMERA_IDS}
    knock = PoseCorrection(
        np.array([0.004, -0.006, 0.001, 0.005, -0.004, 0.003]), np.eye(6), np.zeros((6, 6)), np.zeros(6)
    )
    true = {"cam2": P["cam2"], "cam3": corrected_projection(P["cam3"], knock)}
    observer = MarkerObserver(MARKERS, arm, P)
    ready = np.deg2rad(REAL_CELL_READY_Q_DEG)
    for _ in range(40):  # still poses around the ready pose
        q = ready + rng.normal(scale=np.deg2rad(4.0), size=6)
        p = marker_points(arm.T_world_base @ forward(arm.geometry, q), MARKERS.positions_tool_m)
        for cam in CAMERA_IDS:
            observer.observe(
                cam, _draw(rng, true[cam], CAMERA_K[cam][0, 0], p, MARKERS.radius_m), q_rad=q, qd_rad_s=np.zeros(6)
            )
    assert observer.counts["cam3"][2] > 30  # most images taught
    # the corrected camera predicts the knocked one's image of the catch region within a few tenths of a pixel
    pts = rng.uniform([-3.3, -0.4, 0.5], [-2.7, 0.3, 1.1], size=(100, 3))
    shift = project_points(observer.corrected("cam3"), pts) - project_points(true["cam3"], pts)
    before = project_points(P["cam3"], pts) - project_points(true["cam3"], pts)
    assert np.abs(before).max() > 3.0
    assert np.sqrt(np.mean(shift**2)) < 0.3
    assert observer.correction("cam2").rotation_deg < 0.1
    # a fast arm is not searched
    assert observer.observe("cam2", np.zeros((240, 320, 3), np.uint8), q_rad=ready, qd_rad_s=np.full(6, 1.0)) is None


def _state(frame, q_deg, qd_deg_s):
    return protocol.RobotState(
        throw_id=3,
        frame=frame,
        t_s=frame / 30.0,
        q_deg=np.asarray(q_deg, float),
        T_world_tool=np.eye(4),
        qd_deg_s=np.asarray(qd_deg_s, float),
    )


def test_joints_at_an_exposure_between_reports():
    feedback = RobotFeedback(0.06)
    # a joint moving at constant acceleration: the cubic through both reports with their speeds is exact
    a = 90.0
    for frame in range(4):
        t = frame / 30.0
        feedback.add(_state(frame, np.full(6, 0.5 * a * t**2), np.full(6, a * t)), 3)
    t = 1.4 / 30.0
    q, qd = feedback.joints_at(3, t)
    assert np.allclose(np.rad2deg(q), 0.5 * a * t**2, atol=1e-9)
    assert np.allclose(np.rad2deg(qd), a * t, atol=1e-9)
    assert feedback.joints_at(3, 5.0) is None  # beyond the reports
    assert feedback.joints_at(4, t) is None  # another throw's


def test_closed_needs_the_intercept_planner():
    with pytest.raises(ValueError, match="servo closed needs planner intercept"):
        PlannerConfig(servo=Servo.CLOSED)
    assert pipeline_for(Profile.REAL).servo is Servo.OPEN


def test_what_the_cameras_taught_outlives_a_throw_unless_the_learning_is_per_throw():
    P = {cam: projection(CAMERA_K[cam], T_WORLD_CAMERA[cam]) for cam in CAMERA_IDS}
    closed = dataclasses.replace(pipeline_for(Profile.REAL), servo=Servo.CLOSED)
    for learning, kept in ((Learning.ACROSS_THROWS, True), (Learning.PER_THROW, False)):
        planner = CatchPlanner(
            StereoRig("cam2", "cam3", P["cam2"], P["cam3"]), dataclasses.replace(closed, learning=learning)
        )
        planner.set_markers(MARKERS)
        observer = planner.servo
        planner.reset()
        assert (planner.servo is observer) is kept
        assert planner.servo.markers is MARKERS


def test_a_cameras_delay_is_learnt_from_the_moving_arm():
    """Markers drawn where the arm was at each image's exposure, 31 ms before its stamp: the
    observer, told nothing of the delay, learns it from the moving frames, and the ball's
    detections then carry it."""
    from vision_controller.servo.observer import ServoConfig
    from vision_controller.servo.time_offset import TimeOffsetConfig

    rng = np.random.default_rng(2025)
    arm = ArmModel()
    P = {cam: projection(CAMERA_K[cam], T_WORLD_CAMERA[cam]) for cam in CAMERA_IDS}
    observer = MarkerObserver(MARKERS, arm, P, config=ServoConfig(time_offset=TimeOffsetConfig()))
    ready = np.deg2rad(REAL_CELL_READY_Q_DEG)
    delay_s = {"cam2": 0.021, "cam3": 0.031}

    def joints(t, reach, duration_s=0.5):
        s = np.clip(t / duration_s, 0.0, 1.0)
        inside = 0.0 < t < duration_s
        shape = 10 * s**3 - 15 * s**4 + 6 * s**5
        speed = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration_s * inside
        return ready + reach * shape, reach * speed

    for _ in range(3):  # three throws, the arm reaching somewhere each time
        observer.new_throw()
        reach = rng.uniform(-0.15, 0.15, size=6) * np.array([1, 1, 1, 0, 0, 0])
        for stamp in np.arange(0.0, 0.6, 1.0 / 30.0):
            for cam in CAMERA_IDS:
                q_true = joints(stamp - delay_s[cam], reach)[0]
                p = marker_points(arm.T_world_base @ forward(arm.geometry, q_true), MARKERS.positions_tool_m)
                image = _draw(rng, P[cam], CAMERA_K[cam][0, 0], p, MARKERS.radius_m)
                q, qd = joints(observer.exposure_time_s(cam, stamp), reach)
                observer.observe(cam, image, q_rad=q, qd_rad_s=qd)
    for cam in CAMERA_IDS:
        estimate = observer.time_offset(cam)
        assert estimate is not None and estimate.frames >= 10
        assert abs(estimate.offset_s - delay_s[cam]) < 0.003, (cam, estimate)
        assert observer.camera_correction(cam).exposure_time_s(1.0) == pytest.approx(1.0 - estimate.offset_s)
    # Without the time offset learnt the moving arm is not searched, and no offset is given.
    plain = MarkerObserver(MARKERS, arm, P)
    q, qd = joints(0.25, np.full(6, 0.2))
    assert plain.observe("cam2", image, q_rad=q, qd_rad_s=qd) is None
    assert plain.time_offset("cam2") is None and plain.camera_correction("cam2") is None


def test_the_same_cameras_again_keep_what_was_learnt():
    """A world back after a lost link sends the same cameras: the corrections stay; other cameras
    start afresh."""
    P = {cam: projection(CAMERA_K[cam], T_WORLD_CAMERA[cam]) for cam in CAMERA_IDS}
    closed = dataclasses.replace(pipeline_for(Profile.REAL), servo=Servo.CLOSED)
    planner = CatchPlanner(StereoRig("cam2", "cam3", P["cam2"], P["cam3"]), closed)
    planner.set_markers(MARKERS)
    observer = planner.servo
    planner.rig = StereoRig("cam2", "cam3", P["cam2"].copy(), P["cam3"].copy())
    assert planner.servo is observer
    moved = P["cam3"].copy()
    moved[0, 3] += 1.0
    planner.rig = StereoRig("cam2", "cam3", P["cam2"], moved)
    assert planner.servo is not observer and planner.servo.markers is MARKERS
