"""Closed-form forward and inverse kinematics of an ortho-parallel arm with a spherical wrist;
frames, zero pose and derivation in ``docs/robot.md``, branch choice in ``ik_selection``."""

from __future__ import annotations

import numpy as np

from vision_controller.arm.model import ArmGeometry

__all__ = [
    "COS_SLACK",
    "R_BASE_TOOL_HOME",
    "SINGULAR_SIN_Q5",
    "elbow_psi",
    "forward",
    "forward_many",
    "inverse",
    "joint_vector",
    "wrap_to_pi",
    "wrist_in_arm_plane",
]

# Below this |sin q5| the wrist is taken as singular; setting q4 = 0 there moves the pose by at
# most ~|sin q5| * pi, far below the 1e-9 round-trip tolerance.
SINGULAR_SIN_Q5 = 1e-12
# Rounding slack for the law of cosines at full stretch / full fold.
COS_SLACK = 1e-12
# Joint vectors closer than this (rad) are one solution: at full stretch / fold the two elbow
# branches coincide.
_SAME_SOLUTION_RAD = 1e-12
# A T_base_tool whose rotation is further than this from orthonormal is a caller's bug.
_ROTATION_TOLERANCE = 1e-6

# R_base_tool at q = 0: tool z along base +x, tool x along base -z.
R_BASE_TOOL_HOME = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
R_BASE_TOOL_HOME.setflags(write=False)


def _rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def wrap_to_pi(q: np.ndarray) -> np.ndarray:
    """Angles into (-pi, pi]."""
    return np.pi - np.mod(np.pi - q, 2.0 * np.pi)


def joint_vector(q, name: str) -> np.ndarray:
    """``q`` as a float array of 6 joint angles; ValueError naming ``name`` otherwise."""
    q = np.asarray(q, dtype=float)
    if q.shape != (6,):
        raise ValueError(f"{name}: expected 6 joint angles of shape (6,), got shape {q.shape}")
    return q


def elbow_psi(geometry: ArmGeometry) -> float:
    """Angle from the upper arm to the elbow-to-wrist-centre vector when q3 = 0."""
    return float(np.arctan2(geometry.c3, geometry.a2))


def wrist_in_arm_plane(geometry: ArmGeometry, q2, q3):
    """(x, z) of the wrist centre in the arm plane (x forward from joint 1's axis, z up); floats,
    or arrays of shape (n,) for arrays of angles."""
    g = geometry
    t23 = q2 + q3
    x = g.a1 + g.c2 * np.sin(q2) + g.c3 * np.cos(t23) + g.a2 * np.sin(t23)
    z = g.c1 + g.c2 * np.cos(q2) - g.c3 * np.sin(t23) + g.a2 * np.cos(t23)
    if np.ndim(x) == 0:
        return float(x), float(z)
    return x, z


def _rotations(axis: str, a: np.ndarray) -> np.ndarray:
    """``_rx`` / ``_ry`` / ``_rz`` of each angle of ``a`` (n,), shape (n, 3, 3): the same entries."""
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((len(a), 3, 3))
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    R[:, 3 - i - j, 3 - i - j] = 1.0
    R[:, i, i], R[:, i, j], R[:, j, i], R[:, j, j] = c, -s, s, c
    return R


def forward(geometry: ArmGeometry, q) -> np.ndarray:
    """The grasp point's pose for given joint angles.

    Parameters
    ----------
    geometry : ArmGeometry
    q : array-like, shape (6,)
        Joint angles, rad.

    Returns
    -------
    T_base_tool : ndarray, shape (4, 4)
        Maps tool (TCP) points to base points, m.

    Raises
    ------
    ValueError
        If ``q`` does not have shape (6,).
    """
    return forward_many(geometry, joint_vector(q, "forward: q")[None])[0]


def forward_many(geometry: ArmGeometry, q) -> np.ndarray:
    """The grasp point's pose for many joint vectors at once (``forward`` is one of them).

    Parameters
    ----------
    geometry : ArmGeometry
    q : array-like, shape (n, 6)
        Joint angles, rad.

    Returns
    -------
    T_base_tool : ndarray, shape (n, 4, 4)

    Raises
    ------
    ValueError
        If ``q`` does not have shape (n, 6).
    """
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != 6:
        raise ValueError(f"forward_many: expected q of shape (n, 6), got shape {q.shape}")
    g = geometry
    x, z = wrist_in_arm_plane(g, q[:, 1], q[:, 2])
    R1 = _rotations("z", q[:, 0])
    R_base_tool = R1 @ _rotations("y", q[:, 1] + q[:, 2])
    for axis, angle in (("x", q[:, 3]), ("y", q[:, 4]), ("x", q[:, 5])):
        R_base_tool = R_base_tool @ _rotations(axis, angle)
    R_base_tool = R_base_tool @ R_BASE_TOOL_HOME
    T_base_tool = np.zeros((len(q), 4, 4))
    T_base_tool[:, 3, 3] = 1.0
    T_base_tool[:, :3, :3] = R_base_tool
    wrist = np.column_stack([x, np.full(len(q), g.b), z])[:, :, None]
    T_base_tool[:, :3, 3] = (R1 @ wrist)[:, :, 0] + (g.c4 + g.tool_length) * R_base_tool[:, :, 2]
    return T_base_tool


