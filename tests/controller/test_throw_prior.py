"""The prior on the cell's throws: its moments against the world's windows, and the drag fit under
it (a known throw from few rays, the prior fading with data, the failure paths)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from protocol.conventions import project, projection
from vision_controller.config import REAL_CELL_THROW_PRIOR_BROADEN, REAL_CELL_THROWER
from vision_controller.estimation.drag_fit import DragFitConfig, identify_with_drag
from vision_controller.estimation.regression import GRAVITY_M_S2
from vision_controller.estimation.throw_prior import ThrowerAssumption, ThrowPrior, prior_start, throw_prior
from world_server.cell.layout import CAMERA_K, T_WORLD_CAMERA
from world_server.cell.throws import EXTENDED_WINDOW, STANDARD_WINDOW, CatchWindow, generate_throws, velocity

P = {cam: projection(CAMERA_K[cam], T_WORLD_CAMERA[cam]) for cam in ("cam2", "cam3")}
K_NOMINAL = 0.014


def _assumption(window: CatchWindow) -> ThrowerAssumption:
    return ThrowerAssumption(
        release_m=window.release_m,
        release_spread_m=window.release_spread_m,
        y_m=window.y_m,
        z_m=window.z_m,
        flight_s=window.flight_s,
        X_P=window.X_P,
    )


def _flight(throw, k=K_NOMINAL):
    def f(_, y):
        v = y[3:]
        return np.r_[v, -k * np.linalg.norm(v) * v - [0.0, 0.0, GRAVITY_M_S2]]

    return solve_ivp(f, (0.0, 1.2), np.r_[throw.p0, velocity(throw)], rtol=1e-12, atol=1e-12, dense_output=True).sol


def _rays(flight, times_by_camera, rng, sigma_px):
    """(t, P, uv): each camera's observations at its own exposure times."""
    t_s, Ps, uvs = [], [], []
    for cam, times in times_by_camera.items():
        for t in times:
            t_s.append(t)
            Ps.append(P[cam])
            uvs.append(project(P[cam], flight(t)[:3]) + rng.normal(0.0, sigma_px, 2))
    return np.array(t_s), np.array(Ps), np.array(uvs)


def test_the_moments_are_those_of_the_windows_throws():
    # The standard window draws as the assumption says (no rule of visibility, the release per axis).
    prior = throw_prior(_assumption(STANDARD_WINDOW), broaden=1.0)
    mean, information = prior.arrays()
    states = np.array([np.r_[t.p0, velocity(t)] for t in generate_throws(4000, seed=3)])
    sigma = np.sqrt(np.diag(np.linalg.inv(information)))
    np.testing.assert_allclose((states.mean(axis=0) - mean) / sigma, 0.0, atol=0.05)
    np.testing.assert_allclose(states.std(axis=0) / sigma, 1.0, atol=0.03)


@pytest.mark.parametrize("window", [STANDARD_WINDOW, EXTENDED_WINDOW], ids=["standard", "extended"])
def test_the_real_cells_prior_holds_both_windows_throws(window):
    # Every throw inside the chi-square's 99.9 % of six degrees of freedom (22.5), nine in ten inside
    # its 90 % (10.6).
    mean, information = throw_prior(REAL_CELL_THROWER, REAL_CELL_THROW_PRIOR_BROADEN).arrays()
    d = np.array([np.r_[t.p0, velocity(t)] for t in generate_throws(2000, seed=4, window=window)]) - mean
    squared = np.einsum("ni,ij,nj->n", d, information, d)
    assert np.max(squared) < 22.5 and np.mean(squared < 10.6) > 0.9


def test_broadening_scales_the_covariance():
    narrow, broad = (throw_prior(broaden=b).arrays()[1] for b in (1.0, 2.0))
    np.testing.assert_allclose(np.linalg.inv(broad), 4.0 * np.linalg.inv(narrow), rtol=1e-9)


def test_without_rays_the_start_is_the_prior_mean():
    prior = throw_prior()
    start = prior_start(prior, np.zeros(0), np.zeros((0, 3, 4)), np.zeros((0, 2)), sigma_px=0.2)
    np.testing.assert_allclose(start, prior.mean, atol=1e-12)


def test_a_known_throw_from_the_release_point_and_one_ray_of_each_camera():
    # The thrower's hold: both cameras see the release point at t = 0; one flight ray of each.
    rng = np.random.default_rng(4)
    config = DragFitConfig(prior=throw_prior())
    for throw in generate_throws(20, seed=14, window=EXTENDED_WINDOW):
        flight = _flight(throw)
        rays = _rays(flight, {"cam2": [0.0, 0.02], "cam3": [0.0, 0.035]}, rng, sigma_px=0.15)
        estimate = identify_with_drag(*rays, config=config)
        assert estimate.t_ref_s == 0.0
        np.testing.assert_allclose(estimate.state[:3], throw.p0, atol=0.01)
        # Two rays 20 and 35 ms into the flight fix the velocity to a few dm/s: the catch ~0.5 s
        # later to a decimetre or two, where the prior alone leaves the whole window.
        p_catch = estimate.flight(0.6).at([0.5])[0][0]
        assert np.linalg.norm(p_catch - flight(0.5)[:3]) < 0.25
        mean, information = config.prior.arrays()
        prior_catch = mean[:3] + 0.5 * mean[3:] - [0.0, 0.0, 0.5 * GRAVITY_M_S2 * 0.25]
        assert np.linalg.norm(p_catch - flight(0.5)[:3]) < np.linalg.norm(prior_catch - flight(0.5)[:3]) + 0.05


