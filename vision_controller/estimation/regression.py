"""System identification of a throw from triangulated samples (thesis 6.1, eq. 13-31), angles
inverted with their signs (``docs/catcher.md``, the thesis's regression)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "GRAVITY_M_S2",
    "MIN_OBSERVATIONS",
    "MIN_SAMPLES",
    "ThrowEstimate",
    "identify",
    "identify_from_rays",
    "ray_observations",
]

GRAVITY_M_S2 = 9.82  # thesis eq. 3

# Two samples fit the two parameters per axis exactly, leaving nothing to check the fit against;
# from three on, residual_rms_m says whether the samples agree with one throw.
MIN_SAMPLES = 3
# identify_from_rays: 6 unknowns, two equations per image observation; 6 observations leave some
# redundancy to average over.
MIN_OBSERVATIONS = 6


@dataclass(frozen=True)
class ThrowEstimate:
    """The parameters of eq. 1-3 identified from ``samples`` samples.

    ``x0, y0, z0`` (m) are the position at t = 0 of the clock the samples were timed on,
    ``v0`` (m/s) the speed, ``theta`` (rad) the elevation above the horizontal plane and ``phi``
    (rad) the heading in it, as in eq. 1-3. ``residual_rms_m`` is the root mean square distance
    between the samples and the fitted trajectory at their times. When the ball has no horizontal
    speed, ``phi`` is arbitrary: it then does not affect the trajectory.
    """

    x0: float
    y0: float
    z0: float
    v0: float
    theta: float
    phi: float
    samples: int
    residual_rms_m: float

    def position(self, t_s: float | np.ndarray, g: float = GRAVITY_M_S2) -> np.ndarray:
        """Eq. 1-3 at time(s) ``t_s``: shape (3,) for a scalar, ``t_s.shape + (3,)`` otherwise."""
        t_s = np.asarray(t_s, dtype=float)
        horizontal = self.v0 * np.cos(self.theta)
        X = -horizontal * np.sin(self.phi) * t_s + self.x0
        Y = -horizontal * np.cos(self.phi) * t_s + self.y0
        Z = self.v0 * np.sin(self.theta) * t_s - 0.5 * g * t_s**2 + self.z0
        return np.stack([X, Y, Z], axis=-1)


def identify(t_s: np.ndarray, p_world: np.ndarray, g: float = GRAVITY_M_S2) -> ThrowEstimate | None:
    """Fit eq. 1-3 to the samples ``p_world[k]`` taken at times ``t_s[k]`` (eq. 16).

    Parameters
    ----------
    t_s : array-like, shape (N,)
        Capture times, s. They are the real times, so gaps from lost frames are fine; their zero
        is the model's t = 0, the instant ``x0, y0, z0`` refer to (keep them small, e.g. relative
        to the first sample, not epoch time, or ``[1, t]`` loses all precision).
    p_world : array-like, shape (N, 3)
        Triangulated ball centres in the world frame, m.
    g : float
        Gravitational acceleration, m/s^2.

    Returns
    -------
    ThrowEstimate or None
        The least-squares estimate; None with fewer than ``MIN_SAMPLES`` samples or when all
        samples share one time, so no speed can be identified.

    Raises
    ------
    ValueError
        If the shapes are wrong or disagree, or the inputs hold non-finite values.
    """
    t_s = np.asarray(t_s, dtype=float)
    p_world = np.asarray(p_world, dtype=float)
    if t_s.ndim != 1:
        raise ValueError(f"t_s: expected shape (N,), got {t_s.shape}")
    if p_world.ndim != 2 or p_world.shape[1] != 3:
        raise ValueError(f"p_world: expected shape (N, 3), got {p_world.shape}")
    if p_world.shape[0] != t_s.shape[0]:
        raise ValueError(f"t_s and p_world: expected one time per sample, got {t_s.shape} and {p_world.shape}")
    if not (np.all(np.isfinite(t_s)) and np.all(np.isfinite(p_world))):
        raise ValueError("t_s and p_world: expected finite values")
    n = t_s.shape[0]
    if n < MIN_SAMPLES:
        return None

    y = p_world + np.outer(0.5 * g * t_s**2, [0.0, 0.0, 1.0])
    Phi = np.column_stack([np.ones(n), t_s])
    vartheta, _, rank, _ = np.linalg.lstsq(Phi, y, rcond=None)
    if rank < 2:
        return None
    residual = y - Phi @ vartheta
    return _estimate_from_state(vartheta.reshape(-1), n, float(np.sqrt(np.mean(np.sum(residual**2, axis=1)))))


def _estimate_from_state(state: np.ndarray, samples: int, residual_rms_m: float) -> ThrowEstimate:
    (x0, y0, z0), (a, b, c) = state[:3], state[3:]
    return ThrowEstimate(
        x0=float(x0),
        y0=float(y0),
        z0=float(z0),
        v0=float(np.sqrt(a**2 + b**2 + c**2)),
        theta=float(np.arctan2(c, np.hypot(a, b))),
        phi=float(np.arctan2(-a, -b)),
        samples=samples,
        residual_rms_m=residual_rms_m,
    )


def identify_from_rays(
    t_s: np.ndarray,
    P: np.ndarray,
    uv: np.ndarray,
    g: float = GRAVITY_M_S2,
    iterations: int = 3,
    min_observations: int = MIN_OBSERVATIONS,
) -> ThrowEstimate | None:
    """Fit eq. 1-3 straight to image observations, without triangulating first.

    Beyond the thesis: every detection, from either camera, is one ray the ball was on at its
    time. Each gives two equations linear in (x0, y0, z0, a, b, c) (the cross product of the
    pixel with ``P @ X(t)``), so the whole throw is one linear least-squares problem in which a
    frame seen by only one camera still counts, and each camera's pixel error is weighed as such
    (rows are divided by the point's depth from the previous iterate, making the residual the
    reprojection error in pixels) instead of through a triangulated point whose depth error
    grows with the square of the distance.

    Parameters
    ----------
    t_s : array-like, shape (N,)
        Capture time of each observation, s (small, as in ``identify``).
    P : array-like, shape (N, 3, 4)
        The projection matrix of the camera that made each observation.
    uv : array-like, shape (N, 2)
        The ball's centroid in that camera, pixels.
    g : float
        Gravitational acceleration, m/s^2.
    iterations : int
        Depth re-weightings of the linear system.
    min_observations : int
        Fewer observations give None (at least 3: six unknowns, two equations each).

    Returns
    -------
    ThrowEstimate or None
        The estimate (``samples`` = N observations, ``residual_rms_m`` = RMS distance from the
        fitted positions to their rays); None with fewer than ``min_observations`` observations
        or when they do not determine the throw (rank < 6, or a fitted point behind a camera).

    Raises
    ------
    ValueError
        If the shapes disagree or a value is not finite.
    """
    t_s, P, uv = ray_observations(t_s, P, uv)
    n = t_s.shape[0]
    if n < max(min_observations, 3):
        return None

    # X(t) = A(t) @ state + gravity(t), with state = (x0, y0, z0, a, b, c).
    A = np.zeros((n, 3, 6))
    A[:, :, :3] = np.eye(3)
    A[:, :, 3:] = t_s[:, None, None] * np.eye(3)
    gravity = np.zeros((n, 3))
    gravity[:, 2] = -0.5 * g * t_s**2
    # Rows u * p3 - p1 and v * p3 - p2 vanish on the point's homogeneous coordinates.
    rows = uv[:, :, None] * P[:, 2:3, :] - P[:, :2, :]  # (n, 2, 4)
    lhs = np.einsum("nij,njk->nik", rows[:, :, :3], A)  # (n, 2, 6)
    rhs = -(np.einsum("nij,nj->ni", rows[:, :, :3], gravity) + rows[:, :, 3])  # (n, 2)
    weight = np.ones(n)
    for _ in range(iterations):
        state, _, rank, _ = np.linalg.lstsq(
            (lhs * weight[:, None, None]).reshape(-1, 6), (rhs * weight[:, None]).reshape(-1), rcond=None
        )
        if rank < 6:
            return None
        X = np.einsum("nij,j->ni", A, state) + gravity
        depth = np.einsum("nj,nj->n", P[:, 2, :3], X) + P[:, 2, 3]
        if np.any(depth <= 0):
            return None
        weight = 1.0 / depth
    # Metric residual: the distance of each fitted position from its observation's ray.
    M_inv = np.linalg.inv(P[:, :, :3])
    centres = -np.einsum("nij,nj->ni", M_inv, P[:, :, 3])
    directions = np.einsum("nij,nj->ni", M_inv, np.column_stack([uv, np.ones(n)]))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    offsets = X - centres
    off_ray = offsets - np.einsum("ni,ni->n", offsets, directions)[:, None] * directions
    return _estimate_from_state(state, n, float(np.sqrt(np.mean(np.sum(off_ray**2, axis=1)))))


def ray_observations(t_s, P, uv) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The observations of a ray fit as float arrays, checked: times ``(N,)``, each observation's
    camera matrix ``(N, 3, 4)`` and pixel ``(N, 2)``.

    Raises
    ------
    ValueError
        If the shapes disagree or a value is not finite.
    """
    t_s = np.asarray(t_s, dtype=float)
    P = np.asarray(P, dtype=float)
    uv = np.asarray(uv, dtype=float)
    if t_s.ndim != 1:
        raise ValueError(f"t_s: expected shape (N,), got {t_s.shape}")
    n = t_s.shape[0]
    if P.shape != (n, 3, 4):
        raise ValueError(f"P: expected shape ({n}, 3, 4), got {P.shape}")
    if uv.shape != (n, 2):
        raise ValueError(f"uv: expected shape ({n}, 2), got {uv.shape}")
    if not (np.all(np.isfinite(t_s)) and np.all(np.isfinite(P)) and np.all(np.isfinite(uv))):
        raise ValueError("t_s, P and uv: expected finite values")
    return t_s, P, uv
