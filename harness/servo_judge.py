"""The cameras a throw's rays went through (the calibration, corrected by a closed servo loop) judged
against the world's truth of that throw: per camera and over the catch region (docs/report.md)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

import protocol
from protocol.conventions import CAMERA_IDS
from vision_controller.arm.model import T_WORLD_BASE
from vision_controller.cameras.calibration_file import CameraCalibration, CellCalibration
from vision_controller.cameras.extrinsics import CameraModel
from vision_controller.servo.gripper_pose import rotation

from .calibration_judge import judge_calibration

__all__ = ["corrected_calibration", "nominal_calibration", "rig_error"]


def nominal_calibration(infos: Mapping[str, protocol.CameraInfo]) -> CellCalibration:
    """The world's camera info as a calibration file has it: relative to the drawing's robot base (the
    controller's), no distortion, no time offset.

    Raises
    ------
    ValueError
        If a camera is missing.
    """
    missing = [cam for cam in CAMERA_IDS if cam not in infos]
    if missing:
        raise ValueError(f"no camera info of {', '.join(missing)}")
    T_base_world = np.linalg.inv(T_WORLD_BASE)
    cameras = []
    for cam in CAMERA_IDS:
        info = infos[cam]
        model = CameraModel(np.asarray(info.K), np.zeros(5), T_base_world @ np.asarray(info.T_world_camera))
        cameras.append(CameraCalibration.from_model(cam, model, (info.width, info.height), 0.0, 0.0, 0))
    return CellCalibration(tuple(cameras), "nominal")


def corrected_calibration(calibration: CellCalibration, xi: Mapping[str, np.ndarray]) -> CellCalibration:
    """``calibration`` with each camera in ``xi`` moved by its servo correction (``xi`` (6,): rotation
    vector, rad, then translation, m, in the camera's frame; ``T_camera_base_true = exp(xi) @
    T_camera_base``, docs/servo.md; (9,): then the lens it learnt, k1, the focal lengths'
    relative error and k2, in place of the calibration's); the others as they are."""
    cameras = []
    for c in calibration.cameras:
        model = c.model()
        if c.camera_name in xi:
            x = np.asarray(xi[c.camera_name], dtype=float)
            if len(x) not in (6, 9):
                raise ValueError(f"a correction is 6 or 9 numbers, got {len(x)}")
            exp_xi = np.eye(4)
            exp_xi[:3, :3], exp_xi[:3, 3] = rotation(x[:3]), x[3:6]
            K, dist = model.K, model.dist
            if len(x) == 9:
                K, dist = np.array(K, dtype=float), np.array([x[6], x[8], 0.0, 0.0, 0.0])
                K[:2, :2] *= 1.0 + x[7]
            model = CameraModel(K, dist, model.T_base_camera @ np.linalg.inv(exp_xi))
        size = (c.image_width, c.image_height)
        cameras.append(CameraCalibration.from_model(c.camera_name, model, size, c.time_offset_s, 0.0, c.views))
    return CellCalibration(tuple(cameras), calibration.date)


def rig_error(
    calibration: CellCalibration,
    truths: Mapping[str, protocol.TrueCalibration],
    xi: Mapping[str, np.ndarray] | None = None,
) -> dict:
    """The error of the cameras ``calibration`` (corrected by ``xi`` when given) against ``truths`` (the
    throw's true cameras; their ``T_world_base`` the base where it truly stands): per camera its
    centre's distance and its turn from the true one, in the robot base frame; for the pair the
    triangulation error over the catch region's grid (``calibration_judge.judge_calibration``).

    Raises
    ------
    ValueError
        If a camera is missing on either side, a truth has no time offset (ideal cameras), or a
        correction is neither 6 nor 9 numbers.
    """
    rig = calibration if xi is None else corrected_calibration(calibration, xi)
    judged = judge_calibration(rig, truths)
    region = judged.catch_region
    return {
        "cameras": {
            cam: {"position_error_m": e.position_error_m, "rotation_error_deg": e.rotation_error_deg}
            for cam, e in sorted(judged.cameras.items())
        },
        "catch_region_rms_error_m": region.catch_region_rms_error_m,
        "catch_region_max_error_m": region.catch_region_max_error_m,
    }
