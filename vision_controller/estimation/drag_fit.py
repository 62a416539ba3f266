"""Identification of a throw in air (drag coefficient unknown) from image observations: a robust,
warm-started fit with its covariance, and the drag prior pooled over throws (``docs/catcher.md``)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from vision_controller.estimation.flight import STATE_SIZE, FlightSolution, integrate
from vision_controller.estimation.regression import GRAVITY_M_S2, ThrowEstimate, identify_from_rays, ray_observations
from vision_controller.estimation.throw_prior import ThrowPrior, prior_start

__all__ = ["DragEstimate", "DragFitConfig", "DragPrior", "identify_with_drag"]

# Median of the norm of a 2-D isotropic Gaussian residual, in units of its per-axis sigma:
# sqrt(2 ln 2) (Rayleigh distribution).
_RAYLEIGH_MEDIAN = float(np.sqrt(2.0 * np.log(2.0)))
# H is judged singular (the observations do not determine the throw) below this reciprocal
# condition number.
_MIN_RCOND = 1e-12


@dataclass(frozen=True)
class DragFitConfig:
    """Settings of ``identify_with_drag`` (pixels, seconds, 1/m)."""

    min_observations: int = 4  # two frame pairs: 8 equations for 7 unknowns, k held by its prior
    k_prior_per_m: float = 0.014  # rho Cd A / (2 m): 1.2, 0.47, pi 0.03^2, 0.057 kg (docs/lab.md)
    k_sigma_per_m: float = 0.006
    huber_sigmas: float = 2.5
    gate_sigmas: float = 6.0
    gate_floor_px: float = 5.0
    gate_after: int = 10
    sigma_floor_px: float = 0.15
    first_iterations: int = 5
    warm_iterations: int = 2
    step_s: float = 1.0 / 30.0  # RK4 grid; its error is ~1e-8 m over a throw
    converged_px: float = 1e-3  # stop once a step moves no observation by more than this
    # A prior on the release state (t = 0): the fit's state is then the release's, and it starts
    # from ``prior_min_observations`` rays (docs/catcher.md, "A prior on the cell's throws").
    prior: ThrowPrior | None = None
    prior_min_observations: int = 1

    def __post_init__(self) -> None:
        for name in ("k_sigma_per_m", "huber_sigmas", "gate_sigmas", "sigma_floor_px", "step_s", "converged_px"):
            if not getattr(self, name) > 0:
                raise ValueError(f"DragFitConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.k_prior_per_m < 0:
            raise ValueError(f"DragFitConfig.k_prior_per_m must be >= 0, got {self.k_prior_per_m}")
        if self.min_observations < 4:
            raise ValueError(f"DragFitConfig.min_observations must be >= 4, got {self.min_observations}")
        if self.first_iterations < 1 or self.warm_iterations < 1:
            raise ValueError("DragFitConfig: iteration counts must be >= 1")
        if self.prior_min_observations < 1:
            raise ValueError(f"DragFitConfig.prior_min_observations must be >= 1, got {self.prior_min_observations}")

    @property
    def needed_observations(self) -> int:
        """The fewest observations a fit is made from: the prior holds what fewer rays leave open."""
        return self.min_observations if self.prior is None else self.prior_min_observations


@dataclass(frozen=True, eq=False)
class DragEstimate:
    """The fitted throw: ``state`` (7,) = position (m), velocity (m/s) at ``t_ref_s`` and k (1/m).

    ``covariance`` (7, 7) is the state's; ``sigma_px`` the robust pixel standard deviation it is
    scaled by; ``inliers`` (N,) which observations the fit kept; ``residual_rms_px`` the RMS
    reprojection error of the inliers; ``solution`` the fit's integration of ``state``, whose
    nodes every ``flight`` of it shares (the next frame's fit, warm-started here, too).
    """

    t_ref_s: float
    state: np.ndarray
    covariance: np.ndarray
    sigma_px: float
    inliers: np.ndarray
    residual_rms_px: float
    g: float = GRAVITY_M_S2
    solution: FlightSolution | None = field(default=None, repr=False)

    @property
    def observations(self) -> int:
        return int(self.inliers.size)

    @property
    def k_per_m(self) -> float:
        return float(self.state[6])

    def flight(self, t_end_s: float, step_s: float = 1.0 / 30.0) -> FlightSolution:
        """The trajectory from ``t_ref_s`` to ``t_end_s`` (see ``flight.integrate``)."""
        return integrate(self.state, self.t_ref_s, max(t_end_s, self.t_ref_s), step_s, self.g, like=self.solution)

    def position_covariance(self, dp_dstate: np.ndarray) -> np.ndarray:
        """Covariance (n, 3, 3) of positions whose sensitivities are ``dp_dstate`` (n, 3, 7)."""
        return np.einsum("nij,jk,nlk->nil", dp_dstate, self.covariance, dp_dstate)

    def as_throw_estimate(self) -> ThrowEstimate:
        """The state at ``t_ref_s`` in the thesis's symbols (eq. 1-3), for traces and plots."""
        (x, y, z), (vx, vy, vz) = self.state[:3], self.state[3:6]
        return ThrowEstimate(
            x0=float(x),
            y0=float(y),
            z0=float(z),
            v0=float(np.sqrt(vx * vx + vy * vy + vz * vz)),
            theta=float(np.arctan2(vz, np.hypot(vx, vy))),
            phi=float(np.arctan2(-vx, -vy)),
            samples=self.observations,
            residual_rms_m=float("nan"),
        )


def _initial_state(t_s: np.ndarray, P: np.ndarray, uv: np.ndarray, t_ref_s: float, config: DragFitConfig, g: float):
    linear = identify_from_rays(t_s - t_ref_s, P, uv, g=g, min_observations=config.min_observations)
    if linear is None:
        return None
    horizontal = linear.v0 * np.cos(linear.theta)
    v = np.array([-horizontal * np.sin(linear.phi), -horizontal * np.cos(linear.phi), linear.v0 * np.sin(linear.theta)])
    return np.concatenate([linear.position(0.0, g=g), v, [config.k_prior_per_m]])


def _residuals(solution: FlightSolution, t_s, P, uv):
    """Pixel residuals (N, 2), their Jacobian (N, 2, 7) and the depths (N,) on the flight ``solution``."""
    p, _, dp, _ = solution.at(t_s)
    h = np.einsum("nij,nj->ni", P[:, :, :3], p) + P[:, :, 3]
    depth = h[:, 2]
    safe = np.where(depth > 0, depth, 1.0)
    projected = h[:, :2] / safe[:, None]
    residual = projected - uv
    d_projected = (P[:, :2, :3] - projected[:, :, None] * P[:, 2:3, :3]) / safe[:, None, None]
    return residual, np.einsum("nij,njk->nik", d_projected, dp), depth


def _median(x: np.ndarray) -> float:
    """``np.median`` of a 1-D array, its arithmetic (the middle value, or the two middle values'
    sum halved; NaN if any is), without its general machinery (a fit takes a few a frame)."""
    ordered = np.sort(x)
    half = len(ordered) // 2
    if len(ordered) == 0 or np.isnan(ordered[-1]):
        return float("nan")
    return float(ordered[half]) if len(ordered) % 2 else float((ordered[half - 1] + ordered[half]) / 2)


def _scale(norms: np.ndarray, in_front: np.ndarray, config: DragFitConfig) -> float:
    """The robust per-axis pixel sigma: from the median residual norm, scaled up by the degrees of
    freedom left (2 N equations, and a prior's 6, for 7 unknowns; at most 3 times), never below the floor."""
    equations = 2 * int(np.count_nonzero(in_front)) + (0 if config.prior is None else 6)
    dof = min(3.0, np.sqrt(equations / max(equations - STATE_SIZE, equations / 9.0)))
    return max(config.sigma_floor_px, dof * _median(norms[in_front]) / _RAYLEIGH_MEDIAN)


def _weights(norms: np.ndarray, in_front: np.ndarray, sigma: float, config: DragFitConfig) -> np.ndarray:
    """Huber weights per observation, 0 for the gated ones and those behind the camera."""
    weights = np.minimum(1.0, config.huber_sigmas * sigma / np.maximum(norms, 1e-300))
    if np.count_nonzero(in_front) >= config.gate_after:
        weights[norms > max(config.gate_sigmas * sigma, config.gate_floor_px)] = 0.0
    weights[~in_front] = 0.0
    return weights


def _robust_cost(
    norms: np.ndarray, in_front: np.ndarray, sigma: float, state: np.ndarray, config: DragFitConfig
) -> float:
    """Huber's loss of the residuals at a fixed sigma (gated ones count as at the gate), plus the priors."""
    c = config.huber_sigmas * sigma
    gate = max(config.gate_sigmas * sigma, config.gate_floor_px)
    gated = np.minimum(norms, gate) if np.count_nonzero(in_front) >= config.gate_after else norms
    r = np.where(in_front, gated, gate)
    loss = np.where(r <= c, r * r, 2.0 * c * r - c * c)
    cost = float(np.sum(loss) / sigma**2 + ((state[6] - config.k_prior_per_m) / config.k_sigma_per_m) ** 2)
    if config.prior is not None:
        mean, information = config.prior.arrays()
        d = state[:6] - mean
        cost += float(d @ information @ d)
    return cost


def _normal_equations(w: np.ndarray, J: np.ndarray, residual: np.ndarray, state: np.ndarray, config: DragFitConfig):
    """Gauss-Newton's H (7, 7) and gradient b (7,) with the priors; (None, None) if H is singular."""
    H = np.einsum("n,nik,nil->kl", w, J, J)
    b = np.einsum("n,nik,ni->k", w, J, residual)
    prior_information = 1.0 / config.k_sigma_per_m**2
    H[6, 6] += prior_information
    b[6] += prior_information * (state[6] - config.k_prior_per_m)
    if config.prior is not None:
        mean, information = config.prior.arrays()
        H[:6, :6] += information
        b[:6] += information @ (state[:6] - mean)
    # np.linalg.cond's reciprocal, without its wrapping (a zero singular value: infinite).
    singular_values = np.linalg.svd(H, compute_uv=False)
    if not singular_values[-1] > 0.0 or 1.0 / (singular_values[0] / singular_values[-1]) < _MIN_RCOND:
        return None, None
    return H, b


def identify_with_drag(
    t_s,
    P,
    uv,
    *,
    previous: DragEstimate | None = None,
    config: DragFitConfig = DragFitConfig(),
    g: float = GRAVITY_M_S2,
) -> DragEstimate | None:
    """Fit the drag ODE to image observations by robust Gauss-Newton.

    Parameters
    ----------
    t_s : array-like, shape (N,)
        Capture time of each observation, s (small numbers, e.g. since release).
    P : array-like, shape (N, 3, 4)
        Projection matrix of the camera that made each observation.
    uv : array-like, shape (N, 2)
        The ball's centroid in that camera, pixels (column, row; row 0 at the top).
    previous : DragEstimate, optional
        The last frame's estimate of the same throw: the fit starts from it (and keeps its
        ``t_ref_s``). Without one, it starts from the linear vacuum fit, k at the prior (with
        ``config.prior``: from the linear fit under it, ``t_ref_s`` = 0, the release).
    config : DragFitConfig
    g : float
        Gravitational acceleration along world -z, m/s^2.

    Returns
    -------
    DragEstimate or None
        None with fewer than ``config.needed_observations`` observations, or when they do not determine
        the throw (a singular system, most observations behind a camera, no inliers left).

    Raises
    ------
    ValueError
        If the shapes disagree, a value is not finite, ``previous`` starts after the first
        observation, or with ``config.prior`` an observation comes before the release.
    """
    t_s, P, uv = ray_observations(t_s, P, uv)
    n = t_s.shape[0]
    needed = config.needed_observations
    if n < needed:
        return None
    if previous is None and config.prior is not None:
        if t_s.min() < 0.0:
            raise ValueError(
                f"t_s: with a prior on the release (t = 0), expected no earlier observation, got {t_s.min()}"
            )
        t_ref_s = 0.0
        start = prior_start(config.prior, t_s, P, uv, config.sigma_floor_px, g)
        if start is None:
            return None
        state = np.concatenate([start, [config.k_prior_per_m]])
        iterations = config.first_iterations
    elif previous is None:
        t_ref_s = float(t_s.min())
        state = _initial_state(t_s, P, uv, t_ref_s, config, g)
        if state is None:
            return None
        iterations = config.first_iterations
    else:
        t_ref_s = previous.t_ref_s
        if t_s.min() < t_ref_s - 1e-9:
            raise ValueError(f"previous: its t_ref_s {t_ref_s} is after the first observation {t_s.min()}")
        state = previous.state.copy()
        iterations = config.warm_iterations

    solution = integrate(
        state, t_ref_s, float(t_s.max()), config.step_s, g, like=None if previous is None else previous.solution
    )
    residual, J, depth = _residuals(solution, t_s, P, uv)
    for _ in range(iterations):
        in_front = depth > 0
        if np.count_nonzero(in_front) < needed:
            return None
        norms = np.linalg.norm(residual, axis=1)
        sigma = _scale(norms, in_front, config)
        weights = _weights(norms, in_front, sigma, config)
        H, b = _normal_equations(weights / sigma**2, J, residual, state, config)
        if H is None:
            return None
        step = -np.linalg.solve(H, b)
        step[6] = max(step[6], -state[6])  # k >= 0: the air never pushes the ball along
        cost = _robust_cost(norms, in_front, sigma, state, config)
        for _halving in range(4):
            candidate = state + step
            new_solution = integrate(candidate, t_ref_s, float(t_s.max()), config.step_s, g)
            new_residual, new_J, new_depth = _residuals(new_solution, t_s, P, uv)
            new_norms = np.linalg.norm(new_residual, axis=1)
            if _robust_cost(new_norms, new_depth > 0, sigma, candidate, config) <= cost:
                break
            step = 0.5 * step  # Gauss-Newton overshot (far from the solution): halve the step
        else:
            break  # no descent along the step: this is the minimum
        moved_px = float(np.max(np.abs(np.einsum("nik,k->ni", J, step))))
        state, solution, residual, J, depth = candidate, new_solution, new_residual, new_J, new_depth
        if moved_px < config.converged_px:
            break

    in_front = depth > 0
    if np.count_nonzero(in_front) < needed:
        return None
    norms = np.linalg.norm(residual, axis=1)
    sigma = _scale(norms, in_front, config)
    weights = _weights(norms, in_front, sigma, config)
    if np.count_nonzero(weights) < needed:
        return None
    H, _ = _normal_equations(weights / sigma**2, J, residual, state, config)
    if H is None:
        return None
    covariance = np.linalg.inv(H)
    inliers = weights > 0
    return DragEstimate(
        t_ref_s=t_ref_s,
        state=state,
        covariance=0.5 * (covariance + covariance.T),
        sigma_px=sigma,
        inliers=inliers,
        residual_rms_px=float(np.sqrt(np.mean(norms[inliers] ** 2))),
        g=g,
        solution=solution,
    )


class DragPrior:
    """The prior on k for the next throw, learnt from the throws so far (empirical Bayes).

    Each throw's k is the cell's mean k plus a throw-to-throw spread (its own Cd). A finished
    throw's fit gives, with the prior it was fitted under taken out again, what its data alone
    said: an estimate ``k_i`` with information ``I_i``. The mean is then the precision-weighted
    mean of the ``k_i`` (weights ``1 / (1 / I_i + spread^2)``) and the initial prior; the next
    throw's prior is that mean with its uncertainty and the spread.

    Parameters
    ----------
    config : DragFitConfig
        Its ``k_prior_per_m`` and ``k_sigma_per_m`` are the prior before any throw.
    spread_per_m : float
        Standard deviation of k from throw to throw (1/m, > 0).
    """

    def __init__(self, config: DragFitConfig = DragFitConfig(), spread_per_m: float = 0.0015) -> None:
        if not spread_per_m > 0:
            raise ValueError(f"DragPrior: spread_per_m must be > 0, got {spread_per_m}")
        self.base = config
        self.spread_per_m = float(spread_per_m)
        self._precision = 1.0 / config.k_sigma_per_m**2
        self._weighted_sum = config.k_prior_per_m * self._precision
        self.throws = 0

    @property
    def k_per_m(self) -> float:
        return max(0.0, self._weighted_sum / self._precision)

    @property
    def sigma_per_m(self) -> float:
        if self.throws == 0:
            return self.base.k_sigma_per_m
        return float(np.sqrt(1.0 / self._precision + self.spread_per_m**2))

    def config(self) -> DragFitConfig:
        """The fit's settings for the next throw: the base ones with this prior."""
        return replace(self.base, k_prior_per_m=self.k_per_m, k_sigma_per_m=self.sigma_per_m)

    def add(self, estimate: DragEstimate, fitted_with: DragFitConfig) -> bool:
        """Learn from a finished throw's last estimate, fitted under ``fitted_with``'s prior.

        Returns whether its data said anything about k (a fit held at the prior says nothing).
        """
        posterior_precision = 1.0 / estimate.covariance[6, 6]
        prior_precision = 1.0 / fitted_with.k_sigma_per_m**2
        data_precision = posterior_precision - prior_precision
        if not np.isfinite(data_precision) or data_precision <= 1e-3 * prior_precision:
            return False
        k_data = (posterior_precision * estimate.k_per_m - prior_precision * fitted_with.k_prior_per_m) / data_precision
        weight = 1.0 / (1.0 / data_precision + self.spread_per_m**2)
        self._precision += weight
        self._weighted_sum += weight * k_data
        self.throws += 1
        return True
