import dataclasses

import numpy as np
import pytest

from vision_controller.estimation.prediction import CATCH_PLANE_X_M, Crossing, predict_crossing
from vision_controller.estimation.regression import ThrowEstimate, identify

G = 9.82


def newtonian(params, t_s):
    """Thesis eq. 1-3, written out independently of the modules under test."""
    x0, y0, z0, v0, theta, phi = params
    X = -v0 * np.cos(theta) * np.sin(phi) * t_s + x0
    Y = -v0 * np.cos(theta) * np.cos(phi) * t_s + y0
    Z = v0 * np.sin(theta) * t_s - 0.5 * G * t_s**2 + z0
    return np.column_stack([X, Y, Z])


def throw_toward_the_robot(rng):
    """From around the thesis's origin toward -x: sin(phi) > 0, so dX/dt < 0."""
    return (
        rng.uniform(-0.3, 0.3),
        rng.uniform(-0.5, 0.5),
        rng.uniform(0.8, 1.4),
        rng.uniform(4.0, 10.0),
        rng.uniform(-0.2, 0.9),
        rng.uniform(0.3, np.pi - 0.3),
    )


def estimate_of(params):
    return ThrowEstimate(*params, samples=20, residual_rms_m=0.0)


def analytic_crossing(params, X_P=-3.0):
    """Eq. 32-34 evaluated directly."""
    x0, y0, z0, v0, theta, phi = params
    t_P = (X_P - x0) / (-v0 * np.cos(theta) * np.sin(phi))
    Y_P = -v0 * np.cos(theta) * np.cos(phi) * t_P + y0
    Z_P = v0 * np.sin(theta) * t_P - 0.5 * G * t_P**2 + z0
    return t_P, Y_P, Z_P


def test_equals_thesis_equations_32_to_34():
    rng = np.random.default_rng(20)
    for _ in range(500):
        params = throw_toward_the_robot(rng)
        X_P = rng.uniform(-3.5, -1.0)
        crossing = predict_crossing(estimate_of(params), X_P=X_P)
        t_P, Y_P, Z_P = analytic_crossing(params, X_P)
        np.testing.assert_allclose([crossing.t_P, crossing.Y_P, crossing.Z_P], [t_P, Y_P, Z_P], rtol=1e-12, atol=1e-12)
        assert crossing.X_P == X_P


def test_default_plane_is_the_thesis_one():
    assert CATCH_PLANE_X_M == -3.0
    crossing = predict_crossing(estimate_of((0.0, 0.0, 1.0, 7.0, 0.5, np.pi / 2)))
    assert crossing.X_P == -3.0
    assert crossing.t_P == pytest.approx(3.0 / (7.0 * np.cos(0.5)), rel=1e-12)


def test_round_trip_through_the_model():
    rng = np.random.default_rng(21)
    for _ in range(500):
        params = throw_toward_the_robot(rng)
        estimate = estimate_of(params)
        crossing = predict_crossing(estimate)
        at_t_P = estimate.position(crossing.t_P)
        np.testing.assert_allclose(at_t_P, crossing.point, rtol=0, atol=1e-12)
        assert at_t_P[0] == pytest.approx(CATCH_PLANE_X_M, abs=1e-12)
        np.testing.assert_allclose(newtonian(params, np.array([crossing.t_P]))[0], crossing.point, rtol=0, atol=1e-12)


def test_crossing_point_and_frozen():
    crossing = Crossing(t_P=0.5, X_P=-3.0, Y_P=0.2, Z_P=1.1)
    np.testing.assert_array_equal(crossing.point, [-3.0, 0.2, 1.1])
    with pytest.raises(dataclasses.FrozenInstanceError):
        crossing.t_P = 1.0


@pytest.mark.parametrize(
    "params",
    [
        (0.0, 0.0, 1.0, 7.0, 0.4, -np.pi / 2),  # toward +x, away from the plane at -3
        (0.0, 0.0, 1.0, 7.0, 0.4, -2.0),  # away, at an angle
        (-3.5, 0.0, 1.0, 7.0, 0.4, 1.0),  # already beyond the plane and still moving on
        (0.0, 0.0, 1.0, 7.0, 0.4, 0.0),  # along -y: parallel to the plane
        (0.0, 0.0, 1.0, 7.0, -0.4, 0.0),  # down along -y: parallel to the plane
        (0.0, 0.0, 1.0, 0.0, 0.0, 1.0),  # dropped: no horizontal speed
    ],
)
def test_ball_that_never_reaches_the_plane_gives_none(params):
    with np.errstate(all="raise"):  # no warning may hide behind the None
        assert predict_crossing(estimate_of(params)) is None


def test_nearly_parallel_throw_crosses_far_away_and_far_below():
    # cos(pi/2) and sin(pi) are ~1e-16, not 0: the model then crosses after ~1e16 s, which is a
    # crossing, not an error; the caller's reachability check rejects it.
    for params in [(0.0, 0.0, 1.0, 7.0, np.pi / 2, 1.0), (0.0, 0.0, 1.0, 7.0, 0.4, np.pi)]:
        crossing = predict_crossing(estimate_of(params))
        assert crossing.t_P > 1e12 and crossing.Z_P < -1e20


def test_crossing_at_the_start_is_not_ahead():
    assert predict_crossing(estimate_of((-3.0, 0.0, 1.0, 7.0, 0.4, 1.0))) is None


def test_ball_coming_back_from_beyond_the_plane_crosses_it():
    crossing = predict_crossing(estimate_of((-4.0, 0.0, 1.0, 5.0, 0.0, -np.pi / 2)))
    assert crossing.t_P == pytest.approx(0.2, rel=1e-12)


def test_identify_then_predict_from_growing_sample_sets():
    # Thesis 6.2: predict from samples 1..k for k = 6..20 at 30 Hz; noise-free, every prediction
    # must be the analytic crossing.
    rng = np.random.default_rng(22)
    t_s = np.arange(20) / 30.0
    for _ in range(100):
        params = throw_toward_the_robot(rng)
        p_world = newtonian(params, t_s)
        t_P, Y_P, Z_P = analytic_crossing(params)
        for k in range(6, 21):
            estimate = identify(t_s[:k], p_world[:k])
            crossing = predict_crossing(estimate)
            np.testing.assert_allclose([crossing.t_P, crossing.Y_P, crossing.Z_P], [t_P, Y_P, Z_P], rtol=0, atol=1e-9)


def test_identify_then_predict_with_lost_frames_and_noise():
    rng = np.random.default_rng(23)
    params = (0.0, 0.1, 1.0, 7.0, np.deg2rad(25.0), np.deg2rad(85.0))
    frames = np.sort(rng.choice(20, size=14, replace=False))
    t_s = frames / 30.0
    p_world = newtonian(params, t_s) + rng.normal(0.0, 0.003, (14, 3))
    crossing = predict_crossing(identify(t_s, p_world))
    t_P, Y_P, Z_P = analytic_crossing(params)
    assert abs(crossing.t_P - t_P) < 0.01
    assert np.hypot(crossing.Y_P - Y_P, crossing.Z_P - Z_P) < 0.05
