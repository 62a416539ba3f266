"""One throw in the lab, step by step: commands in with their latency, arm and gripper driven, physics
stepped, the throw judged; no Zenoh. How it steps: docs/lab.md ("The lab's stepping").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import world_server.robot.urdf as robot
from world_server.cell.layout import BALL_RADIUS_M, CATCH_PLANE_X_M, CATCH_RADIUS_M
from world_server.cell.profile import CellConfig
from world_server.cell.throws import Throw
from world_server.lab import Lab
from world_server.physics.drag import draw_drag_k
from world_server.robot.command_schedule import Command, CommandSchedule
from world_server.task.arm_drive import ArmDrive
from world_server.task.judge import GraspJudge, GraspVerdict, PlaneCrossing, find_crossing
from world_server.task.step_history import StepHistory

__all__ = ["CONTROLLER_LOST", "REST_S", "Episode", "ThrowResult"]

REST_S = 0.05  # a grasp scene at rest this long is left as it is until something is commanded
_STILL_RAD_S = 1e-9  # an arm joint slower than this stands still
# The drawn joints kept: beyond the oldest exposure a camera delivers (~80 ms before its tick).
_DRAWN_HISTORY_S = 0.2
CONTROLLER_LOST = "controller_lost"  # the end reason of a throw whose controller left mid-throw


@dataclass(frozen=True)
class ThrowResult:
    """How a throw ended. ``reason``: "crossed" (the ball's contact-free path reached the catch
    plane), "ground", "timeout" or "controller_lost"; ``frames`` the camera frames published;
    ``grasp`` the physical verdict (gripper on), None without the gripper."""

    throw_id: int
    reason: str
    frames: int
    crossing: PlaneCrossing | None
    grasp: GraspVerdict | None = None

    @property
    def caught_geometric(self) -> bool:
        """The thesis's verdict: ball centre within ``CATCH_RADIUS_M`` of the grasp point at the plane."""
        return self.crossing is not None and self.crossing.miss_m <= CATCH_RADIUS_M

    @property
    def caught(self) -> bool:
        """The physical verdict with the gripper, else the geometric one."""
        return self.grasp.caught if self.grasp is not None else self.caught_geometric