def test_the_prior_fades_as_rays_come():
    rng = np.random.default_rng(5)
    with_prior = DragFitConfig(prior=throw_prior())
    for throw in generate_throws(8, seed=15, window=EXTENDED_WINDOW):
        flight = _flight(throw)
        frames = np.arange(16) / 30.0
        rays = _rays(flight, {"cam2": frames, "cam3": frames}, rng, sigma_px=0.15)
        fitted = identify_with_drag(*rays, config=with_prior)
        plain = identify_with_drag(*rays)  # its state at the first ray, t = 0 here too
        # Half a second of rays: the prior moves the fit by less than the fit's own uncertainty.
        difference = fitted.state[:6] - plain.state[:6]
        sigma = np.sqrt(np.diag(plain.covariance))[:6]
        assert np.all(np.abs(difference) < sigma), (difference, sigma)
        np.testing.assert_allclose(fitted.state[3:6], velocity(throw), atol=0.05)
        # And its information is what the data add to it: the covariance far inside the prior's.
        prior_sigma = np.sqrt(np.diag(np.linalg.inv(with_prior.prior.arrays()[1])))
        assert np.all(np.sqrt(np.diag(fitted.covariance))[:6] < 0.1 * prior_sigma)


def test_warm_started_fits_keep_the_release_as_reference():
    rng = np.random.default_rng(6)
    config = DragFitConfig(prior=throw_prior())
    throw = generate_throws(1, seed=16, window=EXTENDED_WINDOW)[0]
    flight = _flight(throw)
    t, Ps, uvs = _rays(flight, {"cam2": np.arange(1, 12) / 30.0, "cam3": np.arange(1, 12) / 30.0 - 0.01}, rng, 0.15)
    order = np.argsort(t)
    t, Ps, uvs = t[order], Ps[order], uvs[order]
    estimate = None
    for n in range(1, len(t) + 1):
        estimate = identify_with_drag(t[:n], Ps[:n], uvs[:n], previous=estimate, config=config)
        assert estimate is not None and estimate.t_ref_s == 0.0
    np.testing.assert_allclose(estimate.state[:3], throw.p0, atol=0.01)
    np.testing.assert_allclose(estimate.state[3:6], velocity(throw), atol=0.1)


def test_without_a_prior_one_ray_is_too_few_and_with_one_it_is_enough():
    rng = np.random.default_rng(7)
    rays = _rays(_flight(generate_throws(1, seed=17)[0]), {"cam2": [0.03]}, rng, 0.15)
    assert identify_with_drag(*rays) is None
    assert identify_with_drag(*rays, config=DragFitConfig(prior=throw_prior())) is not None
    assert identify_with_drag(*rays, config=DragFitConfig(prior=throw_prior(), prior_min_observations=2)) is None


def test_an_observation_before_the_release_is_a_programmer_error_under_a_prior():
    rng = np.random.default_rng(8)
    rays = _rays(_flight(generate_throws(1, seed=18)[0]), {"cam2": [0.0, 0.03]}, rng, 0.15)
    t = rays[0] - 0.01
    with pytest.raises(ValueError, match="with a prior on the release"):
        identify_with_drag(t, rays[1], rays[2], config=DragFitConfig(prior=throw_prior()))


def test_a_prior_whose_mean_is_behind_the_camera_gives_none():
    # A thrower assumed behind the cameras: the start's points are behind them, no fit.
    behind = ThrowerAssumption(release_m=(3.0, 0.0, 1.0), X_P=6.0)
    rng = np.random.default_rng(9)
    rays = _rays(_flight(generate_throws(1, seed=19)[0]), {"cam2": [0.03]}, rng, 0.15)
    assert prior_start(throw_prior(behind), *rays, sigma_px=0.15) is None
    assert identify_with_drag(*rays, config=DragFitConfig(prior=throw_prior(behind))) is None


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: throw_prior(broaden=0.0), "broaden must be > 0"),
        (lambda: ThrowerAssumption(flight_s=(0.8, 0.45)), r"flight_s must be \(low, high\)"),
        (lambda: ThrowerAssumption(flight_s=(0.0, 0.5)), "flight_s must be > 0"),
        (lambda: ThrowerAssumption(release_spread_m=-0.1), "release_spread_m must be >= 0"),
        (lambda: ThrowPrior((0.0,) * 5, ((1.0,) * 6,) * 6), r"expected mean \(6,\)"),
        (lambda: ThrowPrior((0.0,) * 6, tuple(tuple(r) for r in -np.eye(6))), "positive definite"),
        (lambda: ThrowPrior((0.0,) * 6, tuple(tuple(r) for r in np.triu(np.ones((6, 6))))), "symmetric"),
        (lambda: DragFitConfig(prior_min_observations=0), "prior_min_observations must be >= 1"),
    ],
)
def test_bad_settings_are_rejected(make, match):
    with pytest.raises(ValueError, match=match):
        make()
