"""The ball's contacts in the lab: materials, what the ball touched in a step, whether it can touch
anything soon, and how finely to step when it may. Why and sources: docs/lab.md ("Contacts").
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pybullet

import world_server.robot.urdf as robot
from world_server.cell.layout import BALL_RADIUS_M

__all__ = [
    "GROUND",
    "Contact",
    "ARM_RESTITUTION",
    "BALL_FRICTION",
    "BALL_RESTITUTION",
    "GROUND_RESTITUTION",
    "LINING_FRICTION",
    "LINING_RESTITUTION",
    "MAX_SUBSTEPS",
    "MAX_TRAVEL_M",
    "BallContacts",
]

GROUND = "ground"  # the name contacts with the floor go by


class Contact(NamedTuple):
    """Something the ball touched in one physics step: a robot link's name or ``"ground"``, and
    the speed of the ball relative to that surface just before the step (m/s)."""

    link: str
    speed_m_s: float


# Bullet multiplies the two bodies' restitutions and frictions, so the ball's 1.0 makes each
# surface's own value that of its pair with the ball.
BALL_RESTITUTION = 1.0
BALL_FRICTION = 1.0
LINING_RESTITUTION = 0.1  # the gripper's rubber lining: assumption
LINING_FRICTION = 1.0
ARM_RESTITUTION = 0.5  # painted cast arm: assumption
GROUND_RESTITUTION = 0.75  # a tennis ball on concrete (ITF bounce test: 135-147 cm from 254 cm)
MAX_TRAVEL_M = 0.001  # relative travel per substep near a surface
MAX_SUBSTEPS = 16  # enough for 15 m/s at 960 Hz
_NEAR_M = 0.002
_ARM_SURFACE_SPEED_M_S = 4.0  # faster than any point of the gripper moves at the axis speeds


class BallContacts:
    """The ball's contacts with the floor and the robot in one PyBullet client.

    Parameters
    ----------
    client, ball, ground, robot_body : int
        The PyBullet client and body ids.
    link_names : dict of int to str
        The robot's link names by link index (-1 the base).
    """

    def __init__(self, client: int, ball: int, ground: int, robot_body: int, link_names: dict[int, str]) -> None:
        self._client, self._ball, self._ground, self._robot = client, ball, ground, robot_body
        self._link_names = link_names

    def set_materials(self) -> None:
        """Give the ball, the floor, the gripper's lining and the arm their contact materials."""
        c = self._client
        pybullet.changeDynamics(
            self._ball, -1, restitution=BALL_RESTITUTION, lateralFriction=BALL_FRICTION, physicsClientId=c
        )
        pybullet.changeDynamics(self._ground, -1, restitution=GROUND_RESTITUTION, physicsClientId=c)
        lined = {robot.PALM_LINK, *robot.FINGER_LINKS}
        for link, name in self._link_names.items():
            if name in lined:
                pybullet.changeDynamics(
                    self._robot,
                    link,
                    restitution=LINING_RESTITUTION,
                    lateralFriction=LINING_FRICTION,
                    physicsClientId=c,
                )
            else:
                pybullet.changeDynamics(self._robot, link, restitution=ARM_RESTITUTION, physicsClientId=c)

    def touching(self, v_ball_before: np.ndarray) -> list[Contact]:
        """What the ball touches after the last ``stepSimulation``: bodies that pushed on it or that
        it overlaps, one ``Contact`` per link, with the ball's speed relative to that surface
        before the step (``v_ball_before``, m/s)."""
        found = {}
        motion = _LinkMotion(self._client, self._robot)
        for point in pybullet.getContactPoints(bodyA=self._ball, physicsClientId=self._client):
            body, link, position, distance, force = point[2], point[4], point[6], point[8], point[9]
            if force <= 0.0 and distance >= 0.0:
                continue  # a point within the contact margin that did not act
            name = GROUND if body == self._ground else self._link_names[link]
            if name in found:
                continue
            v_surface = (0.0, 0.0, 0.0) if body == self._ground else motion.point_velocity(link, position)
            found[name] = Contact(name, _distance(v_ball_before, v_surface))
        return list(found.values())

    def point_velocity(self, link: int, p_world: np.ndarray) -> np.ndarray:
        """Velocity (m/s, world) of the robot's material point at ``p_world`` on ``link``."""
        return np.array(_LinkMotion(self._client, self._robot).point_velocity(link, p_world))

    def clear_of(self, p_ball: np.ndarray, path_world: np.ndarray, dt_s: float, robot_too: bool = True) -> bool:
        """Whether the ball, in Bullet at ``p_ball`` now and then along ``path_world`` (shape (n, 3),
        its positions after each of the next n steps of ``dt_s``), cannot touch the floor or (with
        ``robot_too``) the robot, wherever the robot moves meanwhile, in those steps."""
        if np.min(path_world[:, 2]) - BALL_RADIUS_M < _NEAR_M or p_ball[2] - BALL_RADIUS_M < _NEAR_M:
            return False
        if not robot_too:
            return True
        travel = float(np.max(np.linalg.norm(path_world - p_ball, axis=1)))
        reach = travel + _ARM_SURFACE_SPEED_M_S * len(path_world) * dt_s + _NEAR_M
        return not pybullet.getClosestPoints(self._ball, self._robot, reach, physicsClientId=self._client)

    def substeps(
        self, p_ball: np.ndarray, v_ball: np.ndarray, dt_s: float, surface_speed_m_s: float | None = None
    ) -> int:
        """How many substeps the next step of ``dt_s`` needs so that the ball (at ``p_ball``, moving
        at ``v_ball``) travels at most ``MAX_TRAVEL_M`` toward any surface it may reach in it;
        ``surface_speed_m_s``, a bound on the robot's surface speeds if known, may spare the query."""
        speed = math.sqrt(float(v_ball @ v_ball))
        if surface_speed_m_s is not None and (speed + surface_speed_m_s) * dt_s <= MAX_TRAVEL_M:
            return 1  # no relative speed can need more
        fastest = abs(v_ball[2]) if p_ball[2] - BALL_RADIUS_M < abs(v_ball[2]) * dt_s + _NEAR_M else 0.0
        reach = (speed + _ARM_SURFACE_SPEED_M_S) * dt_s + _NEAR_M
        motion = _LinkMotion(self._client, self._robot)
        for point in pybullet.getClosestPoints(self._ball, self._robot, reach, physicsClientId=self._client):
            link, position, distance = point[4], point[6], point[8]
            speed = _distance(v_ball, motion.point_velocity(link, position))
            if distance < speed * dt_s + _NEAR_M:
                fastest = max(fastest, speed)
        return min(MAX_SUBSTEPS, max(1, math.ceil(fastest * dt_s / MAX_TRAVEL_M)))


def _distance(a, b) -> float:
    return math.sqrt((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2)


class _LinkMotion:
    """The robot's link velocities as they are now, each asked of Bullet once."""

    def __init__(self, client: int, robot_body: int) -> None:
        self._client, self._robot = client, robot_body
        self._links: dict[int, tuple] = {}

    def point_velocity(self, link: int, p_world) -> tuple[float, float, float]:
        """``v_com + w x (p - p_com)`` of ``link`` (m/s, world); the fixed base is still."""
        if link == -1:
            return (0.0, 0.0, 0.0)
        state = self._links.get(link)
        if state is None:
            state = pybullet.getLinkState(self._robot, link, computeLinkVelocity=1, physicsClientId=self._client)
            self._links[link] = state
        (cx, cy, cz), (vx, vy, vz), (wx, wy, wz) = state[0], state[6], state[7]
        rx, ry, rz = p_world[0] - cx, p_world[1] - cy, p_world[2] - cz
        return (vx + wy * rz - wz * ry, vy + wz * rx - wx * rz, vz + wx * ry - wy * rx)
