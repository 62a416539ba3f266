"""Exposure blur: a ball moving at a known speed smears by the predicted length; the sub-frames'
instants and count; the rejections."""

import numpy as np
import pytest

from world_server.imaging.exposure import (
    average_subframes,
    smear_length_px,
    subframe_count,
    subframe_instants,
    sweep_region,
)

RADIUS_PX = 4.0


def _ball_at(uv: np.ndarray, size=(96, 48), supersampling: int = 8) -> np.ndarray:
    """A disc of radius RADIUS_PX at ``uv``, each pixel its covered fraction x 200 (8x8 samples)."""
    w, h = size
    offsets = (np.arange(supersampling) + 0.5) / supersampling - 0.5
    u = (np.arange(w)[:, None] + offsets).reshape(-1)
    v = (np.arange(h)[:, None] + offsets).reshape(-1)
    inside = (u[None, :] - uv[0]) ** 2 + (v[:, None] - uv[1]) ** 2 <= RADIUS_PX**2
    return 200.0 * inside.reshape(h, supersampling, w, supersampling).mean(axis=(1, 3))


def _moments(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Intensity-weighted centroid (u, v) and 2x2 covariance."""
    v, u = np.indices(image.shape)
    uv, weight = np.column_stack([u.ravel(), v.ravel()]).astype(float), image.ravel() / image.sum()
    mean = weight @ uv
    return mean, (uv - mean).T @ ((uv - mean) * weight[:, None])


@pytest.mark.parametrize("speed_px_s, exposure_s", [(725.0, 0.002), (725.0, 0.010), (2000.0, 0.004), (90.0, 0.002)])
def test_a_ball_at_known_speed_smears_by_the_predicted_length(speed_px_s, exposure_s):
    direction = np.array([0.8, 0.6])
    uv0, velocity = np.array([40.3, 22.6]), speed_px_s * direction

    def ball(t_s):
        return _ball_at(uv0 + velocity * t_s)

    t_mid = 0.0123
    predicted = smear_length_px(uv0 + velocity * (t_mid - exposure_s / 2), uv0 + velocity * (t_mid + exposure_s / 2))
    assert predicted == pytest.approx(speed_px_s * exposure_s)
    n = subframe_count(predicted, max_step_px=0.1, max_count=256)
    instants = subframe_instants(t_mid, exposure_s, n)
    blurred = average_subframes(ball, instants)
    still_mean = _moments(ball(t_mid))[0]
    still_var = np.mean([_moments(ball(t_s))[1] for t_s in instants], axis=0)
    mean, var = _moments(blurred)
    # The streak is centred on the exposure's middle; along its direction its variance exceeds the
    # ball's own by the spread of n equally spaced positions over the smear, L^2 (n^2 - 1) / (12 n^2).
    assert mean == pytest.approx(still_mean, abs=0.01)
    along = direction @ (var - still_var) @ direction
    measured = np.sqrt(max(along, 0.0) * 12 * n**2 / (n**2 - 1)) if n > 1 else 0.0
    assert measured == pytest.approx(predicted, abs=0.05)
    # The streak's extent along its direction is the smear plus the ball's diameter.
    v, u = np.indices(blurred.shape)
    s = ((u - mean[0]) * direction[0] + (v - mean[1]) * direction[1])[blurred > 1e-3]
    assert s.max() - s.min() == pytest.approx(predicted * (n - 1) / n + 2 * RADIUS_PX, abs=1.5)


def test_subframes_sample_the_middles_of_equal_slices():
    assert subframe_instants(1.0, 0.004, 4) == pytest.approx([0.9985, 0.9995, 1.0005, 1.0015])
    assert subframe_instants(1.0, 0.004, 1) == pytest.approx([1.0])
    assert subframe_count(1.45) == 2
    assert subframe_count(7.3) == 8
    assert subframe_count(30.0) == 8
    assert subframe_count(0.0) == 1


def test_the_sweep_region_holds_every_box():
    assert sweep_region((10, 20, 30, 40), None, (25, 5, 35, 38)) == (10, 5, 35, 40)
    assert sweep_region((1, 2, 3, 4)) == (1, 2, 3, 4)
    assert sweep_region(None, None) is None
    assert sweep_region() is None


def test_a_still_scene_is_unchanged_by_the_average():
    image = np.random.default_rng(1).integers(0, 256, (24, 32, 3)).astype(np.uint8)
    out = average_subframes(lambda t_s: image, subframe_instants(0.0, 0.01, 5))
    assert out.dtype == np.float32 and np.allclose(out, image, atol=1e-4)


def test_bad_subframes_are_rejected():
    with pytest.raises(ValueError, match="need count >= 1"):
        subframe_instants(0.0, 0.002, 0)
    with pytest.raises(ValueError, match="need max_step_px > 0"):
        subframe_count(3.0, max_step_px=0.0)
    with pytest.raises(ValueError, match="at least one sub-frame"):
        average_subframes(lambda t_s: np.zeros((2, 2)), [])
    with pytest.raises(ValueError, match="has shape"):
        average_subframes(lambda t_s: np.zeros((2, 2 + int(t_s > 0))), [0.0, 1.0])
