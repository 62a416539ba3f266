"""Calibration judged against the truth: each error measures what its name says."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from calibration_helpers import built_cell

from vision_controller.cameras.calibration_error import camera_error, catch_region_error, distortion_error_px
from vision_controller.cameras.calibration_file import CameraCalibration
from vision_controller.cameras.extrinsics import CameraModel
from world_server.cell.layout import CAMERA_IDS, CAMERA_SIZE


def _file(cam: str, camera: CameraModel, time_offset_s: float = 0.03) -> CameraCalibration:
    return CameraCalibration.from_model(cam, camera, CAMERA_SIZE, time_offset_s, 0.2, 25)


def _moved(camera: CameraModel, dx_m=0.0, angle_deg=0.0, focal_rel=0.0, dc_px=(0.0, 0.0), dist=None) -> CameraModel:
    K = camera.K.copy()
    K[0, 0] *= 1.0 + focal_rel
    K[:2, 2] += dc_px
    T = camera.T_base_camera.copy()
    T[:3, :3] = T[:3, :3] @ cv2.Rodrigues(np.array([0.0, np.deg2rad(angle_deg), 0.0]))[0]
    T[0, 3] += dx_m
    return CameraModel(K, camera.dist if dist is None else dist, T)


def test_the_truth_has_no_error():
    cell = built_cell(1)
    true = [_file(cam, cell.true[cam]) for cam in CAMERA_IDS]
    for t in true:
        e = camera_error(t, t)
        assert e.focal_error_rel == 0.0 and e.principal_point_error_px == 0.0 and e.position_error_m == 0.0
        assert e.distortion_error_px == 0.0 and e.time_offset_error_s == 0.0 and e.rotation_error_deg < 1e-6
        assert e.reprojection_rms_px == 0.2
    region = catch_region_error(true, true, cell.T_world_base)
    assert region.catch_region_max_error_m < 1e-9 and region.points > 100


def test_each_camera_error_measures_its_own_perturbation():
    cell = built_cell(2)
    camera = cell.true["cam2"]
    true = _file("cam2", camera)
    moved = _moved(camera, dx_m=0.01, angle_deg=0.5, focal_rel=0.004, dc_px=(3.0, -4.0))
    e = camera_error(_file("cam2", moved, time_offset_s=0.0304), true)
    assert e.focal_error_rel == pytest.approx(0.004)
    assert e.principal_point_error_px == pytest.approx(5.0)
    assert e.position_error_m == pytest.approx(0.01)
    assert e.rotation_error_deg == pytest.approx(0.5)
    assert e.time_offset_error_s == pytest.approx(0.0004)
    assert e.distortion_error_px == 0.0
    smaller = CameraCalibration.from_model("cam2", moved, (160, 120), 0.03, 0.2, 25)
    with pytest.raises(ValueError, match="image sizes differ: measured 160x120, true 320x240"):
        camera_error(smaller, true)


def test_distortion_error_is_the_largest_displacement_over_the_image():
    camera = built_cell(3).true["cam3"]
    other = camera.dist + np.array([0.01, 0.0, 0.0, 0.0, 0.0])
    # Independently: the ray through the image's corner pixel, imaged by OpenCV with both sets.
    ideal = cv2.undistortPoints(
        np.array([[[0.0, 0.0]]]),
        camera.K,
        camera.dist,
        criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-14),
    ).reshape(1, 2)
    ray = np.append(ideal, 1.0)[None]
    a = cv2.projectPoints(ray, np.zeros(3), np.zeros(3), camera.K, camera.dist)[0].ravel()
    b = cv2.projectPoints(ray, np.zeros(3), np.zeros(3), camera.K, other)[0].ravel()
    error = distortion_error_px(camera.K, camera.dist, other, CAMERA_SIZE)
    assert error >= np.linalg.norm(a - b) - 1e-9
    assert error < 2.0 * np.linalg.norm(a - b)  # k1 grows with the radius: the largest is near a corner


def test_a_shifted_camera_moves_the_catch_region_by_about_its_shift():
    cell = built_cell(4)
    true = [_file(cam, cell.true[cam]) for cam in CAMERA_IDS]
    measured = [_file("cam2", _moved(cell.true["cam2"], dx_m=0.002)), true[1]]
    region = catch_region_error(measured, true, cell.T_world_base)
    assert 0.0005 < region.catch_region_rms_error_m < 0.02
    with pytest.raises(ValueError, match="cameras differ"):
        catch_region_error(measured[::-1], true, cell.T_world_base)
    with pytest.raises(ValueError, match="expected two cameras each"):
        catch_region_error(measured[:1], true, cell.T_world_base)
