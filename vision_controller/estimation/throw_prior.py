"""A Gaussian prior on the cell's throws (release point and velocity at the release, t = 0), from
what the cell's thrower is assumed to do, and the drag fit's start under it (``docs/catcher.md``,
"A prior on the cell's throws")."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vision_controller.estimation.regression import GRAVITY_M_S2

__all__ = ["ThrowPrior", "ThrowerAssumption", "prior_start", "throw_prior"]

# Gauss-Legendre nodes per drawn quantity: the moments of 1/t over the flight times are exact to
# ~1e-6 with five.
_NODES = 5


@dataclass(frozen=True)
class ThrowerAssumption:
    """What the cell's thrower is assumed to do, as the world's catch windows draw throws: a
    release point within ``release_spread_m`` of ``release_m`` per axis, a ball crossing X = ``X_P``
    inside ``y_m`` x ``z_m`` after ``flight_s``, each uniformly (m, s)."""

    release_m: tuple[float, float, float] = (0.0, 0.0, 1.0)
    release_spread_m: float = 0.1
    y_m: tuple[float, float] = (-0.8, 0.3)
    z_m: tuple[float, float] = (0.3, 1.4)
    flight_s: tuple[float, float] = (0.45, 0.8)
    X_P: float = -3.0

    def __post_init__(self) -> None:
        if not self.release_spread_m >= 0:
            raise ValueError(f"ThrowerAssumption.release_spread_m must be >= 0, got {self.release_spread_m}")
        for name in ("y_m", "z_m", "flight_s"):
            low, high = getattr(self, name)
            if not low <= high:
                raise ValueError(f"ThrowerAssumption.{name} must be (low, high), got {getattr(self, name)}")
        if not self.flight_s[0] > 0:
            raise ValueError(f"ThrowerAssumption.flight_s must be > 0, got {self.flight_s}")


@dataclass(frozen=True)
class ThrowPrior:
    """A Gaussian on the state at the release (t = 0): position (m) and velocity (m/s).

    ``mean`` (6,) and ``information`` (6, 6) (the inverse covariance), as tuples so settings holding
    a prior compare and hash; ``arrays`` gives them as numpy arrays.
    """

    mean: tuple[float, ...]
    information: tuple[tuple[float, ...], ...]

    def __post_init__(self) -> None:
        mean, information = np.asarray(self.mean, dtype=float), np.asarray(self.information, dtype=float)
        if mean.shape != (6,) or information.shape != (6, 6):
            raise ValueError(
                f"ThrowPrior: expected mean (6,), information (6, 6), got {mean.shape}, {information.shape}"
            )
        if not (np.all(np.isfinite(mean)) and np.allclose(information, information.T)):
            raise ValueError("ThrowPrior: mean must be finite and information symmetric")
        if not np.all(np.linalg.eigvalsh(information) > 0):
            raise ValueError("ThrowPrior: information must be positive definite")

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.mean), np.array(self.information)


def throw_prior(assumption: ThrowerAssumption = ThrowerAssumption(), broaden: float = 1.0, g: float = GRAVITY_M_S2):
    """The Gaussian with the moments of the throws ``assumption`` draws (the release point per axis,
    the crossing and the flight time uniform; velocity solved in vacuum, as eq. 1-3 do), its
    standard deviations times ``broaden`` (a thrower a little off its assumption, and air).

    Returns
    -------
    ThrowPrior

    Raises
    ------
    ValueError
        If ``broaden`` is not > 0.
    """
    if not broaden > 0:
        raise ValueError(f"throw_prior: broaden must be > 0, got {broaden}")
    x, w = np.polynomial.legendre.leggauss(_NODES)
    w = w / 2.0

    def uniform(low: float, high: float):
        return 0.5 * (low + high) + 0.5 * (high - low) * x, w

    a = assumption
    axes = [uniform(c - a.release_spread_m, c + a.release_spread_m) for c in a.release_m]
    axes += [uniform(*a.y_m), uniform(*a.z_m), uniform(*a.flight_s)]
    grids = np.meshgrid(*[n for n, _ in axes], indexing="ij")
    weight = np.prod(np.meshgrid(*[w for _, w in axes], indexing="ij"), axis=0).ravel()
    x0, y0, z0, y_c, z_c, t_c = (grid.ravel() for grid in grids)
    state = np.column_stack([x0, y0, z0, (a.X_P - x0) / t_c, (y_c - y0) / t_c, (z_c - z0 + 0.5 * g * t_c**2) / t_c])
    mean = weight @ state
    centred = state - mean
    covariance = broaden**2 * np.einsum("n,ni,nj->ij", weight, centred, centred)
    information = np.linalg.inv(covariance)
    information = 0.5 * (information + information.T)
    return ThrowPrior(tuple(mean.tolist()), tuple(tuple(row) for row in information.tolist()))


def prior_start(
    prior: ThrowPrior, t_s: np.ndarray, P: np.ndarray, uv: np.ndarray, sigma_px: float, g: float = GRAVITY_M_S2
) -> np.ndarray | None:
    """The release state (6,) that best fits the rays in vacuum under ``prior`` (a linear MAP:
    each ray's two equations linear in the state, divided by the point's depth so they are pixels,
    weighed by ``sigma_px``, with the prior's), the drag fit's start from few rays.

    ``t_s`` (N,) since the release, ``P`` (N, 3, 4), ``uv`` (N, 2), already checked. None when a
    fitted point is behind its camera.
    """
    mean, information = prior.arrays()
    A = np.zeros((len(t_s), 3, 6))
    A[:, :, :3] = np.eye(3)
    A[:, :, 3:] = t_s[:, None, None] * np.eye(3)
    gravity = np.zeros((len(t_s), 3))
    gravity[:, 2] = -0.5 * g * t_s**2
    rows = uv[:, :, None] * P[:, 2:3, :] - P[:, :2, :]  # u p3 - p1, v p3 - p2: zero on the ball
    lhs = np.einsum("nij,njk->nik", rows[:, :, :3], A)
    rhs = -(np.einsum("nij,nj->ni", rows[:, :, :3], gravity) + rows[:, :, 3])
    state = mean
    for _ in range(3):  # the depths from the last iterate (the prior's mean first)
        X = np.einsum("nij,j->ni", A, state) + gravity
        depth = np.einsum("nj,nj->n", P[:, 2, :3], X) + P[:, 2, 3]
        if np.any(depth <= 0):
            return None
        scale = 1.0 / (depth * sigma_px)
        J = (lhs * scale[:, None, None]).reshape(-1, 6)
        r = (rhs * scale[:, None]).reshape(-1)
        state = np.linalg.solve(J.T @ J + information, J.T @ r + information @ mean)
    return state
