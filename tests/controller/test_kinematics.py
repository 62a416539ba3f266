"""Closed-form kinematics of the controller's arm: round trips, branches, window, rejections."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vision_controller.arm.ik_selection import (
    NO_SOLUTION_IN_BRANCH,
    NO_SOLUTION_ON_ARM_BRANCH,
    NO_SOLUTION_WITHIN_LIMITS,
    OK,
    UNREACHABLE,
    branch_of,
    select,
    solve,
    solve_many,
    within_limits,
)
from vision_controller.arm.kinematics import forward, inverse
from vision_controller.arm.model import (
    ANY_BRANCH,
    FRONT_NOFLIP,
    IRB2000,
    T_WORLD_BASE,
    ArmGeometry,
    ArmModel,
    IKBranch,
    grasp_pose_world,
)
from world_server.robot.urdf import READY_Q_RAD

G = IRB2000
ARM = ArmModel()
Q_MIN = np.array(G.q_min)
Q_MAX = np.array(G.q_max)
T_BASE_WORLD = np.linalg.inv(T_WORLD_BASE)
WINDOW_Y_M = np.linspace(-0.35, 0.15, 11)
WINDOW_Z_M = np.linspace(0.6, 1.0, 9)


def wrap(q):
    return np.pi - np.mod(np.pi - np.asarray(q), 2 * np.pi)


def pose_error(T_a, T_b) -> tuple[float, float]:
    """(position error in m, rotation angle between the two orientations in rad)."""
    position = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
    angle = float(Rotation.from_matrix(T_a[:3, :3].T @ T_b[:3, :3]).magnitude())
    return position, angle


def catch_target(y_m: float, z_m: float) -> np.ndarray:
    """T_base_tool for a grasp at world (-3, y, z) with the thesis 6.3 orientation."""
    return T_BASE_WORLD @ grasp_pose_world([-3.0, y_m, z_m])


def test_home_pose_is_abb_home():
    T_base_tool = forward(G, np.zeros(6))
    reach = G.a1 + G.c3 + G.c4 + G.tool_length
    np.testing.assert_allclose(T_base_tool[:3, 3], [reach, G.b, G.c1 + G.c2 + G.a2], atol=1e-15)
    np.testing.assert_allclose(T_base_tool[:3, :3], [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-15)


def test_joint_directions():
    # Positive q2 leans the upper arm forward, positive q3 and q5 tip the forearm / tool down.
    home = forward(G, np.zeros(6))[:3, 3]
    for joint in (1, 2, 4):
        q = np.zeros(6)
        q[joint] = 0.1
        assert forward(G, q)[2, 3] < home[2], joint
    q = np.zeros(6)
    q[0] = 0.1
    assert forward(G, q)[1, 3] > 0.0  # joint 1 counter-clockwise seen from above


def test_round_trip_every_solution_1000_poses():
    rng = np.random.default_rng(20240601)
    worst_position, worst_angle = 0.0, 0.0
    for _ in range(1000):
        q = rng.uniform(Q_MIN, Q_MAX)
        T_base_tool = forward(G, q)
        solutions = inverse(G, T_base_tool)
        assert 1 <= len(solutions) <= 8
        assert np.all(solutions > -np.pi) and np.all(solutions <= np.pi)
        for s in solutions:
            position, angle = pose_error(forward(G, s), T_base_tool)
            worst_position, worst_angle = max(worst_position, position), max(worst_angle, angle)
        assert np.min(np.max(np.abs(wrap(solutions - q)), axis=1)) < 1e-8
    assert worst_position <= 1e-9
    assert worst_angle <= 1e-9


def test_generic_pose_has_all_eight_branches_once():
    rng = np.random.default_rng(7)
    for _ in range(50):
        solutions = inverse(G, forward(G, rng.uniform(Q_MIN, Q_MAX)))
        assert len(solutions) == 8
        branches = {branch_of(G, s) for s in solutions}
        assert len(branches) == 8


def test_wrist_singularity_sets_q4_to_zero():
    q = np.array([0.3, 0.2, -0.4, 0.7, 0.0, 0.2])
    T_base_tool = forward(G, q)
    solutions = inverse(G, T_base_tool)
    for s in solutions:
        position, angle = pose_error(forward(G, s), T_base_tool)
        assert position <= 1e-12 and angle <= 1e-12
    front_up = [s for s in solutions if branch_of(G, s) == FRONT_NOFLIP]
    assert len(front_up) == 1
    np.testing.assert_allclose(front_up[0], [0.3, 0.2, -0.4, 0.0, 0.0, 0.9], atol=1e-12)


def test_select_uses_two_pi_equivalents_of_j4_and_j6():
    q = np.array([0.2, 0.1, 0.3, 3.0, -0.5, -3.0])
    solutions = inverse(G, forward(G, q))
    q_current = np.array([0.2, 0.1, 0.3, 3.3, -0.5, -3.3])  # past +-pi on j4 and j6
    result = select(G, solutions, q_current, branch=ANY_BRANCH)
    assert result.ok and result.reason == OK
    np.testing.assert_allclose(result.q, q, atol=1e-9)  # not q4 - 2 pi, q6 + 2 pi
    far = select(G, solutions, q_current - [0, 0, 0, 2 * np.pi, 0, -2 * np.pi], branch=ANY_BRANCH)
    np.testing.assert_allclose(far.q, q - [0, 0, 0, 2 * np.pi, 0, -2 * np.pi], atol=1e-9)


def test_catch_window_reachable_from_ready():
    worst_margin = np.full(6, np.inf)
    for y_m in WINDOW_Y_M:
        for z_m in WINDOW_Z_M:
            target = catch_target(y_m, z_m)
            result = solve(ARM, target, READY_Q_RAD)
            assert result.ok, (y_m, z_m, result.reason)
            assert within_limits(G, result.q)
            assert branch_of(G, result.q) == FRONT_NOFLIP
            position, angle = pose_error(forward(G, result.q), target)
            assert position <= 1e-9 and angle <= 1e-9
            margin = np.minimum(result.q - Q_MIN, Q_MAX - result.q)
            worst_margin = np.minimum(worst_margin, margin)
    # docs/robot.md reports these; joint 3 (the fold, +60 deg) is the tight one.
    np.testing.assert_allclose(np.rad2deg(worst_margin), [139.74, 71.11, 1.28, 156.96, 38.41, 170.04], atol=0.01)


def test_unreachable_poses_give_explicit_result():
    too_far = catch_target(-0.1, 0.8)
    too_far[:3, 3] = [2.5, 0.0, 1.0]
    inside_fold = forward(G, READY_Q_RAD)
    inside_fold[:3, 3] = [0.0, 0.0, G.c1] + (G.c4 + G.tool_length) * inside_fold[:3, 2]
    for T_base_tool in (too_far, inside_fold):
        assert len(inverse(G, T_base_tool)) == 0
        assert select(G, inverse(G, T_base_tool), READY_Q_RAD).reason == UNREACHABLE
        result = solve(ARM, T_base_tool, READY_Q_RAD)
        assert result.q is None and result.reason == NO_SOLUTION_ON_ARM_BRANCH
    # Geometrically reachable, but only past a joint limit (j2 / j5 here).
    below_floor = np.eye(4)
    below_floor[:3, :3] = [[1, 0, 0], [0, -1, 0], [0, 0, -1]]  # tool pointing down
    below_floor[:3, 3] = [0.9, 0.0, -0.8]
    behind_facing_away = forward(G, np.zeros(6))
    behind_facing_away[:3, 3] = [-0.2, 0.0, 1.0]
    for T_base_tool in (below_floor, behind_facing_away):
        assert len(inverse(G, T_base_tool)) == 8
        for branch in (FRONT_NOFLIP, ANY_BRANCH):
            result = select(G, inverse(G, T_base_tool), READY_Q_RAD, branch=branch)
            assert result.q is None and result.reason == NO_SOLUTION_WITHIN_LIMITS
        assert solve(ARM, T_base_tool, READY_Q_RAD).reason == NO_SOLUTION_ON_ARM_BRANCH
    elbow_down = select(G, inverse(G, catch_target(-0.1, 0.8)), READY_Q_RAD, branch=IKBranch(elbow_up=False))
    assert elbow_down.q is None and elbow_down.reason == NO_SOLUTION_WITHIN_LIMITS


def test_no_solution_in_the_requested_branch():
    solutions = inverse(G, catch_target(-0.1, 0.8))
    back = solutions[[not branch_of(G, s).front for s in solutions]]
    result = select(G, back, READY_Q_RAD, branch=FRONT_NOFLIP)
    assert result.q is None and result.reason == NO_SOLUTION_IN_BRANCH
    assert select(G, np.empty((0, 6)), READY_Q_RAD).reason == UNREACHABLE


def test_within_limits_rows():
    q = np.vstack([np.zeros(6), np.deg2rad([0, 0, 61, 0, 0, 0])])
    np.testing.assert_array_equal(within_limits(G, q), [True, False])
    assert within_limits(G, np.zeros(6)) is True


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: forward(G, np.zeros(5)), r"forward: q.*got shape \(5,\)"),
        (lambda: inverse(G, np.eye(3)), r"inverse: .*got shape \(3, 3\)"),
        (lambda: inverse(G, np.full((4, 4), np.nan)), r"inverse: T_base_tool contains non-finite"),
        (lambda: inverse(G, np.diag([1.0, 1.0, 2.0, 1.0])), r"inverse: .*not a rigid transform"),
        (lambda: inverse(G, np.diag([1.0, 1.0, -1.0, 1.0])), r"inverse: .*det R = -1"),
        (lambda: within_limits(G, np.zeros(3)), r"within_limits: .*got shape \(3,\)"),
        (lambda: select(G, np.zeros(6), np.zeros(6)), r"select: .*solutions .*got shape \(6,\)"),
        (lambda: select(G, np.zeros((2, 6)), np.zeros(7)), r"select: q_current.*got shape \(7,\)"),
        (lambda: solve(ARM, np.eye(4), np.zeros((1, 6))), r"solve_many: q_near.*got shape \(1, 6\)"),
        (lambda: ArmModel(branch=ANY_BRANCH), r"ArmModel.branch: expected a fully specified IK branch"),
        (lambda: ArmModel(T_world_base_rows=np.eye(3)), r"ArmModel.T_world_base_rows: expected a finite 4x4"),
        (lambda: branch_of(G, np.zeros(2)), r"branch_of: q.*got shape \(2,\)"),
        (lambda: grasp_pose_world([1.0, 2.0]), r"p_world of shape \(3,\), got \(2,\)"),
        (lambda: dataclasses.replace(G, q_min=(0.0,) * 5), r"ArmGeometry.q_min: .*got 5"),
        (lambda: dataclasses.replace(G, q_min=G.q_max), r"ArmGeometry: q_min .* not below q_max"),
    ],
)
def test_bad_shapes_raise_value_error(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_geometry_is_frozen():
    assert isinstance(G, ArmGeometry)
    with pytest.raises(dataclasses.FrozenInstanceError):
        G.c1 = 1.0  # type: ignore[misc]


def test_solve_many_is_the_nearest_solution_of_the_branch_for_each_pose():
    rng = np.random.default_rng(40)
    n = 600
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=41).as_matrix()
    T[:, :3, 3] = rng.uniform([-0.5, -1.5, -0.2], [2.0, 1.5, 2.2], (n, 3))
    q_current = READY_Q_RAD + rng.uniform(-0.5, 0.5, 6)
    for branch in (FRONT_NOFLIP, IKBranch(True, True, False), IKBranch(False, True, True)):
        many = solve_many(ArmModel(branch=branch), T, q_current)
        found = 0
        for i in range(n):
            # The reference: every closed-form solution, then the selection of the branch.
            result = select(G, inverse(G, T[i]), q_current, branch=branch)
            if result.ok:
                found += 1
                np.testing.assert_allclose(many[i], result.q, atol=1e-9)
            else:
                assert np.all(np.isnan(many[i]))
        assert found > 50  # the comparison covers solutions, not just empty rows


def test_solve_many_needs_poses():
    with pytest.raises(ValueError, match=r"shape \(n, 4, 4\)"):
        solve_many(ARM, np.eye(4), READY_Q_RAD)
