"""The calibration's robot motions: stops over the catch region that the arm reaches and both cameras
see, visited in a short order, and the fast moves that time the cameras (docs/calibration.md)."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from vision_controller.arm.ik_selection import solve, within_limits
from vision_controller.arm.kinematics import forward
from vision_controller.arm.model import ArmLimits, ArmModel
from vision_controller.cameras.extrinsics import CATCH_REGION_WORLD_M, CameraModel, plan_flange_poses, project_px

__all__ = ["CalibrationPlan", "facing_rotation", "move_time_s", "nearest_neighbour_order", "plan_calibration"]

_log = logging.getLogger(__name__)

# The timing moves swing joint 1 by at most this many half degrees either way (30 deg): wider, the
# camera would see the gripper from its side.
_SWING_STEPS = 60


@dataclass(frozen=True, eq=False)
class CalibrationPlan:
    """Where the arm goes while it calibrates.

    Attributes
    ----------
    q_stops : ndarray, shape (S, 6)
        The stops' joint angles (rad), in visiting order after the timing moves.
    T_base_tool : ndarray, shape (S, 4, 4)
        The tool pose planned at each stop (the reported joints decide the one used).
    q_moves : ndarray, shape (M + 1, 6)
        The timing moves' start, then each move's end (rad), visited first, at full speed; empty
        without timing moves.
    unseen, unreachable : int
        Poses drawn and skipped: the target outside a nominal image, or no IK solution on the
        arm's branch within its joint ranges.
    """

    q_stops: np.ndarray
    T_base_tool: np.ndarray
    q_moves: np.ndarray
    unseen: int
    unreachable: int

    @property
    def skipped(self) -> int:
        return self.unseen + self.unreachable


def move_time_s(q_from, q_to, limits: ArmLimits) -> np.ndarray:
    """The time a point-to-point move from rest to rest takes, per move: the slowest joint's
    velocity- and acceleration-limited (trapezoid) time, jerk neglected.

    Parameters
    ----------
    q_from, q_to : array-like, shape (..., 6)
        Joint angles, rad (broadcast against each other).
    limits : ArmLimits

    Returns
    -------
    ndarray, shape (...)
    """
    distance = np.abs(np.asarray(q_to, dtype=float) - np.asarray(q_from, dtype=float))
    v, a = np.asarray(limits.velocity_rad_s), np.asarray(limits.acceleration_rad_s2)
    cruising = distance >= v**2 / a
    t = np.where(cruising, distance / v + v / a, 2.0 * np.sqrt(distance / a))
    return t.max(axis=-1)


def nearest_neighbour_order(q: np.ndarray, q_start, limits: ArmLimits) -> np.ndarray:
    """A short order (indices into ``q`` (S, 6)) to visit the stops in from ``q_start`` (6,), by
    ``move_time_s``: always to the stop reached soonest, then 2-opt (a stretch of the walk reversed
    wherever that shortens it) until no reversal does."""
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != 6:
        raise ValueError(f"q: expected joint angles of shape (S, 6), got {q.shape}")
    nodes = np.vstack([np.asarray(q_start, dtype=float)[None], q])  # node 0: where the arm is
    D = move_time_s(nodes[:, None], nodes[None], limits)
    path, left = [0], set(range(1, len(nodes)))
    while left:
        candidates = np.fromiter(left, dtype=int)
        nxt = int(candidates[np.argmin(D[path[-1], candidates])])
        path.append(nxt)
        left.remove(nxt)
    path = np.array(path)
    improved = True
    while improved:
        improved = False
        for i in range(1, len(path) - 1):
            # Reversing path[i..j]: edges (i-1, i) and (j, j+1) become (i-1, j) and (i, j+1).
            j = np.arange(i + 1, len(path))
            after = np.append(path[j[:-1] + 1], -1)
            old = D[path[i - 1], path[i]] + np.where(after >= 0, D[path[j], after], 0.0)
            new = D[path[i - 1], path[j]] + np.where(after >= 0, D[path[i], after], 0.0)
            best = int(np.argmin(new - old))
            if new[best] - old[best] < -1e-9:
                path[i : j[best] + 1] = path[i : j[best] + 1][::-1].copy()
                improved = True
    return path[1:] - 1


def facing_rotation(p_base, toward_base) -> np.ndarray:
    """``R_base_tool`` (3, 3) of a gripper at ``p_base`` (3,) facing ``toward_base`` (3,): tool z
    (the approach axis) towards it, the fingers (along tool y) above and below the target, tool x
    horizontal.

    Seen from near its approach axis, the closed fingers hide the held ball's rim symmetrically; a
    view tilted towards one finger hides more of one side and pulls the ball's centroid away from
    its centre (up to ~2 px at 30 deg here). Facing the cameras, with the fingers across the
    direction the cameras are spread along (horizontally), keeps that tilt small for both.
    """
    z = np.asarray(toward_base, dtype=float) - np.asarray(p_base, dtype=float)
    z /= np.linalg.norm(z)
    y = np.array([0.0, 0.0, 1.0]) - z[2] * z  # base z is up
    y /= np.linalg.norm(y)
    return np.column_stack([np.cross(y, z), y, z])


def _in_view(cameras: Mapping[str, CameraModel], size: tuple[int, int], p_base: np.ndarray, margin_px: float) -> bool:
    width, height = size
    for camera in cameras.values():
        u, v = project_px(camera, p_base[None])[0]
        if not (margin_px <= u <= width - 1 - margin_px and margin_px <= v <= height - 1 - margin_px):
            return False
    return True


def plan_calibration(
    *,
    arm: ArmModel,
    cameras: Mapping[str, CameraModel],
    size: tuple[int, int],
    p_tool_target,
    stops: int,
    moves: int,
    q_start,
    seed: int,
    max_turn_deg: float = 30.0,
    turn_axis_weights: tuple[float, float, float] = (0.0, 1.0, 0.5),
    margin_px: float = 10.0,
    move_margin_px: float = 20.0,
) -> CalibrationPlan:
    """The stops and the timing moves for a cell whose cameras are nominally ``cameras``.

    The stops are ``plan_flange_poses`` of the tool (the target at ``p_tool_target`` in the tool
    frame), facing the cameras (``facing_rotation`` towards the midpoint of their centres) and
    turned up to ``max_turn_deg`` about an axis weighted per tool axis by ``turn_axis_weights``
    (by default about the fingers' axis, which swings the gripper sideways without tilting the
    view towards a finger, and half as much about the approach axis; never about tool x, which
    would), kept where the controller's IK finds joints on the arm's branch within its ranges,
    then ordered by ``nearest_neighbour_order`` from the timing moves' end. The ``moves`` timing moves,
    first (so that the stops can use the time offsets they show), swing
    joint 1 alone from side to side of the catch region's middle, facing the cameras, each end
    ``move_margin_px`` inside both nominal images (``_timing_moves``).

    Parameters
    ----------
    arm : ArmModel
        The drawing's arm: geometry, limits, base pose, IK branch.
    cameras : mapping of camera id to CameraModel
        The nominal cameras, in the base frame of the drawing.
    size : (width, height) in pixels
    p_tool_target : array-like, shape (3,)
        The target's centre in the tool frame, by its drawing (m).
    stops, moves : int
        How many of each to plan (fewer stops when the region runs out of poses).
    q_start : array-like, shape (6,)
        Where the arm is (rad).
    seed : int
    """
    if stops < 0 or moves < 0:
        raise ValueError(f"stops and moves must be >= 0, got {stops} and {moves}")
    q_start = np.asarray(q_start, dtype=float)
    p_target = np.asarray(p_tool_target, dtype=float)
    centre = np.mean([camera.T_base_camera[:3, 3] for camera in cameras.values()], axis=0)
    unreachable = 0

    def reachable(T_base_tool: np.ndarray) -> bool:
        nonlocal unreachable
        ok = solve(arm, T_base_tool, q_start).ok
        unreachable += not ok
        return ok

    plan = plan_flange_poses(
        stops,
        seed,
        cameras,
        size,
        arm.T_world_base,
        lambda p_base: facing_rotation(p_base, centre),
        p_target,
        reachable,
        max_turn_deg=max_turn_deg,
        margin_px=margin_px,
        turn_axis_weights=turn_axis_weights,
    )
    T = np.array(plan.T_base_flange).reshape(-1, 4, 4)
    q = np.array([solve(arm, T_pose, q_start).q for T_pose in T]).reshape(-1, 6)
    q_moves = _timing_moves(arm, cameras, centre, size, p_target, moves, q_start, seed, move_margin_px)
    order = nearest_neighbour_order(q, q_moves[-1] if len(q_moves) else q_start, arm.limits)
    unseen = plan.skipped - unreachable
    _log.info(
        "calibration plan: %d stops (%d poses not in view, %d not reachable), %d timing moves",
        len(q),
        unseen,
        unreachable,
        len(q_moves),
    )
    return CalibrationPlan(q[order], T[order], q_moves, unseen, unreachable)


def _timing_moves(
    arm: ArmModel,
    cameras: Mapping[str, CameraModel],
    centre: np.ndarray,
    size: tuple[int, int],
    p_target: np.ndarray,
    moves: int,
    q_from: np.ndarray,
    seed: int,
    margin_px: float,
) -> np.ndarray:
    """The timing moves' start, facing ``centre`` at the middle of the catch region, then ``moves``
    swings of joint 1 alone, alternately to either side, each 60-100 % of the widest one (at most
    30 deg) that keeps the target ``margin_px`` inside both images.

    Joint 1 turns the gripper about the vertical, the fingers' axis when facing the cameras, so the
    target's image sweeps across both views without the fingers hiding more of it on one side
    (moves of every joint tilt the gripper by tens of degrees on their way, and the centroid with it).
    """
    if moves == 0:
        return np.zeros((0, 6))
    lo, hi = (np.asarray(b, dtype=float) for b in CATCH_REGION_WORLD_M)
    T_base_world = arm.T_base_world
    p_base = T_base_world[:3, :3] @ (0.5 * (lo + hi)) + T_base_world[:3, 3]
    T = np.eye(4)
    T[:3, :3] = facing_rotation(p_base, centre)
    T[:3, 3] = p_base - T[:3, :3] @ p_target
    ik = solve(arm, T, q_from)
    if not ik.ok:
        return np.zeros((0, 6))
    q0 = ik.q

    def swung(dq1: float) -> np.ndarray:
        q = q0.copy()
        q[0] += dq1
        return q

    def fits(dq1: float) -> bool:
        q = swung(dq1)
        T_tool = forward(arm.geometry, q)
        return bool(within_limits(arm.geometry, q)) and _in_view(
            cameras, size, T_tool[:3, :3] @ p_target + T_tool[:3, 3], margin_px
        )

    step = np.deg2rad(0.5)
    widest = {}
    for side in (-1.0, 1.0):
        k = 0
        while k < _SWING_STEPS and fits(side * (k + 1) * step):
            k += 1
        widest[side] = k * step
    rng = np.random.default_rng([seed, 1])
    ends = [
        swung((1.0 if k % 2 == 0 else -1.0) * widest[1.0 if k % 2 == 0 else -1.0] * rng.uniform(0.6, 1.0))
        for k in range(moves)
    ]
    return np.array([q0, *ends])
