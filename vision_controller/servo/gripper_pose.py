"""The gripper seen by the cameras: its markers where the kinematics put them, their images, and
the tool's pose solved from every marker ray of both cameras, with its covariance (``docs/servo.md``)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["ToolPose", "marker_points", "project_points", "projection_jacobian", "rotation", "skew", "solve_tool_pose"]


def skew(v: np.ndarray) -> np.ndarray:
    """(..., 3, 3): the cross-product matrices of vectors ``v`` (..., 3), ``skew(a) @ b = a x b``."""
    v = np.asarray(v, dtype=float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    S[..., 1, 0], S[..., 2, 0], S[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return S


def rotation(rvec: np.ndarray) -> np.ndarray:
    """(3, 3): the rotation by the rotation vector ``rvec`` (3,) (Rodrigues)."""
    angle = float(np.linalg.norm(rvec))
    K = skew(rvec)
    if angle < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(angle) / angle * K + (1.0 - np.cos(angle)) / angle**2 * (K @ K)


def marker_points(T_world_tool: np.ndarray, positions_tool_m: np.ndarray) -> np.ndarray:
    """(N, 3): the markers at ``positions_tool_m`` (N, 3) of the tool frame, in the world, for the
    tool's pose ``T_world_tool`` (4, 4)."""
    T = np.asarray(T_world_tool, dtype=float)
    p = np.asarray(positions_tool_m, dtype=float)
    if T.shape != (4, 4) or p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"expected T_world_tool (4, 4) and positions_tool_m (N, 3), got {T.shape} and {p.shape}")
    return p @ T[:3, :3].T + T[:3, 3]


def project_points(P: np.ndarray, p_world: np.ndarray) -> np.ndarray:
    """(N, 2): the pixels of world points ``p_world`` (N, 3) through ``P`` (3, 4); NaN behind it."""
    h = np.asarray(p_world, dtype=float) @ P[:, :3].T + P[:, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = h[:, :2] / h[:, 2:]
    uv[h[:, 2] <= 0.0] = np.nan
    return uv


def projection_jacobian(P: np.ndarray, p_world: np.ndarray) -> np.ndarray:
    """(N, 2, 3): d(pixel)/d(world point) of ``P`` (3, 4) at the points ``p_world`` (N, 3)."""
    h = np.asarray(p_world, dtype=float) @ P[:, :3].T + P[:, 3]
    uv = h[:, :2] / h[:, 2:]
    return (P[None, :2, :3] - uv[:, :, None] * P[None, 2:3, :3]) / h[:, 2, None, None]


@dataclass(frozen=True, eq=False)
class ToolPose:
    """The tool's pose as the cameras see it: ``T_world_tool`` (4, 4), ``covariance`` (6, 6) of its
    error (rotation vector in the world frame, rad, then the tool origin's position, m),
    ``rms_px`` the whitened residual's RMS and ``observations`` the marker images it used."""

    T_world_tool: np.ndarray
    covariance: np.ndarray
    rms_px: float
    observations: int


def solve_tool_pose(
    *,
    projections: Sequence[np.ndarray],
    uv: Sequence[np.ndarray],
    sigma_px: Sequence[np.ndarray],
    positions_tool_m: np.ndarray,
    T_world_tool_guess: np.ndarray,
    iterations: int = 5,
) -> ToolPose | None:
    """The tool pose whose markers project where the cameras saw them (Gauss-Newton, whitened).

    Parameters
    ----------
    projections : sequence of array-like, shape (3, 4)
        Each camera's ``P`` to undistorted pixels.
    uv : sequence of array-like, shape (N, 2)
        Per camera, each marker's undistorted pixel, NaN rows where it was not found.
    sigma_px : sequence of array-like, shape (N,)
        Per camera, each detection's 1-sigma error, pixels.
    positions_tool_m : array-like, shape (N, 3)
        The markers in the tool frame.
    T_world_tool_guess : array-like, shape (4, 4)
        Where to start (the kinematics' pose).
    iterations : int

    Returns
    -------
    ToolPose or None
        None when fewer than three markers, or fewer than four marker images, were seen (the pose
        is not pinned), or the normal equations are singular.

    Raises
    ------
    ValueError
        If the shapes disagree.
    """
    positions = np.asarray(positions_tool_m, dtype=float)
    n = len(positions)
    if positions.shape != (n, 3) or not len(projections) == len(uv) == len(sigma_px):
        raise ValueError("expected positions_tool_m (N, 3) and one uv and sigma_px per projection")
    rows = []
    for P, uv_c, s_c in zip(projections, uv, sigma_px):
        uv_c, s_c = np.asarray(uv_c, dtype=float), np.asarray(s_c, dtype=float)
        if uv_c.shape != (n, 2) or s_c.shape != (n,):
            raise ValueError(f"expected uv (N, 2) and sigma_px (N,) with N = {n}, got {uv_c.shape} and {s_c.shape}")
        seen = np.all(np.isfinite(uv_c), axis=1) & np.isfinite(s_c) & (s_c > 0)
        rows.append((np.asarray(P, dtype=float), seen, uv_c, s_c))
    seen_any = np.any([seen for _, seen, _, _ in rows], axis=0)
    count = sum(int(seen.sum()) for _, seen, _, _ in rows)
    if seen_any.sum() < 3 or count < 4:
        return None
    T = np.array(T_world_tool_guess, dtype=float)
    for _ in range(iterations):
        H, g, r_all = np.zeros((6, 6)), np.zeros(6), []
        p_world = marker_points(T, positions)
        for P, seen, uv_c, s_c in rows:
            if not seen.any():
                continue
            p = p_world[seen]
            r = (uv_c[seen] - project_points(P, p)) / s_c[seen, None]
            J_p = projection_jacobian(P, p) / s_c[seen, None, None]
            # d p / d(rotation about the tool origin, translation)
            J = np.concatenate([-J_p @ skew(p - T[:3, 3]), J_p], axis=2).reshape(-1, 6)
            H += J.T @ J
            g += J.T @ r.ravel()
            r_all.append(r.ravel())
        if np.linalg.cond(H) > 1e12:
            return None
        step = np.linalg.solve(H, g)
        update = np.eye(4)
        update[:3, :3] = rotation(step[:3])
        T_new = np.eye(4)
        T_new[:3, :3] = update[:3, :3] @ T[:3, :3]
        T_new[:3, 3] = T[:3, 3] + step[3:]
        T = T_new
        if np.linalg.norm(step) < 1e-9:
            break
    r = np.concatenate(r_all)
    return ToolPose(T, np.linalg.inv(H), float(np.sqrt(np.mean(r**2))), count)
