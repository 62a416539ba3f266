"""The rig from a calibration file: it triangulates the file's cameras' distorted images back to the
point, corrects each image's exposure time, refuses a file that is not the world's cameras; the
pipeline fits each camera's observations at their own times."""

from __future__ import annotations

import numpy as np
import pytest
from calibration_helpers import built_cell
from scipy.integrate import solve_ivp

from protocol.conventions import DecisionStatus, projection
from vision_controller.arm.model import T_WORLD_BASE
from vision_controller.cameras.calibration_file import CalibrationFileError, CameraCalibration, CellCalibration
from vision_controller.cameras.extrinsics import CATCH_REGION_WORLD_M, CameraModel, project_px
from vision_controller.cameras.rig import CameraCorrection, calibrated_cameras
from vision_controller.cameras.triangulation import StereoPair
from vision_controller.config import Estimator, Planner, PlannerConfig
from vision_controller.estimation.regression import GRAVITY_M_S2
from vision_controller.perception.color import BallDetection
from vision_controller.perception.tracking import Tracked
from vision_controller.pipeline import CatchPlanner, Detected, StereoRig
from world_server.cell.layout import CAMERA_IDS, CAMERA_K, CAMERA_SIZE, T_WORLD_CAMERA
from world_server.cell.throws import generate_throws, velocity
from world_server.imaging.distortion import distort_pixels

SIZES = dict.fromkeys(CAMERA_IDS, CAMERA_SIZE)
OFFSETS_S = {"cam2": 0.0312, "cam3": 0.0471}


def _calibration(seed: int) -> CellCalibration:
    cell = built_cell(seed)
    cameras = tuple(
        CameraCalibration.from_model(cam, cell.true[cam], CAMERA_SIZE, OFFSETS_S[cam], 0.1, 30) for cam in CAMERA_IDS
    )
    return CellCalibration(cameras, "2026-12-22T03:00:00+00:00")


def _catch_region_points(rng: np.random.Generator, n: int) -> np.ndarray:
    low, high = np.array(CATCH_REGION_WORLD_M)
    return rng.uniform(low, high, (n, 3))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_rig_triangulates_the_files_distorted_cameras_back_to_the_point(seed):
    calibration = _calibration(seed)
    cameras = calibrated_cameras(calibration, T_world_base=T_WORLD_BASE, sizes=SIZES)
    assert list(cameras) == list(CAMERA_IDS)
    pair = StereoPair(cameras["cam2"].P, cameras["cam3"].P)
    # The controller's world is tied to the base by its own base pose: a point there is, in the
    # base frame the file speaks of, inv(T_WORLD_BASE) @ p_world.
    p_world = _catch_region_points(np.random.default_rng(seed), 200)
    T_base_world = np.linalg.inv(T_WORLD_BASE)
    p_base = p_world @ T_base_world[:3, :3].T + T_base_world[:3, 3]
    uv = {c.camera_name: project_px(c.model(), p_base) for c in calibration.cameras}
    # The lens moves the ball by pixels in the catch region: undistortion is what brings it back.
    model = calibration.camera("cam2").model()
    pinhole = project_px(CameraModel(model.K, np.zeros(5), model.T_base_camera), p_base)
    assert np.max(np.linalg.norm(uv["cam2"] - pinhole, axis=1)) > 1.0
    errors = []
    for i, p in enumerate(p_world):
        a, b = (cameras[cam].correction.undistort(uv[cam][i]) for cam in CAMERA_IDS)
        errors.append(np.linalg.norm(pair.triangulate(a, b) - p))
    assert max(errors) < 1e-4, max(errors)


def test_undistortion_inverts_the_worlds_lens():
    rng = np.random.default_rng(4)
    correction = CameraCorrection(CAMERA_K["cam2"], np.array([-0.25, 0.1, 0.002, -0.001, 0.0]), 0.03)
    ideal = rng.uniform([5.0, 5.0], [315.0, 235.0], (100, 2))
    distorted = distort_pixels(ideal, correction.K, correction.dist)
    for u_ideal, u_distorted in zip(ideal, distorted, strict=True):
        np.testing.assert_allclose(correction.undistort(u_distorted), u_ideal, atol=1e-6)


def test_each_image_is_timed_by_its_cameras_offset():
    calibration = _calibration(1)
    cameras = calibrated_cameras(calibration, T_world_base=T_WORLD_BASE, sizes=SIZES)
    for cam in CAMERA_IDS:
        assert cameras[cam].correction.exposure_time_s(0.5) == pytest.approx(0.5 - OFFSETS_S[cam], abs=1e-15)


