"""Where and when to catch: candidate catch poses along the predicted flight, and the choice.

Beyond the thesis (6.2 always waits in the plane X = -3): the catch may happen anywhere along the
predicted trajectory inside a catch region in front of the robot. Candidates are the crossings of
the planes ``X = x`` over the region (the thesis plane is one of them): labelling a catch by its
plane rather than its time means a better estimate of the ball's speed moves the catch's time,
not the arm's target. At each crossing the gripper faces the incoming ball (``grasp``), fully or
with its tilt scaled down. A candidate is

- reachable when the requested IK branch puts the TCP there within the joint ranges;
- on time when the shortest jerk-limited motion from the state the arm will be in when this
  command takes effect ends at least ``margin_s`` before the ball arrives (the same ruckig plan
  the robot controller makes, ``arm_motion``).

Each candidate also says how the ball would meet the gripper if the arm made that motion: where
the ball's path crosses the palm plane of the gripper's pose at the catch time (``miss_m``, across
the approach axis) and at which angles to the approach axis it comes in, along the fingers' closing
direction (``heading_error_rad``, y_tool: the ball grazes a finger) and across it
(``tilt_error_rad``, x_tool: it only rolls along the paddles). On time, the pose is the
candidate's own (no miss, the tilt it gives up); late, it is the pose the motion has reached by
then: a jerk-limited motion covers its last centimetres slowly, so a late arm may still be only
millimetres short.

The choice takes the cheapest candidate on time whose angles the gripper takes
(``angle_limit_rad``); when there is none, the cheapest reachable one. The cost is (in metres,
each term weighted by its config weight) the predicted miss (0 on time), the angle errors (cheap
within ``angle_free_rad``, dear beyond), the lateness, the ball's lateral uncertainty there
(1 sigma, across the approach axis), the distance from the preferred plane and from the previous
frame's choice, so the target moves smoothly from frame to frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .arm import IRB2000, T_WORLD_BASE, ArmGeometry
from .arm_motion import CommandedMotion
from .drag_identification import DragEstimate
from .flight import FlightSolution, crossing_times
from .grasp import approach_poses_world
from .ik_selection import FRONT_NOFLIP, IKBranch, solve_many
from .kinematics import forward_many

__all__ = ["CatchCandidate", "InterceptConfig", "candidates", "choose", "committed", "meeting", "still_meets"]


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


def meeting(T_world_tool, p_world, v_world) -> tuple[float, float, float]:
    """How a ball passing ``p_world`` with velocity ``v_world`` meets a gripper at ``T_world_tool``.

    Parameters
    ----------
    T_world_tool : array-like, shape (4, 4)
        The gripper's pose (TCP frame, z the approach axis).
    p_world, v_world : array-like, shape (3,)
        A point of the ball's (locally straight) path, m, and its velocity there, m/s.

    Returns
    -------
    (miss_m, heading_error_rad, tilt_error_rad)
        Where the path crosses the palm plane (z_tool = 0), its distance from the TCP; the angles
        of the incoming direction to the approach axis in the y_tool-z_tool and x_tool-z_tool
        planes. ``(inf, pi, pi)`` when the ball does not come in along -z_tool.
    """
    T = np.asarray(T_world_tool, dtype=float)
    p, v = (np.asarray(a, dtype=float) for a in (p_world, v_world))
    return tuple(float(a[0]) for a in _meetings(T[None], p[None], v[None]))


def _meetings(T_world_tool: np.ndarray, p_world: np.ndarray, v_world: np.ndarray):
    """``meeting`` of n poses (n, 4, 4) and balls (n, 3), as arrays (n,): the same arithmetic,
    elementwise and one 3x3 product per pose, so each is bit for bit ``meeting``'s."""
    R_T = T_world_tool[:, :3, :3].transpose(0, 2, 1)
    b = (R_T @ (p_world - T_world_tool[:, :3, 3])[:, :, None])[:, :, 0]
    w = (R_T @ v_world[:, :, None])[:, :, 0]
    incoming = w[:, 2] < 0.0
    miss, heading, tilt = np.full(len(w), np.inf), np.full(len(w), np.pi), np.full(len(w), np.pi)
    b, w = b[incoming], w[incoming]
    point = b - w * (b[:, 2] / w[:, 2])[:, None]
    miss[incoming] = np.hypot(point[:, 0], point[:, 1])
    heading[incoming] = np.abs(np.arctan2(-w[:, 1], -w[:, 2]))
    tilt[incoming] = np.abs(np.arctan2(-w[:, 0], -w[:, 2]))
    return miss, heading, tilt


