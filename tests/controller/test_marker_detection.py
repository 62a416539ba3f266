"""The gripper markers' detector on synthetic frames: sub-pixel centres through blur, noise and
light changes; ambiguous, hidden, cut and absent markers refused."""

import numpy as np
import pytest

from vision_controller.perception.markers import MarkerConfig, MarkerStatus, detect_markers, marker_score

COLORS = np.array([[230.0, 30.0, 40.0], [40.0, 60.0, 230.0], [220.0, 40.0, 210.0]])


def _frame(rng, centres, colors, radius_px, *, gain=1.0, blur_px=0.7, noise_dn=2.0, shape=(120, 160)):
    """A grey mottled room with discs (supersampled 8x, so their centres are exact), blurred, lit by
    ``gain`` and noisy."""
    h, w = shape
    image = 110.0 + 25.0 * rng.standard_normal((h // 8 + 1, w // 8 + 1))
    image = np.kron(image, np.ones((8, 8)))[:h, :w, None].repeat(3, axis=2) * np.array([1.0, 0.97, 0.93])
    s = 8
    vv, uu = np.mgrid[0 : h * s, 0 : w * s]
    uu = (uu + 0.5) / s - 0.5
    vv = (vv + 0.5) / s - 0.5
    for (u, v), c in zip(centres, colors):
        cover = ((uu - u) ** 2 + (vv - v) ** 2 <= radius_px**2).astype(float)
        cover = cover.reshape(h, s, w, s).mean(axis=(1, 3))[..., None]
        image = image * (1 - cover) + cover * np.asarray(c)
    import cv2

    image = cv2.GaussianBlur(image, (0, 0), blur_px)
    image = gain * image + noise_dn * rng.standard_normal(image.shape)
    return np.clip(np.round(image), 0, 255).astype(np.uint8)


def test_score_is_one_for_the_colour_and_zero_for_grey():
    pixels = np.array([[[230, 30, 40], [115, 15, 20], [128, 128, 128], [40, 60, 230]]], np.uint8)
    score = marker_score(pixels, COLORS[0], dark_dn=0.0)
    assert score[0, 0] == pytest.approx(1.0, abs=2e-3)
    assert score[0, 1] == pytest.approx(1.0, abs=0.05)  # half as bright: the same chromaticity
    assert score[0, 2] == pytest.approx(0.0, abs=1e-3)
    assert score[0, 3] < 0.0


@pytest.mark.parametrize("gain", [0.7, 1.0, 1.3])
def test_centres_within_a_tenth_of_a_pixel(gain):
    rng = np.random.default_rng(24)
    errors = []
    for _ in range(20):
        centres = rng.uniform([20, 20], [140, 100], size=(3, 2))
        centres[1] = centres[0] + rng.uniform(12, 20, 2)  # markers close together, as on a gripper
        radius = rng.uniform(2.0, 4.0)
        pixels = _frame(rng, centres, COLORS, radius, gain=gain)
        predicted = centres + rng.uniform(-3, 3, size=(3, 2))
        found = detect_markers(pixels, uv_predicted=predicted, colors_rgb=COLORS, radius_px=np.full(3, radius))
        assert found.status == (MarkerStatus.FOUND,) * 3
        assert np.all(found.sigma_px > 0)
        errors.append(np.linalg.norm(found.uv - centres, axis=1))
    errors = np.concatenate(errors)
    assert np.median(errors) < 0.08
    assert errors.max() < 0.35  # a marker on an edge of the mottle: its rim mixes two greys


def test_refusals():
    rng = np.random.default_rng(7)
    red = COLORS[:1]
    # two red blobs near the prediction: ambiguous
    pixels = _frame(rng, [(60, 60), (70, 60)], [COLORS[0], COLORS[0]], 2.5)
    found = detect_markers(pixels, uv_predicted=[[65, 60]], colors_rgb=red, radius_px=[2.5])
    assert found.status == (MarkerStatus.AMBIGUOUS,)
    assert np.isnan(found.uv).all() and not found.found.any()
    # a marker mostly hidden (drawn at a third of its radius): too small
    pixels = _frame(rng, [(60, 60)], [COLORS[0]], 1.2)
    found = detect_markers(pixels, uv_predicted=[[60, 60]], colors_rgb=red, radius_px=[3.5])
    assert found.status == (MarkerStatus.SIZE,)
    # cut by the window: predicted too far off
    pixels = _frame(rng, [(60, 60)], [COLORS[0]], 3.0)
    found = detect_markers(pixels, uv_predicted=[[69, 60]], colors_rgb=red, radius_px=[3.0])
    assert found.status == (MarkerStatus.CUT,)
    # absent, and outside the image
    found = detect_markers(pixels, uv_predicted=[[20, 20], [-40, 10]], colors_rgb=COLORS[:2], radius_px=[3, 3])
    assert found.status == (MarkerStatus.NOT_FOUND, MarkerStatus.OUTSIDE)
    # another marker's colour is not this one's
    found = detect_markers(pixels, uv_predicted=[[60, 60]], colors_rgb=COLORS[1:2], radius_px=[3.0])
    assert found.status == (MarkerStatus.NOT_FOUND,)


def test_bad_input():
    pixels = np.zeros((20, 20, 3), np.uint8)
    with pytest.raises(ValueError, match="expected uv_predicted"):
        detect_markers(pixels, uv_predicted=[[1, 2]], colors_rgb=COLORS, radius_px=[2])
    with pytest.raises(ValueError, match="must be finite"):
        detect_markers(pixels, uv_predicted=[[np.nan, 2]], colors_rgb=COLORS[:1], radius_px=[2])
    with pytest.raises(ValueError, match="not grey"):
        marker_score(pixels, [100, 100, 100])
    with pytest.raises(ValueError, match="min_fill"):
        MarkerConfig(min_fill=4.0)
