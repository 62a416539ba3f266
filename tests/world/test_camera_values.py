"""``PinholeCamera`` is a value: read-only copies of its matrices, equality and hash by content."""

import numpy as np
import pytest

from protocol.conventions import projection
from world_server.cell.layout import CAMERA_K, T_WORLD_CAMERA
from world_server.imaging.cameras import PinholeCamera


def _camera(**changes):
    fields = dict(camera_id="cam2", K=CAMERA_K["cam2"], T_world_camera=T_WORLD_CAMERA["cam2"], width=320, height=240)
    return PinholeCamera(**(fields | changes))


def test_cameras_compare_and_hash_by_value():
    a, b = _camera(), _camera(K=CAMERA_K["cam2"].copy(), T_world_camera=T_WORLD_CAMERA["cam2"].tolist())
    assert a == b and hash(a) == hash(b) and len({a, b}) == 1
    assert a != _camera(K=CAMERA_K["cam3"]) and a != _camera(width=321) and a != _camera(far_m=10.0)


def test_the_matrices_are_read_only_copies():
    K = CAMERA_K["cam2"].copy()
    camera = _camera(K=K)
    K[0, 0] = 1.0
    assert camera.K[0, 0] == CAMERA_K["cam2"][0, 0]
    with pytest.raises(ValueError, match="read-only"):
        camera.K[0, 0] = 2.0
    np.testing.assert_array_equal(camera.P, projection(CAMERA_K["cam2"], T_WORLD_CAMERA["cam2"]))


def test_a_matrix_of_the_wrong_shape_is_refused():
    with pytest.raises(ValueError, match=r"K must have shape \(3, 3\), got \(2, 3\)"):
        _camera(K=np.zeros((2, 3)))
