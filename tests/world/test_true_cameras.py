"""The real cameras' truth without rendering is what the rendering cameras are built from, part by part."""

import numpy as np
import pytest

from world_server.cell.layout import CAMERA_IDS
from world_server.cell.profile import CellConfig, Profile
from world_server.imaging.camera_model import CameraMode, CameraModelConfig, ShutterMode
from world_server.imaging.true_cameras import cell_truth
from world_server.lab import Lab
from world_server.real_cameras import RealCameras


@pytest.fixture(scope="module")
def lab():
    with Lab(CellConfig.for_profile(Profile.REAL)) as lab:
        yield lab


@pytest.mark.parametrize(
    "parts",
    [
        {},
        {"cell_seed": 4},
        {"cell_as_built": False},
        {"distortion": False},
        {"shutters": ShutterMode.SYNCED},
    ],
)
def test_the_truth_is_what_the_real_cameras_render_through(lab, parts):
    config = CameraModelConfig(mode=CameraMode.REAL, distractors=False, **parts)
    truth, rig = cell_truth(config), RealCameras(lab, config, seed=7)
    np.testing.assert_array_equal(truth.T_world_base, rig.T_world_base)
    for cam in CAMERA_IDS:
        true = truth.cameras[cam]
        np.testing.assert_array_equal(true.K, rig.true_cameras[cam].K)
        np.testing.assert_array_equal(true.T_world_camera, rig.true_cameras[cam].T_world_camera)
        np.testing.assert_array_equal(true.dist_coeffs, rig.dist_coeffs[cam])
        assert true.time_offset_s == rig.time_offset_s(cam)


def test_ideal_cameras_have_no_truth_apart_from_their_camera_info():
    with pytest.raises(ValueError, match="ideal cameras' CameraInfo is the truth"):
        cell_truth(CameraModelConfig())
