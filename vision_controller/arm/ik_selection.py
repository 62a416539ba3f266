"""Choosing the joints to command from the closed-form IK: branches, joint ranges, nearest solution.

The branch conventions (front, elbow up, noflip): ``docs/robot.md``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from vision_controller.arm.kinematics import (
    COS_SLACK,
    R_BASE_TOOL_HOME,
    SINGULAR_SIN_Q5,
    elbow_psi,
    joint_vector,
    wrap_to_pi,
    wrist_in_arm_plane,
)
from vision_controller.arm.model import FRONT_NOFLIP, ArmGeometry, ArmModel, IKBranch

__all__ = [
    "NO_SOLUTION_IN_BRANCH",
    "NO_SOLUTION_ON_ARM_BRANCH",
    "NO_SOLUTION_WITHIN_LIMITS",
    "OK",
    "UNREACHABLE",
    "IKResult",
    "branch_of",
    "select",
    "solve",
    "solve_many",
    "within_limits",
]

OK = "ok"
UNREACHABLE = "unreachable"
NO_SOLUTION_IN_BRANCH = "no solution in the requested configuration"
NO_SOLUTION_WITHIN_LIMITS = "no solution within joint limits"
NO_SOLUTION_ON_ARM_BRANCH = "no solution on the arm's IK branch within its joint ranges"


@dataclass(frozen=True, eq=False)  # eq would compare arrays elementwise
class IKResult:
    """``q`` (6,) in radians when a branch was found, else ``None`` with the ``reason``."""

    q: np.ndarray | None
    reason: str

    @property
    def ok(self) -> bool:
        return self.q is not None


def within_limits(geometry: ArmGeometry, q) -> bool | np.ndarray:
    """Whether joint angles lie inside the joint ranges.

    Parameters
    ----------
    geometry : ArmGeometry
    q : array-like, shape (6,) or (n, 6)
        Joint angles, rad.

    Returns
    -------
    inside : bool, or ndarray of bool, shape (n,)

    Raises
    ------
    ValueError
        If ``q`` has another shape.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim not in (1, 2) or q.shape[-1] != 6:
        raise ValueError(f"within_limits: expected q of shape (6,) or (n, 6), got shape {q.shape}")
    inside = np.all((q >= geometry.q_min) & (q <= geometry.q_max), axis=-1)
    return bool(inside) if q.ndim == 1 else inside


def branch_of(geometry: ArmGeometry, q) -> IKBranch:
    """The branch (front, elbow up, noflip) joint angles ``q`` are on.

    Parameters
    ----------
    geometry : ArmGeometry
    q : array-like, shape (6,)
        Joint angles, rad.

    Returns
    -------
    IKBranch
        Fully specified (no ``None``).

    Raises
    ------
    ValueError
        If ``q`` does not have shape (6,).
    """
    q = joint_vector(q, "branch_of: q")
    x, _ = wrist_in_arm_plane(geometry, q[1], q[2])
    return IKBranch(
        front=bool(x >= 0.0),
        elbow_up=bool(np.sin(q[2] + elbow_psi(geometry)) >= 0.0),
        noflip=bool(np.cos(q[3]) >= 0.0),
    )


def _equivalents_in_limits(geometry: ArmGeometry, q: np.ndarray) -> list[np.ndarray]:
    """Every q + 2 pi k (per joint) inside the joint ranges; j4, j6 may have several."""
    per_joint = []
    for qi, lo, hi in zip(q, geometry.q_min, geometry.q_max):
        turns = np.arange(np.ceil((lo - qi) / (2 * np.pi)), np.floor((hi - qi) / (2 * np.pi)) + 1)
        per_joint.append(qi + 2 * np.pi * turns)
    return [np.array(combo) for combo in itertools.product(*per_joint)]


def select(geometry: ArmGeometry, solutions, q_current, *, branch: IKBranch = FRONT_NOFLIP) -> IKResult:
    """The solution of ``branch`` inside the joint ranges nearest the current joints.

    Parameters
    ----------
    geometry : ArmGeometry
    solutions : array-like, shape (n, 6)
        Joint solutions (rad), e.g. from ``inverse``. Each row also stands for its 2 pi
        multiples on joints whose range allows them.
    q_current : array-like, shape (6,)
        Joint angles (rad) to be nearest to: plain Euclidean distance, unweighted.
    branch : IKBranch

    Returns
    -------
    IKResult
        ``q`` and ``OK``; or ``q = None`` with ``UNREACHABLE``, ``NO_SOLUTION_IN_BRANCH`` or
        ``NO_SOLUTION_WITHIN_LIMITS``.

    Raises
    ------
    ValueError
        If ``solutions`` or ``q_current`` have the wrong shape.
    """
    solutions = np.asarray(solutions, dtype=float)
    if solutions.ndim != 2 or solutions.shape[1] != 6:
        raise ValueError(f"select: expected solutions of shape (n, 6), got shape {solutions.shape}")
    q_current = joint_vector(q_current, "select: q_current")
    if len(solutions) == 0:
        return IKResult(None, UNREACHABLE)
    wanted = [q for q in solutions if branch.accepts(branch_of(geometry, q))]
    if not wanted:
        return IKResult(None, NO_SOLUTION_IN_BRANCH)
    candidates = [c for q in wanted for c in _equivalents_in_limits(geometry, q)]
    if not candidates:
        return IKResult(None, NO_SOLUTION_WITHIN_LIMITS)
    best = min(candidates, key=lambda c: float(np.linalg.norm(c - q_current)))
    return IKResult(best, OK)


