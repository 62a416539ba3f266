"""The calibration task's session: the arm follows joint commands holding the ball in its gripper (no
ball physics), and reports its joints as a robot controller does (docs/world.md, "The calibration task")."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import world_server.robot.urdf as robot
from world_server.cell.layout import BALL_RADIUS_M
from world_server.cell.profile import CellConfig
from world_server.lab import Lab
from world_server.robot.command_schedule import Command, CommandSchedule
from world_server.task.arm_drive import ArmDrive
from world_server.task.step_history import StepHistory

__all__ = [
    "BOARD_VIEWS",
    "ENCODER_RESOLUTION_DEG",
    "MOUNT_TOLERANCE_M",
    "ROBOT_STATE_HZ",
    "TARGET_TOOL_M",
    "CalibrationSession",
    "HeldBall",
    "JointReport",
    "encoder_q_deg",
    "mount_error_m",
]

BOARD_VIEWS = 40  # per camera
ROBOT_STATE_HZ = 240.0
ENCODER_RESOLUTION_DEG = 0.001
# By the drawing the ball's centre sits at the TCP, where a caught ball rests on the palm.
TARGET_TOOL_M = np.zeros(3)
TARGET_TOOL_M.setflags(write=False)
MOUNT_TOLERANCE_M = 0.001  # the true mount is off the drawing by up to this per axis
_MOUNT_STREAM = 22  # the mount's error, apart from the cell's other draws (seeded by the cell seed)
_HISTORY_S = 1.0  # the held ball's recorded path: well beyond an exposure's ~20-60 ms before its stamp


def mount_error_m(cell_seed: int) -> np.ndarray:
    """The held target's true offset from ``TARGET_TOOL_M`` in the tool frame, uniform in
    +-``MOUNT_TOLERANCE_M`` per axis, from a stream of the cell seed's own."""
    rng = np.random.default_rng([_MOUNT_STREAM, cell_seed])
    return rng.uniform(-MOUNT_TOLERANCE_M, MOUNT_TOLERANCE_M, 3)


def encoder_q_deg(q_rad: np.ndarray, resolution_deg: float = ENCODER_RESOLUTION_DEG) -> np.ndarray:
    """The joint angles as the encoders read them: degrees rounded to multiples of ``resolution_deg``
    (0: unrounded)."""
    q_deg = np.rad2deg(np.asarray(q_rad, dtype=float))
    if resolution_deg <= 0.0:
        return q_deg
    return np.round(q_deg / resolution_deg) * resolution_deg


@dataclass(frozen=True, eq=False)
class JointReport:
    """One robot-controller report: at ``t_s`` the joints ``q_deg`` (encoder resolution), their rates
    ``qd_deg_s``, and ``T_world_tool`` by the robot controller's model from ``q_deg`` on the drawing's
    base pose (``Lab.reported_T_world_tool``)."""

    t_s: float
    q_deg: np.ndarray
    qd_deg_s: np.ndarray
    T_world_tool: np.ndarray


class HeldBall:
    """The held ball's centre and the arm's joints over the last ``_HISTORY_S``, recorded once per
    physics step, at any instant in between (``StepHistory``): a path for the cameras.

    Parameters
    ----------
    dt_s : float
        The physics step; record ``i`` is at ``i * dt_s``.
    """

    def __init__(self, dt_s: float) -> None:
        self.dt_s = dt_s
        self._p = StepHistory(dt_s, _HISTORY_S)
        self._q = StepHistory(dt_s, _HISTORY_S)

    def record(self, p_world: np.ndarray, q_rad: np.ndarray) -> None:
        """The next step's ball centre (world, m) and joints (rad)."""
        self._p.record(p_world)
        self._q.record(q_rad)

    def at(self, t_s: float) -> np.ndarray:
        """The ball centre (3,), world frame, at ``t_s`` s since the session's start."""
        return self._p.at(t_s)

    def q_at(self, t_s: float) -> np.ndarray:
        """The arm's joints (6,), rad, at ``t_s``."""
        return self._q.at(t_s)


