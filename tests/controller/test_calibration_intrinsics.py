"""Intrinsic calibration from ChArUco views: known cameras come back, bad views are refused."""

from __future__ import annotations

import numpy as np
import pytest
from calibration_helpers import built_cell, synthetic_views

from vision_controller.cameras.calibration_error import distortion_error_px
from vision_controller.cameras.extrinsics import CameraModel, project_px
from vision_controller.cameras.intrinsics import (
    CornerView,
    calibrate_intrinsics,
    check_view,
    detect_charuco,
    undistort_px,
)
from world_server.cell.layout import CAMERA_IDS, CAMERA_SIZE
from world_server.imaging.board import board_poses, make_board, pixel_rays, render_board


def _errors(result, camera):
    focal = np.max(np.abs(np.diag(result.K)[:2] / np.diag(camera.K)[:2] - 1.0))
    principal = np.linalg.norm(result.K[:2, 2] - camera.K[:2, 2])
    return focal, principal, distortion_error_px(camera.K, camera.dist, result.dist, CAMERA_SIZE)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_synthetic_corners_give_back_the_cameras(seed):
    cell = built_cell(seed)
    board = make_board()
    for k, cam in enumerate(CAMERA_IDS):
        camera = cell.true[cam]
        result = calibrate_intrinsics(synthetic_views(board, camera, 40, 10 * seed + k, sigma_px=0.15), CAMERA_SIZE)
        focal, principal, distortion = _errors(result, camera)
        assert focal < 0.005 and principal < 2.0 and distortion <= 0.5, (cam, focal, principal, distortion)
        assert 0.15 < result.rms_px < 0.3  # sqrt(2) * 0.15 per corner
        assert result.views == 40 and result.std.shape == (9,) and np.all(result.std > 0.0)
        # The reported spread is honest: the focal error is within a few of its standard deviations.
        assert abs(result.K[0, 0] - camera.K[0, 0]) < 5.0 * result.std[0]


def test_rendered_board_images_give_back_a_known_camera():
    camera = built_cell(4).true["cam3"]
    board = make_board()
    rays = pixel_rays(camera.K, camera.dist, CAMERA_SIZE, supersampling=3)
    rng = np.random.default_rng(5)
    views = []
    for T in board_poses(board, camera.K, camera.dist, CAMERA_SIZE, 24, seed=6):
        image = render_board(board, T, rays)
        image_u8 = np.clip(np.round(image * 255.0 + rng.normal(0.0, 2.0, image.shape)), 0, 255).astype(np.uint8)
        view = detect_charuco(np.repeat(image_u8[..., None], 3, axis=2), board)
        if check_view(view) is None:
            views.append(view)
    assert len(views) >= 20
    result = calibrate_intrinsics(views, CAMERA_SIZE)
    focal, principal, distortion = _errors(result, camera)
    assert focal < 0.005 and principal < 2.0 and distortion <= 0.5, (focal, principal, distortion)
    assert result.rms_px <= 0.3


def _view(p_board_xy: np.ndarray) -> CornerView:
    ids = np.arange(len(p_board_xy))
    p_board = np.column_stack([p_board_xy, np.zeros(len(ids))])
    return CornerView(ids, 100.0 + 500.0 * p_board_xy, p_board)


def test_a_view_with_too_few_corners_is_refused():
    rng = np.random.default_rng(0)
    good = [_view(rng.uniform(0.0, 0.4, (20, 2))) for _ in range(3)]
    few = _view(rng.uniform(0.0, 0.4, (3, 2)))
    assert check_view(few) == "3 ChArUco corners found, at least 6 needed"
    with pytest.raises(ValueError, match="view 2 refused: 3 ChArUco corners found, at least 6 needed"):
        calibrate_intrinsics([*good[:2], few, good[2]], CAMERA_SIZE)
    line = _view(np.column_stack([np.linspace(0.0, 0.4, 8), np.full(8, 0.08)]))
    with pytest.raises(ValueError, match="view 3 refused: its 8 ChArUco corners lie on one line"):
        calibrate_intrinsics([*good, line], CAMERA_SIZE)
    with pytest.raises(ValueError, match="need at least 3 board views, got 2"):
        calibrate_intrinsics(good[:2], CAMERA_SIZE)


def test_detection_in_an_image_without_the_board_finds_nothing():
    view = detect_charuco(np.full((240, 320), 128, dtype=np.uint8), make_board())
    assert view.count == 0
    assert check_view(view) == "0 ChArUco corners found, at least 6 needed"
    with pytest.raises(ValueError, match="image: expected uint8 of shape"):
        detect_charuco(np.zeros((240, 320), dtype=float), make_board())


def test_undistortion_inverts_the_distortion():
    camera = built_cell(7).true["cam2"]
    rng = np.random.default_rng(8)
    p_camera = np.column_stack([rng.uniform(-0.3, 0.3, (50, 2)), np.ones(50)])
    ideal = (camera.K @ p_camera.T).T[:, :2]  # z = 1
    distorted = project_px(CameraModel(camera.K, camera.dist, np.eye(4)), p_camera)
    np.testing.assert_allclose(undistort_px(distorted, camera.K, camera.dist), ideal, atol=1e-6)
    with pytest.raises(ValueError, match="uv: expected pixels of shape"):
        undistort_px(np.zeros(2), camera.K, camera.dist)
