"""A measured cell calibration judged against the true cell: per camera and over the catch region.

Every error is a magnitude in the robot base frame or the image; docs/calibration.md says what
each means and the targets it is held to.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vision_controller.cameras.calibration_file import CameraCalibration
from vision_controller.cameras.extrinsics import CATCH_REGION_WORLD_M, CameraModel, project_px
from vision_controller.cameras.intrinsics import undistort_px
from vision_controller.cameras.triangulation import StereoPair

__all__ = ["CameraError", "CatchRegionError", "camera_error", "catch_region_error", "distortion_error_px"]


@dataclass(frozen=True)
class CameraError:
    """One camera's calibration errors (measured against true)."""

    reprojection_rms_px: float  # the calibration's own residual, as it reported it
    focal_error_rel: float  # max(|fx - fx_true| / fx_true, |fy - fy_true| / fy_true)
    principal_point_error_px: float
    distortion_error_px: float  # largest displacement difference over the image (see distortion_error_px)
    position_error_m: float  # camera centre in the robot base frame
    rotation_error_deg: float  # angle of R_measured^T R_true, base frame
    time_offset_error_s: float


@dataclass(frozen=True)
class CatchRegionError:
    """Triangulation error over a grid of the catch region, robot base frame."""

    catch_region_rms_error_m: float
    catch_region_max_error_m: float
    points: int  # grid points in view of both cameras


def distortion_error_px(
    K_true: np.ndarray, dist_true: np.ndarray, dist: np.ndarray, size: tuple[int, int], step_px: float = 4.0
) -> float:
    """The largest image displacement between two distortions of one camera, over the whole image.

    The rays through a grid of pixels (``step_px`` apart, borders included) of the true camera
    are distorted by both coefficient sets and imaged through the true ``K``, so only the
    distortion differs; the result is the largest distance between the two images of a ray.
    """
    width, height = size
    u = np.append(np.arange(0.0, width - 1, step_px), width - 1)
    v = np.append(np.arange(0.0, height - 1, step_px), height - 1)
    uv = np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)
    K_true = np.asarray(K_true, dtype=float)
    ideal = undistort_px(uv, K_true, dist_true)
    p_camera = np.linalg.solve(K_true, np.column_stack([ideal, np.ones(len(ideal))]).T).T
    at_origin = np.eye(4)
    a = project_px(CameraModel(K_true, np.asarray(dist_true, dtype=float), at_origin), p_camera)
    b = project_px(CameraModel(K_true, np.asarray(dist, dtype=float), at_origin), p_camera)
    return float(np.max(np.linalg.norm(a - b, axis=1)))


def camera_error(measured: CameraCalibration, true: CameraCalibration) -> CameraError:
    """``measured`` against ``true`` for one camera (same image size)."""
    if (measured.image_width, measured.image_height) != (true.image_width, true.image_height):
        raise ValueError(
            f"image sizes differ: measured {measured.image_width}x{measured.image_height}, "
            f"true {true.image_width}x{true.image_height}"
        )
    m, t = measured.model(), true.model()
    focal = np.abs(np.diag(m.K)[:2] - np.diag(t.K)[:2]) / np.diag(t.K)[:2]
    R_delta = m.T_base_camera[:3, :3].T @ t.T_base_camera[:3, :3]
    cos_angle = np.clip((np.trace(R_delta) - 1.0) / 2.0, -1.0, 1.0)
    return CameraError(
        reprojection_rms_px=measured.reprojection_rms_px,
        focal_error_rel=float(np.max(focal)),
        principal_point_error_px=float(np.linalg.norm(m.K[:2, 2] - t.K[:2, 2])),
        distortion_error_px=distortion_error_px(t.K, t.dist, m.dist, (true.image_width, true.image_height)),
        position_error_m=float(np.linalg.norm(m.T_base_camera[:3, 3] - t.T_base_camera[:3, 3])),
        rotation_error_deg=float(np.degrees(np.arccos(cos_angle))),
        time_offset_error_s=abs(measured.time_offset_s - true.time_offset_s),
    )


def _projection(camera: CameraModel) -> np.ndarray:
    T_camera_base = np.linalg.inv(camera.T_base_camera)
    return camera.K @ T_camera_base[:3]


def catch_region_error(
    measured: Sequence[CameraCalibration],
    true: Sequence[CameraCalibration],
    T_world_base: np.ndarray,
    region_world_m: Sequence[Sequence[float]] = CATCH_REGION_WORLD_M,
    points_per_axis: int = 7,
) -> CatchRegionError:
    """The error that decides a catch: points of the catch region seen by the true cameras,
    triangulated with the measured calibration.

    A grid of ``points_per_axis`` per axis over ``region_world_m`` (world frame) is placed in the
    base frame by the true ``T_world_base``, projected through the two true cameras (with their
    distortion), undistorted and triangulated with the two measured ones, and compared with the
    points, in the base frame. Points outside either true image are left out (``points`` counts
    those kept): no camera measures them.

    Parameters
    ----------
    measured, true : sequence of two CameraCalibration
        The same two cameras, in the same order.
    T_world_base : array-like, shape (4, 4)
        The true robot base pose.
    """
    if len(measured) != 2 or len(true) != 2:
        raise ValueError(f"expected two cameras each, got {len(measured)} measured and {len(true)} true")
    if [c.camera_name for c in measured] != [c.camera_name for c in true]:
        raise ValueError(
            f"cameras differ: measured {[c.camera_name for c in measured]}, true {[c.camera_name for c in true]}"
        )
    lo, hi = (np.asarray(b, dtype=float) for b in region_world_m)
    axes = [np.linspace(lo[j], hi[j], points_per_axis) for j in range(3)]
    p_world = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    T_base_world = np.linalg.inv(np.asarray(T_world_base, dtype=float))
    p_base = p_world @ T_base_world[:3, :3].T + T_base_world[:3, 3]
    uv = [project_px(t.model(), p_base) for t in true]
    seen = np.ones(len(p_base), dtype=bool)
    for t, uv_cam in zip(true, uv):
        seen &= np.all((uv_cam >= 0.0) & (uv_cam <= [t.image_width - 1, t.image_height - 1]), axis=1)
    if not np.any(seen):
        raise ValueError("no catch-region point is in view of both true cameras")
    p_base = p_base[seen]
    ideal = [undistort_px(uv_cam[seen], m.model().K, m.model().dist) for m, uv_cam in zip(measured, uv)]
    pair = StereoPair(_projection(measured[0].model()), _projection(measured[1].model()))
    points = [pair.triangulate(uv_a, uv_b) for uv_a, uv_b in zip(*ideal)]
    lost = sum(p is None for p in points)
    if lost:
        raise ValueError(f"{lost} catch-region points do not triangulate with the measured cameras")
    p_measured = np.array(points)
    error = np.linalg.norm(p_measured - p_base, axis=1)
    return CatchRegionError(float(np.sqrt(np.mean(error**2))), float(np.max(error)), int(error.shape[0]))
