"""Where and when the identified throw crosses the catch plane X = X_P (thesis 6.2, eq. 32-34)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vision_controller.estimation.regression import GRAVITY_M_S2, ThrowEstimate

__all__ = ["CATCH_PLANE_X_M", "Crossing", "predict_crossing"]

CATCH_PLANE_X_M = -3.0  # thesis 6.2


@dataclass(frozen=True)
class Crossing:
    """The predicted crossing: time ``t_P`` (s, on the clock of the identified samples) at which
    the ball centre reaches the plane X = ``X_P``, at ``Y_P``, ``Z_P`` (m, world frame)."""

    t_P: float
    X_P: float
    Y_P: float
    Z_P: float

    @property
    def point(self) -> np.ndarray:
        """The crossing point ``[X_P, Y_P, Z_P]`` in the world frame, metres."""
        return np.array([self.X_P, self.Y_P, self.Z_P])


def predict_crossing(estimate: ThrowEstimate, X_P: float = CATCH_PLANE_X_M, g: float = GRAVITY_M_S2) -> Crossing | None:
    """Eq. 32-34: when and where the throw ``estimate`` reaches the plane X = ``X_P``.

    Parameters
    ----------
    estimate : ThrowEstimate
        The identified throw (eq. 1-3).
    X_P : float
        The catch plane's world X, m.
    g : float
        Gravitational acceleration, m/s^2.

    Returns
    -------
    Crossing or None
        None when the ball does not reach the plane after t = 0 of its clock: it moves parallel
        to the plane or away from it (``t_P <= 0`` or not finite). Whether ``t_P`` is still ahead
        of the present, and whether the point is reachable, is for the caller to judge: a throw
        nearly parallel to the plane gives a finite crossing far in the future and far below the
        floor.
    """
    horizontal = estimate.v0 * np.cos(estimate.theta)
    speed_x = -horizontal * np.sin(estimate.phi)
    # A zero or tiny speed_x yields inf/NaN or overflow here; the finiteness checks turn that
    # into None instead of a warning.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t_P = np.float64(X_P - estimate.x0) / speed_x  # eq. 32
        if not np.isfinite(t_P) or t_P <= 0.0:
            return None
        Y_P = -horizontal * np.cos(estimate.phi) * t_P + estimate.y0  # eq. 33
        Z_P = estimate.v0 * np.sin(estimate.theta) * t_P - 0.5 * g * t_P**2 + estimate.z0  # eq. 34
    if not (np.isfinite(Y_P) and np.isfinite(Z_P)):
        return None
    return Crossing(t_P=float(t_P), X_P=float(X_P), Y_P=float(Y_P), Z_P=float(Z_P))
