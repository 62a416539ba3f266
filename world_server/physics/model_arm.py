"""The arm as its robot controller models it: the drawing's arm on the drawing's base, in a PyBullet
client of its own, for the tool pose a robot controller reports (docs/world.md, "Disturbances")."""

from __future__ import annotations

import numpy as np
import pybullet

import world_server.physics.scene as scene

__all__ = ["ModelArm"]


class ModelArm:
    """The drawing's arm (no kinematic error, no markers) fixed at ``T_WORLD_BASE``, never stepped
    nor rendered: its forward kinematics are the robot controller's.

    Parameters
    ----------
    real_gripper : bool
        The real cell's gripper (else the thesis's); the TCP is the same either way.
    """

    def __init__(self, real_gripper: bool) -> None:
        self._client = pybullet.connect(pybullet.DIRECT)
        self._arm = scene.load_arm(self._client, real_gripper)
        self._joints, self._tcp_link = scene.index_arm(self._client, self._arm)

    def T_world_tool(self, q_rad: np.ndarray) -> np.ndarray:
        """The model's tool (TCP) pose (4, 4) at joints ``q_rad`` (6,), world frame, the base where
        the drawing has it."""
        q = np.asarray(q_rad, dtype=float).reshape(-1, 1).tolist()
        c = self._client
        pybullet.resetJointStatesMultiDof(self._arm, self._joints, q, [[0.0]] * len(q), physicsClientId=c)
        state = pybullet.getLinkState(self._arm, self._tcp_link, computeForwardKinematics=True, physicsClientId=c)
        pose = np.eye(4)
        pose[:3, :3] = np.reshape(pybullet.getMatrixFromQuaternion(state[5]), (3, 3))
        pose[:3, 3] = state[4]
        return pose

    def close(self) -> None:
        if self._client is not None and pybullet.isConnected(self._client):
            pybullet.disconnect(self._client)
        self._client = None

    def __enter__(self) -> ModelArm:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