def _uncertainty(T_world_tool: np.ndarray, v_world: np.ndarray, cov: np.ndarray):
    """The 1-sigma lateral (m) and timing (s) uncertainty of meeting the ball with velocity
    ``v_world`` (n, 3), position covariance ``cov`` (n, 3, 3), at the poses (n, 4, 4): the ball
    meets the plane through the TCP normal to the approach axis; a position error dp there moves
    the meeting point by Q dp and its time by -axis.dp / along. Arrays (n,), each product made per
    pose as for one (the axis a column of the pose), so each is bit for bit that of one."""
    axis_row = T_world_tool[:, None, :3, 2]  # (n, 1, 3), the column's own strides
    axis_column = T_world_tool[:, :3, 2][:, :, None]
    along = (axis_row @ v_world[:, :, None])[:, 0, 0]  # < 0: the ball comes in along -z_tool
    Q = np.eye(3) - (v_world[:, :, None] * T_world_tool[:, None, :3, 2]) / along[:, None, None]
    lateral = Q @ cov @ Q.transpose(0, 2, 1)
    trace = (lateral[:, 0, 0] + lateral[:, 1, 1]) + lateral[:, 2, 2]
    along_axis = ((axis_row @ cov) @ axis_column)[:, 0, 0]
    # np.where(0 > x, 0, x): Python's max(x, 0.0), which the one-candidate form took.
    sigma_lateral_m = np.sqrt(np.where(0.0 > trace, 0.0, trace))
    sigma_t_s = np.sqrt(np.where(0.0 > along_axis, 0.0, along_axis)) / np.abs(along)
    return sigma_lateral_m, sigma_t_s


def committed(previous: CatchCandidate | None, t_effect_s: float, config: InterceptConfig) -> bool:
    """Whether a command taking effect at ``t_effect_s`` is within ``commit_s`` of the catch of
    ``previous`` (the last choice): the arm is committed to its plane and tilt."""
    return previous is not None and previous.t_catch_s - t_effect_s < config.commit_s


def candidates(
    estimate: DragEstimate,
    flight: FlightSolution,
    motion: CommandedMotion,
    t_effect_s: float,
    q_near,
    config: InterceptConfig = InterceptConfig(),
    geometry: ArmGeometry = IRB2000,
    T_world_base: np.ndarray = T_WORLD_BASE,
    branch: IKBranch = FRONT_NOFLIP,
    pose_key: tuple[float, float, float, float] | None = None,
) -> list[CatchCandidate]:
    """Every candidate of the catch region the ball reaches after ``t_effect_s``.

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
    config : InterceptConfig
    geometry : ArmGeometry
    T_world_base : array-like, shape (4, 4)
        The robot base's pose in the world.
    branch : IKBranch
        The IK branch to solve on (fully specified).
    pose_key : tuple, optional
        Only the candidates of this ``CatchCandidate.pose_key`` (all that ``choose`` considers
        when committed to a choice of that pose), each the same as among all.

    Returns
    -------
    list of CatchCandidate
        Ordered by plane, then by tilt fraction as configured; empty when the ball crosses no
        plane of the region above ``z_min_m`` after ``t_effect_s``.
    """
    planes = config.planes_x_m
    t_cross = crossing_times(flight, planes)
    keep = np.isfinite(t_cross) & (t_cross > t_effect_s)
    if not np.any(keep):
        return []
    planes, t_cross = planes[keep], t_cross[keep]
    p, v, dp, _ = flight.at(t_cross)
    above = (p[:, 2] >= config.z_min_m) & (np.hypot(v[:, 0], v[:, 1]) > 1e-6)
    planes, t_cross, p, v, dp = planes[above], t_cross[above], p[above], v[above], dp[above]
    if len(planes) == 0:
        return []
    cov = estimate.position_covariance(dp)
    options = [(f, r, y) for f in config.tilt_fractions for r in config.rolls_rad for y in config.yaw_offsets_rad]
    index = np.repeat(np.arange(len(planes)), len(options))
    fractions, rolls, yaws = (np.tile([o[j] for o in options], len(planes)) for j in range(3))
    T_world_tool = approach_poses_world(p[index], v[index], fractions, rolls, yaws)
    q = solve_many(geometry, np.linalg.inv(T_world_base) @ T_world_tool, q_near, branch)
    if pose_key is not None:  # the rest cannot be chosen: none of their motions is planned
        rows = np.flatnonzero(
            (planes[index] == pose_key[0]) & (fractions == pose_key[1]) & (rolls == pose_key[2]) & (yaws == pose_key[3])
        )
        index, fractions, rolls, yaws, T_world_tool, q = (
            a[rows] for a in (index, fractions, rolls, yaws, T_world_tool, q)
        )
    t_catch, p_catch, v_catch = t_cross[index], p[index], v[index]
    durations, q_at_catch = motion.reach(t_effect_s, q, t_catch)
    on_time = t_effect_s + durations + config.margin_s <= t_catch
    # The ball meets the candidate's own pose when the arm is on time, else the pose the motion
    # has reached by then; no motion, no meeting.
    T_meeting = T_world_tool.copy()
    late = np.isfinite(durations) & ~on_time
    T_meeting[late] = T_world_base @ forward_many(geometry, q_at_catch[late])
    miss, heading, tilt = _meetings(T_meeting, p_catch, v_catch)
    unreached = ~np.isfinite(durations)
    miss[unreached], heading[unreached], tilt[unreached] = np.inf, np.pi, np.pi
    sigma_lateral, sigma_t = _uncertainty(T_world_tool, v_catch, cov[index])
    planes_x, t_planes = planes.tolist(), t_cross.tolist()  # Python floats, as float() of each
    outcomes = zip(*(a.tolist() for a in (durations, on_time, miss, heading, tilt, sigma_lateral, sigma_t)))
    poses = zip(index.tolist(), fractions.tolist(), rolls.tolist(), yaws.tolist(), T_world_tool, q, outcomes)
    return [
        CatchCandidate(planes_x[i], fraction, roll, yaw, t_planes[i], p[i].copy(), v[i].copy(), T, q_n, *outcome)
        for i, fraction, roll, yaw, T, q_n, outcome in poses
    ]


