"""The cell as built, not as drawn: the thesis's camera poses, intrinsics and robot base plus the
errors one build of the cell has (seeded by a cell seed, apart from the throws), and its lenses.

A cell is built once and calibrated once, then many throws are caught in it, so nothing here depends
on the run's seed. The tolerances and their sources: docs/cameras.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from world_server.cell.layout import CAMERA_IDS, CAMERA_K, T_WORLD_BASE, T_WORLD_CAMERA

__all__ = ["DEFAULT_CELL_SEED", "AsBuiltCell", "BuildTolerance", "CameraError", "build_cell", "rotation_from_vector"]

DEFAULT_CELL_SEED = 1
_CELL_STREAM = 7  # keeps the cell's draws apart from every stream seeded by a run seed


@dataclass(frozen=True)
class BuildTolerance:
    """How far a built cell is from its drawing. Each error is drawn uniformly in +-its bound, per
    axis where it has axes, so a per-axis bound b gives an rms error vector of length b.

    Parameters
    ----------
    camera_offset_m : float
        Each camera's mounting offset per axis of its own frame (~1 cm).
    camera_rotation_rad : float
        Each camera's mounting rotation, per axis of its rotation vector (~0.5 deg).
    focal_rel : float
        The relative error of each camera's focal length, the same for fx and fy (1-2 %).
    principal_point_px : float
        Each camera's principal point offset per axis (a few px).
    k1_range, k2_range : (float, float)
        The lenses' radial coefficients (small industrial lenses: k1 -0.3..-0.05, k2 0..0.12).
    tangential_max : float
        The lenses' p1, p2 bound (decentring: 1e-3..1e-2 in published calibrations).
    base_offset_m : float
        The robot base's offset per world axis (a few mm).
    base_yaw_rad : float
        The robot base's turn about the world's vertical (~0.2 deg).
    """

    camera_offset_m: float = 0.01
    camera_rotation_rad: float = float(np.deg2rad(0.5))
    focal_rel: float = 0.015
    principal_point_px: float = 4.0
    k1_range: tuple[float, float] = (-0.3, -0.05)
    k2_range: tuple[float, float] = (0.0, 0.12)
    tangential_max: float = 2e-3
    base_offset_m: float = 0.003
    base_yaw_rad: float = float(np.deg2rad(0.2))

    def __post_init__(self) -> None:
        bounds = ("camera_offset_m", "camera_rotation_rad", "focal_rel", "principal_point_px", "tangential_max")
        for name in (*bounds, "base_offset_m", "base_yaw_rad"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("k1_range", "k2_range"):
            low, high = getattr(self, name)
            if low > high:
                raise ValueError(f"{name} must be (low, high) with low <= high, got {(low, high)}")


@dataclass(frozen=True, eq=False)
class CameraError:
    """One camera's build error: ``T_world_camera_true = T_world_camera_nominal @ T_nominal_true``
    with ``T_nominal_true = [rotation_from_vector(rotation_rad) | offset_m]``."""

    offset_m: np.ndarray
    rotation_rad: np.ndarray
    focal_rel: float
    principal_point_px: np.ndarray


@dataclass(frozen=True, eq=False)
class AsBuiltCell:
    """One built cell: the truth about its cameras and robot base (ground truth only) beside what the
    drawing says (``world_server.cell.layout``).

    Attributes
    ----------
    cell_seed : int
    T_world_camera : dict of str to ndarray, shape (4, 4)
        Each camera's true pose (OpenCV camera axes).
    K : dict of str to ndarray, shape (3, 3)
        Each camera's true intrinsics, pixels for 320x240 frames.
    dist_coeffs : dict of str to ndarray, shape (5,)
        Each camera's lens, OpenCV's (k1, k2, p1, p2, k3).
    T_world_base : ndarray, shape (4, 4)
        The robot base's true pose.
    camera_error : dict of str to CameraError
        What was drawn for each camera.
    base_offset_m : ndarray, shape (3,)
    base_yaw_rad : float
        What was drawn for the base.
    """

    cell_seed: int
    T_world_camera: dict[str, np.ndarray]
    K: dict[str, np.ndarray]
    dist_coeffs: dict[str, np.ndarray]
    T_world_base: np.ndarray
    camera_error: dict[str, CameraError]
    base_offset_m: np.ndarray
    base_yaw_rad: float


def rotation_from_vector(rotation_rad: np.ndarray) -> np.ndarray:
    """The rotation matrix of a rotation vector (axis times angle, rad), Rodrigues' formula."""
    w = np.asarray(rotation_rad, dtype=float)
    if w.shape != (3,):
        raise ValueError(f"expected a rotation vector of shape (3,), got {w.shape}")
    angle = float(np.linalg.norm(w))
    if angle == 0.0:
        return np.eye(3)
    x, y, z = w / angle
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def _draw_camera(rng: np.random.Generator, tol: BuildTolerance) -> tuple[CameraError, np.ndarray]:
    error = CameraError(
        offset_m=rng.uniform(-tol.camera_offset_m, tol.camera_offset_m, 3),
        rotation_rad=rng.uniform(-tol.camera_rotation_rad, tol.camera_rotation_rad, 3),
        focal_rel=float(rng.uniform(-tol.focal_rel, tol.focal_rel)),
        principal_point_px=rng.uniform(-tol.principal_point_px, tol.principal_point_px, 2),
    )
    k1, k2 = rng.uniform(*tol.k1_range), rng.uniform(*tol.k2_range)
    p1, p2 = rng.uniform(-tol.tangential_max, tol.tangential_max, 2)
    # k3 stays 0, as calibrations of small (non-fisheye) lenses fix it.
    return error, np.array([k1, k2, p1, p2, 0.0])


