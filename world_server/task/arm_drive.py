"""The arm's joints following joint commands through the cell's loop latency and its interpolator (or
the thesis's speed-clamped servo), one physics step at a time: what a throw and a calibration share."""

from __future__ import annotations

import numpy as np

from world_server.cell.profile import CellConfig
from world_server.robot.command_schedule import Command, CommandSchedule, latency_steps
from world_server.robot.interpolator import JointInterpolator
from world_server.robot.servo import step_toward

__all__ = ["ArmDrive"]


class ArmDrive:
    """The commands waiting for their effect step and the motion they set.

    Parameters
    ----------
    cell : CellConfig
        Latency, interpolator (or not) and joint limits.
    dt_s : float
        The physics step.
    q_rad : ndarray, shape (6,)
        The joints at the start.
    """

    def __init__(self, cell: CellConfig, dt_s: float, q_rad: np.ndarray) -> None:
        self.cell, self.dt_s = cell, dt_s
        self.schedule = CommandSchedule(cell.steps_per_frame, latency_steps(cell.latency_s, dt_s))
        self._target = q_rad
        self._interpolator = JointInterpolator(cell.limits, dt_s, q_rad) if cell.interpolator else None
        self.command_frame: int | None = None
        self.command_t_s: float | None = None

    @property
    def on_time(self) -> bool | None:
        return None if self._interpolator is None else self._interpolator.on_time

    @property
    def degraded_plans(self) -> int:
        """Re-plans the interpolator could not time-synchronise (``JointInterpolator.degraded``)."""
        return 0 if self._interpolator is None else self._interpolator.degraded

    def submit(self, command: Command, step_index: int) -> int:
        """Schedule a command received before step ``step_index``; returns its effect step."""
        return self.schedule.add(command, step_index)

    def hold(self, q_rad: np.ndarray) -> None:
        """Stop the arm where it is (``q_rad``, without an interpolator)."""
        if self._interpolator is not None:
            self._interpolator.hold()
        else:
            self._target = q_rad.copy()

    def apply_due(self, step_index: int, t_s: float) -> list[Command]:
        """Take the commands due at step ``step_index`` (time ``t_s``); returns those applied."""
        applied = []
        for command in self.schedule.due(step_index):
            if command.q_rad is None:
                continue  # rejected: it answers its frame and changes nothing
            if self._interpolator is not None:
                duration = None if command.t_arrive_s is None else command.t_arrive_s - t_s
                self._interpolator.set_target(command.q_rad, duration)
            else:
                self._target = command.q_rad
            self.command_frame, self.command_t_s = command.frame, t_s
            applied.append(command)
        return applied

    def advance(self, q_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The joints and their rates (rad, rad/s) one step on from ``q_rad``."""
        if self._interpolator is not None:
            self._interpolator.step()
            return self._interpolator.q_rad, self._interpolator.qd_rad_s
        q_next = step_toward(q_rad, self._target, self.cell.limits.velocity_rad_s, self.dt_s)
        return q_next, (q_next - q_rad) / self.dt_s