def choose(
    options: list[CatchCandidate],
    t_effect_s: float,
    previous: CatchCandidate | None = None,
    config: InterceptConfig = InterceptConfig(),
) -> tuple[CatchCandidate | None, bool]:
    """The candidate to command, and whether it is on time.

    Parameters
    ----------
    options : list of CatchCandidate
    t_effect_s : float
        When the command takes effect, s.
    previous : CatchCandidate, optional
        Last frame's choice. Within ``commit_s`` of its catch only candidates of its plane and
        tilt are considered (the arm is committed: switching now would swing it away), otherwise
        the cost favours staying near it.
    config : InterceptConfig

    Returns
    -------
    (candidate, on_time)
        The cheapest acceptable candidate on time and True; else the cheapest reachable one and
        whether it is on time; ``(None, False)`` when none is reachable (or, committed, none of
        the committed plane).
    """
    reachable = [c for c in options if c.reachable]
    if committed(previous, t_effect_s, config):
        reachable = [c for c in reachable if c.pose_key == previous.pose_key]
    if not reachable:
        return None, False

    def cost(c: CatchCandidate) -> float:
        angles = (c.heading_error_rad, c.tilt_error_rad)
        value = (
            config.weight_miss * c.miss_m
            + config.weight_angle_m_per_rad * sum(angles)
            + config.weight_angle_excess_m_per_rad * sum(max(0.0, a - config.angle_free_rad) for a in angles)
            + config.weight_late_m_per_s * max(0.0, -c.slack_s(t_effect_s, config.margin_s))
            + config.weight_sigma * c.sigma_lateral_m
            + config.weight_plane * abs(c.x_m - config.preferred_x_m)
        )
        if previous is not None:
            value += config.weight_previous * (
                abs(c.x_m - previous.x_m)
                + 0.1 * abs(c.tilt_fraction - previous.tilt_fraction)
                + 0.1 * abs(c.roll_rad - previous.roll_rad)
                + 0.1 * abs(c.yaw_offset_rad - previous.yaw_offset_rad)
            )
        return value

    acceptable = [c for c in reachable if c.on_time and c.acceptable(config.angle_limit_rad)]
    if acceptable:
        return min(acceptable, key=cost), True
    best = min(reachable, key=cost)
    return best, best.on_time


def still_meets(
    previous: CatchCandidate,
    estimate: DragEstimate,
    flight: FlightSolution,
    motion: CommandedMotion,
    t_effect_s: float,
    config: InterceptConfig = InterceptConfig(),
    geometry: ArmGeometry = IRB2000,
    T_world_base: np.ndarray = T_WORLD_BASE,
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
    config : InterceptConfig
    geometry : ArmGeometry
    T_world_base : array-like, shape (4, 4)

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
    T_world_arm = T_world_base @ forward_many(geometry, motion.state_at(t_catch).q[None])
    miss, heading, tilt = (float(a[0]) for a in _meetings(T_world_arm, p, v))
    if miss > config.keep_within_m or max(heading, tilt) > config.angle_limit_rad:
        return None
    sigma_lateral, sigma_t = _uncertainty(previous.T_world_tool[None], v, estimate.position_covariance(dp))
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