def build_cell(cell_seed: int = DEFAULT_CELL_SEED, tolerance: BuildTolerance = BuildTolerance()) -> AsBuiltCell:
    """The cell built with seed ``cell_seed``: each camera drawn from its own stream (by its index in
    ``CAMERA_IDS``), the base from another, so each part's error depends on the cell seed only."""
    T_world_camera, K, dist_coeffs, errors = {}, {}, {}, {}
    for index, cam in enumerate(CAMERA_IDS):
        error, dist_coeffs[cam] = _draw_camera(np.random.default_rng([_CELL_STREAM, cell_seed, index]), tolerance)
        T_nominal_true = np.eye(4)
        T_nominal_true[:3, :3] = rotation_from_vector(error.rotation_rad)
        T_nominal_true[:3, 3] = error.offset_m
        T_world_camera[cam] = T_WORLD_CAMERA[cam] @ T_nominal_true
        k = CAMERA_K[cam].copy()
        k[:2, :] *= 1.0 + error.focal_rel  # scales fx, fy (and a skew, were there one) ...
        k[:2, 2] = CAMERA_K[cam][:2, 2] + error.principal_point_px  # ... but moves cx, cy on their own
        K[cam], errors[cam] = k, error
    rng = np.random.default_rng([_CELL_STREAM, cell_seed, len(CAMERA_IDS)])
    base_offset_m = rng.uniform(-tolerance.base_offset_m, tolerance.base_offset_m, 3)
    base_yaw_rad = float(rng.uniform(-tolerance.base_yaw_rad, tolerance.base_yaw_rad))
    T_world_base = T_WORLD_BASE.copy()
    T_world_base[:3, :3] = rotation_from_vector(np.array([0.0, 0.0, base_yaw_rad])) @ T_WORLD_BASE[:3, :3]
    T_world_base[:3, 3] += base_offset_m
    return AsBuiltCell(cell_seed, T_world_camera, K, dist_coeffs, T_world_base, errors, base_offset_m, base_yaw_rad)
