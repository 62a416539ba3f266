"""The controller's replay of the robot controller's jerk-limited motions under the commands it sent
(``docs/catcher.md``, arm model)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, Result, Ruckig, RuckigError, Synchronization, Trajectory

from vision_controller.arm.model import ArmModel

__all__ = ["CommandedMotion", "JointState"]

_DOFS = 6


@dataclass(frozen=True, eq=False)
class JointState:
    """Joint angles (rad), velocities (rad/s) and accelerations (rad/s^2), each shape (6,)."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


@dataclass(frozen=True, eq=False)
class _Segment:
    t_effect_s: float
    q_target: np.ndarray
    t_arrive_s: float | None
    trajectory: Trajectory


class CommandedMotion:
    """The arm's motion as the robot controller executes the commands sent so far.

    Parameters
    ----------
    q_rad : array-like, shape (6,)
        Joint angles at rest before the first command.
    arm : ArmModel
        The robot controller's velocity, acceleration and jerk limits (the datasheet), and the
        joint ranges the motions must stay in.
    """

    def __init__(self, q_rad, arm: ArmModel = ArmModel()) -> None:
        limits, geometry = arm.limits, arm.geometry
        self.limits = limits
        self._otg = Ruckig(_DOFS)
        self._input = InputParameter(_DOFS)
        self._input.max_velocity = list(limits.velocity_rad_s)
        self._input.max_acceleration = list(limits.acceleration_rad_s2)
        self._input.max_jerk = list(limits.jerk_rad_s3)
        self._input.min_position = list(geometry.q_min)
        self._input.max_position = list(geometry.q_max)
        self._q_range = (np.array(geometry.q_min), np.array(geometry.q_max))
        self._input.target_velocity = [0.0] * _DOFS
        self._input.target_acceleration = [0.0] * _DOFS
        self.reset(q_rad)

    def reset(self, q_rad) -> None:
        """Forget every command: the arm at rest at ``q_rad`` (6,), rad."""
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (_DOFS,) or not np.all(np.isfinite(q)):
            raise ValueError(f"CommandedMotion.reset: expected 6 finite joint angles, got {q}")
        self._rest = q.copy()
        self._segments: list[_Segment] = []

    def state_at(self, t_s: float) -> JointState:
        """The joints' state at simulated time ``t_s`` (s since release)."""
        for segment in reversed(self._segments):
            if segment.t_effect_s <= t_s:
                q, qd, qdd = segment.trajectory.at_time(min(t_s - segment.t_effect_s, segment.trajectory.duration))
                return JointState(np.array(q), np.array(qd), np.array(qdd))
        zero = np.zeros(_DOFS)
        return JointState(self._rest.copy(), zero, zero.copy())

    def _plan(self, state: JointState, q_target, duration_s: float | None) -> Trajectory | None:
        self._start_at(state)
        return self._plan_from_start(q_target, duration_s)

    def _start_at(self, state: JointState) -> None:
        self._input.current_position = state.q.tolist()
        self._input.current_velocity = state.qd.tolist()
        self._input.current_acceleration = state.qdd.tolist()

    def _plan_from_start(
        self, q_target, duration_s: float | None, trajectory: Trajectory | None = None
    ) -> Trajectory | None:
        """The motion from the state ``_start_at`` set (the input keeps it from plan to plan), in
        ``trajectory`` if given (one a caller reads at once and plans into again), else a new one."""
        self._input.target_position = [float(v) for v in q_target]
        self._input.minimum_duration = duration_s if duration_s is not None and duration_s > 0.0 else None
        if trajectory is None:
            trajectory = Trajectory(_DOFS)
        try:
            result = self._otg.calculate(self._input, trajectory)
        except RuckigError:
            # ruckig 0.19 fails to synchronise the axes from a few states (it raises rather than
            # return an error); the robot controller then moves each axis on its own time-optimal
            # profile, and so does this model.
            self._input.synchronization = Synchronization.No
            try:
                result = self._otg.calculate(self._input, trajectory)
            except RuckigError:
                return None
            finally:
                self._input.synchronization = Synchronization.Time
        return trajectory if result == Result.Working else None

    def reach(self, t_effect_s: float, q_targets, t_at_s) -> tuple[np.ndarray, np.ndarray]:
        """The shortest motions from the state at ``t_effect_s`` to each target, at rest there.

        Parameters
        ----------
        t_effect_s : float
            When a command sent now would take effect, s.
        q_targets : array-like, shape (n, 6)
            Candidate joint targets, rad; NaN rows are skipped.
        t_at_s : array-like, shape (n,)
            A time (s) at which to sample each motion.

        Returns
        -------
        duration_s : ndarray, shape (n,)
            Each motion's duration; inf for NaN rows and targets no motion inside the joint ranges
            reaches.
        q_at : ndarray, shape (n, 6)
            The joints at ``t_at_s`` on each motion (rad; the target once it is reached, NaN where
            the duration is inf).

        Raises
        ------
        ValueError
            If the shapes disagree.
        """
        q_targets = np.asarray(q_targets, dtype=float)
        t_at_s = np.asarray(t_at_s, dtype=float)
        if q_targets.ndim != 2 or q_targets.shape[1] != _DOFS or t_at_s.shape != (len(q_targets),):
            raise ValueError(f"reach: expected q_targets (n, 6) and t_at_s (n,), got {q_targets.shape}, {t_at_s.shape}")
        self._start_at(self.state_at(t_effect_s))  # every motion starts there
        duration = np.full(len(q_targets), np.inf)
        q_at = np.full(q_targets.shape, np.nan)
        targets, times, scratch = q_targets.tolist(), t_at_s.tolist(), Trajectory(_DOFS)
        for i in np.flatnonzero(np.all(np.isfinite(q_targets), axis=1)).tolist():
            trajectory = self._plan_from_start(targets[i], None, scratch)
            if trajectory is not None:
                duration[i] = trajectory.duration
                elapsed = min(max(times[i] - t_effect_s, 0.0), trajectory.duration)
                q_at[i] = trajectory.at_time(elapsed)[0]
        return duration, q_at

    def passing_target(
        self, t_effect_s: float, q_through, t_through_s: float, *, iterations: int = 6, tolerance_rad: float = 1e-4
    ) -> np.ndarray | None:
        """A target whose shortest motion from the state at ``t_effect_s`` passes ``q_through`` at
        ``t_through_s``: for an arm that cannot be at rest there by then, the joints it is to hold
        at that instant, reached on the way to a target beyond them (docs/catcher.md, the late arm).

        Parameters
        ----------
        t_effect_s : float
            When the command takes effect, s.
        q_through : array-like, shape (6,)
            The joints (rad) to pass at ``t_through_s``.
        t_through_s : float
            When, s (after ``t_effect_s``).
        iterations : int
            Corrections of the target at most: each moves it by what the motion still misses
            ``q_through`` by at ``t_through_s``.
        tolerance_rad : float
            Stop once every joint passes this near ``q_through``.

        Returns
        -------
        ndarray, shape (6,) or None
            ``q_through`` itself when the arm is there at rest in time; else, of the targets tried
            (inside the joint ranges), the one whose motion passes nearest ``q_through`` then
            (its largest joint miss): within ``tolerance_rad`` where the fastest motion gets
            there, as near as the corrections come where it cannot; None when no motion inside
            the ranges reaches ``q_through``.

        Raises
        ------
        ValueError
            If ``q_through`` is not 6 finite angles or ``t_through_s`` is not after ``t_effect_s``.
        """
        q_through = np.asarray(q_through, dtype=float)
        if q_through.shape != (_DOFS,) or not np.all(np.isfinite(q_through)):
            raise ValueError(f"passing_target: expected 6 finite joint angles, got {q_through}")
        elapsed = float(t_through_s) - float(t_effect_s)
        if not elapsed > 0.0:
            raise ValueError(f"passing_target: t_through_s {t_through_s} must be after t_effect_s {t_effect_s}")
        self._start_at(self.state_at(t_effect_s))
        q_target, scratch = q_through, Trajectory(_DOFS)
        best, best_shortfall = None, np.inf
        for _ in range(iterations):
            trajectory = self._plan_from_start(q_target, None, scratch)
            if trajectory is None:
                break
            if trajectory.duration <= elapsed and best is None:
                return q_through  # at rest there in time
            shortfall = q_through - np.array(trajectory.at_time(min(elapsed, trajectory.duration))[0])
            worst = float(np.max(np.abs(shortfall)))
            if worst < best_shortfall:
                best, best_shortfall = q_target, worst
            if worst <= tolerance_rad:
                break
            q_target = np.clip(q_target + shortfall, *self._q_range)
        return best

    def command(self, t_effect_s: float, q_target, *, t_arrive_s: float | None = None) -> float | None:
        """Record a command taking effect at ``t_effect_s``; return when the arm will arrive.

        A command taking effect no later than those already recorded supersedes them (the loop
        latency estimate moved): they are dropped. Returns None, recording nothing, when no motion
        within the joint ranges reaches ``q_target`` (the robot controller refuses such a target
        and goes on with the previous motion).
        """
        q_target = np.asarray(q_target, dtype=float)
        if q_target.shape != (_DOFS,) or not np.all(np.isfinite(q_target)):
            raise ValueError(f"command: expected 6 finite joint angles, got {q_target}")
        state = self.state_at(t_effect_s)
        duration = None if t_arrive_s is None else t_arrive_s - t_effect_s
        trajectory = self._plan(state, q_target, duration)
        if trajectory is None:
            return None
        self._segments = [s for s in self._segments if s.t_effect_s < t_effect_s]
        self._segments.append(_Segment(float(t_effect_s), q_target.copy(), t_arrive_s, trajectory))
        return float(t_effect_s + trajectory.duration)

    def drop(self, t_effect_s: float) -> bool:
        """Forget the command that was to take effect at ``t_effect_s``: the robot never carried it
        out (a lockstep world passes over the answer to a frame it did not deliver whole). The
        later commands are planned again from where the arm was without it. Returns whether
        there was such a command."""
        index = next((i for i, s in enumerate(self._segments) if abs(s.t_effect_s - t_effect_s) < 1e-9), None)
        if index is None:
            return False
        later = self._segments[index + 1 :]
        self._segments = self._segments[:index]
        for segment in later:
            self.command(segment.t_effect_s, segment.q_target, t_arrive_s=segment.t_arrive_s)
        return True

    def arrival_s(self) -> float:
        """When the last recorded motion ends (0 before any command)."""
        if not self._segments:
            return 0.0
        last = self._segments[-1]
        return last.t_effect_s + last.trajectory.duration
