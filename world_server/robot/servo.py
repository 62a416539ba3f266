"""The arm's joint servo: each joint moves toward its target no faster than its axis speed."""

from __future__ import annotations

import numpy as np

__all__ = ["step_toward", "check_target"]


def step_toward(q: np.ndarray, q_target: np.ndarray, speed_rad_s: np.ndarray, dt_s: float) -> np.ndarray:
    """Joint angles after ``dt_s`` of moving from ``q`` toward ``q_target`` at most at ``speed_rad_s``."""
    max_step = np.asarray(speed_rad_s) * dt_s
    return q + np.clip(q_target - q, -max_step, max_step)


def check_target(q_deg: np.ndarray, limits_rad: np.ndarray) -> str | None:
    """Why a commanded pose (degrees) must not be executed, or None when it may be."""
    q_deg = np.asarray(q_deg, dtype=float)
    if q_deg.shape != (len(limits_rad),):
        return f"expected {len(limits_rad)} joint angles, got shape {q_deg.shape}"
    if not np.all(np.isfinite(q_deg)):
        return "non-finite joint angle"
    q = np.deg2rad(q_deg)
    low, high = limits_rad[:, 0], limits_rad[:, 1]
    outside = np.nonzero((q < low) | (q > high))[0]
    if outside.size:
        j = int(outside[0])
        return (
            f"joint {j + 1} at {q_deg[j]:.3f} deg is outside [{np.rad2deg(low[j]):.1f}, {np.rad2deg(high[j]):.1f}] deg"
        )
    return None
