"""How the gripper meets the ball: its pose against the incoming ball, where and at which
angles the ball meets a pose and how surely, and when to close it (``docs/catcher.md``, grasp)."""

from __future__ import annotations

import numpy as np

from vision_controller.arm.model import GRIPPER, GripperSpec

__all__ = ["approach_pose_world", "approach_poses_world", "close_time", "meeting", "meeting_uncertainty", "meetings"]


def approach_pose_world(
    p_world, v_world, *, tilt_fraction: float = 1.0, roll_rad: float = 0.0, yaw_offset_rad: float = 0.0
) -> np.ndarray:
    """The TCP pose catching a ball at ``p_world`` coming in with velocity ``v_world``.

    Parameters
    ----------
    p_world : array-like, shape (3,)
        Catch point (the ball's centre at the palm), world frame, m.
    v_world : array-like, shape (3,)
        The ball's velocity there, m/s.
    tilt_fraction : float
        In [0, 1]: 1 puts z_tool exactly against ``v_world``; 0 keeps its heading but levels it
        (z_tool horizontal, as the thesis's gripper).
    roll_rad : float
        Turn of the gripper about its approach axis: 0 puts x_tool down (the fingers either side,
        as the thesis's gripper), pi/2 puts the fingers above and below the ball.
    yaw_offset_rad : float
        Turn of the approach axis's heading away from the ball's, about world z (counter-clockwise
        seen from above): the gripper takes a ball some degrees off its axis, and turning the
        wrist saves the arm a longer motion.

    Returns
    -------
    T_world_tool : ndarray, shape (4, 4)
        z_tool against the ball's heading (tilted by ``tilt_fraction`` of its descent angle),
        x_tool the world's down direction made orthogonal to it and turned by ``roll_rad`` about
        z_tool, y_tool = z x x.

    Raises
    ------
    ValueError
        If a vector has the wrong shape or ``v_world`` has no horizontal component (a ball
        falling straight down has no heading to face).
    """
    p = np.asarray(p_world, dtype=float)
    v = np.asarray(v_world, dtype=float)
    if p.shape != (3,) or v.shape != (3,):
        raise ValueError(f"approach_pose_world: expected p_world and v_world of shape (3,), got {p.shape}, {v.shape}")
    if not 0.0 <= tilt_fraction <= 1.0:
        raise ValueError(f"approach_pose_world: tilt_fraction must be in [0, 1], got {tilt_fraction}")
    if float(np.hypot(v[0], v[1])) < 1e-9:
        raise ValueError(f"approach_pose_world: v_world {v.tolist()} has no horizontal heading")
    return approach_poses_world(
        p[None], v[None], tilt_fraction=[tilt_fraction], roll_rad=[roll_rad], yaw_offset_rad=[yaw_offset_rad]
    )[0]


