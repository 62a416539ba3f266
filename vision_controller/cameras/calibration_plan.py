"""The calibration's robot motions: stops over the catch region that the arm reaches and both cameras
see, visited in a short order, and the fast moves that time the cameras (docs/calibration.md)."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from vision_controller.arm.ik_selection import solve
from vision_controller.arm.model import R_WORLD_TOOL_GRASP, ArmLimits, ArmModel
from vision_controller.cameras.extrinsics import CATCH_REGION_WORLD_M, CameraModel, plan_flange_poses, project_px

__all__ = ["CalibrationPlan", "move_time_s", "nearest_neighbour_order", "plan_calibration"]

_log = logging.getLogger(__name__)

# The timing moves swing the target across the catch region: between its two sides in y, a random
# height, this far inside the region's faces (m, world frame).
_MOVE_INSET_M = 0.1


@dataclass(frozen=True, eq=False)
class CalibrationPlan:
    """Where the arm goes while it calibrates.

    Attributes
    ----------
    q_stops : ndarray, shape (S, 6)
        The stops' joint angles (rad), in visiting order.
    T_base_tool : ndarray, shape (S, 4, 4)
        The tool pose planned at each stop (the reported joints decide the one used).
    q_moves : ndarray, shape (M, 6)
        The timing moves' targets (rad), visited in order after the last stop at full speed.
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
    margin_px: float = 10.0,
    move_margin_px: float = 20.0,
) -> CalibrationPlan:
    """The stops and the timing moves for a cell whose cameras are nominally ``cameras``.

    The stops are ``plan_flange_poses`` of the tool (the target at ``p_tool_target`` in the tool
    frame), turned about the thesis's grasp orientation (tool z along world +x, towards the
    cameras), kept where the controller's IK finds joints on the arm's branch within its ranges,
    then ordered by ``nearest_neighbour_order`` from ``q_start``. The ``moves`` timing moves go
    from side to side of the catch region at a random height in the grasp orientation, each end
    ``move_margin_px`` inside both nominal images.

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
    R_base_tool = arm.T_base_world[:3, :3] @ R_WORLD_TOOL_GRASP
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
        R_base_tool,
        p_target,
        reachable,
        max_turn_deg=max_turn_deg,
        margin_px=margin_px,
    )
    T = np.array(plan.T_base_flange).reshape(-1, 4, 4)
    q = np.array([solve(arm, T_pose, q_start).q for T_pose in T]).reshape(-1, 6)
    order = nearest_neighbour_order(q, q_start, arm.limits)
    q_last = q[order[-1]] if len(q) else q_start
    q_moves = _timing_moves(arm, cameras, size, p_target, moves, q_last, seed, move_margin_px)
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
    size: tuple[int, int],
    p_target: np.ndarray,
    moves: int,
    q_from: np.ndarray,
    seed: int,
    margin_px: float,
) -> np.ndarray:
    """``moves`` targets alternating between the catch region's two sides in y (grasp orientation)."""
    rng = np.random.default_rng([seed, 1])
    lo, hi = (np.asarray(b, dtype=float) + s * _MOVE_INSET_M for b, s in zip(CATCH_REGION_WORLD_M, (1.0, -1.0)))
    T_base_world = arm.T_base_world
    R_base_tool = T_base_world[:3, :3] @ R_WORLD_TOOL_GRASP
    targets, q_near, tries = [], np.asarray(q_from, dtype=float), 0
    while len(targets) < moves and tries < 50 * max(moves, 1):
        tries += 1
        # The outer 30 % of the region's width on alternating sides: long, fast moves.
        side = 0.3 * rng.uniform()
        y = lo[1] + (side if len(targets) % 2 == 0 else 1.0 - side) * (hi[1] - lo[1])
        p_world = np.array([rng.uniform(lo[0], hi[0]), y, rng.uniform(lo[2], hi[2])])
        p_base = T_base_world[:3, :3] @ p_world + T_base_world[:3, 3]
        if not _in_view(cameras, size, p_base, margin_px):
            continue
        T = np.eye(4)
        T[:3, :3] = R_base_tool
        T[:3, 3] = p_base - R_base_tool @ p_target
        ik = solve(arm, T, q_near)
        if not ik.ok:
            continue
        targets.append(ik.q)
        q_near = ik.q
    return np.array(targets).reshape(-1, 6)
