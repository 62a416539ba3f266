import dataclasses

import numpy as np
import pytest

from vision_controller.estimation.regression import (
    GRAVITY_M_S2,
    MIN_SAMPLES,
    ThrowEstimate,
    identify,
)

G = 9.82


def newtonian(params, t_s, g=G):
    """Thesis eq. 1-3, written out independently of the module under test."""
    x0, y0, z0, v0, theta, phi = params
    X = -v0 * np.cos(theta) * np.sin(phi) * t_s + x0
    Y = -v0 * np.cos(theta) * np.cos(phi) * t_s + y0
    Z = v0 * np.sin(theta) * t_s - 0.5 * g * t_s**2 + z0
    return np.column_stack([X, Y, Z])


def random_throw(rng):
    """Any direction: theta over (-pi/2, pi/2), so also downward; phi over all four quadrants."""
    return (
        rng.uniform(-1.0, 1.0),
        rng.uniform(-1.0, 1.0),
        rng.uniform(0.5, 1.5),
        rng.uniform(1.0, 12.0),
        rng.uniform(-0.49 * np.pi, 0.49 * np.pi),
        rng.uniform(-np.pi, np.pi),
    )


def random_times(rng, n):
    """Capture times at 30 Hz from a random start, with random frames lost."""
    frames = np.sort(rng.choice(3 * n, size=n, replace=False))
    return rng.uniform(0.0, 0.2) + frames / 30.0


def assert_recovered(estimate, params, atol=1e-9):
    assert estimate is not None
    got = (estimate.x0, estimate.y0, estimate.z0, estimate.v0, estimate.theta, estimate.phi)
    np.testing.assert_allclose(got, params, rtol=0, atol=atol)


def test_noise_free_samples_recover_every_parameter_for_any_sample_count():
    rng = np.random.default_rng(10)
    for n in range(MIN_SAMPLES, 26):
        for _ in range(40):
            params = random_throw(rng)
            t_s = random_times(rng, n)
            estimate = identify(t_s, newtonian(params, t_s))
            assert_recovered(estimate, params)
            assert estimate.samples == n
            assert estimate.residual_rms_m < 1e-9


@pytest.mark.parametrize("theta_sign", [-1.0, 1.0])
@pytest.mark.parametrize("phi_deg", [-170.0, -100.0, -80.0, -10.0, 10.0, 80.0, 100.0, 170.0])
def test_every_quadrant_and_downward_throws(theta_sign, phi_deg):
    # The thesis's arccos of square roots (eq. 29-31) would return |theta| and a phi in [0, pi/2].
    params = (0.1, -0.2, 1.0, 6.0, theta_sign * 0.4, np.deg2rad(phi_deg))
    t_s = np.arange(8) / 30.0
    assert_recovered(identify(t_s, newtonian(params, t_s)), params)


def test_thesis_throw_toward_the_robot():
    # Thrown from about (0, 0, 1) toward -x (thesis 3.3, fig. 8), sampled 20 times at 30 Hz.
    params = (0.0, 0.0, 1.0, 7.0, np.deg2rad(30.0), np.deg2rad(80.0))
    t_s = np.arange(20) / 30.0
    estimate = identify(t_s, newtonian(params, t_s))
    assert_recovered(estimate, params)
    assert estimate.samples == 20


def test_position_is_the_model_at_the_given_times():
    rng = np.random.default_rng(11)
    for _ in range(50):
        params = random_throw(rng)
        t_s = random_times(rng, 10)
        estimate = identify(t_s, newtonian(params, t_s))
        t_query = rng.uniform(0.0, 1.5, 7)
        np.testing.assert_allclose(estimate.position(t_query), newtonian(params, t_query), rtol=0, atol=1e-9)
        assert estimate.position(0.0).shape == (3,)
        np.testing.assert_allclose(estimate.position(0.0), params[:3], rtol=0, atol=1e-9)
        assert estimate.position(t_query.reshape(7, 1)).shape == (7, 1, 3)


