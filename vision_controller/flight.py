"""The ball's flight in air: quadratic drag, integrated with fixed-step RK4 and its sensitivities.

Beyond the thesis (whose ball flies in vacuum, eq. 1-3): a ball in air decelerates along its
velocity, ``a = g - k |v| v`` with ``g = (0, 0, -9.82)`` m/s^2 and the drag coefficient
``k = rho Cd A / (2 m)`` (1/m; about 0.014 for the lab's 60 mm, 57 g ball). The ODE has no closed
form, so it is integrated on a fixed grid with classical RK4, together with its variational
equations: the sensitivity ``S = d(p, v)(t) / d(p_ref, v_ref, k)`` (6 x 7) follows
``S' = A(v) S + B(v)`` with ``A = [[0, I], [0, -k (|v| I + v v^T / |v|)]]`` and ``B`` the k column
``[0; -|v| v]``. A fit then gets its Jacobian exactly from the same integration (no finite
differences), and a prediction its covariance.

Between grid nodes, every quantity is a cubic Hermite interpolant of the nodes' values and the
ODE's derivatives there. The flight is smooth on the scale of a grid step (drag changes the
velocity by under 1 % per 1/30 s), so RK4 and the interpolant stay within micrometres of a tight
``scipy.integrate.solve_ivp`` solution over a throw (tests/test_catcher_flight.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .identification import GRAVITY_M_S2

__all__ = ["STATE_SIZE", "FlightSolution", "crossing_times", "integrate"]

STATE_SIZE = 7  # p_ref (3), v_ref (3), k: the parameters a flight depends on

_N = 6 + 6 * STATE_SIZE  # p, v and their sensitivities, flattened


def _derivative(y: np.ndarray, k: float, g: float) -> np.ndarray:
    """dy/dt of the augmented state ``y`` (48,): p, v, dp/dstate (3x7), dv/dstate (3x7)."""
    v = y[3:6]
    S_v = y[27:].reshape(3, STATE_SIZE)
    speed = float(np.sqrt(v @ v))
    out = np.empty(_N)
    out[0:3] = v
    out[3:6] = -k * speed * v
    out[5] -= g
    out[6:27] = y[27:]
    # d(|v| v)/dv = |v| I + v v^T / |v|, applied to S_v without forming it.
    dS_v = -k * speed * S_v
    if speed > 0.0:
        dS_v -= (k / speed) * (v[:, None] * (v @ S_v)[None, :])  # np.outer's products, without its checks
    dS_v[:, 6] -= speed * v
    out[27:] = dS_v.ravel()
    return out


@dataclass(frozen=True, eq=False)
class FlightSolution:
    """One integrated flight: the grid ``t_s`` (M,), the augmented state ``y`` (M, 48) at each
    node and its time derivative ``dy`` (M, 48), from which ``at`` interpolates."""

    t_s: np.ndarray
    y: np.ndarray
    dy: np.ndarray

    @property
    def t_end_s(self) -> float:
        return float(self.t_s[-1])

    def at(self, t_s) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and their sensitivities at the times ``t_s``.

        Parameters
        ----------
        t_s : array-like, shape (n,)
            Times (s) inside the integrated span ``[t_s[0], t_end_s]``.

        Returns
        -------
        p_world : ndarray, shape (n, 3)
            Ball centre, m.
        v_world : ndarray, shape (n, 3)
            Ball velocity, m/s.
        dp_dstate : ndarray, shape (n, 3, 7)
            d p_world / d (p_ref, v_ref, k).
        dv_dstate : ndarray, shape (n, 3, 7)
            d v_world / d (p_ref, v_ref, k).

        Raises
        ------
        ValueError
            If a time lies outside the integrated span or is not finite.
        """
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        if t.ndim != 1:
            raise ValueError(f"FlightSolution.at: expected times of shape (n,), got {t.shape}")
        lo, hi = self.t_s[0], self.t_s[-1]
        slack = 1e-9 * max(1.0, abs(hi))
        if not np.all(np.isfinite(t)) or np.any(t < lo - slack) or np.any(t > hi + slack):
            raise ValueError(f"FlightSolution.at: times must lie in [{lo:.6f}, {hi:.6f}] s, got {t.min()}..{t.max()}")
        i = np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, len(self.t_s) - 2)
        h = self.t_s[i + 1] - self.t_s[i]
        s = ((t - self.t_s[i]) / h)[:, None]
        s2, s3 = s * s, s * s * s
        y = (
            (2 * s3 - 3 * s2 + 1) * self.y[i]
            + (s3 - 2 * s2 + s) * h[:, None] * self.dy[i]
            + (-2 * s3 + 3 * s2) * self.y[i + 1]
            + (s3 - s2) * h[:, None] * self.dy[i + 1]
        )
        n = len(t)
        return (
            y[:, 0:3],
            y[:, 3:6],
            y[:, 6:27].reshape(n, 3, STATE_SIZE),
            y[:, 27:].reshape(n, 3, STATE_SIZE),
        )


