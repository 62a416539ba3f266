import numpy as np
import pytest

from protocol.conventions import projection
from world_server.cell import layout
from world_server.cell.layout import CAMERA_IDS, T_WORLD_BASE, T_WORLD_CAMERA, nearest_rotation


@pytest.mark.parametrize("cam", CAMERA_IDS)
def test_camera_poses_are_rigid_and_match_the_thesis_to_4_digits(cam):
    T = T_WORLD_CAMERA[cam]
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    thesis = layout._THESIS_CAMERA_TRANSFORM[cam]
    # OpenCV axes = thesis (OpenGL-style) axes with y and z flipped.
    np.testing.assert_allclose(R @ np.diag([1, -1, -1]), thesis[:, :3], atol=6e-4)
    np.testing.assert_array_equal(T[:3, 3], thesis[:, 3])


@pytest.mark.parametrize("cam", CAMERA_IDS)
def test_cameras_look_toward_the_robot_and_see_release_and_catch(cam):
    forward_world = T_WORLD_CAMERA[cam][:3, 2]
    assert forward_world[0] < -0.95  # looking down the throw, toward -x
    P = projection(layout.CAMERA_K[cam], T_WORLD_CAMERA[cam])
    for p in ([0.0, 0.0, 1.0], [-3.0, -0.1, 0.8]):
        h = P @ np.r_[p, 1.0]
        u, v = h[:2] / h[2]
        assert h[2] > 0 and 0 <= u < 320 and 0 <= v < 240


def test_robot_base_is_thesis_robot_rt():
    thesis = np.array([[0.9064, 0.4233, 0, -4], [-0.4233, 0.9064, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    np.testing.assert_allclose(T_WORLD_BASE, thesis, atol=1e-3)


def test_nearest_rotation_rejects_bad_shape():
    with pytest.raises(ValueError, match="3x3"):
        nearest_rotation(np.eye(4))