class Episode:
    """One throw from release to verdict.

    Parameters
    ----------
    lab : Lab
        The scene, built with the same ``cell``.
    cell : CellConfig
        What is simulated.
    throw_id : int
        The throw's index (seeds its drag).
    throw : Throw
        Release state.
    seed : int
        Seed of the per-throw drag coefficients.
    max_flight_s : float
        The throw ends (timeout) at this simulated time.
    """

    def __init__(
        self, lab: Lab, cell: CellConfig, throw_id: int, throw: Throw, seed: int = 0, max_flight_s: float = 3.0
    ) -> None:
        if lab.cell != cell:
            raise ValueError("the lab was built for another cell configuration")
        self.lab, self.cell, self.throw_id, self.throw = lab, cell, throw_id, throw
        self.max_flight_s = max_flight_s
        self.drag_k_per_m = draw_drag_k(seed, throw_id, cell.drag_spread) if cell.drag else None
        self.step_index = 0
        self.t_s = 0.0
        self.q_rad = cell.home_q_rad
        self.qd_rad_s = np.zeros(6)
        self.drive = ArmDrive(cell, lab.dt_s, self.q_rad)
        self._close_at_s: float | None = None
        self._closing = False
        self.judge = GraspJudge() if cell.gripper else None
        self.crossing: PlaneCrossing | None = None
        self.grasp: GraspVerdict | None = None
        self.result: ThrowResult | None = None
        self.frames = 0  # frames published so far (the server counts them in)
        self._rest_steps = 0  # steps the grasp scene has been at rest (REST_S)
        self._touched: frozenset[str] = frozenset()
        self._T_world_tool = lab.T_world_tool()
        self._still = False  # the arm was still in the last step too

        lab.set_joints(self.q_rad)
        if cell.gripper:
            lab.open_gripper()
        lab.release(throw, self.drag_k_per_m)
        # The arm's and fingers' joints per step, for cameras that expose before the tick.
        self.drawn = StepHistory(lab.dt_s, _DRAWN_HISTORY_S)
        self._record_drawn()
        self._ball = lab.ball_world()
        self._tcp = lab.T_world_tool()[:3, 3]
        self._ghost = lab.ghost_world()

    # -- what the world publishes --------------------------------------------------------------

    @property
    def streaming(self) -> bool:
        """Whether camera frames still go out: until the throw ends, and with the gripper only
        until the ball first touches something (the rest is the grip test, which nothing steers)."""
        return self.result is None and (self.judge is None or not self.judge.touched_anything)

    @property
    def on_time(self) -> bool | None:
        return self.drive.on_time

    @property
    def degraded_plans(self) -> int:
        """Re-plans the interpolator could not time-synchronise (``JointInterpolator.degraded``)."""
        return self.drive.degraded_plans

    @property
    def schedule(self) -> CommandSchedule:
        return self.drive.schedule

    @property
    def command_frame(self) -> int | None:
        """The frame whose command the arm follows (None before the first)."""
        return self.drive.command_frame

    @property
    def command_t_s(self) -> float | None:
        """When that command took effect."""
        return self.drive.command_t_s

    # -- commands ------------------------------------------------------------------------------

    def submit(self, command: Command) -> int:
        """Schedule a command received now (before step ``step_index``); returns its effect step."""
        return self.drive.submit(command, self.step_index)

    def hold(self) -> None:
        """Stop the arm where it is (commands ceased or the controller left)."""
        self.drive.hold(self.q_rad)

    # -- simulation ----------------------------------------------------------------------------

    def drawn_joints_at(self, t_s: float) -> np.ndarray:
        """The arm's joints and then the fingers' (``Lab.show_joints``) at ``t_s`` since release (the
        release pose before it); an instant after the latest step is that step's (``StepHistory``)."""
        return self.drawn.at(min(t_s, self.drawn.last_t_s))

    def _record_drawn(self) -> None:
        self.drawn.record(np.concatenate([self.q_rad, self.lab.finger_positions_m()]))

    def end(self, reason: str) -> ThrowResult:
        """End the throw now, undecided (e.g. the controller left)."""
        self.result = ThrowResult(self.throw_id, reason, self.frames, None)
        return self.result

    def step(self) -> ThrowResult | None:
        """Simulate one physics step; the result once the throw has ended."""
        lab, cell = self.lab, self.cell
        for command in self.drive.apply_due(self.step_index, self.t_s):
            if not self._closing:
                self._close_at_s = command.t_close_s
        if cell.gripper and not self._closing and self._close_at_s is not None and self.t_s >= self._close_at_s:
            lab.close_gripper()
            self._closing = True
        q = self.q_rad
        q_next, qd_next = self.drive.advance(q)
        still = cell.gripper and max(map(abs, qd_next.tolist())) < _STILL_RAD_S
        if still and (self._closing or self._close_at_s is None) and self._rest_steps >= round(REST_S / lab.dt_s):
            lab.step_at_rest()  # the arm's creep below _STILL_RAD_S is not simulated either
            self.step_index += 1
            self._record_drawn()
            t_next = self.t_s + lab.dt_s
            self._judge_physical(t_next, self._ball, self._T_world_tool)
            self.t_s = t_next
            return self.result
        if cell.gripper:
            lab.drive_joints(q, (q_next - q) / lab.dt_s)
            lab.step()
            lab.pose_joints(q_next, qd_next)
        else:
            lab.step()
            lab.set_joints(q_next)
        qd = self.qd_rad_s
        self.q_rad, self.qd_rad_s = q_next, qd_next
        self.step_index += 1
        self._record_drawn()
        if lab.last_step_clear:  # nothing can have touched the ball: only the plane crossing to watch
            self._judge_clear(self.t_s + lab.dt_s, q, qd)
            return self.result
        if self._tcp is None:  # last step was the ghost's alone: the grasp point then, if needed
            self._tcp = self._tcp_at(q, qd) if self._ghost_crosses(lab.ghost_world()) else self._tcp
        t_next, ball_next = self.t_s + lab.dt_s, lab.ball_world()
        # An arm still since the last step has not moved its grasp point by a nanometre.
        T_world_tool = self._T_world_tool if still and self._still else lab.T_world_tool()
        self._still = still
        tcp_next = T_world_tool[:3, 3]
        if self.judge is None:
            self._judge_geometric(t_next, ball_next, tcp_next)
        else:
            self._judge_physical(t_next, ball_next, T_world_tool)
            touched = frozenset(c.link for c in lab.touching)
            at_rest = still and touched == self._touched and lab.at_rest()
            self._rest_steps, self._touched, self._T_world_tool = (
                self._rest_steps + 1 if at_rest else 0,
                touched,
                T_world_tool,
            )
        self.t_s, self._ball, self._tcp = t_next, ball_next, tcp_next
        return self.result

    def _ghost_crosses(self, ghost_next: np.ndarray) -> bool:
        return self.crossing is None and self._ghost[0] > CATCH_PLANE_X_M >= ghost_next[0]

    def _tcp_at(self, q_rad: np.ndarray, qd_rad_s: np.ndarray) -> np.ndarray:
        """The grasp point with the arm at ``q_rad``; the arm is posed back where it is now."""
        lab = self.lab
        lab.set_joints(q_rad, qd_rad_s)
        tcp = lab.T_world_tool()[:3, 3]
        lab.pose_joints(self.q_rad, self.qd_rad_s)
        return tcp

    def _judge_clear(self, t_next: float, q_rad: np.ndarray, qd_rad_s: np.ndarray) -> None:
        """``_judge_physical`` for a step in which the ball flew free and clear of every surface:
        the grasp point is needed only if the ghost crossed the catch plane."""
        ghost_next = self.lab.ghost_world()
        if self._ghost_crosses(ghost_next):
            tcp = self._tcp if self._tcp is not None else self._tcp_at(q_rad, qd_rad_s)
            tcp_next = self.lab.T_world_tool()[:3, 3]
            self.crossing = find_crossing(self.t_s, t_next, self._ghost, ghost_next, tcp, tcp_next, CATCH_PLANE_X_M)
            self._tcp = tcp_next
        else:
            self._tcp = None
        self._ghost, self._ball, self.t_s = ghost_next, ghost_next, t_next
        if t_next >= self.max_flight_s:
            self.grasp = self.judge.timeout(self.crossing is not None)
            reason = "crossed" if self.crossing is not None else "timeout"
            self.result = ThrowResult(self.throw_id, reason, self.frames, self.crossing, self.grasp)

    def _judge_geometric(self, t_next: float, ball_next: np.ndarray, tcp_next: np.ndarray) -> None:
        """The thesis's lab: the throw ends where the ball crosses the plane (or lands)."""
        crossing = find_crossing(self.t_s, t_next, self._ball, ball_next, self._tcp, tcp_next, CATCH_PLANE_X_M)
        if crossing is not None:
            self.result = ThrowResult(self.throw_id, "crossed", self.frames, crossing)
        elif ball_next[2] <= BALL_RADIUS_M + 1e-3:
            self.result = ThrowResult(self.throw_id, "ground", self.frames, None)
        elif t_next >= self.max_flight_s:
            self.result = ThrowResult(self.throw_id, "timeout", self.frames, None)

    def _judge_physical(self, t_next: float, ball_next: np.ndarray, T_world_tool: np.ndarray) -> None:
        """The real cell: the geometric verdict from the contact-free path, the physical one from
        the contacts; the throw ends when both are known."""
        lab = self.lab
        ghost_next = lab.ghost_world()
        tcp_next = T_world_tool[:3, 3]
        if self.crossing is None:
            self.crossing = find_crossing(
                self.t_s, t_next, self._ghost, ghost_next, self._tcp, tcp_next, CATCH_PLANE_X_M
            )
        ghost_landed = ghost_next[2] <= BALL_RADIUS_M
        receding = float((ghost_next - tcp_next) @ (ghost_next - self._ghost)) > 0.0
        self._ghost = ghost_next
        p_tool = T_world_tool[:3, :3].T @ (ball_next - tcp_next)
        finger_y = robot.FINGER_OPEN_Y_M - lab.finger_stroke_m()
        if self.grasp is None:
            self.grasp = self.judge.update(t_next, lab.touching, p_tool, finger_y, self.crossing is not None, receding)
        timed_out = t_next >= self.max_flight_s
        if self.grasp is None and timed_out:
            self.grasp = self.judge.timeout(self.crossing is not None)
        if self.grasp is not None and (self.crossing is not None or ghost_landed or timed_out):
            reason = "crossed" if self.crossing is not None else "ground" if ghost_landed else "timeout"
            self.result = ThrowResult(self.throw_id, reason, self.frames, self.crossing, self.grasp)
