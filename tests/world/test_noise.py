"""World-side measurement noise (thesis 7.6): seeded, exact where it can be, invisible to physics."""

import numpy as np
import pytest

from harness import RunSettings, run_loopback
from vision_controller.perception.color import detect_ball
from world_server.cell.profile import Profile
from world_server.cell.throws import generate_throws
from world_server.imaging.noise import FrameNoise, NoiseConfig, add_pixel_noise
from world_server.lab import Lab


@pytest.fixture(scope="module")
def lab():
    with Lab() as lab:
        yield lab


def test_noise_draws_repeat_per_throw_and_differ_between_throws():
    config = NoiseConfig(centroid_sigma_px=1.0, drop_probability=0.3, seed=5)

    def draws(throw_id):
        noise = FrameNoise(config, throw_id)
        return [(dropped, shift.tolist()) for dropped, shift in (noise.draw() for _ in range(30))]

    assert draws(3) == draws(3)
    assert draws(3) != draws(4)


def test_drop_rate_and_shift_spread_match_the_settings():
    noise = FrameNoise(NoiseConfig(centroid_sigma_px=2.0, drop_probability=0.25, seed=1), 0)
    draws = [noise.draw() for _ in range(20000)]
    assert np.mean([d for d, _ in draws]) == pytest.approx(0.25, abs=0.01)
    shifts = np.array([s for _, s in draws])
    assert shifts.std(axis=0) == pytest.approx([2.0, 2.0], rel=0.03)


@pytest.mark.parametrize("bad", [dict(centroid_sigma_px=-1), dict(pixel_sigma=-0.5), dict(drop_probability=1.0)])
def test_bad_noise_settings_are_rejected(bad):
    with pytest.raises(ValueError, match="noise standard deviations|drop probability"):
        NoiseConfig(**bad)


def test_pixel_noise_has_the_requested_spread_and_stays_uint8():
    rng = np.random.default_rng(0)
    image = np.full((240, 320, 3), 128, np.uint8)
    noisy = add_pixel_noise(image, 5.0, rng)
    assert noisy.dtype == np.uint8
    assert (noisy.astype(float) - 128).std() == pytest.approx(5.0, rel=0.02)
    saturated = add_pixel_noise(np.full((10, 10, 3), 255, np.uint8), 20.0, rng)
    assert saturated.max() == 255


def test_shifted_point_moves_the_image_exactly_at_the_same_depth(lab):
    rng = np.random.default_rng(2)
    for camera in lab.cameras.values():
        for _ in range(50):
            p = np.array([rng.uniform(-3, -1), rng.uniform(-0.3, 0.2), rng.uniform(0.6, 1.2)])
            shift = rng.normal(0, 3, 2)
            q = camera.shifted_point(p, shift)
            np.testing.assert_allclose(camera.project(q), camera.project(p) + shift, atol=1e-9)
            assert camera.depth(q) == pytest.approx(camera.depth(p), abs=1e-12)


def test_a_shifted_render_moves_the_detection_and_leaves_the_physics_alone(lab):
    throw = generate_throws(1, seed=3)[0]
    lab.release(throw)
    for _ in range(40):
        lab.step()
    before = (lab.ball_world(), lab.T_world_tool())
    plain = detect_ball(lab.render("cam2"))
    shifted = detect_ball(lab.render("cam2", np.array([1.5, -2.0])))
    np.testing.assert_allclose(shifted.uv - plain.uv, [1.5, -2.0], atol=0.1)
    np.testing.assert_array_equal(lab.ball_world(), before[0])
    lab.step()
    after_shifted = lab.ball_world()
    lab.release(throw)
    for _ in range(41):
        lab.step()
    np.testing.assert_array_equal(lab.ball_world(), after_shifted)  # same trajectory, bit for bit


@pytest.mark.slow
def test_lockstep_run_with_lost_frames_completes_without_timeouts(tmp_path):
    data = run_loopback(
        RunSettings(
            throws=4,
            seed=2,
            profile=Profile.THESIS,
            log_dir=tmp_path,
            drop_frames=0.2,
            world_args=("--command-timeout", "10"),
        )
    )
    assert len(data.finished) == 4
    assert data.rejected.get("command_timeouts", 0) == 0
    for record in data.finished:
        lost = [t for t in record.traces if t.uv_cam2 is None or t.uv_cam3 is None]
        assert lost, "20% frame loss must show as lost samples"
        assert all(t.p_world is None for t in lost)
    assert sum(r.caught for r in data.finished) >= 3


@pytest.mark.slow
def test_a_seeded_lockstep_run_with_lost_frames_is_reproducible(tmp_path):
    runs = [
        run_loopback(
            RunSettings(
                throws=3,
                seed=6,
                profile=Profile.THESIS,
                log_dir=tmp_path / str(i),
                drop_frames=0.25,
                centroid_noise_px=0.5,
            )
        )
        for i in range(2)
    ]
    for a, b in zip(*(r.finished for r in runs)):
        assert a.end == b.end
