"""The EMVA 1288 sensor model: per-pixel mean and variance over many frames against the standard's
formulas (the photon transfer curve), saturation, the Bayer round trip, the seeded streams."""

import numpy as np
import pytest

from world_server.imaging.sensor import (
    SensorConfig,
    ShotNoise,
    demosaic,
    expose,
    mosaic,
    sensor_image,
    sensor_rng,
    standard_normal,
)

EXPOSURE_S = 0.002


@pytest.mark.parametrize("shot_noise", list(ShotNoise))
def test_photon_transfer_curve_matches_the_emva_formulas(shot_noise):
    config = SensorConfig(shot_noise=shot_noise)
    # Each column a level, from ~1 DN of noise (where the 1/12 DN^2 of quantisation noise holds) to
    # near saturation.
    levels = np.linspace(40.0, 200.0, 9)
    irradiance = np.tile(levels, (64, 1))
    frames = np.stack(
        [expose(irradiance, config, EXPOSURE_S, 1.1, sensor_rng(3, 0, 0, frame)) for frame in range(300)]
    ).astype(float)
    mean_px, var_px = frames.mean(axis=0), frames.var(axis=0, ddof=1)
    mu_e = config.quantum_efficiency * config.photons_per_s_white * EXPOSURE_S * 1.1 * levels / 255
    K = config.gain_dn_per_e
    mu_y = config.black_level_dn + K * mu_e
    var_y = K**2 * (config.dark_noise_e**2 + mu_e) + 1 / 12
    assert mean_px.mean(axis=0) == pytest.approx(mu_y, abs=0.05)
    assert var_px.mean(axis=0) == pytest.approx(var_y, rel=0.03)
    # The curve's slope is the system gain K (EMVA 1288's photon transfer method).
    slope = np.polyfit(mean_px.mean(axis=0), var_px.mean(axis=0), 1)[0]
    assert slope == pytest.approx(K, rel=0.05)


def test_a_bright_surface_saturates_at_the_full_well():
    config = SensorConfig()
    image = expose(np.full((8, 8), 255.0), config, EXPOSURE_S, 1.5, sensor_rng(0, 0, 0, 0))
    assert (image == 255).all()
    dark = expose(np.zeros((64, 64)), config, EXPOSURE_S, 1.0, sensor_rng(0, 0, 0, 1))
    assert dark.astype(float).mean() == pytest.approx(config.black_level_dn, abs=0.05)


def test_exposure_and_lighting_scale_the_signal():
    config = SensorConfig()
    base = config.mean_electrons(np.array([100.0]), EXPOSURE_S, 1.0)
    assert config.mean_electrons(np.array([100.0]), 2 * EXPOSURE_S, 1.0) == pytest.approx(2 * base)
    assert config.mean_electrons(np.array([100.0]), EXPOSURE_S, 0.7) == pytest.approx(0.7 * base)
    # The assumption behind the default photon flux: white at 2 ms fills 70 % of the well.
    assert config.mean_electrons(np.array([255.0]), 0.002, 1.0) == pytest.approx(0.7 * config.full_well_e)


def test_frames_repeat_per_seed_and_differ_per_camera_and_frame():
    config, render = SensorConfig(), np.full((240, 320, 3), 120, dtype=np.uint8)

    def frame(*key):
        return sensor_image(render, config, EXPOSURE_S, 1.0, sensor_rng(*key))

    assert np.array_equal(frame(1, 2, 0, 5), frame(1, 2, 0, 5))
    for other in [(1, 2, 1, 5), (1, 2, 0, 6), (1, 3, 0, 5), (2, 2, 0, 5)]:
        assert not np.array_equal(frame(1, 2, 0, 5), frame(*other))


def test_standard_normal_draws_have_unit_moments():
    z = standard_normal((400, 500), np.random.default_rng(4)).astype(float)
    assert z.dtype == float
    assert z.mean() == pytest.approx(0.0, abs=0.005)
    assert z.var() == pytest.approx(1.0, abs=0.005)
    assert np.mean(np.abs(z) > 2) == pytest.approx(0.0455, abs=0.002)


def test_a_uniform_colour_survives_the_bayer_round_trip():
    for rgb in [(200, 0, 0), (0, 200, 0), (0, 0, 200), (30, 90, 160)]:
        image = np.empty((8, 10, 3), dtype=np.uint8)
        image[:] = rgb
        assert (demosaic(mosaic(image))[2:-2, 2:-2] == rgb).all()


def test_sensor_image_keeps_the_shape_and_colour_of_the_render():
    render = np.zeros((240, 320, 3), dtype=np.uint8)
    render[..., 1] = 200
    image = sensor_image(render, SensorConfig(), EXPOSURE_S, 1.0, sensor_rng(0, 0, 0, 0))
    assert image.shape == render.shape and image.dtype == np.uint8
    # White (255) fills 70 % of the well at 2 ms, so green 200 reads 2 DN + 0.7 x 200 DN.
    assert image[..., 1].mean() == pytest.approx(142.0, abs=0.3)
    assert image[..., [0, 2]].mean(axis=(0, 1)) == pytest.approx([2.0, 2.0], abs=0.15)


@pytest.mark.parametrize(
    "bad, match",
    [
        (dict(quantum_efficiency=0.0), "quantum efficiency"),
        (dict(dark_noise_e=-1.0), "dark_noise_e"),
        (dict(full_well_e=0.0), "full_well_e"),
        (dict(gain_dn_per_e=-0.1), "gain_dn_per_e"),
    ],
)
def test_bad_sensor_settings_are_rejected(bad, match):
    with pytest.raises(ValueError, match=match):
        SensorConfig(**bad)


def test_bad_images_and_exposures_are_rejected():
    rng, config = np.random.default_rng(0), SensorConfig()
    with pytest.raises(ValueError, match=r"raw \(H, W\) irradiance"):
        expose(np.zeros((4, 4, 3)), config, EXPOSURE_S, 1.0, rng)
    with pytest.raises(ValueError, match="exposure and lighting must be > 0"):
        expose(np.zeros((4, 4)), config, 0.0, 1.0, rng)
    with pytest.raises(ValueError, match="H and W even"):
        mosaic(np.zeros((5, 4, 3)))