def test_the_file_is_placed_by_the_controllers_base_pose():
    calibration = _calibration(1)
    T_world_base = T_WORLD_BASE.copy()
    T_world_base[:3, 3] += [0.1, -0.2, 0.05]
    cameras = calibrated_cameras(calibration, T_world_base=T_world_base, sizes=SIZES)
    for cam in CAMERA_IDS:
        model = calibration.camera(cam).model()
        np.testing.assert_allclose(cameras[cam].P, projection(model.K, T_world_base @ model.T_base_camera))


def test_a_file_of_other_cameras_is_refused():
    calibration = _calibration(1)
    only_cam2 = CellCalibration(calibration.cameras[:1], calibration.date)
    with pytest.raises(CalibrationFileError, match=r"cameras \['cam2'\] in the calibration, but the world serves"):
        calibrated_cameras(only_cam2, T_world_base=T_WORLD_BASE, sizes=SIZES)
    with pytest.raises(CalibrationFileError, match="cam3 calibrated for 320x240 images, the world serves 640x480"):
        calibrated_cameras(calibration, T_world_base=T_WORLD_BASE, sizes={"cam2": CAMERA_SIZE, "cam3": (640, 480)})


def _flight(throw, k: float):
    def f(_, y):
        v = y[3:]
        return np.r_[v, -k * np.linalg.norm(v) * v - [0.0, 0.0, GRAVITY_M_S2]]

    return solve_ivp(f, (0.0, 1.2), np.r_[throw.p0, velocity(throw)], rtol=1e-12, atol=1e-12, dense_output=True).sol


def _detected(t_s: float, uv: np.ndarray) -> Detected:
    return Detected(Tracked(BallDetection(uv, 20), windowed=False), 0.0, t_s, uv)


@pytest.mark.parametrize("own_times", [True, False])
def test_the_drag_fit_takes_each_cameras_observation_at_its_own_time(own_times):
    """Cameras exposed 13 ms apart: fitted at their own times the rays give the flight; at the
    pair's time they would not."""
    P = {cam: projection(CAMERA_K[cam], T_WORLD_CAMERA[cam]) for cam in CAMERA_IDS}
    planner = CatchPlanner(
        StereoRig("cam2", "cam3", P["cam2"], P["cam3"]),
        PlannerConfig(estimator=Estimator.DRAG, planner=Planner.PLANE, latency_s=0.06),
    )
    throw = generate_throws(1, seed=35)[0]
    flight = _flight(throw, 0.014)
    lag_s = {"cam2": 0.0, "cam3": 0.013}
    for k in range(10):
        t = k / 30.0
        found = {}
        for cam in CAMERA_IDS:
            t_cam = t + lag_s[cam]
            p = np.append(flight(t_cam)[:3], 1.0)
            uv = (P[cam] @ p)[:2] / (P[cam] @ p)[2]
            found[cam] = _detected(t_cam if own_times else t, uv)
        decision = planner.step_found(t, found, latency_s=0.06)
    assert decision.status is DecisionStatus.PREDICTED
    miss_m = np.linalg.norm(np.asarray(decision.crossing.point) - flight(decision.crossing.t_P)[:3])
    if own_times:
        assert miss_m < 0.01, miss_m
    else:
        assert miss_m > 0.02, miss_m


def test_images_exposed_before_the_release_are_left_out_of_the_fit():
    """A camera late by 25 ms delivers, at the first frames, images of the ball still in the hand."""
    P = {cam: projection(CAMERA_K[cam], T_WORLD_CAMERA[cam]) for cam in CAMERA_IDS}
    config = PlannerConfig(estimator=Estimator.DRAG, planner=Planner.PLANE, latency_s=0.06)
    throw = generate_throws(1, seed=36)[0]
    flight = _flight(throw, 0.014)
    decisions = {}
    for with_early in (True, False):
        planner = CatchPlanner(StereoRig("cam2", "cam3", P["cam2"], P["cam3"]), config)
        for k in range(10):
            found = {}
            for cam in CAMERA_IDS:
                t_cam = k / 30.0 - 0.025
                p = np.append(flight(max(t_cam, 0.0))[:3], 1.0)
                if t_cam >= 0.0 or with_early:
                    found[cam] = _detected(t_cam, (P[cam] @ p)[:2] / (P[cam] @ p)[2])
            decision = planner.step_found(k / 30.0, found, latency_s=0.06)
        decisions[with_early] = decision
    np.testing.assert_array_equal(decisions[True].q_deg, decisions[False].q_deg)
    assert decisions[True].crossing == decisions[False].crossing
