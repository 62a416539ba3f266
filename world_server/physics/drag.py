"""The ball in air: quadratic drag ``a = g - k |v| v``, each throw's drag coefficient, and the RK4
integration of its free flight. Derivation, accuracy and sources: docs/lab.md ("The ball in air").
"""

from __future__ import annotations

import math

import numpy as np

from world_server.cell.layout import BALL_RADIUS_M, GRAVITY_M_S2
from world_server.cell.profile import DRAG_CD_SPREAD

__all__ = [
    "AIR_DENSITY_KG_M3",
    "BALL_MASS_KG",
    "DRAG_CD",
    "acceleration",
    "draw_drag_k",
    "drag_k_per_m",
    "rk4_flight",
    "rk4_step",
]

AIR_DENSITY_KG_M3 = 1.2  # dry air at about 20 C, sea level
BALL_MASS_KG = 0.057  # a tennis ball (ITF: 56.0-59.4 g), the size of the thesis's r = 3 cm ball
DRAG_CD = 0.47  # smooth sphere, subcritical Reynolds number (Re ~ 2e4 at 6 m/s)


def drag_k_per_m(
    cd: float = DRAG_CD,
    rho_kg_m3: float = AIR_DENSITY_KG_M3,
    radius_m: float = BALL_RADIUS_M,
    mass_kg: float = BALL_MASS_KG,
) -> float:
    """The drag coefficient ``k = rho Cd A / (2 m)`` of ``a = g - k |v| v``.

    Parameters
    ----------
    cd : float
        Drag coefficient of the sphere (dimensionless).
    rho_kg_m3 : float
        Air density.
    radius_m, mass_kg : float
        The ball's radius and mass.

    Returns
    -------
    k : float
        In 1/m; 0.0140 for the nominal tennis ball.
    """
    return rho_kg_m3 * cd * math.pi * radius_m**2 / (2.0 * mass_kg)


def draw_drag_k(seed: int, throw_id: int, spread: float = DRAG_CD_SPREAD) -> float:
    """One throw's true drag coefficient k (1/m): Cd uniform in ``(1 +- spread) DRAG_CD``.

    Seeded by ``(seed, throw_id)`` on a stream of its own, so a throw's drag depends neither on the
    throws before it nor on the measurement noise.

    Raises
    ------
    ValueError
        If ``spread`` is not in [0, 1).
    """
    if not (math.isfinite(spread) and 0.0 <= spread < 1.0):
        raise ValueError(f"drag spread must be in [0, 1), got {spread}")
    u = np.random.default_rng([seed, throw_id, 0xD4A6]).uniform(-1.0, 1.0)
    return drag_k_per_m(DRAG_CD * (1.0 + spread * float(u)))


def acceleration(v_world: np.ndarray, k_per_m: float, g: float = GRAVITY_M_S2) -> np.ndarray:
    """``g - k |v| v`` (m/s^2), world frame with z up.

    Parameters
    ----------
    v_world : array-like, shape (..., 3)
        Ball velocity (m/s).
    k_per_m : float
        Drag coefficient (1/m); 0 gives vacuum.
    g : float
        Gravity (m/s^2), acting along -z.
    """
    v = np.asarray(v_world, dtype=float)
    a = -k_per_m * np.linalg.norm(v, axis=-1, keepdims=True) * v
    a[..., 2] -= g
    return a


def rk4_flight(
    p_world: np.ndarray, v_world: np.ndarray, k_per_m: float, dt_s: float, steps: int, g: float = GRAVITY_M_S2
) -> tuple[np.ndarray, np.ndarray]:
    """The ball's free flight over ``steps`` classic RK4 steps of ``dt_s``, in one call.

    Parameters
    ----------
    p_world, v_world : array-like, shape (3,)
        Position (m) and velocity (m/s) now.
    k_per_m : float
        Drag coefficient (1/m).
    dt_s : float
        Step (s); negative integrates backwards.
    steps : int
        How many steps.
    g : float
        Gravity (m/s^2).

    Returns
    -------
    p_world, v_world : ndarray, shape (steps, 3)
        The state after each step. Exact (to rounding) in vacuum, where the motion is a polynomial.
    """
    # Plain floats: for a 3-vector, numpy's per-call overhead is most of the cost of a step.
    x, y, z = (float(c) for c in p_world)
    u, v, w = (float(c) for c in v_world)
    k, h, half = float(k_per_m), float(dt_s), 0.5 * float(dt_s)
    out = np.empty((steps, 6))
    for n in range(steps):
        s1 = k * math.sqrt(u * u + v * v + w * w)
        a1u, a1v, a1w = -s1 * u, -s1 * v, -s1 * w - g
        u2, v2, w2 = u + half * a1u, v + half * a1v, w + half * a1w
        s2 = k * math.sqrt(u2 * u2 + v2 * v2 + w2 * w2)
        a2u, a2v, a2w = -s2 * u2, -s2 * v2, -s2 * w2 - g
        u3, v3, w3 = u + half * a2u, v + half * a2v, w + half * a2w
        s3 = k * math.sqrt(u3 * u3 + v3 * v3 + w3 * w3)
        a3u, a3v, a3w = -s3 * u3, -s3 * v3, -s3 * w3 - g
        u4, v4, w4 = u + h * a3u, v + h * a3v, w + h * a3w
        s4 = k * math.sqrt(u4 * u4 + v4 * v4 + w4 * w4)
        a4u, a4v, a4w = -s4 * u4, -s4 * v4, -s4 * w4 - g
        x += h / 6.0 * (u + 2.0 * u2 + 2.0 * u3 + u4)
        y += h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
        z += h / 6.0 * (w + 2.0 * w2 + 2.0 * w3 + w4)
        u += h / 6.0 * (a1u + 2.0 * a2u + 2.0 * a3u + a4u)
        v += h / 6.0 * (a1v + 2.0 * a2v + 2.0 * a3v + a4v)
        w += h / 6.0 * (a1w + 2.0 * a2w + 2.0 * a3w + a4w)
        out[n] = x, y, z, u, v, w
    return out[:, :3], out[:, 3:]


def rk4_step(
    p_world: np.ndarray, v_world: np.ndarray, k_per_m: float, dt_s: float, g: float = GRAVITY_M_S2
) -> tuple[np.ndarray, np.ndarray]:
    """The ball's (position, velocity) after ``dt_s`` of free flight: one step of ``rk4_flight``.

    Parameters
    ----------
    p_world, v_world : array-like, shape (3,)
        Position (m) and velocity (m/s) now.
    k_per_m : float
        Drag coefficient (1/m).
    dt_s : float
        Step (s).
    g : float
        Gravity (m/s^2).

    Returns
    -------
    p_world, v_world : ndarray, shape (3,)
        The state ``dt_s`` later.
    """
    p, v = rk4_flight(p_world, v_world, k_per_m, dt_s, 1, g)
    return p[0], v[0]
