"""The world's URDF arm against its constants, and the controller's model against PyBullet's FK."""

from __future__ import annotations

import dataclasses

import numpy as np
import pybullet as p
import pytest
from scipy.spatial.transform import Rotation

from vision_controller.arm import model as arm
from vision_controller.arm.ik_selection import branch_of, solve, within_limits
from vision_controller.arm.kinematics import forward, inverse
from vision_controller.arm.model import FRONT_NOFLIP, ArmModel
from world_server.cell import layout
from world_server.robot import urdf as robot

G = arm.IRB2000


@pytest.fixture(scope="module")
def bullet(tmp_path_factory):
    """(client, body, {link name: index}) with the URDF loaded at the world origin."""
    client = p.connect(p.DIRECT)
    try:
        path = robot.write_urdf(tmp_path_factory.mktemp("urdf"))
        body = p.loadURDF(str(path), useFixedBase=True, physicsClientId=client)
        links = {
            p.getJointInfo(body, j, physicsClientId=client)[12].decode(): j
            for j in range(p.getNumJoints(body, physicsClientId=client))
        }
        yield client, body, links
    finally:
        p.disconnect(client)


def link_pose(bullet, name: str, q) -> np.ndarray:
    """T_base_link from PyBullet's forward kinematics with the joints set to ``q``."""
    client, body, links = bullet
    for j, angle in enumerate(q):
        p.resetJointState(body, links[f"link_{j + 1}"], float(angle), physicsClientId=client)
    state = p.getLinkState(body, links[name], computeForwardKinematics=True, physicsClientId=client)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(state[5]).as_matrix()  # link frame, x y z w
    T[:3, 3] = state[4]
    return T


def pose_error(T_a, T_b) -> tuple[float, float]:
    position = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
    angle = float(Rotation.from_matrix(T_a[:3, :3].T @ T_b[:3, :3]).magnitude())
    return position, angle


def test_urdf_joints_match_constants(bullet):
    client, body, _ = bullet
    revolute = [
        p.getJointInfo(body, j, physicsClientId=client)
        for j in range(p.getNumJoints(body, physicsClientId=client))
        if p.getJointInfo(body, j, physicsClientId=client)[2] == p.JOINT_REVOLUTE
    ]
    assert tuple(info[1].decode() for info in revolute) == robot.JOINT_NAMES
    limits = [info[8:10] for info in revolute]
    np.testing.assert_allclose(limits, robot.JOINT_LIMITS_RAD, atol=1e-12)
    np.testing.assert_allclose([info[11] for info in revolute], robot.JOINT_SPEED_RAD_S, atol=1e-12)


def test_urdf_has_frames_and_no_green(bullet):
    client, body, links = bullet
    assert {robot.TOOL0_LINK, robot.TCP_LINK, robot.GRIPPER_LINK} <= set(links)
    colours = [shape[7] for shape in p.getVisualShapeData(body, physicsClientId=client)]
    assert len(colours) > 10
    for r, g, b, _ in colours:
        assert g <= max(r, b), (r, g, b)  # the ball is found by its green


def test_urdf_text_round_trips_through_write(tmp_path):
    path = robot.write_urdf(tmp_path / "new")
    assert path.name == robot.URDF_FILENAME
    assert path.read_text() == robot.urdf_text()


def test_controller_model_matches_world_constants():
    assert (G.a1, G.a2, G.b, G.c1, G.c2, G.c3, G.c4, G.tool_length) == (
        robot.A1_M,
        robot.A2_M,
        robot.B_M,
        robot.C1_M,
        robot.C2_M,
        robot.C3_M,
        robot.C4_M,
        robot.TOOL_LENGTH_M,
    )
    limits = np.column_stack([G.q_min, G.q_max])
    np.testing.assert_allclose(limits, robot.JOINT_LIMITS_RAD, atol=1e-15)
    np.testing.assert_allclose(arm.T_WORLD_BASE, layout.T_WORLD_BASE, atol=1e-15)


def test_every_ik_solution_matches_pybullet_fk(bullet):
    rng = np.random.default_rng(11)
    flange = dataclasses.replace(G, tool_length=0.0)
    worst = np.zeros(4)
    for _ in range(200):
        T_base_tool = forward(G, rng.uniform(G.q_min, G.q_max))
        solutions = inverse(G, T_base_tool)
        assert len(solutions) > 0
        for q in solutions:
            tcp = pose_error(link_pose(bullet, robot.TCP_LINK, q), T_base_tool)
            tool0 = pose_error(link_pose(bullet, robot.TOOL0_LINK, q), forward(flange, q))
            worst = np.maximum(worst, tcp + tool0)
    assert np.all(worst <= 1e-6), worst


def test_ready_pose_is_the_front_noflip_solution_at_window_centre():
    T_base_tool = np.linalg.inv(arm.T_WORLD_BASE) @ arm.grasp_pose_world([-3.0, -0.1, 0.8])
    result = solve(ArmModel(geometry=G), T_base_tool, robot.READY_Q_RAD)
    assert result.ok
    assert np.max(np.abs(np.rad2deg(result.q) - robot.READY_Q_DEG)) <= 0.005 + 1e-9
    in_limits = [q for q in inverse(G, T_base_tool) if branch_of(G, q) == FRONT_NOFLIP and within_limits(G, q)]
    assert len(in_limits) == 1  # no other branch the ready pose could have meant
    np.testing.assert_allclose(robot.READY_Q_RAD, np.deg2rad(robot.READY_Q_DEG), atol=0)


def test_ready_pose_in_the_world_puts_grasp_point_at_window_centre(bullet):
    T_world_tcp = layout.T_WORLD_BASE @ link_pose(bullet, robot.TCP_LINK, robot.READY_Q_RAD)
    position, angle = pose_error(T_world_tcp, arm.grasp_pose_world([-3.0, -0.1, 0.8]))
    assert position <= 1e-3 and angle <= 1e-3  # READY_Q_DEG is rounded to 0.01 deg
