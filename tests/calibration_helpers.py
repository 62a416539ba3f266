"""A synthetic cell for the calibration tests: true cameras off their drawing, and their board corners."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vision_controller.cameras.extrinsics import CameraModel
from vision_controller.cameras.intrinsics import CornerView
from world_server.cell.layout import CAMERA_IDS, CAMERA_K, CAMERA_SIZE, T_WORLD_BASE, T_WORLD_CAMERA
from world_server.imaging.board import board_corners_px, board_poses

# Plumb-bob coefficients of small industrial lenses (docs/lab.md's published calibrations).
TRUE_DIST = {
    "cam2": np.array([-0.22, 0.09, 0.002, -0.0015, 0.0]),
    "cam3": np.array([-0.16, 0.06, -0.001, 0.002, 0.0]),
}


@dataclass(frozen=True, eq=False)
class Cell:
    """The cell as built: ``true`` cameras (base frame), the drawing's ``nominal`` ones, true base pose."""

    true: dict[str, CameraModel]
    nominal: dict[str, CameraModel]
    T_world_base: np.ndarray


def _rotation(axis_angle) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(axis_angle, dtype=float))[0]


def built_cell(seed: int) -> Cell:
    """Cameras ~1 cm and ~0.5 deg off their mounts, focal lengths ~1.5 % and principal points a few
    pixels off the datasheet, the base a few mm and ~0.2 deg of yaw off its drawing."""
    rng = np.random.default_rng(seed)
    T_world_base = T_WORLD_BASE.copy()
    T_world_base[:3, :3] = _rotation([0.0, 0.0, np.deg2rad(rng.normal(0.0, 0.2))]) @ T_world_base[:3, :3]
    T_world_base[:3, 3] += rng.normal(0.0, 0.003, 3)
    true, nominal = {}, {}
    for cam in CAMERA_IDS:
        K = CAMERA_K[cam].copy()
        K[0, 0] *= 1.0 + rng.normal(0.0, 0.015)
        K[1, 1] *= 1.0 + rng.normal(0.0, 0.015)
        K[:2, 2] += rng.normal(0.0, 3.0, 2)
        T = T_WORLD_CAMERA[cam].copy()
        T[:3, :3] = T[:3, :3] @ _rotation(rng.normal(0.0, np.deg2rad(0.5) / np.sqrt(3.0), 3))
        T[:3, 3] += rng.normal(0.0, 0.01 / np.sqrt(3.0), 3)
        true[cam] = CameraModel(K, TRUE_DIST[cam].copy(), np.linalg.inv(T_world_base) @ T)
        nominal[cam] = CameraModel(CAMERA_K[cam], np.zeros(5), np.linalg.inv(T_WORLD_BASE) @ T_WORLD_CAMERA[cam])
    return Cell(true, nominal, T_world_base)


def synthetic_views(board, camera: CameraModel, n: int, seed: int, sigma_px: float) -> list[CornerView]:
    """``n`` board views of ``camera``: the corners inside the image, with Gaussian pixel noise."""
    rng = np.random.default_rng(seed)
    views = []
    for T_camera_board in board_poses(board, camera.K, camera.dist, CAMERA_SIZE, n, seed):
        uv = board_corners_px(board, camera.K, camera.dist, CAMERA_SIZE, T_camera_board)
        ids = np.flatnonzero(np.all((uv >= 0.0) & (uv <= np.array(CAMERA_SIZE) - 1.0), axis=1))
        noisy = uv[ids] + rng.normal(0.0, sigma_px, (len(ids), 2))
        views.append(CornerView(ids, noisy, board.getChessboardCorners().astype(float)[ids]))
    return views