def test_gravity_is_a_parameter():
    params = (0.0, 0.2, 1.2, 5.0, 0.3, 1.2)
    t_s = np.arange(10) / 30.0
    samples = newtonian(params, t_s, g=1.62)
    estimate = identify(t_s, samples, g=1.62)
    assert_recovered(estimate, params)
    np.testing.assert_allclose(estimate.position(t_s, g=1.62), samples, rtol=0, atol=1e-9)
    assert identify(t_s, samples).residual_rms_m > 1e-3  # the wrong g cannot fit
    assert GRAVITY_M_S2 == G


def test_residual_is_the_rms_distance_to_the_fit():
    rng = np.random.default_rng(12)
    params = random_throw(rng)
    t_s = np.arange(15) / 30.0
    samples = newtonian(params, t_s) + rng.normal(0.0, 0.005, (15, 3))
    estimate = identify(t_s, samples)
    fitted = estimate.position(t_s)
    expected = np.sqrt(np.mean(np.sum((samples - fitted) ** 2, axis=1)))
    assert estimate.residual_rms_m == pytest.approx(expected, rel=1e-9)
    assert 0.001 < estimate.residual_rms_m < 0.02


def test_least_squares_matches_the_thesis_normal_equations():
    # vartheta = (Phi^T Phi)^-1 Phi^T y, thesis 6.1, on noisy samples.
    rng = np.random.default_rng(13)
    params = random_throw(rng)
    t_s = random_times(rng, 12)
    samples = newtonian(params, t_s) + rng.normal(0.0, 0.01, (12, 3))
    Phi = np.column_stack([np.ones(12), t_s])
    y = samples + np.column_stack([np.zeros(12), np.zeros(12), 0.5 * G * t_s**2])
    (x0, y0, z0), (a, b, c) = np.linalg.solve(Phi.T @ Phi, Phi.T @ y)
    estimate = identify(t_s, samples)
    np.testing.assert_allclose([estimate.x0, estimate.y0, estimate.z0], [x0, y0, z0], atol=1e-9)
    horizontal = estimate.v0 * np.cos(estimate.theta)
    slopes = [
        -horizontal * np.sin(estimate.phi),
        -horizontal * np.cos(estimate.phi),
        estimate.v0 * np.sin(estimate.theta),
    ]
    np.testing.assert_allclose(slopes, [a, b, c], atol=1e-9)


def test_estimate_is_frozen():
    t_s = np.arange(5) / 30.0
    estimate = identify(t_s, newtonian((0, 0, 1, 5, 0.2, 1.0), t_s))
    assert isinstance(estimate, ThrowEstimate)
    with pytest.raises(dataclasses.FrozenInstanceError):
        estimate.v0 = 1.0


@pytest.mark.parametrize("n", [0, 1, 2])
def test_too_few_samples_give_none(n):
    t_s = np.arange(n) / 30.0
    assert identify(t_s, newtonian((0, 0, 1, 5, 0.2, 1.0), t_s).reshape(n, 3)) is None


@pytest.mark.parametrize("n", [3, 10])
def test_samples_all_at_one_time_give_none(n):
    t_s = np.full(n, 0.1)
    p_world = np.tile([0.0, 0.0, 1.0], (n, 1))
    assert identify(t_s, p_world) is None


def test_repeated_times_among_distinct_ones_still_fit():
    params = (0.0, 0.0, 1.0, 5.0, 0.2, 1.0)
    t_s = np.array([0.0, 0.0, 1 / 30, 1 / 30])
    assert_recovered(identify(t_s, newtonian(params, t_s)), params)


@pytest.mark.parametrize(
    ("t_s", "p_world", "match"),
    [
        (np.zeros((4, 1)), np.zeros((4, 3)), r"t_s: expected shape \(N,\), got \(4, 1\)"),
        (np.zeros(4), np.zeros((4, 2)), r"p_world: expected shape \(N, 3\), got \(4, 2\)"),
        (np.zeros(4), np.zeros(12), r"p_world: expected shape \(N, 3\), got \(12,\)"),
        (np.zeros(4), np.zeros((5, 3)), r"one time per sample, got \(4,\) and \(5, 3\)"),
        (np.array([0.0, np.nan, 0.2]), np.zeros((3, 3)), r"expected finite values"),
        (np.arange(3.0), np.full((3, 3), np.inf), r"expected finite values"),
    ],
)
def test_rejects_bad_arguments(t_s, p_world, match):
    with pytest.raises(ValueError, match=match):
        identify(t_s, p_world)
