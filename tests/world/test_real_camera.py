"""Real cameras in the lab: the truth they publish, where the ball lands in their frames, their
shutters, the cell as built and the layered background of the cluttered room."""

from __future__ import annotations

import numpy as np
import pybullet
import pytest

from world_server.cell.as_built import build_cell
from world_server.cell.layout import CAMERA_IDS, CAMERA_K, CAMERA_RATE_HZ, T_WORLD_CAMERA
from world_server.cell.profile import CellConfig, Profile
from world_server.cell.throws import WINDOWS, generate_throws
from world_server.imaging.camera_model import CameraMode, CameraModelConfig, ShutterMode
from world_server.imaging.distortion import distort_pixels
from world_server.lab import Lab
from world_server.node.config import WorldConfig
from world_server.real_cameras import RealCameras

CELL = CellConfig.for_profile(Profile.REAL)
THROW = generate_throws(1, 5, WINDOWS[CELL.window])[0]


@pytest.fixture(scope="module")
def lab():
    with Lab(CELL) as lab:
        yield lab


def _rig(lab: Lab, **parts) -> RealCameras:
    rig = RealCameras(lab, CameraModelConfig(mode=CameraMode.REAL, **parts), seed=7)
    rig.throw_started(0, THROW, 0.012)
    return rig


def test_ideal_is_the_default():
    assert WorldConfig().cameras == CameraModelConfig()
    assert CameraModelConfig().mode is CameraMode.IDEAL


def test_bad_camera_model_values_are_refused():
    with pytest.raises(ValueError, match="cell seed must be an integer >= 0"):
        CameraModelConfig(cell_seed=-1)
    with pytest.raises(ValueError, match="exposure must be in"):
        CameraModelConfig(exposure_s=0.05)
    with pytest.raises(ValueError, match="mode must be a CameraMode"):
        CameraModelConfig(mode="real")


def test_the_true_cameras_are_the_drawn_build_not_the_drawing(lab):
    rig = _rig(lab, distractors=False)
    built = build_cell(1)
    for cam in CAMERA_IDS:
        true = rig.true_cameras[cam]
        np.testing.assert_array_equal(true.K, built.K[cam])
        np.testing.assert_array_equal(true.T_world_camera, built.T_world_camera[cam])
        assert np.linalg.norm(true.T_world_camera[:3, 3] - T_WORLD_CAMERA[cam][:3, 3]) > 1e-3
        assert not np.allclose(true.K, CAMERA_K[cam])
    np.testing.assert_array_equal(rig.T_world_base, built.T_world_base)


def test_truth_is_the_distorted_projection_of_the_ball(lab):
    rig = _rig(lab, distractors=False)
    for cam in CAMERA_IDS:
        for t_s in np.linspace(0.0, 0.5, 11):
            uv, _ = rig.truth(cam, t_s)
            true = rig.true_cameras[cam]
            expected = distort_pixels(true.project(rig._path.at(t_s)), true.K, rig.dist_coeffs[cam])
            np.testing.assert_allclose(uv, expected, atol=1e-9)


@pytest.mark.parametrize("sensor", [False, True])
def test_the_ball_is_rendered_where_its_truth_says(lab, sensor):
    """The green centroid of a frame (distortion, blur and, noisy, the sensor) lies on the true centre."""
    rig = _rig(lab, distractors=False, sensor=sensor)
    errors = []
    for frame in (4, 8, 12):
        for cam in CAMERA_IDS:
            shot = rig.render(cam, frame, frame / CAMERA_RATE_HZ)
            assert shot.in_view
            img = shot.pixels.astype(float)
            u0, v0 = (int(round(c)) - 12 for c in shot.uv)
            patch = img[max(v0, 0) : v0 + 25, max(u0, 0) : u0 + 25]
            green = np.clip(patch[..., 1] - 0.5 * (patch[..., 0] + patch[..., 2]) - (30 if sensor else 10), 0, None)
            vv, uu = np.mgrid[: patch.shape[0], : patch.shape[1]]
            centroid = np.array([(uu * green).sum(), (vv * green).sum()]) / green.sum() + [max(u0, 0), max(v0, 0)]
            errors.append(np.linalg.norm(centroid - shot.uv))
    assert max(errors) < (1.0 if sensor else 0.6), errors


def test_free_shutters_expose_at_their_own_phases_and_stamp_near_the_tick(lab):
    rig = _rig(lab, distractors=False)
    period = 1.0 / CAMERA_RATE_HZ
    offsets = []
    for frame in range(30):
        t_s = frame * period
        mids = {}
        for cam in CAMERA_IDS:
            n, mid, stamp = rig.exposure(cam, frame, t_s)
            clock = rig._clocks[cam]
            assert mid == pytest.approx(clock.exposure_mid_s(n) - rig._release_s, abs=1e-12)
            assert abs(stamp - t_s) <= 0.5 * period + 5 * clock.jitter_sigma_s
            assert stamp - mid == pytest.approx(clock.delay_s, abs=5 * clock.jitter_sigma_s)
            mids[cam] = mid
        offsets.append(mids["cam2"] - mids["cam3"])
    c2, c3 = rig._clocks["cam2"], rig._clocks["cam3"]
    drawn = c2.phase_s - c3.phase_s
    # Their exposures differ by the drawn phases, modulo a frame, plus the drift since the cameras
    # started (under 100 ppm of 2 s: 0.2 ms).
    assert all(abs(((o - drawn + period / 2) % period) - period / 2) < 5e-4 for o in offsets)
    assert np.ptp(offsets) < 5e-4


def test_synced_shutters_expose_at_the_tick(lab):
    rig = _rig(lab, distractors=False, shutters=ShutterMode.SYNCED)
    assert rig.exposure("cam2", 5, 5 / CAMERA_RATE_HZ) == (5, 5 / CAMERA_RATE_HZ, 5 / CAMERA_RATE_HZ)


def test_the_layered_background_is_the_full_render_of_the_room(lab):
    rig = _rig(lab)
    lab.set_joints(np.asarray(CELL.home_q_rad) + [0.3, -0.2, 0.3, 0.5, 0.3, 0.2])
    try:
        for cam in CAMERA_IDS:
            camera = rig._render_cameras[cam]
            layered = rig._renderer.background(camera)
            hidden = (lab.ball, rig._clutter.cable)
            colours = [pybullet.getVisualShapeData(b, physicsClientId=lab.client_id)[0][7] for b in hidden]
            for body in hidden:
                pybullet.changeVisualShape(body, -1, rgbaColor=(0, 0, 0, 0), physicsClientId=lab.client_id)
            full = camera.render(pybullet, lab.client_id)
            for body, rgba in zip(hidden, colours):
                pybullet.changeVisualShape(body, -1, rgbaColor=rgba, physicsClientId=lab.client_id)
            np.testing.assert_array_equal(layered, full)
    finally:
        lab.set_joints(CELL.home_q_rad)
