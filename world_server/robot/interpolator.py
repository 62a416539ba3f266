"""The robot controller's interpolator: jerk-limited, time-synchronised point-to-point joint motion
(ruckig), re-planned at each new target. How it plans and falls back: docs/lab.md ("The arm's motion").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import (
    ControlInterface,
    DurationDiscretization,
    InputParameter,
    OutputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
    Trajectory,
)

import world_server.robot.urdf as robot

__all__ = ["JointInterpolator", "JointLimits"]

_DOFS = 6
# How a re-plan is attempted: time-synchronised, arriving on a control cycle; ruckig 0.19 fails to
# synchronise the axes from a few moving states (it raises rather than return an error), then
# without the discrete arrival, and last with each axis on its own time-optimal profile.
_PLANS = (
    (Synchronization.Time, DurationDiscretization.Discrete),
    (Synchronization.Time, DurationDiscretization.Continuous),
    (Synchronization.No, DurationDiscretization.Continuous),
)


@dataclass(frozen=True)
class JointLimits:
    """Per-axis limits of the interpolator (rad, s): velocity, acceleration and jerk, as tuples of
    six floats (so a configuration compares and prints by value); the joint range is the robot's."""

    velocity_rad_s: tuple[float, ...] = tuple(robot.JOINT_SPEED_RAD_S.tolist())
    acceleration_rad_s2: tuple[float, ...] = tuple(robot.JOINT_ACC_RAD_S2.tolist())
    jerk_rad_s3: tuple[float, ...] = tuple(robot.JOINT_JERK_RAD_S3.tolist())

    def __post_init__(self) -> None:
        for name in ("velocity_rad_s", "acceleration_rad_s2", "jerk_rad_s3"):
            value = tuple(float(v) for v in getattr(self, name))
            if len(value) != _DOFS or not all(np.isfinite(value)) or min(value) <= 0:
                raise ValueError(f"{name} must be {_DOFS} finite values > 0, got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)


class JointInterpolator:
    """Six joints following jerk-limited motions, advanced one control cycle ``dt_s`` at a time.

    Parameters
    ----------
    limits : JointLimits
        Per-axis velocity, acceleration and jerk limits.
    dt_s : float
        Control cycle (s): the physics step.
    q_rad : array-like, shape (6,)
        Initial joint angles, at rest.
    """

    def __init__(self, limits: JointLimits, dt_s: float, q_rad: np.ndarray) -> None:
        self.limits = limits
        self.dt_s = float(dt_s)
        self._otg = Ruckig(_DOFS, self.dt_s)
        self._input = InputParameter(_DOFS)
        self._input.max_velocity = list(limits.velocity_rad_s)
        self._input.max_acceleration = list(limits.acceleration_rad_s2)
        self._input.max_jerk = list(limits.jerk_rad_s3)
        self._output = OutputParameter(_DOFS)
        self.reset(q_rad)

    def reset(self, q_rad: np.ndarray) -> None:
        """Stand still at ``q_rad`` with no target but that."""
        q = [float(v) for v in q_rad]
        self._input.current_position = q
        self._input.current_velocity = [0.0] * _DOFS
        self._input.current_acceleration = [0.0] * _DOFS
        self._input.target_position = q
        self._input.target_velocity = [0.0] * _DOFS
        self._input.target_acceleration = [0.0] * _DOFS
        self._input.minimum_duration = None
        self._input.control_interface = ControlInterface.Position
        self._input.synchronization, self._input.duration_discretization = _PLANS[0]
        self._q = np.array(q)
        self._qd = np.zeros(_DOFS)
        self._qdd = np.zeros(_DOFS)
        self.on_time: bool | None = None
        self.duration_s = 0.0  # of the motion planned by the last target
        self.degraded = 0  # re-plans that needed a fallback of ``_PLANS``

    @property
    def q_rad(self) -> np.ndarray:
        return self._q.copy()

    @property
    def qd_rad_s(self) -> np.ndarray:
        return self._qd.copy()

    @property
    def qdd_rad_s2(self) -> np.ndarray:
        return self._qdd.copy()

    def set_target(self, q_rad: np.ndarray, duration_s: float | None = None) -> None:
        """Re-plan toward ``q_rad`` (at rest there), from the current state.

        Parameters
        ----------
        q_rad : array-like, shape (6,)
            Target joint angles, inside the joint range.
        duration_s : float or None
            Arrive this long from now when feasible (ruckig's minimum duration); None (or <= 0):
            as fast as the limits allow. ``on_time`` then says whether the motion meets it.

        Raises
        ------
        ValueError
            If the target is not 6 finite angles inside the joint range (the world checks every
            command before it gets here).
        """
        q = np.asarray(q_rad, dtype=float)
        low, high = robot.JOINT_LIMITS_RAD[:, 0], robot.JOINT_LIMITS_RAD[:, 1]
        if q.shape != (_DOFS,) or not np.all(np.isfinite(q)) or np.any((q < low) | (q > high)):
            raise ValueError(f"target must be {_DOFS} finite joint angles inside the joint range, got {q_rad!r}")
        self._input.control_interface = ControlInterface.Position
        self._input.target_position = q.tolist()
        self._input.target_velocity = [0.0] * _DOFS
        asked = duration_s is not None and duration_s > 0.0
        self._input.minimum_duration = float(duration_s) if asked else None
        trajectory = Trajectory(_DOFS)
        for synchronization, discretization in _PLANS:
            # The plan that worked stays in the input: update() re-plans from it identically.
            self._input.synchronization = synchronization
            self._input.duration_discretization = discretization
            try:
                if self._otg.calculate(self._input, trajectory) == Result.Working:
                    break
            except RuckigError:
                continue
        else:
            raise RuntimeError(f"ruckig could not plan a motion from a valid state:\n{self._input}")
        self.degraded += (synchronization, discretization) != _PLANS[0]
        self.duration_s = trajectory.duration
        if duration_s is None:
            self.on_time = None
        else:
            # Motions end on a control cycle: on time is the first cycle at or after the asked instant.
            self.on_time = bool(asked and trajectory.duration <= duration_s + self.dt_s * (1.0 + 1e-9))

    def hold(self) -> None:
        """Brake every axis to a stop, jerk-limited, and stay wherever that ends (the controller's
        stop when its commands cease)."""
        self._input.control_interface = ControlInterface.Velocity
        self._input.target_velocity = [0.0] * _DOFS
        self._input.minimum_duration = None
        self.on_time = None

    def step(self) -> None:
        """Advance one control cycle along the current motion."""
        result = self._otg.update(self._input, self._output)
        if result not in (Result.Working, Result.Finished):
            raise RuntimeError(f"ruckig failed on an accepted target: {result.name}")
        self._output.pass_to_input(self._input)
        self._q = np.array(self._output.new_position)
        self._qd = np.array(self._output.new_velocity)
        self._qdd = np.array(self._output.new_acceleration)
