"""What the robot's states report back about the controller's commands: the loop latency, and
which commands the robot passed over."""

from __future__ import annotations

from collections import deque

import numpy as np

import protocol
from vision_controller.estimation.loop_latency import LatencyEstimator
from vision_controller.pipeline import CatchPlanner

__all__ = ["RobotFeedback"]


class RobotFeedback:
    """This throw's robot states, folded in as the frame pairs they belong to are answered.

    Parameters
    ----------
    latency_prior_s : float
        The loop latency assumed until the first report, s.
    """

    def __init__(self, latency_prior_s: float) -> None:
        self.latency = LatencyEstimator(latency_prior_s)
        self.frame_t_s: dict[int, float] = {}  # capture time of each frame of this throw answered
        self._followed_frame = -1  # the latest frame whose command the robot's state showed it following
        self._states: list[protocol.RobotState] = []  # this throw's, not yet folded into the latency
        self.seen: tuple[int, int] = (-1, -1)  # (throw id, frame) of the latest robot state
        self._recent: deque[protocol.RobotState] = deque(maxlen=8)  # the latest states, in order

    def add(self, state: protocol.RobotState, throw_id: int | None) -> None:
        """Take a checked robot state; ``throw_id`` is the throw in progress (None: none)."""
        if (state.throw_id, state.frame) > self.seen:
            self.seen = (state.throw_id, state.frame)
            self._recent.append(state)
        if throw_id is None or state.throw_id >= throw_id:
            self._states.append(state)

    def joints_at(self, throw_id: int, t_s: float) -> tuple[np.ndarray, np.ndarray | None] | None:
        """The arm's joints (rad) and speeds (rad/s, None if not reported) at time ``t_s`` of throw
        ``throw_id`` (an image's exposure), interpolated between the latest states of that throw
        (cubic Hermite with their speeds); None outside what they span."""
        states = [s for s in self._recent if s.throw_id == throw_id]
        for before, after in zip(states, states[1:]):
            if before.t_s <= t_s <= after.t_s:
                return _hermite(before, after, t_s)
        return None

    def start_throw(self, throw_id: int, forget_latency: bool = False) -> None:
        """Forget the last throw's frames (with ``forget_latency`` its latency measurements too:
        the prior stands again); keep the states of this throw and later ones."""
        if forget_latency:
            self.latency = LatencyEstimator(self.latency.prior_s)
        self.frame_t_s.clear()
        self._followed_frame = -1
        self._states = [s for s in self._states if s.throw_id >= throw_id]

    def fold(self, throw_id: int | None, up_to_frame: int, planner: CatchPlanner) -> None:
        """Learn from throw ``throw_id``'s robot states of frames <= ``up_to_frame``: the latency,
        and which answered frames' commands the robot passed over (those its state never showed it
        following, though a later one's it did), which ``planner`` is told of."""
        later = []
        for state in sorted(self._states, key=lambda s: (s.throw_id, s.frame)):
            if state.throw_id != throw_id or state.frame > up_to_frame:
                later.append(state)
                continue
            frame = state.command_frame
            frame_t_s = self.frame_t_s.get(frame) if frame is not None else None
            if frame_t_s is not None and state.command_t_s is not None:
                self.latency.add(frame_t_s, state.command_t_s)
            if frame is not None and frame > self._followed_frame:
                for skipped in range(self._followed_frame + 1, frame):
                    if skipped in self.frame_t_s:
                        planner.not_carried_out(self.frame_t_s[skipped])
                self._followed_frame = frame
        self._states = later


def _hermite(a: protocol.RobotState, b: protocol.RobotState, t_s: float) -> tuple[np.ndarray, np.ndarray | None]:
    """Joints (rad) and speeds (rad/s) between states ``a`` and ``b`` at ``t_s``: a cubic through
    both with their speeds, or a line without them."""
    h = b.t_s - a.t_s
    qa, qb = np.deg2rad(a.q_deg), np.deg2rad(b.q_deg)
    if h <= 0.0:
        return qb, None if b.qd_deg_s is None else np.deg2rad(b.qd_deg_s)
    s = (t_s - a.t_s) / h
    if a.qd_deg_s is None or b.qd_deg_s is None:
        return qa + s * (qb - qa), (qb - qa) / h
    va, vb = np.deg2rad(a.qd_deg_s) * h, np.deg2rad(b.qd_deg_s) * h
    q = (2 * s**3 - 3 * s**2 + 1) * qa + (s**3 - 2 * s**2 + s) * va + (-2 * s**3 + 3 * s**2) * qb + (s**3 - s**2) * vb
    dq = (6 * s**2 - 6 * s) * qa + (3 * s**2 - 4 * s + 1) * va + (-6 * s**2 + 6 * s) * qb + (3 * s**2 - 2 * s) * vb
    return q, dq / h
