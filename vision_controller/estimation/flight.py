"""The ball's flight in air: quadratic drag, integrated with fixed-step RK4 and its sensitivities
(``docs/catcher.md``, flight model)."""

from __future__ import annotations

import bisect
import math

import numpy as np

from vision_controller.estimation.regression import GRAVITY_M_S2

__all__ = ["STATE_SIZE", "FlightSolution", "crossing_times", "integrate"]

STATE_SIZE = 7  # p_ref (3), v_ref (3), k: the parameters a flight depends on

# A node's augmented state, 48 numbers: p and its sensitivities to (v_ref, k) (15, the "p part"),
# v and its (15, the "v part"), then the sensitivities to p_ref (18), which stay what they start
# as (the ODE does not depend on p: dp/dp_ref = I, dv/dp_ref = 0) and are not integrated.
_PART = 3 + 3 * 4
_LIVE = 2 * _PART
_N = 6 + 6 * STATE_SIZE
_X, _VX = 0, _PART  # where x and vx lie in a node


def _layout() -> np.ndarray:
    """Node index of each of ``at``'s columns: p, v, dp/dstate (3 x 7), dv/dstate (3 x 7)."""
    p, v = np.arange(3), _PART + np.arange(3)
    sensitivities = []
    for part in (0, _PART):
        rows = np.empty((3, STATE_SIZE), int)
        rows[:, :3] = _LIVE + (9 if part else 0) + 3 * np.arange(3)[None, :] + np.arange(3)[:, None]
        rows[:, 3:] = part + 3 + 3 * np.arange(4)[None, :] + np.arange(3)[:, None]
        sensitivities.append(rows.ravel())
    return np.concatenate([p, v, *sensitivities])


_AS_RETURNED = _layout()


def _v_slope(v_part: list[float], k: float, g: float) -> list[float]:
    """d/dt of a node's v part (its p part's is the v part): drag and gravity on v, and on the
    sensitivities d(-k |v| v)/d(v, k) = -k (|v| I + v v^T / |v|) and -|v| v.

    Python floats, one IEEE operation at a time: the numbers of numpy's elementwise form
    (``v @ S`` and ``v . v`` summed in index order), at a fraction of its calls.
    """
    vx, vy, vz, a0, b0, c0, a1, b1, c1, a2, b2, c2, a3, b3, c3 = v_part
    speed = math.sqrt((vx * vx + vy * vy) + vz * vz)
    c = -k * speed
    if not speed > 0.0:
        return [vx * c, vy * c, vz * c - g, *(x * c for x in v_part[3:12])] + [
            a3 * c - speed * vx,
            b3 * c - speed * vy,
            c3 * c - speed * vz,
        ]
    ks = k / speed
    # v^T applied to each sensitivity column (v_ref x, y, z, k).
    w0, w1 = (vx * a0 + vy * b0) + vz * c0, (vx * a1 + vy * b1) + vz * c1
    w2, w3 = (vx * a2 + vy * b2) + vz * c2, (vx * a3 + vy * b3) + vz * c3
    return [
        vx * c,
        vy * c,
        vz * c - g,
        a0 * c - (vx * w0) * ks,
        b0 * c - (vy * w0) * ks,
        c0 * c - (vz * w0) * ks,
        a1 * c - (vx * w1) * ks,
        b1 * c - (vy * w1) * ks,
        c1 * c - (vz * w1) * ks,
        a2 * c - (vx * w2) * ks,
        b2 * c - (vy * w2) * ks,
        c2 * c - (vz * w2) * ks,
        (a3 * c - (vx * w3) * ks) - speed * vx,  # the k column
        (b3 * c - (vy * w3) * ks) - speed * vy,
        (c3 * c - (vz * w3) * ks) - speed * vz,
    ]


