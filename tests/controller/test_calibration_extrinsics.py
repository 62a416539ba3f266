"""Camera poses against the robot by bundle adjustment of a robot-held target, and the plan of stops."""

from __future__ import annotations

import numpy as np
import pytest
from calibration_helpers import built_cell, synthetic_views

from vision_controller.cameras.calibration_error import catch_region_error
from vision_controller.cameras.calibration_file import CameraCalibration
from vision_controller.cameras.extrinsics import (
    CATCH_REGION_WORLD_M,
    CameraModel,
    calibrate_extrinsics,
    initial_pose,
    plan_flange_poses,
    project_px,
    target_points,
)
from vision_controller.cameras.intrinsics import calibrate_intrinsics
from world_server.cell.layout import CAMERA_IDS, CAMERA_SIZE, T_WORLD_BASE
from world_server.imaging.board import make_board

P_FLANGE_TARGET = np.array([0.0, 0.0, 0.15])  # the ball in the gripper, from the drawing
FRAMES_PER_STOP = 9  # the arm settles, then each camera's centroids of a stop are averaged


def _measured_cell(seed: int, stops: int, sigma_px: float):
    """A built cell, its board calibration, and the target seen at ``stops`` planned flange poses."""
    rng = np.random.default_rng(seed)
    cell = built_cell(seed)
    board = make_board()
    intrinsics = {
        cam: calibrate_intrinsics(synthetic_views(board, cell.true[cam], 30, 100 * seed + k, 0.15), CAMERA_SIZE)
        for k, cam in enumerate(CAMERA_IDS)
    }
    plan = plan_flange_poses(
        stops, seed, cell.nominal, CAMERA_SIZE, T_WORLD_BASE, np.eye(3), P_FLANGE_TARGET, lambda T: True
    )
    T_base_flange = np.array(plan.T_base_flange)
    p_flange_true = P_FLANGE_TARGET + rng.normal(0.0, 1e-3 / np.sqrt(3.0), 3)  # mounted ~1 mm off its drawing
    p_base = target_points(T_base_flange, p_flange_true)
    noise = rng.normal(0.0, sigma_px, (len(CAMERA_IDS), FRAMES_PER_STOP, len(p_base), 2)).mean(axis=1)
    uv = {cam: project_px(cell.true[cam], p_base) + noise[k] for k, cam in enumerate(CAMERA_IDS)}
    reported = T_base_flange.copy()
    reported[:, :3, 3] += rng.normal(0.0, 1e-4, (len(p_base), 3))  # the robot's reported flange, ~0.1 mm
    return cell, intrinsics, reported, uv, p_flange_true


def _as_file(cam: str, camera: CameraModel) -> CameraCalibration:
    return CameraCalibration.from_model(cam, camera, CAMERA_SIZE, 0.0, 0.0, 0)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_bundle_adjustment_recovers_the_cell_from_noisy_centroids(seed):
    cell, intrinsics, T_base_flange, uv, p_flange_true = _measured_cell(seed, stops=150, sigma_px=0.3)
    result = calibrate_extrinsics(T_base_flange, uv, intrinsics, P_FLANGE_TARGET, sigma_px=0.3 / 3.0)
    error = catch_region_error(
        [_as_file(cam, result.cameras[cam]) for cam in CAMERA_IDS],
        [_as_file(cam, cell.true[cam]) for cam in CAMERA_IDS],
        cell.T_world_base,
    )
    assert error.points > 100
    assert error.catch_region_rms_error_m <= 0.002 and error.catch_region_max_error_m <= 0.005, error
    assert np.linalg.norm(result.p_flange_target - p_flange_true) < 1e-3
    for cam in CAMERA_IDS:
        assert result.rms_px[cam] < 0.25
        position_error = np.linalg.norm(result.cameras[cam].T_base_camera[:3, 3] - cell.true[cam].T_base_camera[:3, 3])
        assert position_error < 0.03
    std = result.std
    assert len(std) == 2 * 15 + 3 and all(np.isfinite(v) and v > 0.0 for v in std.values())
    assert 1e-4 < std["target.x"] < 1e-3  # better than the drawing's 1 mm


def test_pnp_gives_back_an_exact_pose():
    cell = built_cell(5)
    camera = cell.true["cam2"]
    rng = np.random.default_rng(6)
    T_base_world = np.linalg.inv(cell.T_world_base)
    lo, hi = (np.array(b) for b in CATCH_REGION_WORLD_M)
    p_base = rng.uniform(lo, hi, (30, 3)) @ T_base_world[:3, :3].T + T_base_world[:3, 3]
    T = initial_pose(p_base, project_px(camera, p_base), camera.K, camera.dist)
    np.testing.assert_allclose(T, camera.T_base_camera, atol=1e-6)
    with pytest.raises(ValueError, match="PnP needs at least 6 points, got 5"):
        initial_pose(p_base[:5], project_px(camera, p_base[:5]), camera.K, camera.dist)


def test_bad_observations_are_refused():
    cell, intrinsics, T_base_flange, uv, _ = _measured_cell(7, stops=20, sigma_px=0.3)
    blind = dict(uv, cam3=np.where(np.arange(20)[:, None] < 5, uv["cam3"], np.nan))
    with pytest.raises(ValueError, match="camera 'cam3' saw the target at 5 stops, at least 6 needed"):
        calibrate_extrinsics(T_base_flange, blind, intrinsics, P_FLANGE_TARGET)
    with pytest.raises(ValueError, match="camera 'cam2' has observations but no intrinsics"):
        calibrate_extrinsics(T_base_flange, uv, {"cam3": intrinsics["cam3"]}, P_FLANGE_TARGET)
    with pytest.raises(ValueError, match=r"uv\['cam2'\]: expected shape \(20, 2\)"):
        calibrate_extrinsics(T_base_flange, dict(uv, cam2=uv["cam2"][:10]), intrinsics, P_FLANGE_TARGET)


def test_the_plan_is_seeded_seen_by_both_cameras_and_reachable():
    cell = built_cell(8)
    lo, hi = (np.array(b) for b in CATCH_REGION_WORLD_M)

    def reachable(T_base_flange):
        return T_base_flange[2, 3] > 0.5  # a stand-in for the arm's reach

    plan = plan_flange_poses(40, 9, cell.nominal, CAMERA_SIZE, T_WORLD_BASE, np.eye(3), P_FLANGE_TARGET, reachable)
    again = plan_flange_poses(40, 9, cell.nominal, CAMERA_SIZE, T_WORLD_BASE, np.eye(3), P_FLANGE_TARGET, reachable)
    assert len(plan.T_base_flange) == 40 and plan.skipped > 0
    assert all(np.array_equal(a, b) for a, b in zip(plan.T_base_flange, again.T_base_flange))
    T = np.array(plan.T_base_flange)
    assert np.all(T[:, 2, 3] > 0.5)
    p_base = target_points(T, P_FLANGE_TARGET)
    p_world = p_base @ T_WORLD_BASE[:3, :3].T + T_WORLD_BASE[:3, 3]
    assert np.all((p_world >= lo - 1e-9) & (p_world <= hi + 1e-9))
    for cam in CAMERA_IDS:
        uv = project_px(cell.nominal[cam], p_base)
        assert np.all((uv >= 10.0) & (uv <= np.array(CAMERA_SIZE) - 11.0))
    nowhere = plan_flange_poses(
        5, 9, cell.nominal, CAMERA_SIZE, T_WORLD_BASE, np.eye(3), P_FLANGE_TARGET, lambda T: False
    )
    assert nowhere.T_base_flange == () and nowhere.skipped > 100
