"""The ball in air: quadratic drag ``a = g - k |v| v`` and its integration (issue 11, part 1).

``k = rho Cd A / (2 m)`` (1/m) with the ball's cross-section ``A = pi r^2``. Each throw draws its
own drag coefficient around the nominal one (seeded), so a catcher must estimate it. The world
integrates the ball's free flight itself with classic RK4 at the physics rate and writes the state
into Bullet, which takes over once anything touches the ball (``sim.Lab``); RK4's local error at
these step sizes is ~1e-13 m, far below the 0.5 mm the tests allow against a tight reference.
Sources and assumptions of the constants: ``docs/lab.md``.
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


def rk4_step(
    p_world: np.ndarray, v_world: np.ndarray, k_per_m: float, dt_s: float, g: float = GRAVITY_M_S2
) -> tuple[np.ndarray, np.ndarray]:
    """The ball's (position, velocity) after ``dt_s`` of free flight, by one classic RK4 step.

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
        The state ``dt_s`` later. Exact (to rounding) in vacuum, where the motion is a polynomial.
    """
    p = np.asarray(p_world, dtype=float)
    v = np.asarray(v_world, dtype=float)
    a1 = acceleration(v, k_per_m, g)
    v2 = v + 0.5 * dt_s * a1
    a2 = acceleration(v2, k_per_m, g)
    v3 = v + 0.5 * dt_s * a2
    a3 = acceleration(v3, k_per_m, g)
    v4 = v + dt_s * a3
    a4 = acceleration(v4, k_per_m, g)
    p_next = p + dt_s / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
    v_next = v + dt_s / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return p_next, v_next