class _Nodes:
    """The RK4 nodes of one flight (state, ``t_ref_s``, step, g), integrated as far as asked and
    kept, so every span of that flight shares them: node n is the same numbers however far the
    integration goes (each step depends on the node before it only)."""

    def __init__(self, state: np.ndarray, t_ref_s: float, step_s: float, g: float) -> None:
        self.state, self.t_ref_s, self.step_s, self.g = state.copy(), t_ref_s, step_s, g
        self.k = float(state[6])
        self.y = self._blank(16)
        self.dy = np.zeros((16, _N))
        p, v = state[:3].tolist(), state[3:6].tolist()
        # The last node's parts, and its v part's slope once known.
        self._p = p + [0.0] * 12
        self._v = v + [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
        self._slope: list[float] | None = None
        self.y[0, :_LIVE] = self._p + self._v
        self.count = 1  # nodes with their y
        self.with_dy = 0  # nodes with their dy too

    @staticmethod
    def _blank(count: int) -> np.ndarray:
        y = np.zeros((count, _N))
        y[:, _LIVE : _LIVE + 9 : 4] = 1.0  # dp/dp_ref = I
        return y

    def same_flight(self, state: np.ndarray, t_ref_s: float, step_s: float, g: float) -> bool:
        return (t_ref_s, step_s, g) == (self.t_ref_s, self.step_s, self.g) and np.array_equal(state, self.state)

    def ensure(self, count: int) -> None:
        """Integrate until the first ``count`` nodes have their y and dy."""
        if count > len(self.y):
            size = max(count, 2 * len(self.y))
            self.y = np.concatenate([self.y, self._blank(size - len(self.y))])
            self.dy = np.concatenate([self.dy, np.zeros((size - len(self.dy), _N))])
        k, g, h = self.k, self.g, self.step_s
        half_h, sixth_h = 0.5 * h, h / 6.0
        p, v, k1 = self._p, self._v, self._slope
        for n in range(self.count - 1, count - 1):
            if k1 is None:
                k1 = _v_slope(v, k, g)
            # A stage's state counts by its v part only: its slope's, and its p part's slope.
            s2 = [a + half_h * b for a, b in zip(v, k1)]
            k2 = _v_slope(s2, k, g)
            s3 = [a + half_h * b for a, b in zip(v, k2)]
            k3 = _v_slope(s3, k, g)
            s4 = [a + h * b for a, b in zip(v, k3)]
            k4 = _v_slope(s4, k, g)
            self.dy[n, :_LIVE] = v + k1
            # y + h / 6 (k1 + 2 k2 + 2 k3 + k4), in that order.
            p = [a + sixth_h * (((b + 2.0 * c) + 2.0 * d) + e) for a, b, c, d, e in zip(p, v, s2, s3, s4)]
            v = [a + sixth_h * (((b + 2.0 * c) + 2.0 * d) + e) for a, b, c, d, e in zip(v, k1, k2, k3, k4)]
            self.y[n + 1, :_LIVE] = p + v
            k1 = None
            self.count, self.with_dy = n + 2, n + 1
        self._p, self._v, self._slope = p, v, k1
        if self.with_dy < count:
            self._slope = _v_slope(v, k, g)
            self.dy[count - 1, :_LIVE] = v + self._slope
            self.with_dy = count


class FlightSolution:
    """One integrated flight: the grid ``t_s`` (M,), the augmented state ``y`` (M, 48) at each
    node and its time derivative ``dy`` (M, 48), from which ``at`` interpolates.

    The nodes are integrated as they are first needed (``at``, ``crossing_times``; ``y`` and
    ``dy`` need them all): a planner that reads the flight only up to the catch region does not
    integrate it further, and the numbers are the same either way.
    """

    def __init__(self, nodes: _Nodes, steps: int) -> None:
        self._nodes = nodes
        self.t_s = nodes.t_ref_s + nodes.step_s * np.arange(steps + 1)
        self._times: list[float] | None = None  # t_s as floats, once a single time is asked

    @property
    def y(self) -> np.ndarray:
        return self._upto(len(self.t_s))[0]

    @property
    def dy(self) -> np.ndarray:
        return self._upto(len(self.t_s))[1]

    @property
    def t_end_s(self) -> float:
        return float(self.t_s[-1])

    def _upto(self, count: int) -> tuple[np.ndarray, np.ndarray]:
        """y and dy of the first ``count`` nodes (at most all of this span's)."""
        count = min(count, len(self.t_s))
        self._nodes.ensure(count)
        return self._nodes.y[:count], self._nodes.dy[:count]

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
        lo, hi = float(self.t_s[0]), float(self.t_s[-1])
        slack = 1e-9 * max(1.0, abs(hi))
        n = len(t)
        if n == 1:
            outside = not lo - slack <= float(t[0]) <= hi + slack  # NaN too
        else:
            outside = not np.isfinite(t).all() or (t < lo - slack).any() or (t > hi + slack).any()
        if outside:
            raise ValueError(f"FlightSolution.at: times must lie in [{lo:.6f}, {hi:.6f}] s, got {t.min()}..{t.max()}")
        # C order, as the callers' einsums have always seen it (a column gather gives F order,
        # and einsum's sums may round otherwise on other strides).
        y = (
            self._interpolate_one(float(t[0]))
            if n == 1
            else np.ascontiguousarray(self._interpolate(t)[:, _AS_RETURNED])
        )
        return (
            y[:, 0:3],
            y[:, 3:6],
            y[:, 6:27].reshape(n, 3, STATE_SIZE),
            y[:, 27:].reshape(n, 3, STATE_SIZE),
        )

    def _interpolate_one(self, t: float) -> np.ndarray:
        """``_interpolate`` of one time in ``at``'s column order, shape (1, 48): Python floats, one
        IEEE operation at a time in the same order, so the same numbers (a planner's one catch
        time is 48 numbers, where numpy's calls cost more)."""
        if self._times is None:
            self._times = self.t_s.tolist()
        times = self._times
        i = min(max(bisect.bisect_right(times, t) - 1, 0), len(times) - 2)
        y_nodes, dy_nodes = self._upto(i + 2)
        a, b, c, d = _hermite(t, times[i], times[i + 1])
        rows = (y_nodes[i], dy_nodes[i], y_nodes[i + 1], dy_nodes[i + 1])
        y_i, dy_i, y_j, dy_j = (row[_AS_RETURNED].tolist() for row in rows)
        y = np.empty((_N, 1)).T  # strides (8, 8), as the vectorised form's column gather lays one row out
        y[0] = [a * p + b * q + c * r + d * u for p, q, r, u in zip(y_i, dy_i, y_j, dy_j)]
        return y

    def _interpolate(self, t: np.ndarray) -> np.ndarray:
        """The cubic Hermite interpolant of the nodes' y at the times ``t`` (n,) inside the span;
        elementwise, so a column is the same numbers whichever others are asked with it."""
        t_s = self.t_s
        i = np.minimum(np.maximum(np.searchsorted(t_s, t, side="right") - 1, 0), len(t_s) - 2)
        j = i + 1
        y_nodes, dy_nodes = self._upto(int(i.max()) + 2)
        t_i = t_s[i]
        h = t_s[j] - t_i
        s = ((t - t_i) / h)[:, None]
        s2 = s * s
        s3 = s2 * s
        h = h[:, None]
        # The basis 2s^3 - 3s^2 + 1, s^3 - 2s^2 + s, 3s^2 - 2s^3, s^3 - s^2 (3s^2 - 2s^3 is the
        # same number as -2s^3 + 3s^2: IEEE adds commute, and b - a is b + (-a)).
        twice_s3, thrice_s2 = 2 * s3, 3 * s2
        return (
            (twice_s3 - thrice_s2 + 1) * y_nodes[i]
            + (s3 - 2 * s2 + s) * h * dy_nodes[i]
            + (thrice_s2 - twice_s3) * y_nodes[j]
            + (s3 - s2) * h * dy_nodes[j]
        )


def integrate(
    state,
    t_ref_s: float,
    t_end_s: float,
    step_s: float = 1.0 / 60.0,
    g: float = GRAVITY_M_S2,
    like: FlightSolution | None = None,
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
    like : FlightSolution, optional
        An integration of the same flight (``state``, ``t_ref_s``, ``step_s``, ``g``) over any
        span: its nodes are shared, not integrated again. Ignored when it is another flight.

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
    if state.shape != (STATE_SIZE,) or not np.isfinite(state).all():
        raise ValueError(f"integrate: expected a finite state of shape (7,), got {state.shape} {state}")
    k = float(state[6])
    if k < 0.0:
        raise ValueError(f"integrate: drag coefficient k must be >= 0, got {k}")
    if not (np.isfinite(step_s) and step_s > 0.0):
        raise ValueError(f"integrate: step_s must be > 0, got {step_s}")
    if not (np.isfinite(t_ref_s) and np.isfinite(t_end_s)) or t_end_s < t_ref_s:
        raise ValueError(f"integrate: expected t_ref_s <= t_end_s, got {t_ref_s} and {t_end_s}")
    steps = max(1, int(np.ceil((t_end_s - t_ref_s) / step_s - 1e-9)))
    if like is not None and like._nodes.same_flight(state, t_ref_s, step_s, g):
        return FlightSolution(like._nodes, steps)
    return FlightSolution(_Nodes(state, t_ref_s, step_s, g), steps)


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
    # The first crossing node j of each plane, on as many nodes as it takes (integrated on demand;
    # the first crossing among the first nodes is the first among all).
    j = np.full(len(planes_x_m), -1)
    count = max(2, min(flight._nodes.count, len(flight.t_s)))
    while True:
        y, _ = flight._upto(count)
        x_nodes, vx_nodes = y[:, _X], y[:, _VX]
        open_ = j < 0
        crosses = (
            (x_nodes[None, :-1] > planes_x_m[open_, None])
            & (x_nodes[None, 1:] <= planes_x_m[open_, None])
            & (vx_nodes[None, 1:] < 0)
        )
        j[open_] = np.where(crosses.any(axis=1), np.argmax(crosses, axis=1), -1)
        if (j >= 0).all() or count == len(flight.t_s):
            break
        # On to where the ball, flying on as now, passes the farthest plane still to cross (all
        # the span when it is past that plane already or not flying toward it).
        beyond_m, vx = x_nodes[-1] - np.min(planes_x_m[j < 0]), vx_nodes[-1]
        if vx < 0 and beyond_m > 0:
            count = min(len(flight.t_s), count + 1 + int(np.ceil(beyond_m / (-vx * flight._nodes.step_s))))
        else:
            count = len(flight.t_s)
    t = np.full(len(planes_x_m), np.nan)
    if (j >= 0).any():
        columns = _Columns(flight, len(x_nodes))
        for plane, (index, x_m) in enumerate(zip(j.tolist(), planes_x_m.tolist())):
            if index >= 0:
                t[plane] = columns.crossing(index, x_m)
    return t


class _Columns:
    """x and vx of a flight's nodes and their slopes as Python floats, for ``_interpolate``'s
    arithmetic on scalars: a plane's crossing is a few numbers, where numpy's calls cost more."""

    def __init__(self, flight: FlightSolution, count: int) -> None:
        self.flight = flight
        self.times = flight.t_s.tolist()
        self._read(count)

    def _read(self, count: int) -> None:
        y, dy = self.flight._upto(count)
        self.count = len(y)
        self.x, self.vx = y[:, _X].tolist(), y[:, _VX].tolist()
        self.dx, self.dvx = dy[:, _X].tolist(), dy[:, _VX].tolist()

    def crossing(self, j: int, x_m: float) -> float:
        """When the interpolant crosses ``X = x_m``, the ball between nodes ``j`` and ``j + 1``:
        the node-wise linear guess (off by ~|a| h^2 / 8 / |v|), then 3 Newton steps on ``at``'s x
        and vx; one IEEE operation at a time, the numbers of ``_interpolate``'s elementwise form."""
        times, x_nodes = self.times, self.x
        t = times[j] + ((x_nodes[j] - x_m) / (x_nodes[j] - x_nodes[j + 1])) * (times[j + 1] - times[j])
        t_lo, t_hi, last = times[0], times[-1], len(times) - 2
        for _ in range(3):
            i = min(max(bisect.bisect_right(times, t) - 1, 0), last)
            if i + 2 > self.count:
                self._read(i + 2)
            a, b, c, d = _hermite(t, times[i], times[i + 1])
            x = a * self.x[i] + b * self.dx[i] + c * self.x[i + 1] + d * self.dx[i + 1]
            vx = a * self.vx[i] + b * self.dvx[i] + c * self.vx[i + 1] + d * self.dvx[i + 1]
            t = min(max(t - _divide(x - x_m, vx), t_lo), t_hi)
        return t


def _hermite(t: float, t_i: float, t_j: float) -> tuple[float, float, float, float]:
    """The cubic Hermite weights at ``t`` in [t_i, t_j], in Python floats: of y_i, dy_i, y_j, dy_j
    (the order of operations the vectorised interpolation's, so the numbers are its own)."""
    h = t_j - t_i
    s = (t - t_i) / h
    s2 = s * s
    s3 = s2 * s
    twice_s3, thrice_s2 = 2.0 * s3, 3.0 * s2
    return twice_s3 - thrice_s2 + 1.0, (s3 - 2.0 * s2 + s) * h, thrice_s2 - twice_s3, (s3 - s2) * h


def _divide(a: float, b: float) -> float:
    """``a / b`` as numpy divides: signed infinity, or NaN for 0 / 0, where b is zero."""
    if b != 0.0:
        return a / b
    if a == 0.0 or a != a:
        return math.nan
    return math.copysign(math.inf, a) * math.copysign(1.0, b)
