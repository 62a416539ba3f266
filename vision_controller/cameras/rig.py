"""The cameras as a calibration file measured them, placed in the controller's world: each one's
projection, and the correction of its detections (lens undistortion, exposure time) (docs/calibration.md)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from protocol.conventions import projection
from vision_controller.cameras.calibration_file import CalibrationFileError, CellCalibration
from vision_controller.cameras.intrinsics import undistort_px

__all__ = ["CalibratedCamera", "CameraCorrection", "calibrated_cameras"]


@dataclass(frozen=True, eq=False)
class CameraCorrection:
    """What a calibration corrects in one camera's detections: its lens (``K`` (3, 3), plumb-bob
    ``dist`` (5,)) and its ``time_offset_s`` (a frame stamped ``t`` was exposed at ``t - time_offset_s``)."""

    K: np.ndarray
    dist: np.ndarray
    time_offset_s: float

    def exposure_time_s(self, t_s: float) -> float:
        """The exposure time, on the robot's clock, of the image stamped ``t_s``."""
        return float(t_s) - self.time_offset_s

    def undistort(self, uv: np.ndarray) -> np.ndarray:
        """The pixel (2,) ``uv`` of the distorted image as the ideal pinhole ``K`` sees it."""
        return undistort_px(np.asarray(uv, dtype=float).reshape(1, 2), self.K, self.dist)[0]


@dataclass(frozen=True, eq=False)
class CalibratedCamera:
    """One camera as measured: ``P`` (3, 4) maps world points to undistorted pixels; ``correction``
    takes its detections there."""

    camera_id: str
    P: np.ndarray
    correction: CameraCorrection


def calibrated_cameras(
    calibration: CellCalibration, *, T_world_base: np.ndarray, sizes: Mapping[str, tuple[int, int]]
) -> dict[str, CalibratedCamera]:
    """The cameras of ``calibration`` in the world frame, ``T_world_camera = T_world_base @ T_base_camera``.

    The file is relative to the robot base; the controller plans in its world frame, tied to the
    base by ``T_world_base`` (its arm model's), so the measured cameras are placed through it.

    Parameters
    ----------
    calibration : CellCalibration
        The file's cameras.
    T_world_base : array-like, shape (4, 4)
        The robot base's pose in the controller's world.
    sizes : mapping of str to (int, int)
        The cameras the world serves, by id, and their image (width, height).

    Returns
    -------
    cameras : dict of str to CalibratedCamera
        By camera id, in the order of ``sizes``.

    Raises
    ------
    CalibrationFileError
        If the file's cameras are not the world's, or a camera's image size is not the world's.
    """
    names = sorted(c.camera_name for c in calibration.cameras)
    if names != sorted(sizes):
        raise CalibrationFileError(f"cameras {names} in the calibration, but the world serves {sorted(sizes)}")
    T_world_base = np.asarray(T_world_base, dtype=float)
    cameras = {}
    for cam, size in sizes.items():
        c = calibration.camera(cam)
        if (c.image_width, c.image_height) != tuple(size):
            raise CalibrationFileError(
                f"{cam} calibrated for {c.image_width}x{c.image_height} images, the world serves {size[0]}x{size[1]}"
            )
        model = c.model()
        P = projection(model.K, T_world_base @ model.T_base_camera)
        cameras[cam] = CalibratedCamera(cam, P, CameraCorrection(model.K, model.dist, float(c.time_offset_s)))
    return cameras
