"""The ChArUco board the world shows its cameras: rendered corners land where OpenCV projects them."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from world_server.cell.layout import CAMERA_K, CAMERA_SIZE
from world_server.imaging.board import board_corners_px, board_poses, make_board, pixel_rays, render_board

K = CAMERA_K["cam2"]
DIST = np.array([-0.22, 0.09, 0.002, -0.0015, 0.0])


def _image_u8(image: np.ndarray, rng: np.random.Generator, sigma_dn: float = 2.0) -> np.ndarray:
    return np.clip(np.round(image * 255.0 + rng.normal(0.0, sigma_dn, image.shape)), 0, 255).astype(np.uint8)


def _detected_errors(board, poses, rays, seed):
    rng = np.random.default_rng(seed)
    detector = cv2.aruco.CharucoDetector(board)
    errors, found = [], []
    for T in poses:
        image = render_board(board, T, rays)
        assert image.shape == (CAMERA_SIZE[1], CAMERA_SIZE[0])
        corners, ids, _, _ = detector.detectBoard(_image_u8(image, rng))
        found.append(0 if ids is None else len(ids))
        if ids is not None:
            errors.append(corners.reshape(-1, 2) - board_corners_px(board, K, DIST, CAMERA_SIZE, T)[ids.ravel()])
    return np.linalg.norm(np.concatenate(errors), axis=1), found


def test_rendered_corners_of_a_coarse_board_are_found_where_opencv_projects_them():
    # 80 mm squares: large in the image, so the detector's own error stays small and the
    # comparison checks the rendering (warp, distortion, anti-aliasing).
    board = make_board((7, 5), 0.08, 0.05)
    rays = pixel_rays(K, DIST, CAMERA_SIZE, supersampling=4)
    poses = board_poses(board, K, DIST, CAMERA_SIZE, 5, seed=2, distance_m=(0.8, 1.2), max_tilt_deg=30.0)
    e, found = _detected_errors(board, poses, rays, seed=1)
    assert min(found) >= 6
    assert np.sqrt(np.mean(e**2)) < 0.1
    assert np.max(e) < 0.3


def test_the_default_board_is_found_in_every_generated_pose():
    board = make_board()
    rays = pixel_rays(K, DIST, CAMERA_SIZE, supersampling=3)
    e, found = _detected_errors(board, board_poses(board, K, DIST, CAMERA_SIZE, 6, seed=3), rays, seed=2)
    assert min(found) >= 6
    assert np.sqrt(np.mean(e**2)) < 0.25


def test_pixel_rays_undistort_through_opencv_and_reduce_to_inv_k_without_distortion():
    rays = pixel_rays(K, DIST, CAMERA_SIZE, supersampling=2)
    xy1 = np.concatenate([rays.xy.reshape(-1, 2), np.ones((rays.xy.size // 2, 1))], axis=1)[::101].copy()
    uv = cv2.projectPoints(xy1, np.zeros(3), np.zeros(3), K, DIST)[0].reshape(-1, 2)
    # The sheared sub-grid of 2x2 samples: offsets 1/8, 5/8 (x) against 3/8, 7/8 (y) and back.
    col, row = np.meshgrid(np.arange(CAMERA_SIZE[0] * 2), np.arange(CAMERA_SIZE[1] * 2))
    u = col // 2 - 0.5 + ((col % 2) + ((row % 2) + 0.5) / 2) / 2
    v = row // 2 - 0.5 + ((row % 2) + ((col % 2) + 0.5) / 2) / 2
    grid = np.stack([u, v], axis=-1).reshape(-1, 2)[::101]
    np.testing.assert_allclose(uv, grid, atol=1e-6)
    ideal = pixel_rays(K, None, CAMERA_SIZE, supersampling=1).xy
    np.testing.assert_allclose(ideal[0, 0], -K[:2, 2] / np.diag(K)[:2], atol=1e-12)
    assert len(np.unique(pixel_rays(K, None, CAMERA_SIZE, supersampling=4).xy[:4, :4, 0])) == 16


def test_board_poses_are_seeded_in_range_and_cover_the_image():
    board = make_board()
    poses = board_poses(board, K, DIST, CAMERA_SIZE, 18, seed=4)
    again = board_poses(board, K, DIST, CAMERA_SIZE, 18, seed=4)
    assert all(np.array_equal(a, b) for a, b in zip(poses, again))
    nx, ny = board.getChessboardSize()
    centre = 0.5 * board.getSquareLength() * np.array([nx, ny, 0.0])
    cells = set()
    for T in poses:
        p_centre = T[:3, :3] @ centre + T[:3, 3]
        assert 0.4 - 1e-9 <= np.linalg.norm(p_centre) <= 1.2 + 1e-9
        uv = K @ p_centre / p_centre[2]
        cells.add((int(uv[0] // (CAMERA_SIZE[0] / 3)), int(uv[1] // (CAMERA_SIZE[1] / 3))))
        inside = np.all((board_corners_px(board, K, DIST, CAMERA_SIZE, T) >= 4) & (uv[:2] < 1e9), axis=1)
        assert np.count_nonzero(inside) >= 12
    assert len(cells) == 9


def test_corners_behind_the_camera_are_nan():
    board = make_board()
    T = np.eye(4)
    T[:3, 3] = [-0.2, -0.1, -0.5]
    assert np.all(np.isnan(board_corners_px(board, K, DIST, CAMERA_SIZE, T)))


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="marker_m must be in"):
        make_board(square_m=0.04, marker_m=0.05)
    with pytest.raises(ValueError, match="no board pose shows 100 corners"):
        board_poses(make_board(), K, DIST, CAMERA_SIZE, 1, seed=0, min_corners=100)
    with pytest.raises(ValueError, match="distance_m must be"):
        board_poses(make_board(), K, DIST, CAMERA_SIZE, 1, seed=0, distance_m=(1.0, 0.5))
    with pytest.raises(ValueError, match="T_camera_board: expected a finite 4x4"):
        render_board(make_board(), np.eye(3), pixel_rays(K, None, CAMERA_SIZE, 1))
    with pytest.raises(ValueError, match="dist: expected plumb-bob"):
        pixel_rays(K, np.zeros(4), CAMERA_SIZE)