def integrate(
    state, t_ref_s: float, t_end_s: float, step_s: float = 1.0 / 60.0, g: float = GRAVITY_M_S2
) -> FlightSolution:
    """RK4 of the drag ODE and its sensitivities from ``t_ref_s`` to (at least) ``t_end_s``.

    Parameters
    ----------
    state : array-like, shape (7,)
        ``(x, y, z, vx, vy, vz, k)``: the ball's position (m) and velocity (m/s) in the world frame
        at ``t_ref_s``, and the drag coefficient k (1/m, >= 0; 0 is vacuum, eq. 1-3).
    t_ref_s, t_end_s : float
        Start and end of the span, s; ``t_end_s >= t_ref_s``. The last node is the first grid
        node at or after ``t_end_s``.
    step_s : float
        Grid step, s.
    g : float
        Gravitational acceleration along world -z, m/s^2.

    Returns
    -------
    FlightSolution

    Raises
    ------
    ValueError
        If ``state`` is not 7 finite numbers, k is negative, the span is reversed or the step is
        not positive.
    """
    state = np.asarray(state, dtype=float)
    if state.shape != (STATE_SIZE,) or not np.all(np.isfinite(state)):
        raise ValueError(f"integrate: expected a finite state of shape (7,), got {state.shape} {state}")
    k = float(state[6])
    if k < 0.0:
        raise ValueError(f"integrate: drag coefficient k must be >= 0, got {k}")
    if not (np.isfinite(step_s) and step_s > 0.0):
        raise ValueError(f"integrate: step_s must be > 0, got {step_s}")
    if not (np.isfinite(t_ref_s) and np.isfinite(t_end_s)) or t_end_s < t_ref_s:
        raise ValueError(f"integrate: expected t_ref_s <= t_end_s, got {t_ref_s} and {t_end_s}")
    steps = max(1, int(np.ceil((t_end_s - t_ref_s) / step_s - 1e-9)))
    t = t_ref_s + step_s * np.arange(steps + 1)
    y = np.zeros((steps + 1, _N))
    dy = np.empty((steps + 1, _N))
    y[0, :6] = state[:6]
    S0 = np.zeros((6, STATE_SIZE))
    S0[:, :6] = np.eye(6)
    y[0, 6:27] = S0[:3].ravel()
    y[0, 27:] = S0[3:].ravel()
    h = step_s
    for n in range(steps):
        k1 = _derivative(y[n], k, g)
        k2 = _derivative(y[n] + 0.5 * h * k1, k, g)
        k3 = _derivative(y[n] + 0.5 * h * k2, k, g)
        k4 = _derivative(y[n] + h * k3, k, g)
        dy[n] = k1
        y[n + 1] = y[n] + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    dy[steps] = _derivative(y[steps], k, g)
    return FlightSolution(t_s=t, y=y, dy=dy)


def crossing_times(flight: FlightSolution, planes_x_m) -> np.ndarray:
    """When the ball crosses each plane ``X = x`` while flying toward -x.

    Parameters
    ----------
    flight : FlightSolution
    planes_x_m : array-like, shape (n,)
        World X of each plane, m.

    Returns
    -------
    t_s : ndarray, shape (n,)
        The first crossing of each plane within the integrated span (s), NaN where there is none.
    """
    planes_x_m = np.atleast_1d(np.asarray(planes_x_m, dtype=float))
    x_nodes, vx_nodes = flight.y[:, 0], flight.y[:, 3]
    t = np.full(len(planes_x_m), np.nan)
    for i, x in enumerate(planes_x_m):
        after = np.nonzero((x_nodes[:-1] > x) & (x_nodes[1:] <= x) & (vx_nodes[1:] < 0))[0]
        if after.size:
            j = after[0]
            s = (x_nodes[j] - x) / (x_nodes[j] - x_nodes[j + 1])
            t[i] = flight.t_s[j] + s * (flight.t_s[j + 1] - flight.t_s[j])
    found = np.isfinite(t)
    if np.any(found):
        # Newton on the interpolant: the node-wise linear guess is off by ~|a| h^2 / 8 / |v|.
        for _ in range(3):
            p, v, _, _ = flight.at(t[found])
            t[found] = np.clip(t[found] - (p[:, 0] - planes_x_m[found]) / v[:, 0], flight.t_s[0], flight.t_end_s)
    return t
