"""Rendered frames against the pinhole model K [R|t] X, in the real scene (floor, arm, ball)."""

import numpy as np
import pytest

from vision_controller.perception.color import detect_ball
from world_server.cell.layout import CAMERA_IDS
from world_server.lab import Lab


@pytest.fixture(scope="module")
def lab():
    with Lab() as lab:
        yield lab


def _positions_in_view(lab, cam, n, rng):
    """Ball positions spread over the camera's whole view (at least 8 px inside the border)."""
    camera = lab.cameras[cam]
    found = []
    while len(found) < n:
        p = np.array([rng.uniform(-3.2, -0.3), rng.uniform(-0.9, 0.9), rng.uniform(0.2, 1.8)])
        u, v = camera.project(p)
        if camera.depth(p) > 0.3 and 8 <= u < camera.width - 8 and 8 <= v < camera.height - 8:
            found.append(p)
    return found


@pytest.mark.parametrize("cam", CAMERA_IDS)
def test_ball_centroid_lies_on_its_projection(lab, cam):
    rng = np.random.default_rng({"cam2": 2, "cam3": 3}[cam])
    camera = lab.cameras[cam]
    errors = []
    for p in _positions_in_view(lab, cam, 24, rng):
        lab.place_ball(p)
        detection = detect_ball(lab.render(cam))
        assert detection is not None, f"ball at {p} not found in {cam}"
        errors.append(np.linalg.norm(detection.uv - camera.project(p)))
    errors = np.array(errors)
    assert errors.max() <= 0.5, errors
    assert np.median(errors) <= 0.3, errors


def test_render_is_deterministic(lab):
    lab.place_ball([-1.5, -0.1, 0.9])
    a, b = lab.render("cam2"), lab.render("cam2")
    assert a.shape == (240, 320, 3) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)


def test_ball_out_of_view_is_not_detected(lab):
    lab.place_ball([3.0, 0.0, 1.0])  # behind both cameras
    for cam in CAMERA_IDS:
        assert detect_ball(lab.render(cam)) is None
