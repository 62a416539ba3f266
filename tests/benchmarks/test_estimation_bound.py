"""The estimation bound (benchmarks/estimation_bound.py): its Jacobians against finite differences,
its catch probability against closed forms and sampling, its observations against the world's own
episode and detector, and the bound itself against Monte-Carlo maximum-likelihood fits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import load_benchmark

from vision_controller.perception.color import detect_ball
from world_server.cell.profile import CellConfig
from world_server.cell.throws import STANDARD_WINDOW, Throw, generate_throws
from world_server.lab import Lab
from world_server.task.episode import Episode


def _load():
    return load_benchmark("estimation_bound")


eb = _load()
THROWS = generate_throws(200, seed=1)


def test_pixel_and_crossing_jacobians_match_central_differences():
    for throw in THROWS[:10]:
        theta = eb.throw_parameters(throw)
        obs = eb.observations(throw, STANDARD_WINDOW)
        _, H = eb.pixel_jacobian(theta, obs.t_s, obs.P)
        _, _, G = eb.crossing_jacobian(theta, STANDARD_WINDOW.X_P)
        for i in range(6):
            step = np.zeros(6)
            step[i] = 1e-6
            plus, minus = (
                eb.pixel_jacobian(theta + step, obs.t_s, obs.P)[0],
                eb.pixel_jacobian(theta - step, obs.t_s, obs.P)[0],
            )
            np.testing.assert_allclose(H[:, :, i], (plus - minus) / 2e-6, rtol=1e-6, atol=1e-4)
            cp, cm = (eb.crossing_jacobian(theta + s, STANDARD_WINDOW.X_P) for s in (step, -step))
            numeric = np.array([(cp[0] - cm[0]), *(cp[1][1:] - cm[1][1:])]) / 2e-6
            np.testing.assert_allclose(G[:, i], numeric, rtol=1e-6, atol=1e-9)


def test_catch_probability_matches_the_closed_forms_and_sampling():
    r = 0.02
    for s in (0.002, 0.008, 0.02, 0.05):
        isotropic = np.diag([s * s, s * s])
        assert eb.catch_probability(isotropic, r) == pytest.approx(1.0 - math.exp(-(r * r) / (2 * s * s)), abs=1e-10)
    # One axis without error: the other axis' two-sided Gaussian probability.
    assert eb.catch_probability(np.diag([0.0, 0.01**2]), r) == pytest.approx(math.erf(2.0 / math.sqrt(2.0)), abs=1e-10)
    assert eb.catch_probability(np.zeros((2, 2)), r) == 1.0
    rng = np.random.default_rng(3)
    for _ in range(5):
        a = rng.normal(0.0, 0.012, (2, 2))
        covariance = a @ a.T
        samples = rng.multivariate_normal(np.zeros(2), covariance, 400_000)
        sampled = np.mean(np.linalg.norm(samples, axis=1) <= r)
        assert eb.catch_probability(covariance, r) == pytest.approx(sampled, abs=4e-3)  # ~5 sampling sigmas
    batch = np.stack([np.diag([1e-4, 4e-5]), np.diag([4e-5, 1e-4])])
    np.testing.assert_allclose(eb.catch_probability(batch, r), eb.catch_probability(batch[0], r), atol=1e-12)


def test_the_bound_is_zero_without_noise_and_scales_with_sigma():
    bound = eb.throw_bound(THROWS[0], STANDARD_WINDOW)
    np.testing.assert_array_equal(bound.covariance(0.0), np.zeros((2, 2)))
    np.testing.assert_array_equal(bound.covariance(0.0, "window"), np.zeros((2, 2)))
    assert eb.catch_probability(bound.covariance(0.0)) == 1.0
    np.testing.assert_allclose(bound.covariance(2.0), 4.0 * bound.covariance(1.0), rtol=1e-12)
    # A prior only adds information.
    for prior in ("release", "window"):
        assert np.trace(bound.covariance(2.0, prior)) < np.trace(bound.covariance(2.0))


def test_the_observations_are_the_worlds_frames_up_to_the_crossing():
    """The thesis profile's episode publishes one frame a tick until the ball crosses the plane;
    the bound counts the same frames, and a camera's centroid exactly where the detector finds the
    whole ball in the world's own render."""
    cell = CellConfig()
    with Lab(cell) as lab:
        for throw_id, throw in enumerate(THROWS[:3]):
            episode = Episode(lab, cell, throw_id, throw)
            obs = eb.observations(throw, STANDARD_WINDOW)
            bound = eb.throw_bound(throw, STANDARD_WINDOW)
            seen, frames, result = set(), 0, None
            while result is None:
                for cam in ("cam2", "cam3"):
                    if detect_ball(lab.render(cam)) is not None:
                        seen.add((frames, cam))
                frames += 1
                for _ in range(cell.steps_per_frame):
                    if (result := episode.step()) is not None:
                        break
            assert result.reason == "crossed"
            assert result.crossing.t_s == pytest.approx(bound.t_P_s, abs=1e-9)
            # The judge interpolates the step linearly: the parabola's chord is off by <= g dt^2 / 8.
            np.testing.assert_allclose(result.crossing.ball_world, bound.crossing_world, atol=3e-5)
            assert frames == bound.last_frame + 1  # the last frame published is the last that counts
            counted = {
                (int(k), cam)
                for k, P in zip(obs.frame, obs.P)
                for cam in ("cam2", "cam3")
                if np.array_equal(P, eb._PROJECTIONS[cam])
            }
            assert counted == seen


