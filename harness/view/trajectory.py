"""The ball's path as the controller identified it: thesis eq. 1-3, or the same throw with drag
(docs/harness.md#the-identified-path)."""

from __future__ import annotations

import math

import numpy as np

from world_server.cell.layout import BALL_RADIUS_M, GRAVITY_M_S2
from world_server.physics.drag import rk4_step

__all__ = ["DRAG_STEP_S", "PATH_STEP_S", "path_ahead", "positions", "release_state"]

DRAG_STEP_S = 1e-3  # RK4 step: the drag term changes the path by far less than a millimetre per step
PATH_STEP_S = 0.01  # spacing of the drawn path ahead (about 10 cm at throwing speeds)


def release_state(estimate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position (m) and velocity (m/s) of an identified throw at the time its estimate refers to.

    Parameters
    ----------
    estimate : array-like, shape (6,)
        ``[x0, y0, z0, v0, theta, phi]`` (m, m, m, m/s, rad, rad), thesis eq. 1-3.

    Returns
    -------
    p0_world, v0_world : ndarray, shape (3,) each
    """
    estimate = np.asarray(estimate, dtype=float)
    if estimate.shape != (6,):
        raise ValueError(f"estimate: expected shape (6,) [x0, y0, z0, v0, theta, phi], got {estimate.shape}")
    x0, y0, z0, v0, theta, phi = estimate
    horizontal = v0 * math.cos(theta)
    return np.array([x0, y0, z0]), np.array(
        [-horizontal * math.sin(phi), -horizontal * math.cos(phi), v0 * math.sin(theta)]
    )


def positions(
    estimate: np.ndarray,
    t_s: np.ndarray,
    *,
    t0_s: float = 0.0,
    drag_k_per_m: float | None = None,
    g: float = GRAVITY_M_S2,
) -> np.ndarray:
    """The ball centre (world, m) of an identified throw at the times ``t_s``.

    Parameters
    ----------
    estimate : array-like, shape (6,)
        ``[x0, y0, z0, v0, theta, phi]``, as in ``ControllerTrace.estimate``: the state at ``t0_s``.
    t_s : array-like, shape (N,)
        Non-decreasing times (s since release), none before ``t0_s`` when ``drag_k_per_m`` is given.
    t0_s : float
        The time the estimate's state refers to (s since release).
    drag_k_per_m : float, optional
        ``k`` of ``a = g - k |v| v`` (1/m); None or 0 for eq. 1-3.
    g : float
        Gravitational acceleration (m/s^2).

    Returns
    -------
    p_world : ndarray, shape (N, 3)

    Raises
    ------
    ValueError
        For a wrong shape, or times out of order (or before ``t0_s``, with drag).
    """
    p0, v0 = release_state(estimate)
    t_s = np.asarray(t_s, dtype=float)
    if t_s.ndim != 1:
        raise ValueError(f"t_s: expected shape (N,), got {t_s.shape}")
    if np.any(np.diff(t_s) < 0):
        raise ValueError("t_s: expected non-decreasing times")
    if not drag_k_per_m:
        dt = t_s - t0_s
        return p0 + np.outer(dt, v0) + np.outer(0.5 * dt**2, [0.0, 0.0, -g])
    if t_s.size and t_s[0] < t0_s:
        raise ValueError(f"t_s: the drag model starts at t0 = {t0_s:.3f} s, got t = {t_s[0]:.3f} s")
    out = np.empty((t_s.size, 3))
    p, v, t = p0, v0, t0_s
    for i, target in enumerate(t_s):
        # Equal substeps land exactly on each requested time, whatever the spacing of t_s.
        steps = math.ceil((target - t) / DRAG_STEP_S - 1e-9)
        for _ in range(steps):
            p, v = rk4_step(p, v, k_per_m=drag_k_per_m, dt_s=(target - t) / steps, g=g)
        t = target
        out[i] = p
    return out


def path_ahead(
    estimate: np.ndarray,
    t_from_s: float,
    *,
    t_to_s: float | None = None,
    horizon_s: float = 1.0,
    t0_s: float = 0.0,
    drag_k_per_m: float | None = None,
    g: float = GRAVITY_M_S2,
) -> np.ndarray:
    """The identified path from ``t_from_s`` on: up to ``t_to_s`` (the predicted grasp) when given,
    otherwise for ``horizon_s`` or until the ball would touch the floor, whichever comes first.

    Returns
    -------
    p_world : ndarray, shape (N, 3), N >= 2
        Points ``PATH_STEP_S`` apart, the last one exactly at the end.
    """
    end = t_to_s if t_to_s is not None and t_to_s > t_from_s else t_from_s + horizon_s
    count = max(2, math.ceil((end - t_from_s) / PATH_STEP_S) + 1)
    path = positions(estimate, np.linspace(t_from_s, end, count), t0_s=t0_s, drag_k_per_m=drag_k_per_m, g=g)
    if t_to_s is None:
        below = np.flatnonzero(path[:, 2] < BALL_RADIUS_M)
        if below.size:
            path = path[: max(2, below[0] + 1)]
    return path
