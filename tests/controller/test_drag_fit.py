"""identify_with_drag: the throw in air fitted to image observations, against solve_ivp throws."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from protocol.conventions import project, projection
from vision_controller.estimation.drag_fit import DragEstimate, DragFitConfig, DragPrior, identify_with_drag
from vision_controller.estimation.regression import GRAVITY_M_S2
from world_server.cell.layout import CAMERA_K, T_WORLD_CAMERA
from world_server.cell.throws import generate_throws, velocity

P = {cam: projection(CAMERA_K[cam], T_WORLD_CAMERA[cam]) for cam in ("cam2", "cam3")}
K_NOMINAL = 0.014  # the lab ball in air (docs/lab.md)


def _flight(throw, k):
    """The true flight: a tight solve_ivp of a = g - k |v| v from the release."""

    def f(_, y):
        v = y[3:]
        return np.r_[v, -k * np.linalg.norm(v) * v - [0.0, 0.0, GRAVITY_M_S2]]

    return solve_ivp(f, (0.0, 1.2), np.r_[throw.p0, velocity(throw)], rtol=1e-12, atol=1e-12, dense_output=True).sol


def _observe(flight, frames, rng=None, sigma_px=0.0):
    """(t, P, uv) of both cameras at 30 Hz."""
    t_s, Ps, uvs = [], [], []
    for k in range(frames):
        p = flight(k / 30.0)[:3]
        for Pc in P.values():
            t_s.append(k / 30.0)
            Ps.append(Pc)
            uvs.append(project(Pc, p) + (rng.normal(0.0, sigma_px, 2) if sigma_px else 0.0))
    return np.array(t_s), np.array(Ps), np.array(uvs)


def _frame_by_frame(t, Ps, uvs, config=DragFitConfig()):
    """Warm-started fits as the pipeline makes them, one frame pair at a time."""
    estimate = None
    for frame_t in np.unique(t)[1:]:
        seen = t <= frame_t + 1e-12
        estimate = identify_with_drag(t[seen], Ps[seen], uvs[seen], previous=estimate, config=config)
    return estimate


def test_noise_free_observations_give_back_k_within_ten_percent():
    rng = np.random.default_rng(1)
    for throw in generate_throws(20, seed=11):
        k = K_NOMINAL * rng.uniform(0.85, 1.15)
        flight = _flight(throw, k)
        estimate = _frame_by_frame(*_observe(flight, 16))
        assert abs(estimate.k_per_m / k - 1.0) < 0.10, (estimate.k_per_m, k)
        np.testing.assert_allclose(estimate.state[:3], throw.p0, atol=2e-4)
        np.testing.assert_allclose(estimate.state[3:6], velocity(throw), atol=5e-3)
        # The prediction 0.1 s past the last observation.
        p, _, _, _ = estimate.flight(0.7).at([0.6])
        np.testing.assert_allclose(p[0], flight(0.6)[:3], atol=2e-3)


def test_in_vacuum_the_data_pull_k_from_the_prior_to_zero():
    throw = generate_throws(1, seed=12)[0]
    estimate = _frame_by_frame(*_observe(_flight(throw, 0.0), 16))
    assert estimate.k_per_m < 0.1 * K_NOMINAL


def test_a_single_outlier_detection_is_rejected():
    rng = np.random.default_rng(2)
    for throw in generate_throws(10, seed=13):
        flight = _flight(throw, K_NOMINAL)
        t, Ps, uvs = _observe(flight, 16, rng, sigma_px=0.2)
        i = int(rng.integers(8, len(t)))
        bad = uvs.copy()
        bad[i] += rng.choice([-1.0, 1.0], 2) * rng.uniform(8.0, 30.0, 2)  # a wrong blob
        estimate = _frame_by_frame(t, Ps, bad)
        assert not estimate.inliers[i]
        assert np.count_nonzero(~estimate.inliers) == 1
        # As if that detection had never been made; a plain least-squares fit is thrown.
        others = np.arange(len(t)) != i
        without = _frame_by_frame(t[others], Ps[others], uvs[others])
        plain = identify_with_drag(t, Ps, bad, config=DragFitConfig(huber_sigmas=1e9, gate_sigmas=1e9))
        p_bad, p_without, p_plain = (e.flight(0.7).at([0.6])[0][0] for e in (estimate, without, plain))
        assert np.linalg.norm(p_bad - p_without) < 5e-4
        assert np.linalg.norm(p_plain - p_without) > 2e-3


def test_the_covariance_is_calibrated_at_one_pixel():
    """Over many throws the predicted position's error is distributed as its covariance says."""
    rng = np.random.default_rng(3)
    chi2 = []
    for throw in generate_throws(40, seed=14):
        flight = _flight(throw, K_NOMINAL * rng.uniform(0.85, 1.15))
        estimate = _frame_by_frame(*_observe(flight, 14, rng, sigma_px=1.0))
        p, _, dp, _ = estimate.flight(0.6).at([0.55])
        error = p[0] - flight(0.55)[:3]
        chi2.append(error @ np.linalg.solve(estimate.position_covariance(dp)[0], error))
    # chi-square with 3 degrees of freedom has mean 3; the k prior and the robust scale make it
    # only approximately so.
    assert 1.5 < np.mean(chi2) < 6.0, np.mean(chi2)


