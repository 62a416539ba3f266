"""What the robot's states report back about the controller's commands: the loop latency, and
which commands the robot passed over."""

from __future__ import annotations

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
        self.latest: protocol.RobotState | None = None  # that state

    def add(self, state: protocol.RobotState, throw_id: int | None) -> None:
        """Take a checked robot state; ``throw_id`` is the throw in progress (None: none)."""
        if (state.throw_id, state.frame) > self.seen:
            self.seen = (state.throw_id, state.frame)
            self.latest = state
        if throw_id is None or state.throw_id >= throw_id:
            self._states.append(state)

    def joints_at(self, throw_id: int, frame: int) -> tuple[np.ndarray, np.ndarray | None] | None:
        """The arm's joints (rad) and speeds (rad/s, None if not reported) at frame ``frame`` of
        throw ``throw_id``, if the latest state is that frame's (the world reports a frame's state
        before its images)."""
        state = self.latest
        if state is None or (state.throw_id, state.frame) != (throw_id, frame):
            return None
        qd = None if state.qd_deg_s is None else np.deg2rad(state.qd_deg_s)
        return np.deg2rad(state.q_deg), qd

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
