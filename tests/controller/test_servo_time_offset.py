"""Each camera's time offset from the markers of a moving arm: synthetic marker tracks seen at
``stamp - offset``, predicted at ``stamp - estimate``, give the injected offset back."""

import numpy as np
import pytest

from vision_controller.servo.time_offset import TimeOffsetConfig, TimeOffsetLearner

# Four markers ~20 px apart, as at 5 m.
LAYOUT_PX = np.array([[-10.0, 0.0], [8.0, 6.0], [8.0, -6.0], [-3.0, 12.0]])
FRAME_S = 1.0 / 30.0


def _track(rng):
    """A throw's arm motion in the image: from rest to ~100 px/s and back to rest in ~0.5 s, in a
    random direction, from a random place (px as a function of time, and its velocity)."""
    start = rng.uniform([60.0, 60.0], [260.0, 180.0])
    direction = rng.normal(size=2)
    direction /= np.linalg.norm(direction)
    length_px = rng.uniform(30.0, 60.0)
    duration_s = rng.uniform(0.4, 0.6)

    def at(t):
        s = np.clip(t / duration_s, 0.0, 1.0)
        shape = 10 * s**3 - 15 * s**4 + 6 * s**5  # rest to rest
        speed = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration_s * (0.0 < t / duration_s < 1.0)
        return start + LAYOUT_PX + length_px * shape * direction, np.tile(length_px * speed * direction, (4, 1))

    return at, duration_s


def _learn(rng, offset_s, throws, *, bias_px=0.0, noise_px=0.2, config=TimeOffsetConfig()):
    learner = TimeOffsetLearner(config)
    for _ in range(throws):
        learner.new_segment()
        at, duration_s = _track(rng)
        bias = rng.normal(scale=bias_px, size=2)  # the pose and lens not yet learnt, this throw
        for stamp in np.arange(0.0, duration_s + 0.1, FRAME_S):
            used = learner.offset_s
            seen = at(stamp - offset_s)[0] + bias + rng.normal(scale=noise_px, size=(4, 2))
            seen[rng.integers(4)] = np.nan  # one marker hidden
            predicted, velocity = at(stamp - used)
            learner.add(
                uv=seen, uv_predicted=predicted, velocity_px_s=velocity, sigma_px=np.full(4, 0.2), offset_used_s=used
            )
    return learner


@pytest.mark.parametrize("offset_s", [0.021, 0.031, 0.055, -0.01])
def test_recovers_an_injected_offset(offset_s):
    for seed in range(5):
        rng = np.random.default_rng(700 + seed)
        estimate = _learn(rng, offset_s, throws=3, bias_px=2.0).estimate()
        assert estimate is not None
        assert abs(estimate.offset_s - offset_s) < max(4 * estimate.sigma_s, 1e-3), (estimate, offset_s)
        assert abs(estimate.offset_s - offset_s) < 2e-3
        assert estimate.sigma_s < 2e-3


def test_a_bias_per_throw_is_not_taken_for_time():
    """Without the bias per segment a pose error of a few px would read as a delay."""
    rng = np.random.default_rng(11)
    estimate = _learn(rng, 0.03, throws=6, bias_px=5.0).estimate()
    assert abs(estimate.offset_s - 0.03) < 2e-3


def test_sigma_shrinks_with_moving_frames():
    rng = np.random.default_rng(12)
    one, three = (_learn(np.random.default_rng(12), 0.03, throws=n).estimate() for n in (1, 3))
    assert three.sigma_s < one.sigma_s
    assert _learn(rng, 0.03, throws=1).frames >= TimeOffsetConfig().min_frames


def test_too_few_moving_frames_give_no_estimate():
    learner = TimeOffsetLearner(TimeOffsetConfig(min_frames=6))
    rng = np.random.default_rng(13)
    at, _ = _track(rng)
    for stamp in (0.15, 0.2, 0.25):  # three moving frames
        predicted, velocity = at(stamp)
        assert learner.add(
            uv=at(stamp - 0.03)[0],
            uv_predicted=predicted,
            velocity_px_s=velocity,
            sigma_px=np.full(4, 0.2),
            offset_used_s=0.0,
        )
    assert learner.estimate() is None
    assert learner.offset_s == TimeOffsetConfig().prior_s  # the prior stands
    assert learner.sigma_s == TimeOffsetConfig().prior_sigma_s


def test_a_still_arm_or_unseen_markers_teach_nothing():
    learner = TimeOffsetLearner()
    still = LAYOUT_PX + 100.0
    for _ in range(20):
        assert not learner.add(
            uv=still, uv_predicted=still, velocity_px_s=np.zeros((4, 2)), sigma_px=np.full(4, 0.2), offset_used_s=0.0
        )
        unseen = np.full((4, 2), np.nan)
        unseen[0] = still[0]
        assert not learner.add(
            uv=unseen,
            uv_predicted=still,
            velocity_px_s=np.full((4, 2), 80.0),
            sigma_px=np.full(4, 0.2),
            offset_used_s=0.0,
        )
    assert learner.frames == 0 and learner.estimate() is None


def test_a_stray_blob_is_gated_out():
    rng = np.random.default_rng(14)
    learner = TimeOffsetLearner()
    at, duration_s = _track(rng)
    for stamp in np.arange(0.0, duration_s, FRAME_S):
        used = learner.offset_s
        seen = at(stamp - 0.03)[0] + rng.normal(scale=0.2, size=(4, 2))
        seen[2] += 15.0  # one marker's window caught something else
        predicted, velocity = at(stamp - used)
        learner.add(
            uv=seen, uv_predicted=predicted, velocity_px_s=velocity, sigma_px=np.full(4, 0.2), offset_used_s=used
        )
    assert abs(learner.estimate().offset_s - 0.03) < 3e-3


def test_rejects_mismatched_shapes_and_settings():
    learner = TimeOffsetLearner()
    with pytest.raises(ValueError, match=r"expected uv, uv_predicted, velocity_px_s \(N, 2\)"):
        learner.add(
            uv=np.zeros((4, 2)),
            uv_predicted=np.zeros((3, 2)),
            velocity_px_s=np.zeros((4, 2)),
            sigma_px=np.ones(4),
            offset_used_s=0.0,
        )
    with pytest.raises(ValueError, match="prior_sigma_s must be finite and > 0"):
        TimeOffsetConfig(prior_sigma_s=0.0)
    with pytest.raises(ValueError, match="min_frames must be an integer >= 1"):
        TimeOffsetConfig(min_frames=0)
