"""The rays' cameras judged against the truth: a calibration corrected by the servo's xi, the report's
rig_error per throw."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import protocol
from harness.calibration_judge import true_cameras
from harness.servo_judge import corrected_calibration, nominal_calibration, rig_error
from vision_controller.cameras.calibration_file import CameraCalibration, CellCalibration
from vision_controller.servo.gripper_pose import rotation
from world_server.cell.as_built import build_cell
from world_server.cell.layout import CAMERA_IDS, CAMERA_SIZE


def _truths(cell_seed: int = 3) -> dict[str, protocol.TrueCalibration]:
    cell = build_cell(cell_seed)
    return {
        cam: protocol.TrueCalibration(
            world_id="lab",
            camera_id=cam,
            cell_seed=cell_seed,
            width=CAMERA_SIZE[0],
            height=CAMERA_SIZE[1],
            K=cell.K[cam],
            T_world_camera=cell.T_world_camera[cam],
            dist_coeffs=cell.dist_coeffs[cam],
            T_world_base=cell.T_world_base,
            time_offset_s=0.0,
        )
        for cam in CAMERA_IDS
    }


def _exact(truths) -> CellCalibration:
    return CellCalibration(true_cameras(truths)[0], "truth")


def _knocked(truths, cam: str, xi: np.ndarray) -> dict[str, protocol.TrueCalibration]:
    """``cam`` truly at ``exp(xi) @ T_camera_world``: the knock a correction ``xi`` undoes."""
    exp_xi = np.eye(4)
    exp_xi[:3, :3], exp_xi[:3, 3] = rotation(xi[:3]), xi[3:]
    T_world_camera = truths[cam].T_world_camera @ np.linalg.inv(exp_xi)
    return {**truths, cam: dataclasses.replace(truths[cam], T_world_camera=T_world_camera)}


def test_the_exact_calibration_has_no_error():
    truths = _truths()
    error = rig_error(_exact(truths), truths)
    assert error["catch_region_rms_error_m"] < 1e-6
    assert all(e["position_error_m"] < 1e-9 and e["rotation_error_deg"] < 1e-6 for e in error["cameras"].values())


def test_a_knock_is_in_the_open_rig_and_the_correction_that_undoes_it_has_none():
    truths = _truths()
    xi = np.array([0.0, np.radians(0.5), 0.0, 0.01, 0.0, 0.0])
    knocked = _knocked(truths, "cam3", xi)
    open_loop = rig_error(_exact(truths), knocked)
    assert open_loop["cameras"]["cam3"]["rotation_error_deg"] == pytest.approx(0.5, abs=1e-6)
    assert open_loop["cameras"]["cam2"]["rotation_error_deg"] < 1e-6
    assert open_loop["catch_region_rms_error_m"] > 0.01
    closed = rig_error(_exact(truths), knocked, {"cam3": xi, "cam2": np.zeros(6)})
    assert closed["catch_region_rms_error_m"] < 1e-6
    assert closed["cameras"]["cam3"]["position_error_m"] < 1e-9
    half = rig_error(_exact(truths), knocked, {"cam3": xi / 2})
    assert 0.0 < half["catch_region_rms_error_m"] < open_loop["catch_region_rms_error_m"]


def test_a_correction_of_a_camera_not_in_the_calibration_is_ignored():
    truths = _truths()
    calibration = _exact(truths)
    same = corrected_calibration(calibration, {"cam9": np.ones(6)})
    assert [c.T_base_camera for c in same.cameras] == [c.T_base_camera for c in calibration.cameras]


def test_the_nominal_calibration_is_the_camera_info_on_the_drawings_base():
    truths = _truths()
    infos = {
        cam: protocol.CameraInfo(
            world_id="lab", camera_id=cam, width=t.width, height=t.height, K=t.K, T_world_camera=t.T_world_camera
        )
        for cam, t in truths.items()
    }
    nominal = nominal_calibration(infos)
    assert all(isinstance(c, CameraCalibration) and not any(c.distortion_coefficients) for c in nominal.cameras)
    with pytest.raises(ValueError, match="no camera info of cam3"):
        nominal_calibration({"cam2": infos["cam2"]})
    # the true lens distorts, the nominal calibration has none: an error over the catch region
    assert rig_error(nominal, truths)["catch_region_rms_error_m"] > 0.005


def test_a_learnt_lens_is_judged_with_the_correction():
    """A correction (9,) carries the lens the servo learnt: the nominal cameras with the true k1,
    focal length and k2 are exact; the nominal lens is not, nor the lens without its k2."""
    truths = {
        cam: dataclasses.replace(t, dist_coeffs=np.array([k1, k2, 0.0, 0.0, 0.0]))
        for (cam, t), (k1, k2) in zip(_truths().items(), ((-0.17, 0.03), (-0.29, 0.09)))
    }
    nominal_K = {cam: np.array(t.K) for cam, t in truths.items()}
    for cam in CAMERA_IDS:
        nominal_K[cam][:2, :2] /= 1.012  # the true focal lengths 1.2 % longer than the calibration's
    calibration = CellCalibration(
        tuple(
            CameraCalibration.from_model(
                c.camera_name,
                dataclasses.replace(c.model(), K=nominal_K[c.camera_name], dist=np.zeros(5)),
                (c.image_width, c.image_height),
                0.0,
                0.0,
                0,
            )
            for c in true_cameras(truths)[0]
        ),
        "nominal",
    )
    pose_only = rig_error(calibration, truths, {cam: np.zeros(6) for cam in CAMERA_IDS})
    lens = {
        cam: np.concatenate([np.zeros(6), [truths[cam].dist_coeffs[0], 0.012, truths[cam].dist_coeffs[1]]])
        for cam in CAMERA_IDS
    }
    learnt = rig_error(calibration, truths, lens)
    no_k2 = rig_error(calibration, truths, {cam: np.concatenate([xi[:8], [0.0]]) for cam, xi in lens.items()})
    assert pose_only["catch_region_rms_error_m"] > 0.005
    assert learnt["catch_region_rms_error_m"] < 1e-4
    assert no_k2["catch_region_rms_error_m"] > 2e-4  # k2 matters little this near the images' centres
    with pytest.raises(ValueError, match="a correction is 6 or 9 numbers, got 8"):
        rig_error(calibration, truths, {cam: xi[:8] for cam, xi in lens.items()})