def test_monte_carlo_maximum_likelihood_fits_reach_the_bound():
    """Gauss-Newton on the pixels (the efficient estimator here) over seeded noisy draws: the
    crossing's sample covariance matches the bound, within Monte-Carlo error, and so does the
    share of draws within the catch radius."""
    rng = np.random.default_rng(11)
    sigma_px, draws = 2.0, 600
    for throw in (THROWS[0], THROWS[7]):
        obs = eb.observations(throw, STANDARD_WINDOW)
        truth = eb.throw_parameters(throw)
        bound = eb.throw_bound(throw, STANDARD_WINDOW)
        uv_true, _ = eb.pixel_jacobian(truth, obs.t_s, obs.P)
        crossings = np.empty((draws, 2))
        for d in range(draws):
            uv_seen = uv_true + rng.normal(0.0, sigma_px, uv_true.shape)
            theta = truth + np.concatenate([rng.normal(0, 0.02, 3), rng.normal(0, 0.1, 3)])  # start off the truth
            for _ in range(6):
                uv, H = eb.pixel_jacobian(theta, obs.t_s, obs.P)
                theta = theta + np.linalg.lstsq(H.reshape(-1, 6), (uv_seen - uv).reshape(-1), rcond=None)[0]
            crossings[d] = eb.crossing_jacobian(theta, STANDARD_WINDOW.X_P)[1][1:]
        covariance = bound.covariance(sigma_px)
        sample = np.cov(crossings.T)
        # The trace of a 600-draw sample covariance scatters by ~6 %.
        assert np.trace(sample) == pytest.approx(np.trace(covariance), rel=0.15)
        np.testing.assert_allclose(np.diag(sample), np.diag(covariance), rtol=0.2)
        bias = crossings.mean(axis=0) - bound.crossing_world[1:]
        assert np.all(np.abs(bias) < 4.0 * np.sqrt(np.diag(covariance) / draws))
        caught = np.mean(np.linalg.norm(crossings - bound.crossing_world[1:], axis=1) <= 0.02)
        assert caught == pytest.approx(eb.catch_probability(covariance), abs=0.05)


def test_the_window_bound_covers_the_runs_throws():
    bounds = eb.window_bounds(throws=20, seed=1)
    assert [b.crossing_world[1] for b in bounds] == pytest.approx(
        [eb.crossing_jacobian(eb.throw_parameters(t), STANDARD_WINDOW.X_P)[1][1] for t in THROWS[:20]]
    )
    assert all(30 <= b.observations <= 40 for b in bounds)


def test_later_commands_count_fewer_frames():
    plain = eb.observations(THROWS[0], STANDARD_WINDOW)
    late = eb.observations(THROWS[0], STANDARD_WINDOW, eb.BoundSettings(latency_s=0.060))
    cut = eb.observations(THROWS[0], STANDARD_WINDOW, eb.BoundSettings(cutoff_s=0.1))
    assert plain.frame.max() - late.frame.max() == 2  # 60 ms at 240 Hz: 15 steps, 2 frames of 8
    assert cut.t_s.max() <= eb.throw_bound(THROWS[0], STANDARD_WINDOW).t_P_s - 0.1


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: eb.BoundSettings(physics_hz=100), "whole multiple"),
        (lambda: eb.BoundSettings(latency_s=-0.01), "latency_s must be"),
        (lambda: eb.BoundSettings(cutoff_s=math.nan), "cutoff_s must be"),
        (lambda: eb.catch_probability(np.eye(3)), r"shape \(\.\.\., 2, 2\)"),
        (lambda: eb.catch_probability(np.eye(2), radius_m=0.0), "radius_m must be > 0"),
        (lambda: eb.prior_information(np.ones(6), STANDARD_WINDOW, "flat"), "prior must be one of"),
        (lambda: eb.crossing_covariance(np.eye(6), np.ones((2, 6)), -1.0), "sigma_px must be"),
        (lambda: eb.pixel_jacobian(np.ones(5), np.zeros(1), np.zeros((1, 3, 4))), "expected theta"),
        (lambda: eb.fisher_information(np.ones(6), None, 0.0), "sigma_px must be > 0"),
        (lambda: eb.observations(Throw(0.0, 0.0, 1.0, 5.0, 0.3, -0.5 * math.pi), STANDARD_WINDOW), "does not cross"),
        (lambda: eb.observations(Throw(0.0, 0.0, 1.0, 5.0, 0.3, math.pi), STANDARD_WINDOW), "within 3 s"),
    ],
)
def test_bad_arguments_are_rejected(call, message):
    with pytest.raises(ValueError, match=message):
        call()
