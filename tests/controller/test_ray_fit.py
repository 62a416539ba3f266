"""identify_from_rays: the throw fitted straight to image observations (beyond the thesis)."""

import numpy as np
import pytest

from protocol.conventions import projection
from vision_controller.cameras.triangulation import triangulate
from vision_controller.config import PlannerConfig
from vision_controller.estimation.prediction import predict_crossing
from vision_controller.estimation.regression import MIN_OBSERVATIONS, identify, identify_from_rays
from world_server.cell.layout import CAMERA_K, T_WORLD_CAMERA
from world_server.cell.throws import crossing, generate_throws, position

P = {cam: projection(CAMERA_K[cam], T_WORLD_CAMERA[cam]) for cam in ("cam2", "cam3")}


def _observe(throw, frames, rng=None, sigma_px=0.0, lose=()):
    """(t, P, uv) for every camera frame of a throw at 30 Hz, minus the (frame, cam) in ``lose``."""
    t_s, Ps, uvs = [], [], []
    for k in range(frames):
        p = position(throw, k / 30.0)
        for cam, Pc in P.items():
            if (k, cam) in lose:
                continue
            h = Pc @ np.r_[p, 1.0]
            uv = h[:2] / h[2] + (rng.normal(0, sigma_px, 2) if sigma_px else 0.0)
            t_s.append(k / 30.0)
            Ps.append(Pc)
            uvs.append(uv)
    return np.array(t_s), np.array(Ps), np.array(uvs)


def _params(e):
    return np.array([e.x0, e.y0, e.z0, e.v0, e.theta, e.phi])


def test_noise_free_observations_give_back_the_throw_exactly():
    for throw in generate_throws(30, seed=8):
        truth = np.array([throw.x0, throw.y0, throw.z0, throw.v0, throw.theta, throw.phi])
        for frames in (3, 6, 12, 17):
            estimate = identify_from_rays(*_observe(throw, frames))
            np.testing.assert_allclose(_params(estimate), truth, atol=1e-9)
            assert estimate.samples == 2 * frames and estimate.residual_rms_m < 1e-9


def test_frames_seen_by_one_camera_still_count():
    throw = generate_throws(1, seed=9)[0]
    lose = {(k, "cam2") for k in range(0, 10, 2)} | {(k, "cam3") for k in range(1, 10, 2)}
    estimate = identify_from_rays(*_observe(throw, 10, lose=lose))  # no frame seen by both
    np.testing.assert_allclose(estimate.x0, throw.x0, atol=1e-9)
    np.testing.assert_allclose(estimate.v0, throw.v0, atol=1e-9)


def test_on_noisy_pixels_it_predicts_better_than_triangulate_then_regress():
    rng = np.random.default_rng(12)
    errors = {"thesis": [], "rays": []}
    for throw in generate_throws(60, seed=13):
        t, Ps, uvs = _observe(throw, 15, rng=rng, sigma_px=1.0)
        _, p_true = crossing(throw)
        points = [triangulate(P["cam2"], P["cam3"], uvs[i], uvs[i + 1]) for i in range(0, len(t), 2)]
        thesis = predict_crossing(identify(t[::2], np.array(points)))
        rays = predict_crossing(identify_from_rays(t, Ps, uvs))
        errors["thesis"].append(np.linalg.norm(thesis.point - p_true))
        errors["rays"].append(np.linalg.norm(rays.point - p_true))
    assert np.median(errors["rays"]) < 0.9 * np.median(errors["thesis"]), {k: np.median(v) for k, v in errors.items()}


def test_too_few_observations_is_an_explicit_none():
    throw = generate_throws(1, seed=1)[0]
    t, Ps, uvs = _observe(throw, 3)
    assert (
        identify_from_rays(t[: MIN_OBSERVATIONS - 1], Ps[: MIN_OBSERVATIONS - 1], uvs[: MIN_OBSERVATIONS - 1]) is None
    )


def test_one_instant_seen_many_times_does_not_determine_a_speed():
    t, Ps, uvs = _observe(generate_throws(1, seed=2)[0], 1)
    assert identify_from_rays(np.zeros(8), np.repeat(Ps, 4, axis=0), np.repeat(uvs, 4, axis=0)) is None


@pytest.mark.parametrize(
    "t, Ps, uvs, match",
    [
        (np.zeros((6, 1)), np.zeros((6, 3, 4)), np.zeros((6, 2)), r"t_s: expected shape \(N,\)"),
        (np.zeros(6), np.zeros((6, 3, 3)), np.zeros((6, 2)), r"P: expected shape \(6, 3, 4\)"),
        (np.zeros(6), np.zeros((6, 3, 4)), np.zeros((5, 2)), r"uv: expected shape \(6, 2\)"),
        (np.full(6, np.nan), np.zeros((6, 3, 4)), np.zeros((6, 2)), "expected finite values"),
    ],
)
def test_bad_shapes_are_programmer_errors(t, Ps, uvs, match):
    with pytest.raises(ValueError, match=match):
        identify_from_rays(t, Ps, uvs)


def test_unknown_estimator_is_rejected():
    with pytest.raises(ValueError, match="estimator must be one of Estimator"):
        PlannerConfig(estimator="kalman")