def approach_poses_world(p_world, v_world, *, tilt_fraction, roll_rad, yaw_offset_rad) -> np.ndarray:
    """``approach_pose_world`` for many catches at once (not checked: a planner's own values).

    Parameters
    ----------
    p_world, v_world : array-like, shape (n, 3)
        Catch points and the ball's velocities there, world frame (m, m/s); every velocity with a
        horizontal component.
    tilt_fraction, roll_rad, yaw_offset_rad : array-like, shape (n,)
        As ``approach_pose_world``'s, per catch.

    Returns
    -------
    T_world_tool : ndarray, shape (n, 4, 4)
    """
    p = np.asarray(p_world, dtype=float)
    v = np.asarray(v_world, dtype=float)
    tilt_fraction, roll_rad, yaw_offset_rad = (
        np.asarray(a, dtype=float) for a in (tilt_fraction, roll_rad, yaw_offset_rad)
    )
    n = len(p)
    horizontal = np.hypot(v[:, 0], v[:, 1])
    c, s = np.cos(yaw_offset_rad), np.sin(yaw_offset_rad)
    turn = np.empty((n, 2, 2))
    turn[:, 0, 0], turn[:, 0, 1], turn[:, 1, 0], turn[:, 1, 1] = c, -s, s, c
    heading = (turn @ (-v[:, :2] / horizontal[:, None])[:, :, None])[:, :, 0]
    elevation = tilt_fraction * np.arctan2(-v[:, 2], horizontal)
    cos_elevation = np.cos(elevation)
    z = np.column_stack([cos_elevation * heading[:, 0], cos_elevation * heading[:, 1], np.sin(elevation)])
    down = np.array([0.0, 0.0, -1.0]) - z * -z[:, 2:3]
    down /= np.linalg.norm(down, axis=1, keepdims=True)
    x = np.cos(roll_rad)[:, None] * down + np.sin(roll_rad)[:, None] * np.cross(z, down)
    T_world_tool = np.zeros((n, 4, 4))
    T_world_tool[:, 3, 3] = 1.0
    T_world_tool[:, :3, 0] = x
    T_world_tool[:, :3, 1] = np.cross(z, x)
    T_world_tool[:, :3, 2] = z
    T_world_tool[:, :3, 3] = p
    return T_world_tool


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
    return tuple(float(a[0]) for a in meetings(T[None], p[None], v[None]))


def meetings(T_world_tool: np.ndarray, p_world: np.ndarray, v_world: np.ndarray):
    """``meeting`` of n poses (n, 4, 4) and balls (n, 3), as three arrays (n,)."""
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


def meeting_uncertainty(T_world_tool: np.ndarray, v_world: np.ndarray, cov: np.ndarray):
    """The 1-sigma lateral (m) and timing (s) uncertainty of meeting the ball with velocity
    ``v_world`` (n, 3), position covariance ``cov`` (n, 3, 3), at the poses (n, 4, 4): the ball
    meets the plane through the TCP normal to the approach axis; a position error dp there moves
    the meeting point by Q dp and its time by -axis.dp / along. Arrays (n,)."""
    axis = T_world_tool[:, :3, 2]
    along = np.einsum("ni,ni->n", axis, v_world)  # < 0: the ball comes in along -z_tool
    Q = np.eye(3) - (v_world[:, :, None] * axis[:, None, :]) / along[:, None, None]
    lateral = Q @ cov @ Q.transpose(0, 2, 1)
    trace = np.trace(lateral, axis1=1, axis2=2)
    along_axis = np.einsum("ni,nij,nj->n", axis, cov, axis)
    # Rounding can leave a variance of 0 a hair below it.
    sigma_lateral_m = np.sqrt(np.maximum(trace, 0.0))
    sigma_t_s = np.sqrt(np.maximum(along_axis, 0.0)) / np.abs(along)
    return sigma_lateral_m, sigma_t_s


def close_time(
    t_arrival_s: float,
    t_effect_s: float,
    *,
    previous_s: float | None = None,
    shut_after_s: float = 0.02,
    gripper: GripperSpec = GRIPPER,
) -> float:
    """When the fingers must start closing, for a command taking effect at ``t_effect_s``.

    Parameters
    ----------
    t_arrival_s : float
        Predicted time the ball's centre reaches the TCP (it rests on the palm), s.
    t_effect_s : float
        When the command carrying the answer takes effect (its frame's capture time plus the
        loop latency), s.
    previous_s : float, optional
        The close time commanded before, if any.
    shut_after_s : float
        The fingers are to be shut this long after the ball reaches the palm, s.
    gripper : GripperSpec
        For the stroke time.

    Returns
    -------
    t_close_s : float
        ``t_arrival_s + shut_after_s - stroke_s``; but ``previous_s`` when the closing it asked
        for has begun by ``t_effect_s``, and never before ``t_effect_s`` (no command acts
        earlier).
    """
    if previous_s is not None and previous_s <= t_effect_s:
        return previous_s
    return max(t_arrival_s + shut_after_s - gripper.stroke_s, t_effect_s)