def _wrist_branches(M: np.ndarray) -> list[tuple[float, float, float]]:
    """Both (q4, q5, q6) with Rx(q4) Ry(q5) Rx(q6) = M; q5 >= 0 first."""
    s5 = np.hypot(M[1, 0], M[2, 0])
    q5 = np.arctan2(s5, M[0, 0])
    q4 = np.arctan2(M[1, 0], -M[2, 0]) if s5 > SINGULAR_SIN_Q5 else 0.0
    # q6 from what is left after q4, q5: exact even where q4 is poorly conditioned (small q5).
    N = _ry(q5).T @ _rx(q4).T @ M
    q6 = np.arctan2(N[2, 1], N[1, 1])
    return [(q4, q5, q6), (q4 + np.pi, -q5, q6 + np.pi)]


def inverse(geometry: ArmGeometry, T_base_tool) -> np.ndarray:
    """Every joint solution placing the grasp point at a pose.

    Parameters
    ----------
    geometry : ArmGeometry
    T_base_tool : array-like, shape (4, 4)
        The wanted TCP pose in the base frame (rigid transform, m).

    Returns
    -------
    q : ndarray, shape (n, 6), n <= 8
        Joint angles (rad) wrapped into (-pi, pi], joint limits not applied (see
        ``ik_selection.select``); (0, 6) for an unreachable pose.

    Raises
    ------
    ValueError
        If ``T_base_tool`` is not a finite 4x4 rigid transform.
    """
    T = np.asarray(T_base_tool, dtype=float)
    if T.shape != (4, 4):
        raise ValueError(f"inverse: expected T_base_tool of shape (4, 4), got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError("inverse: T_base_tool contains non-finite values")
    R = T[:3, :3]
    rotation_error = np.max(np.abs(R.T @ R - np.eye(3)))
    if rotation_error > _ROTATION_TOLERANCE or np.linalg.det(R) < 0 or np.any(T[3] != [0, 0, 0, 1]):
        raise ValueError(
            f"inverse: T_base_tool is not a rigid transform (|R^T R - I| = {rotation_error:.3g},"
            f" det R = {np.linalg.det(R):.3g}, last row {T[3].tolist()})"
        )
    g = geometry
    c = T[:3, 3] - (g.c4 + g.tool_length) * R[:, 2]
    rho_sq = c[0] ** 2 + c[1] ** 2 - g.b**2
    if rho_sq < 0.0:
        return np.empty((0, 6))
    rho = np.sqrt(rho_sq)
    k = np.hypot(g.c3, g.a2)
    psi = elbow_psi(g)
    solutions: list[np.ndarray] = []
    for r in (rho, -rho):  # front, back
        q1 = np.arctan2(c[1], c[0]) - np.arctan2(g.b, r)
        dx, dz = r - g.a1, c[2] - g.c1
        cos_phi3 = (dx**2 + dz**2 - g.c2**2 - k**2) / (2.0 * g.c2 * k)
        if abs(cos_phi3) > 1.0 + COS_SLACK:
            continue
        bend = np.arccos(np.clip(cos_phi3, -1.0, 1.0))
        for phi3 in (bend, -bend):
            # phi3 = q3 + psi, the upper arm to elbow-wrist angle; elbow up first.
            q3 = phi3 - psi
            q2 = np.arctan2(dx, dz) - np.arctan2(k * np.sin(phi3), g.c2 + k * np.cos(phi3))
            M = (_rz(q1) @ _ry(q2 + q3)).T @ R @ R_BASE_TOOL_HOME.T
            for q4, q5, q6 in _wrist_branches(M):
                q = wrap_to_pi(np.array([q1, q2, q3, q4, q5, q6]))
                # A duplicate of one already found (e.g. the two elbows at full stretch).
                if (
                    not solutions
                    or np.min(np.max(np.abs(wrap_to_pi(q - np.array(solutions))), axis=1)) >= _SAME_SOLUTION_RAD
                ):
                    solutions.append(q)
    return np.array(solutions).reshape(-1, 6)
