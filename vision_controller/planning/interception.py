"""Candidate catches along the predicted flight: the crossings of the catch region's planes, the
gripper facing the ball, each reachable, on time or late, and how the ball would meet it
(``docs/catcher.md``, interception)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from vision_controller.arm.grasp import approach_poses_world, meeting_uncertainty, meetings
from vision_controller.arm.ik_selection import solve_many
from vision_controller.arm.kinematics import forward_many
from vision_controller.arm.model import ArmModel
from vision_controller.arm.motion import CommandedMotion
from vision_controller.estimation.drag_fit import DragEstimate
from vision_controller.estimation.flight import FlightSolution, crossing_times

__all__ = [
    "CandidateTable",
    "CatchCandidate",
    "InterceptConfig",
    "candidate_table",
    "still_meets",
]


@dataclass(frozen=True)
class InterceptConfig:
    """The catch region and the weights of the choice (world frame, m, s, m/rad)."""

    x_near_m: float = -3.40  # nearest the robot (its base is at X = -4)
    x_far_m: float = -2.50
    x_step_m: float = 0.05
    z_min_m: float = 0.25  # lower, the gripper comes too close to the floor
    preferred_x_m: float = -3.0  # thesis 6.2's plane
    tilt_fractions: tuple[float, ...] = (1.0, 0.75, 0.5)
    rolls_rad: tuple[float, ...] = (0.0,)
    yaw_offsets_rad: tuple[float, ...] = (0.0, float(np.deg2rad(10.0)), float(np.deg2rad(-10.0)))
    margin_s: float = 0.01  # the arm is to be at rest this long before the ball arrives
    commit_s: float = 0.15  # this close to the catch, stay on the chosen plane and tilt
    # Keep the last command while the arm, carrying it out, still meets the newest estimate of the
    # ball this well: chasing every centimetre a noisy estimate moves would keep the arm from
    # settling, for a ball the gripper takes 30 mm off centre anyway.
    keep_within_m: float = 0.01
    # An arm too late to be at rest at its catch is sent this fraction of the way from the catch
    # to the target it would pass the catch on the way to (CommandedMotion.passing_target): 0 sends
    # it to the catch, still short of it when the ball comes; 1 has it there, but moving fast.
    pass_through: float = 0.5
    # The gripper takes a ball up to ~20 deg off its approach axis either way and ~30 mm off its
    # centre (measured in the real cell's physics): angles cost little up to angle_free_rad.
    angle_free_rad: float = float(np.deg2rad(15.0))
    angle_limit_rad: float = float(np.deg2rad(18.0))  # beyond, a catch on time is no catch
    weight_miss: float = 1.0
    weight_angle_m_per_rad: float = 0.02
    weight_angle_excess_m_per_rad: float = 0.3
    weight_late_m_per_s: float = 0.5
    weight_sigma: float = 1.0
    weight_plane: float = 0.02
    weight_previous: float = 0.2

    def __post_init__(self) -> None:
        if not self.x_near_m <= self.x_far_m:  # equal: one plane
            raise ValueError(f"InterceptConfig: x_near_m {self.x_near_m} must not be above x_far_m {self.x_far_m}")
        if not self.x_step_m > 0:
            raise ValueError(f"InterceptConfig.x_step_m must be > 0, got {self.x_step_m}")
        if not self.tilt_fractions or any(not 0.0 <= f <= 1.0 for f in self.tilt_fractions):
            raise ValueError(f"InterceptConfig.tilt_fractions must be in [0, 1], got {self.tilt_fractions}")
        if not 0.0 <= self.pass_through <= 1.0:
            raise ValueError(f"InterceptConfig.pass_through must be in [0, 1], got {self.pass_through}")
        if self.margin_s < 0 or self.commit_s < 0:
            raise ValueError(f"InterceptConfig: margin_s, commit_s must be >= 0, got {self.margin_s}, {self.commit_s}")

    @property
    def planes_x_m(self) -> np.ndarray:
        count = int(round((self.x_far_m - self.x_near_m) / self.x_step_m)) + 1
        return np.linspace(self.x_near_m, self.x_far_m, count)


@dataclass(frozen=True, eq=False)
class CatchCandidate:
    """One way to catch: the ball crossing ``X = x_m`` at ``t_catch_s`` (at ``p_world`` with
    ``v_world``), met by the TCP at ``T_world_tool`` with joints ``q`` (rad; NaN when unreachable)
    after a shortest motion of ``duration_s`` (inf when unreachable) from the command's effect
    time; how the ball would meet the gripper after that motion (module docstring); the 1-sigma
    lateral and timing uncertainty of the meeting."""

    x_m: float
    tilt_fraction: float
    roll_rad: float
    yaw_offset_rad: float
    t_catch_s: float
    p_world: np.ndarray
    v_world: np.ndarray
    T_world_tool: np.ndarray
    q: np.ndarray
    duration_s: float
    on_time: bool
    miss_m: float
    heading_error_rad: float
    tilt_error_rad: float
    sigma_lateral_m: float
    sigma_t_s: float

    @property
    def reachable(self) -> bool:
        return math.isfinite(self.duration_s) and bool(np.isfinite(self.q).all())

    def acceptable(self, angle_limit_rad: float) -> bool:
        """Whether the ball comes in within ``angle_limit_rad`` of the approach axis both ways."""
        return self.heading_error_rad <= angle_limit_rad and self.tilt_error_rad <= angle_limit_rad

    @property
    def pose_key(self) -> tuple[float, float, float, float]:
        """(plane, tilt fraction, roll, yaw offset): which candidate this is, from frame to frame."""
        return (self.x_m, self.tilt_fraction, self.roll_rad, self.yaw_offset_rad)

    def slack_s(self, t_effect_s: float, margin_s: float) -> float:
        """Time to spare: the ball's arrival minus the arm's (at the earliest) minus the margin."""
        return self.t_catch_s - (t_effect_s + self.duration_s + margin_s)


@dataclass(frozen=True, eq=False)
class CandidateTable:
    """The candidates of one frame as columns, a row per candidate: ``CatchCandidate``'s fields
    as arrays, shape (n,), ``p_world`` and ``v_world`` (n, 3), ``T_world_tool`` (n, 4, 4), ``q``
    (n, 6). A planner weighs the rows and makes a ``CatchCandidate`` of the one it takes."""

    x_m: np.ndarray
    tilt_fraction: np.ndarray
    roll_rad: np.ndarray
    yaw_offset_rad: np.ndarray
    t_catch_s: np.ndarray
    p_world: np.ndarray
    v_world: np.ndarray
    T_world_tool: np.ndarray
    q: np.ndarray
    duration_s: np.ndarray
    on_time: np.ndarray
    miss_m: np.ndarray
    heading_error_rad: np.ndarray
    tilt_error_rad: np.ndarray
    sigma_lateral_m: np.ndarray
    sigma_t_s: np.ndarray

    def __len__(self) -> int:
        return len(self.x_m)

    def row(self, n: int) -> CatchCandidate:
        """Row ``n`` as a ``CatchCandidate``: Python floats and bools, arrays of its own."""
        values = (getattr(self, f.name)[n] for f in fields(self))
        return CatchCandidate(*(v.copy() if v.ndim else v.item() for v in values))


def _empty_table() -> CandidateTable:
    shapes = {"p_world": (3,), "v_world": (3,), "T_world_tool": (4, 4), "q": (6,)}
    return CandidateTable(
        **{
            f.name: np.zeros((0, *shapes.get(f.name, ())), dtype=bool if f.name == "on_time" else float)
            for f in fields(CandidateTable)
        }
    )


def candidate_table(
    estimate: DragEstimate,
    flight: FlightSolution,
    *,
    motion: CommandedMotion,
    t_effect_s: float,
    q_near,
    arm: ArmModel = ArmModel(),
    config: InterceptConfig = InterceptConfig(),
    pose_key: tuple[float, float, float, float] | None = None,
) -> CandidateTable:
    """Every candidate of the catch region the ball reaches after ``t_effect_s``, as a table.

    Parameters
    ----------
    estimate : DragEstimate
        The throw, for the covariance.
    flight : FlightSolution
        ``estimate``'s trajectory, integrated far enough to cross the region.
    motion : CommandedMotion
        The arm's motion under the commands sent so far.
    t_effect_s : float
        When the command being planned takes effect, s.
    q_near : array-like, shape (6,)
        Joints (rad) the IK solutions should be nearest to (the last target).
    arm : ArmModel
        The arm's geometry, base pose, limits and IK branch.
    config : InterceptConfig
    pose_key : tuple, optional
        Only the candidates of this ``CatchCandidate.pose_key`` (all that ``choose`` considers
        when committed to a choice of that pose), each the same as among all.

    Returns
    -------
    CandidateTable
        Rows ordered by plane, then by tilt fraction as configured; none when the ball crosses no
        plane of the region above ``z_min_m`` after ``t_effect_s``.
    """
    planes = config.planes_x_m
    if pose_key is not None:  # the other planes' candidates cannot be chosen: none is made
        planes = planes[planes == pose_key[0]]
    t_cross = crossing_times(flight, planes)
    keep = np.isfinite(t_cross) & (t_cross > t_effect_s)
    if not np.any(keep):
        return _empty_table()
    planes, t_cross = planes[keep], t_cross[keep]
    p, v, dp, _ = flight.at(t_cross)
    above = (p[:, 2] >= config.z_min_m) & (np.hypot(v[:, 0], v[:, 1]) > 1e-6)
    planes, t_cross, p, v, dp = planes[above], t_cross[above], p[above], v[above], dp[above]
    if len(planes) == 0:
        return _empty_table()
    cov = estimate.position_covariance(dp)
    options = [(f, r, y) for f in config.tilt_fractions for r in config.rolls_rad for y in config.yaw_offsets_rad]
    index = np.repeat(np.arange(len(planes)), len(options))
    fractions, rolls, yaws = (np.tile([o[j] for o in options], len(planes)) for j in range(3))
    if pose_key is not None:  # nor the other poses' (each row is computed on its own, as among all)
        rows = np.flatnonzero((fractions == pose_key[1]) & (rolls == pose_key[2]) & (yaws == pose_key[3]))
        index, fractions, rolls, yaws = (a[rows] for a in (index, fractions, rolls, yaws))
    T_world_tool = approach_poses_world(
        p[index], v[index], tilt_fraction=fractions, roll_rad=rolls, yaw_offset_rad=yaws
    )
    q = solve_many(arm, arm.T_base_world @ T_world_tool, q_near)
    t_catch, p_catch, v_catch = t_cross[index], p[index], v[index]
    durations, q_at_catch = motion.reach(t_effect_s, q, t_catch)
    on_time = t_effect_s + durations + config.margin_s <= t_catch
    # The ball meets the candidate's own pose when the arm is on time, else the pose the motion
    # has reached by then; no motion, no meeting.
    T_meeting = T_world_tool.copy()
    late = np.isfinite(durations) & ~on_time
    T_meeting[late] = arm.T_world_base @ forward_many(arm.geometry, q_at_catch[late])
    miss, heading, tilt = meetings(T_meeting, p_catch, v_catch)
    unreached = ~np.isfinite(durations)
    miss[unreached], heading[unreached], tilt[unreached] = np.inf, np.pi, np.pi
    sigma_lateral, sigma_t = meeting_uncertainty(T_world_tool, v_catch, cov[index])
    return CandidateTable(
        planes[index],
        fractions,
        rolls,
        yaws,
        t_catch,
        p_catch,
        v_catch,
        T_world_tool,
        q,
        durations,
        on_time,
        miss,
        heading,
        tilt,
        sigma_lateral,
        sigma_t,
    )


def still_meets(
    previous: CatchCandidate,
    estimate: DragEstimate,
    flight: FlightSolution,
    *,
    motion: CommandedMotion,
    t_effect_s: float,
    arm: ArmModel = ArmModel(),
    config: InterceptConfig = InterceptConfig(),
) -> CatchCandidate | None:
    """The last choice judged again on a newer estimate, if keeping its command still catches.

    Parameters
    ----------
    previous : CatchCandidate
        The choice last commanded (the motion's last command goes to its joints).
    estimate, flight : DragEstimate, FlightSolution
        The newer estimate and its trajectory.
    motion : CommandedMotion
        The arm's motion under the commands sent so far.
    t_effect_s : float
        When a command sent now would take effect, s.
    arm : ArmModel
    config : InterceptConfig

    Returns
    -------
    CatchCandidate or None
        ``previous`` with the ball's new crossing of its plane, and how the arm, where that
        motion has it then, meets the ball; None when the ball no longer crosses the plane after
        ``t_effect_s``, or would meet the gripper more than ``keep_within_m`` off its centre or
        beyond ``angle_limit_rad``.
    """
    t_catch = float(crossing_times(flight, [previous.x_m])[0])
    if not np.isfinite(t_catch) or t_catch <= t_effect_s:
        return None
    p, v, dp, _ = flight.at([t_catch])
    T_world_arm = arm.T_world_base @ forward_many(arm.geometry, motion.state_at(t_catch).q[None])
    miss, heading, tilt = (float(a[0]) for a in meetings(T_world_arm, p, v))
    if miss > config.keep_within_m or max(heading, tilt) > config.angle_limit_rad:
        return None
    sigma_lateral, sigma_t = meeting_uncertainty(previous.T_world_tool[None], v, estimate.position_covariance(dp))
    return replace(
        previous,
        t_catch_s=t_catch,
        p_world=p[0],
        v_world=v[0],
        duration_s=max(0.0, motion.arrival_s() - t_effect_s),
        on_time=bool(motion.arrival_s() + config.margin_s <= t_catch),
        miss_m=miss,
        heading_error_rad=heading,
        tilt_error_rad=tilt,
        sigma_lateral_m=float(sigma_lateral[0]),
        sigma_t_s=float(sigma_t[0]),
    )
