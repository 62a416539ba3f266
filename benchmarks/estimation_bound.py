"""What any estimator can reach: the Cramér-Rao bound on the catch-plane crossing, and the catch rate it
implies (method: docs/catcher.md, "What any estimator can reach at 2 px").

    .venv/bin/python benchmarks/estimation_bound.py [--window standard] [--throws 200] [--seed 1]
        [--sigmas 0 0.5 1 2 4] [--arm-miss-mm 0.9] [--latency-ms 0] [--cutoff-s 0]
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass

import numpy as np

from protocol.conventions import projection
from world_server.cell.layout import (
    BALL_RADIUS_M,
    CAMERA_IDS,
    CAMERA_K,
    CAMERA_RATE_HZ,
    CAMERA_SIZE,
    CATCH_RADIUS_M,
    GRAVITY_M_S2,
    T_WORLD_CAMERA,
)
from world_server.cell.profile import CellConfig, Profile
from world_server.cell.throws import WINDOWS, CatchWindow, Throw, Window, generate_throws, velocity
from world_server.imaging.cameras import PinholeCamera
from world_server.robot.command_schedule import CommandSchedule, latency_steps

__all__ = [
    "PRIORS",
    "arm_sigma_m",
    "BoundSettings",
    "Observations",
    "ThrowBound",
    "catch_probability",
    "crossing_covariance",
    "crossing_jacobian",
    "fisher_information",
    "main",
    "observations",
    "pixel_jacobian",
    "prior_information",
    "throw_bound",
    "throw_parameters",
    "window_bounds",
]

PRIORS = ("none", "release", "window")

_CAMERAS = {cam: PinholeCamera(cam, CAMERA_K[cam], T_WORLD_CAMERA[cam], *CAMERA_SIZE) for cam in CAMERA_IDS}
_PROJECTIONS = {cam: projection(CAMERA_K[cam], T_WORLD_CAMERA[cam]) for cam in CAMERA_IDS}
# Median radius of an isotropic 2-D Gaussian in units of its per-axis sigma (Rayleigh).
_RAYLEIGH_MEDIAN = math.sqrt(2.0 * math.log(2.0))
# Gauss-Legendre nodes on [-pi/2, pi/2] for catch_probability (the integrand is smooth there).
_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(96)
_erf = np.vectorize(math.erf, otypes=[float])


@dataclass(frozen=True)
class BoundSettings:
    """Which observations count: the cell's physics rate and loop latency (when commands take
    effect), the image border margin (px), an extra cut-off before the crossing (s: frames
    captured later than ``t_P - cutoff_s`` are left out, to see what the last frames are worth)
    and the longest flight the world waits for (s)."""

    physics_hz: int = CellConfig.for_profile(Profile.THESIS).rate_hz
    latency_s: float = CellConfig.for_profile(Profile.THESIS).latency_s
    margin_px: float = 0.0
    cutoff_s: float = 0.0
    max_flight_s: float = 3.0  # Episode's default: a throw still flying then has timed out
    g: float = GRAVITY_M_S2

    def __post_init__(self) -> None:
        steps = self.physics_hz / CAMERA_RATE_HZ
        if isinstance(self.physics_hz, bool) or not isinstance(self.physics_hz, int) or steps < 1 or steps % 1:
            raise ValueError(f"physics_hz must be a whole multiple of {CAMERA_RATE_HZ:g} Hz, got {self.physics_hz!r}")
        for name in ("latency_s", "margin_px", "cutoff_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"BoundSettings.{name} must be a finite number >= 0, got {value}")
        if not (math.isfinite(self.max_flight_s) and self.max_flight_s > 0.0):
            raise ValueError(f"BoundSettings.max_flight_s must be > 0, got {self.max_flight_s}")
        if not (math.isfinite(self.g) and self.g > 0.0):
            raise ValueError(f"BoundSettings.g must be > 0, got {self.g}")

    @property
    def dt_s(self) -> float:
        return 1.0 / self.physics_hz


@dataclass(frozen=True, eq=False)
class Observations:
    """The centroids a throw yields: capture times ``t_s`` (N,), s since release; camera matrices
    ``P`` (N, 3, 4) of the camera that made each; the frame indices ``frame`` (N,)."""

    t_s: np.ndarray
    P: np.ndarray
    frame: np.ndarray

    def __len__(self) -> int:
        return int(self.t_s.size)


@dataclass(frozen=True, eq=False)
class ThrowBound:
    """One throw's bound: ``crossing_world`` (3,) the true crossing, ``t_P_s`` its time,
    ``observations`` the centroids counted (both cameras' together), ``last_frame`` the last frame
    counted, ``information_1px`` (6, 6) the Fisher information at 1 px, and ``G`` (2, 6) the
    crossing's (Y_P, Z_P) gradient w.r.t. theta, ``prior`` (prior name -> (6, 6) information)."""

    crossing_world: np.ndarray
    t_P_s: float
    observations: int
    last_frame: int
    information_1px: np.ndarray
    G: np.ndarray
    prior: dict[str, np.ndarray]

    def covariance(self, sigma_px: float, prior: str = "none") -> np.ndarray:
        """The (2, 2) bound on the crossing's (Y_P, Z_P) covariance, m^2, at ``sigma_px``."""
        return crossing_covariance(self.information_1px, self.G, sigma_px, self.prior[prior])


def throw_parameters(throw: Throw, g: float = GRAVITY_M_S2) -> np.ndarray:
    """theta (6,) = release point (m) and velocity at release (m/s), world frame."""
    return np.concatenate([throw.p0, velocity(throw, 0.0, g)])


def _positions(theta: np.ndarray, t_s: np.ndarray, g: float) -> np.ndarray:
    t = np.asarray(t_s, dtype=float)[:, None]
    return theta[:3] + theta[3:] * t + np.array([0.0, 0.0, -0.5 * g]) * t**2


def _crossing_step(theta: np.ndarray, X_P: float, settings: BoundSettings) -> tuple[float, int]:
    """(t_P, n): the crossing time and the physics step n (from n dt to (n + 1) dt) it falls in.

    The world's ball is at eq. 1-3 at every step, and ``judge.find_crossing`` takes the step with
    x(n dt) > X_P >= x((n + 1) dt)."""
    t_P = (X_P - theta[0]) / theta[3]
    return float(t_P), math.ceil(t_P / settings.dt_s) - 1


def observations(throw: Throw, window: CatchWindow, settings: BoundSettings = BoundSettings()) -> Observations:
    """The centroids of ``throw`` that can steer the arm before it crosses the catch plane.

    Raises
    ------
    ValueError
        If the throw never crosses the plane ahead of its release.
    """
    theta = throw_parameters(throw, settings.g)
    t_P = (window.X_P - theta[0]) / theta[3] if theta[3] != 0.0 else math.inf
    if not 0.0 < t_P <= settings.max_flight_s:
        raise ValueError(
            f"the throw does not cross X = {window.X_P} within {settings.max_flight_s:g} s: "
            f"release {throw.p0.tolist()}, vx {theta[3]:.3g} m/s"
        )
    t_P, crossing_step = _crossing_step(theta, window.X_P, settings)
    spf = round(settings.physics_hz / CAMERA_RATE_HZ)
    schedule = CommandSchedule(spf, latency_steps(settings.latency_s, settings.dt_s))
    frames = np.arange(crossing_step // spf + 1)
    # A frame counts when its command acts no later than the crossing step (lockstep: every answer
    # lands on its step) and it was captured ``cutoff_s`` before the crossing.
    frames = frames[[schedule.effect_step(int(k)) <= crossing_step for k in frames]]
    frames = frames[frames / CAMERA_RATE_HZ <= t_P - settings.cutoff_s]
    p = _positions(theta, frames / CAMERA_RATE_HZ, settings.g)
    width, height = CAMERA_SIZE
    lo, hi_u, hi_v = 0.5 + settings.margin_px, width - 1.5 - settings.margin_px, height - 1.5 - settings.margin_px
    t_s, P, frame = [], [], []
    for k, p_world in zip(frames, p):
        for cam in CAMERA_IDS:
            bounds = _CAMERAS[cam].sphere_bounds(p_world, BALL_RADIUS_M)
            if bounds is None:
                continue
            u0, v0, u1, v1 = bounds
            if u0 >= lo and v0 >= lo and u1 <= hi_u and v1 <= hi_v:
                t_s.append(k / CAMERA_RATE_HZ)
                P.append(_PROJECTIONS[cam])
                frame.append(k)
    return Observations(np.array(t_s, dtype=float), np.array(P).reshape(-1, 3, 4), np.array(frame, dtype=int))


def pixel_jacobian(theta: np.ndarray, t_s: np.ndarray, P: np.ndarray, g: float = GRAVITY_M_S2):
    """Projected ball centres ``uv`` (N, 2) px and their Jacobian ``H`` (N, 2, 6) = d uv / d theta
    for theta (6,) (release point m, velocity m/s, world frame), capture times ``t_s`` (N,) s since
    release and each observation's camera matrix ``P`` (N, 3, 4); gravity ``g`` along world -z.
    ValueError if the shapes disagree or a point is not in front of its camera."""
    theta = np.asarray(theta, dtype=float)
    t_s = np.asarray(t_s, dtype=float)
    P = np.asarray(P, dtype=float)
    if theta.shape != (6,) or t_s.ndim != 1 or P.shape != (t_s.size, 3, 4):
        raise ValueError(f"expected theta (6,), t_s (N,), P (N, 3, 4); got {theta.shape}, {t_s.shape}, {P.shape}")
    p = _positions(theta, t_s, g)
    h = np.einsum("nij,nj->ni", P[:, :, :3], p) + P[:, :, 3]
    depth = h[:, 2]
    if np.any(depth <= 0.0):
        raise ValueError(f"{int(np.sum(depth <= 0.0))} of {t_s.size} points are not in front of their camera")
    uv = h[:, :2] / depth[:, None]
    duv_dp = (P[:, :2, :3] - uv[:, :, None] * P[:, 2:3, :3]) / depth[:, None, None]
    # p(t) = p0 + v0 t + a t^2 / 2: dp/dtheta = [I, t I].
    return uv, np.concatenate([duv_dp, duv_dp * t_s[:, None, None]], axis=2)


def fisher_information(theta: np.ndarray, obs: Observations, sigma_px: float = 1.0, g: float = GRAVITY_M_S2):
    """Fisher information (6, 6) about theta of ``obs`` with independent Gaussian pixel noise of
    ``sigma_px`` per axis (> 0)."""
    if not sigma_px > 0:
        raise ValueError(f"sigma_px must be > 0 for an information, got {sigma_px}")
    _, H = pixel_jacobian(theta, obs.t_s, obs.P, g)
    return np.einsum("nki,nkj->ij", H, H) / sigma_px**2


def crossing_jacobian(theta: np.ndarray, X_P: float, g: float = GRAVITY_M_S2):
    """The crossing of X = X_P and its sensitivities to theta.

    Returns
    -------
    t_P : float
        Crossing time, s.
    p_world : ndarray, shape (3,)
        Crossing point (X_P, Y_P, Z_P), m.
    G : ndarray, shape (3, 6)
        d (t_P, Y_P, Z_P) / d theta: the crossing time moves with the throw too.
    """
    x0, y0, z0, vx, vy, vz = (float(v) for v in theta)
    if vx == 0.0:
        raise ValueError("vx = 0: the throw never crosses the plane")
    t_P = (X_P - x0) / vx
    dt = np.array([-1.0 / vx, 0.0, 0.0, -t_P / vx, 0.0, 0.0])
    dy = vy * dt + np.array([0.0, 1.0, 0.0, 0.0, t_P, 0.0])
    dz = (vz - g * t_P) * dt + np.array([0.0, 0.0, 1.0, 0.0, 0.0, t_P])
    p_world = np.array([X_P, y0 + vy * t_P, z0 + vz * t_P - 0.5 * g * t_P**2])
    return t_P, p_world, np.stack([dt, dy, dz])


def prior_information(theta: np.ndarray, window: CatchWindow, kind: str, g: float = GRAVITY_M_S2) -> np.ndarray:
    """Information (6, 6) of a Gaussian prior with the variances of the window's uniform draws.

    ``none``: zero. ``release``: the release point (uniform +- ``release_spread_m`` per axis,
    variance spread^2 / 3). ``window``: also the crossing (Y_P, Z_P) and the flight time t_P,
    uniform over the window's ranges, linearised at theta.
    """
    if kind not in PRIORS:
        raise ValueError(f"prior must be one of {', '.join(PRIORS)}, got {kind!r}")
    information = np.zeros((6, 6))
    if kind == "none":
        return information
    if window.release_in_ball:  # uniform in a ball of radius s: variance s^2 / 5 per axis
        release_var = window.release_spread_m**2 / 5.0
    else:
        release_var = window.release_spread_m**2 / 3.0
    information[:3, :3] = np.eye(3) / release_var
    if kind == "window":
        _, _, G = crossing_jacobian(theta, window.X_P, g)
        spans = (window.flight_s, window.y_m, window.z_m)
        for row, (lo, hi) in zip(G, spans):
            information += np.outer(row, row) / ((hi - lo) ** 2 / 12.0)
    return information


def crossing_covariance(information_1px: np.ndarray, G: np.ndarray, sigma_px: float, prior: np.ndarray | None = None):
    """``G (J / sigma^2 + prior)^-1 G^T``, the bound on the crossing's covariance, from the data's
    Fisher information ``J`` (6, 6) at 1 px, the gradient ``G`` (m, 6) of the predicted quantity
    (e.g. (Y_P, Z_P)) w.r.t. theta, the pixel noise per axis (>= 0; 0 gives 0) and a prior (6, 6)."""
    if not (math.isfinite(sigma_px) and sigma_px >= 0.0):
        raise ValueError(f"sigma_px must be a finite number >= 0, got {sigma_px}")
    G = np.asarray(G, dtype=float)
    if sigma_px == 0.0:
        return np.zeros((G.shape[0], G.shape[0]))
    information = np.asarray(information_1px, dtype=float) / sigma_px**2
    if prior is not None:
        information = information + prior
    covariance = G @ np.linalg.solve(information, G.T)
    return 0.5 * (covariance + covariance.T)


def catch_probability(covariance: np.ndarray, radius_m: float = CATCH_RADIUS_M) -> np.ndarray:
    """P(|e| <= radius) for a zero-mean 2-D Gaussian error e of the given covariance(s).

    Along the principal axes (sigmas s1 >= s2), P = integral over e1 in [-r, r] of
    N(e1; s1) erf(sqrt(r^2 - e1^2) / (s2 sqrt 2)); with e1 = r sin(phi) the integrand is smooth on
    [-pi/2, pi/2], and 96-point Gauss-Legendre quadrature gives it to ~1e-12. ``covariance`` is
    (..., 2, 2) in m^2, ``radius_m`` > 0; the result has shape (...).
    """
    covariance = np.asarray(covariance, dtype=float)
    if covariance.shape[-2:] != (2, 2):
        raise ValueError(f"expected covariances of shape (..., 2, 2), got {covariance.shape}")
    if not radius_m > 0:
        raise ValueError(f"radius_m must be > 0, got {radius_m}")
    eigenvalues = np.clip(np.linalg.eigvalsh(0.5 * (covariance + np.swapaxes(covariance, -1, -2))), 0.0, None)
    s2, s1 = np.sqrt(eigenvalues[..., 0]), np.sqrt(eigenvalues[..., 1])
    phi = 0.5 * np.pi * _NODES
    e1 = radius_m * np.sin(phi)
    half_chord = radius_m * np.cos(phi)
    out = np.ones(s1.shape)
    for index in np.ndindex(s1.shape):
        a, b = s1[index], s2[index]
        if a == 0.0:
            continue  # no error at all: always within the radius
        inner = np.ones_like(half_chord) if b == 0.0 else _erf(half_chord / (b * math.sqrt(2.0)))
        density = np.exp(-0.5 * (e1 / a) ** 2) / (a * math.sqrt(2.0 * math.pi))
        out[index] = float(np.sum(_WEIGHTS * density * inner * half_chord) * 0.5 * np.pi)
    return out


def throw_bound(throw: Throw, window: CatchWindow, settings: BoundSettings = BoundSettings()) -> ThrowBound:
    """The bound's ingredients for one throw (``ThrowBound``)."""
    obs = observations(throw, window, settings)
    theta = throw_parameters(throw, settings.g)
    t_P, p_world, G = crossing_jacobian(theta, window.X_P, settings.g)
    return ThrowBound(
        crossing_world=p_world,
        t_P_s=t_P,
        observations=len(obs),
        last_frame=int(obs.frame.max()) if len(obs) else -1,
        information_1px=fisher_information(theta, obs, 1.0, settings.g),
        G=G[1:],
        prior={kind: prior_information(theta, window, kind, settings.g) for kind in PRIORS},
    )


def window_bounds(
    throws: int = 200, seed: int = 1, window: Window = Window.STANDARD, settings: BoundSettings = BoundSettings()
) -> list[ThrowBound]:
    """``throw_bound`` of each of the run's seeded throws (``generate_throws``, as the world draws them)."""
    catch_window = WINDOWS[window]
    return [throw_bound(t, catch_window, settings) for t in generate_throws(throws, seed, catch_window)]


def arm_sigma_m(arm_miss_median_m: float) -> float:
    """Per-axis sigma of an isotropic 2-D Gaussian whose median radius is ``arm_miss_median_m``."""
    return arm_miss_median_m / _RAYLEIGH_MEDIAN


def _row(bounds: list[ThrowBound], sigma_px: float, arm_var_m2: float) -> str:
    cells = []
    rms = {}
    for prior in ("none", "release", "window"):
        covariances = np.array([b.covariance(sigma_px, prior) for b in bounds])
        cells.append(f"{100 * np.mean(catch_probability(covariances)):.1f} %")
        rms[prior] = 1e3 * np.sqrt(np.trace(covariances, axis1=1, axis2=2))
    covariances = np.array([b.covariance(sigma_px, "release") + arm_var_m2 * np.eye(2) for b in bounds])
    cells.append(f"{100 * np.mean(catch_probability(covariances)):.1f} %")
    for prior in ("none", "release"):
        cells.append(f"{np.median(rms[prior]):.2f} / {np.percentile(rms[prior], 95):.2f}")
    return f"| {sigma_px:g} px | " + " | ".join(cells) + " |"


def main(
    throws: int, seed: int, window: Window, sigmas: list[float], arm_miss_median_m: float, settings: BoundSettings
) -> int:
    bounds = window_bounds(throws, seed, window, settings)
    counts = np.array([b.observations for b in bounds])
    last = np.array([b.t_P_s - b.last_frame / CAMERA_RATE_HZ for b in bounds])
    print(
        f"{throws} throws, seed {seed}, {window.value} window; centroids counted per throw: "
        f"{counts.min()}-{counts.max()} (median {np.median(counts):g}); last frame counted "
        f"{1e3 * last.min():.0f}-{1e3 * last.max():.0f} ms before the crossing; catch radius "
        f"{1e3 * CATCH_RADIUS_M:g} mm; arm residual {1e3 * arm_miss_median_m:g} mm median"
    )
    print()
    print(
        "| centroid noise | caught: no prior | release prior | window prior | release prior + arm | "
        "RMS radius, no prior: median / p95 [mm] | release prior [mm] |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    arm_var = arm_sigma_m(arm_miss_median_m) ** 2
    for sigma_px in sigmas:
        print(_row(bounds, sigma_px, arm_var))
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--window", choices=[w.value for w in Window], default=Window.STANDARD.value)
    parser.add_argument("--throws", type=int, default=200, help="seeded throws (default 200)")
    parser.add_argument("--seed", type=int, default=1, help="throw seed (default 1)")
    parser.add_argument("--sigmas", type=float, nargs="+", default=[0.0, 0.5, 1.0, 2.0, 4.0], help="px per axis")
    parser.add_argument("--arm-miss-mm", type=float, default=0.9, help="the arm's median residual miss (mm)")
    parser.add_argument("--latency-ms", type=float, default=0.0, help="loop latency (default 0: the thesis's)")
    parser.add_argument("--cutoff-s", type=float, default=0.0, help="leave out frames this close to the crossing")
    args = parser.parse_args()
    try:
        if args.throws < 0 or any(not (math.isfinite(s) and s >= 0) for s in args.sigmas) or args.arm_miss_mm < 0:
            raise ValueError("--throws, --sigmas and --arm-miss-mm must be >= 0")
        bound_settings = BoundSettings(latency_s=1e-3 * args.latency_ms, cutoff_s=args.cutoff_s)
    except ValueError as exc:
        print(f"estimation_bound: {exc}", file=sys.stderr)
        sys.exit(2)
    sys.exit(main(args.throws, args.seed, Window(args.window), args.sigmas, 1e-3 * args.arm_miss_mm, bound_settings))