class CalibrationSession:
    """The robot holding the ball through a calibration session, step by step; no Zenoh.

    Parameters
    ----------
    lab : Lab
        The scene (built for ``cell``), its arm's base where the cell was built; its robot controller's
        reports by ``Lab.reported_T_world_tool``.
    cell : CellConfig
        Latency, interpolator, physics rate.
    p_tool_ball : ndarray, shape (3,)
        The ball's true centre in the tool frame (``TARGET_TOOL_M`` plus ``mount_error_m``).
    state_every : int
        Report the joints every this many physics steps.
    resolution_deg : float
        The encoders' resolution.
    """

    throw_id = 0  # one session, one id: what the lockstep answers carry

    def __init__(
        self,
        lab: Lab,
        cell: CellConfig,
        *,
        p_tool_ball: np.ndarray,
        state_every: int,
        resolution_deg: float = ENCODER_RESOLUTION_DEG,
    ) -> None:
        if lab.cell != cell:
            raise ValueError("the lab was built for another cell configuration")
        if state_every < 1:
            raise ValueError(f"state_every must be >= 1, got {state_every}")
        self.lab, self.cell = lab, cell
        self.p_tool_ball = np.asarray(p_tool_ball, dtype=float)
        self.state_every, self.resolution_deg = state_every, resolution_deg
        self.step_index = 0
        self.t_s = 0.0
        self.q_rad = cell.home_q_rad
        self.qd_rad_s = np.zeros(6)
        self.drive = ArmDrive(cell, lab.dt_s, self.q_rad)
        self.held = HeldBall(lab.dt_s)
        self.frames = 0  # camera frames published (the server counts them in)
        self._reports: list[JointReport] = []
        if cell.gripper:
            lab.set_finger_stroke(robot.FINGER_OPEN_Y_M - BALL_RADIUS_M)  # the fingers on the ball
        self._record()

    @property
    def schedule(self) -> CommandSchedule:
        return self.drive.schedule

    @property
    def ball_world(self) -> np.ndarray:
        """The held ball's true centre now."""
        return self.held.at(self.t_s)

    def T_world_tool(self) -> np.ndarray:
        """The tool's true pose now."""
        self.lab.set_joints(self.q_rad, self.qd_rad_s)
        return self.lab.T_world_tool()

    def submit(self, command: Command) -> int:
        """Schedule a command received now (before step ``step_index``); returns its effect step."""
        return self.drive.submit(command, self.step_index)

    def hold(self) -> None:
        """Stop the arm where it is."""
        self.drive.hold(self.q_rad)

    def step(self) -> None:
        """One physics step of the arm; the ball moves with the gripper."""
        self.drive.apply_due(self.step_index, self.t_s)
        self.q_rad, self.qd_rad_s = self.drive.advance(self.q_rad)
        self.step_index += 1
        self.t_s = self.step_index * self.lab.dt_s  # not summed: a session runs for many minutes
        self._record()

    def _record(self) -> None:
        T_world_tool = self.T_world_tool()
        self.held.record(T_world_tool[:3, :3] @ self.p_tool_ball + T_world_tool[:3, 3], self.q_rad)
        if self.step_index % self.state_every == 0:
            q_deg = encoder_q_deg(self.q_rad, self.resolution_deg)
            T_reported = self.lab.reported_T_world_tool(np.deg2rad(q_deg))
            self._reports.append(JointReport(self.t_s, q_deg, np.rad2deg(self.qd_rad_s), T_reported))

    def take_reports(self) -> list[JointReport]:
        """The joint reports made since the last call, oldest first."""
        reports, self._reports = self._reports, []
        return reports

    @property
    def command_frame(self) -> int | None:
        return self.drive.command_frame

    @property
    def command_t_s(self) -> float | None:
        return self.drive.command_t_s

    @property
    def on_time(self) -> bool | None:
        return self.drive.on_time