def test_warm_start_reaches_the_cold_fit():
    throw = generate_throws(1, seed=15)[0]
    t, Ps, uvs = _observe(_flight(throw, K_NOMINAL), 15, np.random.default_rng(4), sigma_px=0.5)
    warm = _frame_by_frame(t, Ps, uvs)
    cold = identify_with_drag(t, Ps, uvs, config=DragFitConfig(first_iterations=20))
    tolerance = np.array([1e-4] * 3 + [1e-3] * 3 + [2e-4])
    assert np.all(np.abs(warm.state - cold.state) <= tolerance), warm.state - cold.state


def test_one_camera_frames_count():
    throw = generate_throws(1, seed=16)[0]
    t, Ps, uvs = _observe(_flight(throw, K_NOMINAL), 16)
    keep = np.arange(len(t)) % 4 != 1  # every other frame seen by cam2 only
    both = _frame_by_frame(t, Ps, uvs)
    some = _frame_by_frame(t[keep], Ps[keep], uvs[keep])
    assert some.observations == np.count_nonzero(keep)
    np.testing.assert_allclose(some.state[:6], both.state[:6], atol=2e-3)


def test_too_few_observations_is_an_explicit_none():
    throw = generate_throws(1, seed=17)[0]
    t, Ps, uvs = _observe(_flight(throw, K_NOMINAL), 2)
    assert identify_with_drag(t[:3], Ps[:3], uvs[:3]) is None
    assert identify_with_drag(t, Ps, uvs) is not None  # two frame pairs suffice


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((np.zeros((6, 1)), np.zeros((6, 3, 4)), np.zeros((6, 2))), r"t_s: expected shape \(N,\)"),
        ((np.zeros(6), np.zeros((6, 3, 3)), np.zeros((6, 2))), r"P: expected shape \(6, 3, 4\)"),
        ((np.zeros(6), np.zeros((6, 3, 4)), np.zeros((5, 2))), r"uv: expected shape \(6, 2\)"),
        ((np.full(6, np.nan), np.zeros((6, 3, 4)), np.zeros((6, 2))), "expected finite values"),
    ],
)
def test_bad_shapes_are_programmer_errors(args, match):
    with pytest.raises(ValueError, match=match):
        identify_with_drag(*args)


def test_a_previous_estimate_of_a_later_start_is_rejected():
    throw = generate_throws(1, seed=18)[0]
    t, Ps, uvs = _observe(_flight(throw, K_NOMINAL), 6)
    later = identify_with_drag(t[4:], Ps[4:], uvs[4:])
    with pytest.raises(ValueError, match="is after the first observation"):
        identify_with_drag(t, Ps, uvs, previous=later)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"k_sigma_per_m": 0.0}, "k_sigma_per_m must be > 0"),
        ({"k_prior_per_m": -0.01}, "k_prior_per_m must be >= 0"),
        ({"min_observations": 3}, "min_observations must be >= 4"),
        ({"warm_iterations": 0}, "iteration counts must be >= 1"),
    ],
)
def test_bad_settings_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DragFitConfig(**kwargs)


@pytest.mark.parametrize("k_cell", [0.0, 0.02])
def test_the_prior_learns_the_cells_k_over_throws(k_cell):
    rng = np.random.default_rng(5)
    prior = DragPrior(DragFitConfig(k_prior_per_m=K_NOMINAL))
    for throw in generate_throws(12, seed=19):
        config = prior.config()
        flight = _flight(throw, k_cell * rng.uniform(0.9, 1.1))
        assert prior.add(_frame_by_frame(*_observe(flight, 15, rng, sigma_px=0.3), config), config)
    assert prior.throws == 12
    assert abs(prior.k_per_m - k_cell) < 0.003, prior.k_per_m
    assert prior.sigma_per_m < 0.5 * DragFitConfig().k_sigma_per_m


def test_a_fit_the_data_cannot_move_teaches_nothing():
    prior = DragPrior()
    held = DragEstimate(
        0.0,
        np.r_[np.zeros(6), K_NOMINAL],
        np.diag([1.0] * 6 + [DragFitConfig().k_sigma_per_m ** 2]),
        1.0,
        np.ones(4, bool),
        1.0,
    )
    assert not prior.add(held, DragFitConfig())
    assert prior.throws == 0 and prior.k_per_m == K_NOMINAL
    with pytest.raises(ValueError, match="spread_per_m must be > 0"):
        DragPrior(spread_per_m=0.0)


def test_early_observations_are_not_gated_against_an_early_estimate():
    """With few observations the fit passes closer to them than the truth: none may be gated."""
    rng = np.random.default_rng(8)
    gated, sigmas = 0, []
    for throw in generate_throws(20, seed=20):
        t, Ps, uvs = _observe(_flight(throw, K_NOMINAL), 4, rng, sigma_px=1.0)
        estimate = None
        for frame_t in np.unique(t)[1:]:
            seen = t <= frame_t + 1e-12
            estimate = identify_with_drag(t[seen], Ps[seen], uvs[seen], previous=estimate)
            gated += np.count_nonzero(~estimate.inliers)
        sigmas.append(estimate.sigma_px)
    assert gated == 0
    assert 0.6 < np.mean(sigmas) < 2.0  # the scale, corrected for the fit's freedom, near the true 1 px