def solve(arm: ArmModel, T_base_tool, q_near) -> IKResult:
    """``solve_many`` of one pose (4, 4): the joints to command, or ``NO_SOLUTION_ON_ARM_BRANCH``."""
    q = solve_many(arm, np.asarray(T_base_tool, dtype=float)[None], q_near)[0]
    return IKResult(q, OK) if np.all(np.isfinite(q)) else IKResult(None, NO_SOLUTION_ON_ARM_BRANCH)


def solve_many(arm: ArmModel, T_base_tool, q_near) -> np.ndarray:
    """The joints placing the TCP at each pose on the arm's IK branch, nearest ``q_near``.

    The closed form of ``inverse``, vectorised over poses, on ``arm.branch`` alone; then, per
    joint, the 2 pi multiple inside the joint range nearest ``q_near`` (per joint is nearest
    overall: the distance is a sum over joints).

    Parameters
    ----------
    arm : ArmModel
        The geometry, joint ranges and (fully specified) branch.
    T_base_tool : array-like, shape (n, 4, 4)
        Wanted TCP poses in the base frame (rigid transforms, not checked: a planner's own poses).
    q_near : array-like, shape (6,)
        Joint angles (rad) each solution should be nearest to.

    Returns
    -------
    q : ndarray, shape (n, 6)
        Joint angles, rad; a row of NaN where the pose is unreachable on that branch or only
        past a joint limit.

    Raises
    ------
    ValueError
        If the shapes are wrong.
    """
    T = np.asarray(T_base_tool, dtype=float)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"solve_many: expected T_base_tool of shape (n, 4, 4), got shape {T.shape}")
    q_current = joint_vector(q_near, "solve_many: q_near")
    g, branch = arm.geometry, arm.branch
    R = T[:, :3, :3]
    c = T[:, :3, 3] - (g.c4 + g.tool_length) * R[:, :, 2]
    with np.errstate(invalid="ignore"):
        rho = np.sqrt(c[:, 0] ** 2 + c[:, 1] ** 2 - g.b**2)  # NaN: unreachable
        r = rho if branch.front else -rho
        q1 = np.arctan2(c[:, 1], c[:, 0]) - np.arctan2(g.b, r)
        k = np.hypot(g.c3, g.a2)
        dx, dz = r - g.a1, c[:, 2] - g.c1
        cos_phi3 = (dx**2 + dz**2 - g.c2**2 - k**2) / (2.0 * g.c2 * k)
        cos_phi3 = np.where(np.abs(cos_phi3) > 1.0 + COS_SLACK, np.nan, np.clip(cos_phi3, -1.0, 1.0))
        phi3 = np.arccos(cos_phi3) * (1.0 if branch.elbow_up else -1.0)
    q3 = phi3 - elbow_psi(g)
    q2 = np.arctan2(dx, dz) - np.arctan2(k * np.sin(phi3), g.c2 + k * np.cos(phi3))
    # M = (Rz(q1) Ry(q2 + q3))^T R R_home^T, the wrist's X-Y-X rotation.
    c1, s1 = np.cos(q1), np.sin(q1)
    c23, s23 = np.cos(q2 + q3), np.sin(q2 + q3)
    R_arm = np.zeros((len(T), 3, 3))
    R_arm[:, 0, 0], R_arm[:, 0, 1], R_arm[:, 0, 2] = c1 * c23, -s1, c1 * s23
    R_arm[:, 1, 0], R_arm[:, 1, 1], R_arm[:, 1, 2] = s1 * c23, c1, s1 * s23
    R_arm[:, 2, 0], R_arm[:, 2, 2] = -s23, c23
    M = np.einsum("nji,njk,lk->nil", R_arm, R, R_BASE_TOOL_HOME)
    s5 = np.hypot(M[:, 1, 0], M[:, 2, 0])
    q5 = np.arctan2(s5, M[:, 0, 0])
    q4 = np.where(s5 > SINGULAR_SIN_Q5, np.arctan2(M[:, 1, 0], -M[:, 2, 0]), 0.0)
    # q6 from N = Ry(q5)^T Rx(q4)^T M: N[2, 1] and N[1, 1] need only rows 1, 2 of Rx(q4)^T M.
    c4, s4 = np.cos(q4), np.sin(q4)
    row1 = c4[:, None] * M[:, 1, :] + s4[:, None] * M[:, 2, :]
    row2 = -s4[:, None] * M[:, 1, :] + c4[:, None] * M[:, 2, :]
    c5, s5_signed = np.cos(q5), np.sin(q5)
    N21 = s5_signed * M[:, 0, 1] + c5 * row2[:, 1]
    q6 = np.arctan2(N21, row1[:, 1])
    # The two wrist solutions: (q4, q5, q6) and (q4 + pi, -q5, q6 + pi); noflip is cos(q4) >= 0.
    flip = (np.cos(q4) >= 0.0) != branch.noflip
    q4 = np.where(flip, q4 + np.pi, q4)
    q5 = np.where(flip, -q5, q5)
    q6 = np.where(flip, q6 + np.pi, q6)
    q = wrap_to_pi(np.column_stack([q1, q2, q3, q4, q5, q6]))
    # Per joint, the nearest of q - 2 pi, q, q + 2 pi inside the range.
    lo, hi = np.array(g.q_min), np.array(g.q_max)
    shifted = q[:, :, None] + 2.0 * np.pi * np.array([-1.0, 0.0, 1.0])
    inside = (shifted >= lo[:, None]) & (shifted <= hi[:, None])
    distance = np.where(inside, np.abs(shifted - q_current[:, None]), np.inf)
    best = np.take_along_axis(shifted, np.argmin(distance, axis=2)[:, :, None], axis=2)[:, :, 0]
    best[~np.all(np.any(inside, axis=2), axis=1)] = np.nan
    return best
