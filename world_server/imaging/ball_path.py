"""The ball's free flight at any instant of a throw, for exposures that fall between physics steps:
eq. 1-3 in vacuum, a fine RK4 track with drag; the ball is held at its release point before it."""

from __future__ import annotations

import numpy as np

from world_server.cell.throws import Throw, position, velocity
from world_server.physics.drag import rk4_flight

__all__ = ["BallPath"]

# With drag the track is integrated in steps this long and interpolated linearly: the chord of a
# 1 ms arc is off by a g dt^2 / 8, about a micrometre.
_TRACK_STEP_S = 1e-3


class BallPath:
    """Where the ball is at time ``t_s`` after release, free of any contact.

    Parameters
    ----------
    throw : Throw
        The release state.
    drag_k_per_m : float or None
        The throw's drag coefficient (1/m); None in vacuum.
    duration_s : float
        How long after release positions are asked for (later ones are extrapolated).
    """

    def __init__(self, throw: Throw, drag_k_per_m: float | None, duration_s: float = 3.0) -> None:
        self.throw, self.drag_k_per_m = throw, drag_k_per_m
        self._track = None
        if drag_k_per_m is not None:
            steps = int(np.ceil(duration_s / _TRACK_STEP_S))
            p, _ = rk4_flight(throw.p0, velocity(throw, 0.0), drag_k_per_m, _TRACK_STEP_S, steps)
            self._track = np.vstack([throw.p0[None, :], p])

    def at(self, t_s: float) -> np.ndarray:
        """The ball centre (3,), world frame, at ``t_s`` s since release (at release before it)."""
        t = max(float(t_s), 0.0)
        if self._track is None:
            return position(self.throw, t)
        i = min(int(t / _TRACK_STEP_S), len(self._track) - 2)
        f = t / _TRACK_STEP_S - i
        return (1.0 - f) * self._track[i] + f * self._track[i + 1]
