"""The world's declared truth against its own images, through the controller's code: the truth file
(``catchlab run --calibration truth``) projects, undistorts and times the rendered ball where the
world put it, all over each image and through a throw, and the controller's kinematics put the TCP
where the world's arm has it in the base as built (docs/calibration.md, "Is the truth the truth?")."""

import numpy as np
import pytest

from harness.calibration import true_calibration
from vision_controller.arm.kinematics import forward
from vision_controller.arm.model import IRB2000, ArmModel
from vision_controller.cameras.rig import calibrated_cameras
from vision_controller.perception.color import detect_ball
from world_server.cell.layout import CAMERA_IDS, CAMERA_RATE_HZ, CAMERA_SIZE
from world_server.cell.profile import CellConfig, Profile
from world_server.cell.throws import WINDOWS, generate_throws
from world_server.imaging.camera_model import CameraMode, CameraModelConfig
from world_server.imaging.distortion import undistort_pixels
from world_server.lab import Lab
from world_server.real_cameras import RealCameras

CELL = CellConfig.for_profile(Profile.REAL)
CELL_SEED = 2


class _Still:
    """A ball path standing at one point."""

    def __init__(self, p_world: np.ndarray) -> None:
        self.p_world = p_world

    def at(self, t_s: float) -> np.ndarray:
        return self.p_world


@pytest.fixture
def lab():
    # A lab of its own per test: real cameras move the arm's base to where the build put it.
    with Lab(CELL) as lab:
        yield lab


def _controller_view(config: CameraModelConfig, truth_T_world_base: np.ndarray):
    """The controller's cameras from the truth file, and the map from the world's frame to its own."""
    cameras = calibrated_cameras(
        true_calibration(config), T_world_base=ArmModel().T_world_base, sizes=dict.fromkeys(CAMERA_IDS, CAMERA_SIZE)
    )
    return cameras, ArmModel().T_world_base @ np.linalg.inv(truth_T_world_base)


def _residual_px(camera, T_controller_world: np.ndarray, uv_distorted: np.ndarray, p_world: np.ndarray) -> np.ndarray:
    """The controller's undistorted detection less its projection of the true ball, px."""
    p = T_controller_world[:3, :3] @ p_world + T_controller_world[:3, 3]
    h = camera.P @ np.append(p, 1.0)
    return camera.correction.undistort(uv_distorted) - h[:2] / h[2]


def test_the_truth_file_finds_a_still_ball_where_it_is_all_over_each_image(lab):
    """Lens, remap and pixel convention: a still ball whose image stands on a grid reaching the
    corners, found by the colour detector (no sensor: its noise hides a tenth of a pixel)."""
    config = CameraModelConfig(mode=CameraMode.REAL, cell_seed=CELL_SEED, distractors=False, sensor=False)
    rig = RealCameras(lab, config, seed=3)
    cameras, T_controller_world = _controller_view(config, rig.T_world_base)
    width, height = CAMERA_SIZE
    grid = np.stack(np.meshgrid(np.linspace(12, width - 13, 5), np.linspace(12, height - 13, 4)), -1).reshape(-1, 2)
    for cam in CAMERA_IDS:
        true = rig.true_cameras[cam]
        ideal = undistort_pixels(grid, true.K, rig.dist_coeffs[cam])
        rays = np.column_stack([ideal, np.ones(len(ideal))]) @ np.linalg.inv(true.K).T
        residuals = []
        for throw_id, ray in enumerate(rays):
            p_world = true.T_world_camera[:3, :3] @ (4.0 * ray) + true.T_world_camera[:3, 3]
            rig.follow(_Still(p_world), throw_id=throw_id)
            shot = rig.render(cam, 3, 0.1)
            detection = detect_ball(shot.pixels)
            assert detection is not None, (cam, ideal)
            residuals.append(_residual_px(cameras[cam], T_controller_world, detection.uv, p_world))
        residuals = np.array(residuals)
        norm = np.linalg.norm(residuals, axis=1)
        # Where the ball stands over an edge of the scene behind it, its coverage weights lean: a few tenths.
        assert norm.max() < 0.6 and np.percentile(norm, 90) < 0.12, (cam, np.column_stack([grid, residuals]))
        assert np.abs(residuals.mean(axis=0)).max() < 0.07, (cam, residuals.mean(axis=0))


def test_the_truth_file_follows_a_thrown_ball_in_place_and_time(lab):
    """Blur, sensor, lens and free-running shutters: every frame of a throw, the detection through
    the truth file against the true ball at the true exposure, and the exposure it gives a stamp."""
    config = CameraModelConfig(mode=CameraMode.REAL, cell_seed=CELL_SEED, distractors=False)
    rig = RealCameras(lab, config, seed=5)
    cameras, T_controller_world = _controller_view(config, rig.T_world_base)
    residuals, late_s = {cam: [] for cam in CAMERA_IDS}, []
    for throw_id, throw in enumerate(generate_throws(2, 7, WINDOWS[CELL.window])):
        rig.throw_started(throw_id, throw, 0.012)
        for frame in range(2, 17):
            for cam in CAMERA_IDS:
                shot = rig.render(cam, frame, frame / CAMERA_RATE_HZ)
                detection = detect_ball(shot.pixels)
                if not shot.in_view or detection is None:
                    continue
                p_world = rig._path.at(shot.t_exposure_s)
                residuals[cam].append(_residual_px(cameras[cam], T_controller_world, detection.uv, p_world))
                late_s.append(cameras[cam].correction.exposure_time_s(shot.stamp_s) - shot.t_exposure_s)
    for cam, r in residuals.items():
        r = np.array(r)
        assert len(r) >= 25, cam
        # The sensor pulls a small shaded ball's centroid up by ~0.1 px (docs); a half-pixel slip is 0.5.
        assert np.abs(r.mean(axis=0)).max() < 0.25, (cam, r.mean(axis=0))
        assert np.sqrt((r**2).mean()) < 0.4, (cam, r)
    # The stamps' jitter (1 ms) is all that is left: no bias beyond its standard error.
    late_s = np.array(late_s)
    assert abs(late_s.mean()) < 4.0 * 0.001 / np.sqrt(len(late_s)), late_s.mean()


def test_the_controller_kinematics_put_the_tcp_where_the_world_arm_has_it_in_the_built_base(lab):
    config = CameraModelConfig(mode=CameraMode.REAL, cell_seed=CELL_SEED, distractors=False)
    rig = RealCameras(lab, config, seed=3)
    T_base_world = np.linalg.inv(rig.T_world_base)
    rng = np.random.default_rng(4)
    try:
        for _ in range(30):
            q = np.asarray(CELL.home_q_rad) + rng.uniform(-0.5, 0.5, 6)
            lab.set_joints(q)
            np.testing.assert_allclose(T_base_world @ lab.T_world_tool(), forward(IRB2000, q), atol=1e-6)
    finally:
        lab.set_joints(CELL.home_q_rad)
