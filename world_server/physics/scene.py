"""The lab's bodies in a PyBullet client: the ground, the ball and the arm from its URDF, and where
the arm's joints, links and fingers are (``world_server.lab.Lab`` builds its scene from these).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pybullet

import world_server.robot.urdf as robot
from world_server.cell.layout import BALL_RADIUS_M, BALL_RGBA, T_WORLD_BASE
from world_server.physics.drag import BALL_MASS_KG

__all__ = ["add_ball", "add_ground", "finger_joints", "index_arm", "link_names", "load_arm"]

_GROUND_RGBA = (0.55, 0.55, 0.58, 1.0)


def _quaternion_xyzw(R: np.ndarray) -> list[float]:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_quat().tolist()


def add_ground(c: int) -> int:
    """The floor: a static box whose top face is the plane z = 0, in client ``c``; its body id."""
    ground_half = [15.0, 15.0, 0.05]
    return pybullet.createMultiBody(
        0.0,
        pybullet.createCollisionShape(pybullet.GEOM_BOX, halfExtents=ground_half, physicsClientId=c),
        pybullet.createVisualShape(
            pybullet.GEOM_BOX, halfExtents=ground_half, rgbaColor=_GROUND_RGBA, physicsClientId=c
        ),
        basePosition=[0.0, 0.0, -ground_half[2]],
        physicsClientId=c,
    )


def add_ball(c: int) -> int:
    """The ball, free and undamped, in client ``c``; its body id."""
    ball = pybullet.createMultiBody(
        BALL_MASS_KG,
        pybullet.createCollisionShape(pybullet.GEOM_SPHERE, radius=BALL_RADIUS_M, physicsClientId=c),
        pybullet.createVisualShape(pybullet.GEOM_SPHERE, radius=BALL_RADIUS_M, rgbaColor=BALL_RGBA, physicsClientId=c),
        basePosition=[0.0, 0.0, 1.0],
        physicsClientId=c,
    )
    # Bullet damps velocities by default; drag, where simulated, is ours.
    pybullet.changeDynamics(ball, -1, linearDamping=0.0, angularDamping=0.0, physicsClientId=c)
    return ball


def load_arm(c: int, real_gripper: bool, *, base_shift_m=(0.0, 0.0, 0.0), **build) -> int:
    """The arm on its fixed base at ``T_WORLD_BASE`` (moved by ``base_shift_m``, world frame), with
    the thesis's gripper or the real one and ``build``'s markers and kinematic errors
    (``robot.urdf_text``), in client ``c``; its body id."""
    with tempfile.TemporaryDirectory() as tmp:
        urdf = robot.write_urdf(Path(tmp), real_gripper=real_gripper, **build)
        position = T_WORLD_BASE[:3, 3] + np.asarray(base_shift_m, dtype=float)
        return pybullet.loadURDF(
            str(urdf),
            basePosition=position.tolist(),
            baseOrientation=_quaternion_xyzw(T_WORLD_BASE[:3, :3]),
            useFixedBase=True,
            physicsClientId=c,
        )


def index_arm(c: int, arm: int) -> tuple[list[int], int]:
    """The arm's six revolute joints in ``robot.JOINT_NAMES`` order, and the index of its TCP link."""
    by_joint, tcp = {}, None
    for j in range(pybullet.getNumJoints(arm, physicsClientId=c)):
        info = pybullet.getJointInfo(arm, j, physicsClientId=c)
        if info[2] == pybullet.JOINT_REVOLUTE:
            by_joint[info[1].decode()] = j
        if info[12].decode() == robot.TCP_LINK:
            tcp = j
    joints = [by_joint[name] for name in robot.JOINT_NAMES]
    if tcp is None:
        raise RuntimeError(f"robot URDF has no link {robot.TCP_LINK!r}")
    return joints, tcp


def link_names(c: int, arm: int) -> dict[int, str]:
    """The arm's link names by link index (-1 the base)."""
    return {-1: robot.BASE_LINK} | {
        j: pybullet.getJointInfo(arm, j, physicsClientId=c)[12].decode()
        for j in range(pybullet.getNumJoints(arm, physicsClientId=c))
    }


def finger_joints(c: int, arm: int) -> list[int]:
    """The joint indices of the real gripper's fingers (none with the thesis's gripper)."""
    return [
        j
        for j in range(pybullet.getNumJoints(arm, physicsClientId=c))
        if pybullet.getJointInfo(arm, j, physicsClientId=c)[1].decode() in robot.FINGER_JOINTS
    ]
