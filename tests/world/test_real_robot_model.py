"""The real cell's gripper in the URDF: where its surfaces are, and that the cameras see it."""

import numpy as np
import pybullet as p
import pytest

from world_server.cell.profile import CellConfig, Profile
from world_server.lab import Lab
from world_server.robot import urdf as robot

CELL = CellConfig.for_profile(Profile.REAL)


@pytest.fixture(scope="module")
def lab():
    with Lab(CELL) as lab:
        yield lab


def _links(lab):
    c = lab.client_id
    return {
        p.getJointInfo(lab.robot, j, physicsClientId=c)[12].decode(): j
        for j in range(p.getNumJoints(lab.robot, physicsClientId=c))
    }


def _ray(lab, start_tool, end_tool):
    """(link name, hit point in the tool frame) of the first robot surface on a segment in the tool frame."""
    T = lab.T_world_tool()
    to_world = lambda v: (T[:3, 3] + T[:3, :3] @ np.asarray(v)).tolist()
    body, link, _, hit, _ = p.rayTest(to_world(start_tool), to_world(end_tool), physicsClientId=lab.client_id)[0]
    assert body == lab.robot
    names = {j: n for n, j in _links(lab).items()}
    return names[link], T[:3, :3].T @ (np.array(hit) - T[:3, 3])


def test_urdf_fingers_are_prismatic_with_the_stroke_force_and_speed():
    with Lab(CELL) as lab:
        c = lab.client_id
        joints = {
            info[1].decode(): info
            for info in (
                p.getJointInfo(lab.robot, j, physicsClientId=c)
                for j in range(p.getNumJoints(lab.robot, physicsClientId=c))
            )
        }
        for name, link in zip(robot.FINGER_JOINTS, robot.FINGER_LINKS):
            info = joints[name]
            assert info[2] == p.JOINT_PRISMATIC and info[12].decode() == link
            assert (info[8], info[9]) == (0.0, pytest.approx(robot.FINGER_STROKE_M))
            assert info[10] == pytest.approx(robot.GRIP_FORCE_N)
            assert info[11] == pytest.approx(robot.FINGER_STROKE_M / robot.GRIPPER_STROKE_S)
        assert set(robot.GRIPPER_LINKS) <= set(_links(lab))


def test_the_thesis_urdf_is_unchanged_by_the_real_gripper():
    assert robot.urdf_text() == robot.urdf_text(real_gripper=False)
    assert "finger_plus" not in robot.urdf_text() and "finger_plus" in robot.urdf_text(real_gripper=True)


def test_tcp_is_the_same_point_with_either_gripper(lab):
    rng = np.random.default_rng(2)
    with Lab() as thesis:
        for _ in range(20):
            q = rng.uniform(robot.JOINT_LIMITS_RAD[:, 0], robot.JOINT_LIMITS_RAD[:, 1])
            lab.set_joints(q)
            thesis.set_joints(q)
            np.testing.assert_allclose(lab.T_world_tool(), thesis.T_world_tool(), atol=1e-12)
    lab.set_joints(robot.READY_Q_RAD)


def test_surfaces_sit_where_the_contract_puts_them(lab):
    lab.set_joints(robot.READY_Q_RAD)
    link, hit = _ray(lab, [0, 0, 0.3], [0, 0, -0.2])  # down the approach axis
    assert link == robot.PALM_LINK and hit[2] == pytest.approx(robot.PALM_FACE_Z_M, abs=1e-6)
    for side, finger in zip((1, -1), robot.FINGER_LINKS):
        link, hit = _ray(lab, [0, 0, 0.02], [0, side * 0.2, 0.02])  # outward from the axis
        assert link == finger and hit[1] == pytest.approx(side * robot.FINGER_OPEN_Y_M, abs=1e-6)
        link, hit = _ray(lab, [0, side * 0.07, 0.3], [0, side * 0.07, 0.0])  # onto the finger tip
        assert link == finger and hit[2] == pytest.approx(robot.FINGER_TIP_Z_M, abs=1e-6)
        link, hit = _ray(lab, [-0.1, side * 0.07, 0.0], [0.1, side * 0.07, 0.0])  # across its width
        assert link == finger and hit[0] == pytest.approx(-0.5 * robot.FINGER_WIDTH_M, abs=1e-6)
    c = lab.client_id
    fingers = [_links(lab)[name] for name in robot.FINGER_LINKS]
    for j in fingers:
        p.resetJointState(lab.robot, j, robot.FINGER_STROKE_M, physicsClientId=c)
    link, hit = _ray(lab, [0, 0, 0.02], [0, 0.2, 0.02])
    assert link == "finger_plus" and hit[1] == pytest.approx(robot.FINGER_CLOSED_Y_M, abs=1e-6)
    assert lab.gripper_closed() == pytest.approx(1.0)
    lab.open_gripper()
    assert lab.gripper_closed() == 0.0


def test_the_cameras_see_the_fingers_move(lab):
    lab.set_joints(robot.READY_Q_RAD)
    lab.place_ball([3.0, 0.0, 1.0])  # out of view
    open_images = {cam: lab.render(cam) for cam in lab.cameras}
    c = lab.client_id
    for name in robot.FINGER_LINKS:
        p.resetJointState(lab.robot, _links(lab)[name], robot.FINGER_STROKE_M, physicsClientId=c)
    for cam, image in open_images.items():
        changed = np.any(lab.render(cam) != image, axis=2)
        u, v = lab.cameras[cam].project(lab.T_world_tool()[:3, 3])
        rows, cols = np.nonzero(changed)
        assert len(rows) >= 4, cam  # the fingers are visible and moved
        assert np.max(np.hypot(cols - u, rows - v)) < 25  # and only around the gripper
    lab.open_gripper()
