"""The PyBullet lab (thesis chapter 3): ground, arm, ball and the two cameras, headless.

The arm is driven kinematically: after each physics step its joints are set to the servo's angles,
so what it shows is exactly the commanded motion (the thesis's robot was position-controlled too).

Without the gripper (the thesis profile) the ball does not collide with the arm: catching is judged
geometrically at the catch plane, as in the thesis, and a grazing finger must not knock the ball
off the path being judged. With it (``CellConfig.gripper``) the ball collides with the ground, the
arm, the palm and the fingers; each step the arm's joints are also given the velocity that carries
them to the next step's angles (and velocity motors hold it through the step), so a contact sees
the links moving as they do. The fingers are position motors of limited force and speed.

With drag on, the world integrates the ball's free flight itself (``drag.rk4_step``) and writes
each step's state into Bullet until a contact acts on the ball; from then on Bullet's contact
dynamics carry it, with drag applied as an external force. The contact-free path (the "ghost") is
integrated on to the end of the throw, for the thesis-style geometric verdict.

The bodies are built by ``scene``; the camera frames are rendered by ``rendering``.
"""

from __future__ import annotations

import numpy as np
import pybullet

import world_server.physics.scene as scene
import world_server.robot.urdf as robot
from world_server.cell.layout import CAMERA_IDS, CAMERA_K, CAMERA_SIZE, GRAVITY_M_S2, T_WORLD_CAMERA
from world_server.cell.profile import THESIS_PHYSICS_HZ, CellConfig
from world_server.cell.throws import Throw, velocity
from world_server.imaging.cameras import PinholeCamera
from world_server.imaging.rendering import FrameRenderer
from world_server.physics.contacts import BallContacts, Contact
from world_server.physics.drag import BALL_MASS_KG, rk4_step

__all__ = ["Lab", "PHYSICS_HZ", "make_cameras"]

PHYSICS_HZ = THESIS_PHYSICS_HZ
# Big enough that no ball contact slows a driven joint noticeably (they are reset every step).
_ARM_MOTOR_FORCE = 1e6


def make_cameras() -> dict[str, PinholeCamera]:
    width, height = CAMERA_SIZE
    return {cam: PinholeCamera(cam, CAMERA_K[cam], T_WORLD_CAMERA[cam], width, height) for cam in CAMERA_IDS}


class Lab:
    """One PyBullet DIRECT client holding the scene. Close it when done (or use ``with``).

    Parameters
    ----------
    cell : CellConfig
        What to simulate; the default is the thesis's lab.
    """

    def __init__(self, cell: CellConfig = CellConfig()) -> None:
        self.cell = cell
        self.dt_s = 1.0 / cell.rate_hz
        self.cameras = make_cameras()
        self._client = pybullet.connect(pybullet.DIRECT)
        c = self._client
        pybullet.setGravity(0.0, 0.0, -GRAVITY_M_S2, physicsClientId=c)
        pybullet.setTimeStep(self.dt_s, physicsClientId=c)

        self._ground = scene.add_ground(c)
        self.ball = scene.add_ball(c)
        self.robot = scene.load_arm(c, cell.gripper)
        self._joints, self._tcp_link = scene.index_arm(c, self.robot)
        self._link_names = scene.link_names(c, self.robot)
        self._contacts = BallContacts(c, self.ball, self._ground, self.robot, self._link_names)
        self._fingers = scene.finger_joints(c, self.robot)
        if cell.gripper:
            self._contacts.set_materials()
            self.open_gripper()
        else:
            for link in range(-1, pybullet.getNumJoints(self.robot, physicsClientId=c)):
                pybullet.setCollisionFilterPair(self.robot, self.ball, link, -1, 0, physicsClientId=c)
        self._ghost: list[np.ndarray] | None = None  # contact-free (position, velocity)
        self._drag_k: float | None = None
        self._free = False  # the ball's state is written from the ghost
        self._touching: list[Contact] = []
        self._frames = FrameRenderer(c, self.ball, self.robot, self.cameras)
        self.set_joints(cell.home_q_rad)

    # -- state -----------------------------------------------------------------------------------

    def set_joints(self, q_rad: np.ndarray, qd_rad_s: np.ndarray | None = None) -> None:
        """Put the arm's joints at ``q_rad`` (moving at ``qd_rad_s``; default at rest)."""
        qd = np.zeros(len(self._joints)) if qd_rad_s is None else qd_rad_s
        for j, q, v in zip(self._joints, q_rad, qd):
            pybullet.resetJointState(self.robot, j, float(q), float(v), physicsClientId=self._client)

    def drive_joints(self, q_rad: np.ndarray, qd_rad_s: np.ndarray) -> None:
        """Put the joints at ``q_rad`` moving at ``qd_rad_s``, and hold that velocity through the
        next step (so the links carry their motion into any contact)."""
        self.set_joints(q_rad, qd_rad_s)
        pybullet.setJointMotorControlArray(
            self.robot,
            self._joints,
            pybullet.VELOCITY_CONTROL,
            targetVelocities=[float(v) for v in qd_rad_s],
            forces=[_ARM_MOTOR_FORCE] * len(self._joints),
            physicsClientId=self._client,
        )

    # -- the gripper (CellConfig.gripper) ------------------------------------------------------

    def _drive_fingers(self, stroke_m: float) -> None:
        speed = robot.FINGER_STROKE_M / robot.GRIPPER_STROKE_S
        for j in self._fingers:
            pybullet.setJointMotorControl2(
                self.robot,
                j,
                pybullet.POSITION_CONTROL,
                targetPosition=stroke_m,
                positionGain=1.0,
                velocityGain=0.0,
                maxVelocity=speed,
                force=robot.GRIP_FORCE_N,
                physicsClientId=self._client,
            )

    def open_gripper(self) -> None:
        """Open the fingers at once (between throws) and hold them open."""
        for j in self._fingers:
            pybullet.resetJointState(self.robot, j, 0.0, 0.0, physicsClientId=self._client)
        self._drive_fingers(0.0)

    def close_gripper(self) -> None:
        """Start closing: each finger moves in at the stroke speed until it meets the ball (and
        then presses with the grip force) or the closed stop."""
        self._drive_fingers(robot.FINGER_STROKE_M)

    def finger_stroke_m(self) -> float:
        """How far the fingers have moved in from open (mean of the two), m; 0 without gripper."""
        if not self._fingers:
            return 0.0
        states = pybullet.getJointStates(self.robot, self._fingers, physicsClientId=self._client)
        return float(np.mean([s[0] for s in states]))

    def gripper_closed(self) -> float:
        """The finger stroke, 0 open .. 1 closed."""
        return float(np.clip(self.finger_stroke_m() / robot.FINGER_STROKE_M, 0.0, 1.0))

    def T_world_tool(self) -> np.ndarray:
        state = pybullet.getLinkState(
            self.robot, self._tcp_link, computeForwardKinematics=True, physicsClientId=self._client
        )
        pose = np.eye(4)
        pose[:3, :3] = np.reshape(pybullet.getMatrixFromQuaternion(state[5]), (3, 3))
        pose[:3, 3] = state[4]
        return pose

    def ball_world(self) -> np.ndarray:
        pos, _ = pybullet.getBasePositionAndOrientation(self.ball, physicsClientId=self._client)
        return np.array(pos)

    def ball_velocity(self) -> np.ndarray:
        v, _ = pybullet.getBaseVelocity(self.ball, physicsClientId=self._client)
        return np.array(v)

    def ghost_world(self) -> np.ndarray | None:
        """Where the ball would be had nothing touched it (drag or gripper on), else None."""
        return None if self._ghost is None else self._ghost[0].copy()

    def place_ball(self, p_world: np.ndarray) -> None:
        """Put the ball at rest somewhere (used for calibration checks and between throws)."""
        pybullet.resetBasePositionAndOrientation(
            self.ball, list(map(float, p_world)), [0, 0, 0, 1], physicsClientId=self._client
        )
        pybullet.resetBaseVelocity(self.ball, [0, 0, 0], [0, 0, 0], physicsClientId=self._client)
        self._ghost, self._drag_k, self._free, self._touching = None, None, False, []

    def release(self, throw: Throw, drag_k_per_m: float | None = None) -> None:
        """Start a throw at t = 0, in vacuum or (``drag_k_per_m``) with drag ``a = g - k |v| v``.

        In vacuum Bullet integrates the flight. It integrates semi-implicitly (v += g dt, then
        x += v dt): handing it the velocity of eq. 1-3 at t = -dt/2 (leapfrog's staggered velocity)
        makes its positions at every step equal eq. 1-3 exactly under constant gravity, instead of
        drifting by g dt t / 2 (11 mm at 0.55 s and 240 Hz). With drag the world integrates it.
        """
        self.place_ball(throw.p0)
        self._frames.throw_started()
        if drag_k_per_m is not None or self.cell.gripper:
            self._ghost = [throw.p0, velocity(throw, 0.0)]
            self._drag_k = drag_k_per_m
        if drag_k_per_m is None:
            v_half = velocity(throw, -0.5 * self.dt_s)
            pybullet.resetBaseVelocity(self.ball, v_half.tolist(), [0, 0, 0], physicsClientId=self._client)
        else:
            self._free = True
            pybullet.resetBaseVelocity(self.ball, self._ghost[1].tolist(), [0, 0, 0], physicsClientId=self._client)

    def step(self) -> None:
        """One physics step (and the ghost's), then the ball's contacts (``touching``); with the
        gripper, in substeps while the ball may reach a surface (``contacts.BallContacts.substeps``)."""
        c = self._client
        if self._ghost is None:
            pybullet.stepSimulation(physicsClientId=c)
            return
        k = self._drag_k or 0.0
        v_before = self.ball_velocity()
        substeps = self._contacts.substeps(self.ball_world(), v_before, self.dt_s) if self.cell.gripper else 1
        if substeps > 1:
            pybullet.setTimeStep(self.dt_s / substeps, physicsClientId=c)
        touching: dict[str, Contact] = {}
        for _ in range(substeps):
            if self._drag_k is not None and not self._free:
                v = self.ball_velocity()
                force = -BALL_MASS_KG * k * np.linalg.norm(v) * v
                pybullet.applyExternalForce(
                    self.ball, -1, force.tolist(), self.ball_world().tolist(), pybullet.WORLD_FRAME, physicsClientId=c
                )
            pybullet.stepSimulation(physicsClientId=c)
            for contact in self._contacts.touching(v_before):
                touching.setdefault(contact.link, contact)
        if substeps > 1:
            pybullet.setTimeStep(self.dt_s, physicsClientId=c)
        self._touching = list(touching.values())
        self._ghost = list(rk4_step(self._ghost[0], self._ghost[1], k, self.dt_s))
        if self._free:
            if self._touching:
                self._free = False  # a contact acted on the ball this step: Bullet's state stands
            else:
                p, v = self._ghost
                pybullet.resetBasePositionAndOrientation(self.ball, p.tolist(), [0, 0, 0, 1], physicsClientId=c)
                pybullet.resetBaseVelocity(self.ball, v.tolist(), [0, 0, 0], physicsClientId=c)

    @property
    def touching(self) -> list[Contact]:
        """What the ball touched in the last step (drag or gripper on): bodies that pushed on it or that
        it overlaps, each with the relative speed before the step (m/s)."""
        return list(self._touching)

    @property
    def in_free_flight(self) -> bool:
        """Whether nothing has touched the ball since its release (drag on)."""
        return self._free

    @property
    def client_id(self) -> int:
        """The PyBullet physics client of this lab, for queries the lab does not wrap."""
        return self._client

    def render(self, camera_id: str, ball_shift_px: np.ndarray | None = None, *, cached: bool = True) -> np.ndarray:
        """One camera frame; with ``ball_shift_px`` this camera sees the ball moved by that many
        pixels (same depth), the ball's physical state being restored afterwards.

        The ball's neighbourhood is supersampled (``rendering.BALL_SUPERSAMPLING``^2
        samples a pixel), so its edge pixels blend ball and background as a real sensor's do;
        TinyRenderer alone samples each pixel once, which limits any centroid to about 0.15 px
        and the stereo depth at the catch plane to about 7 mm. Re-rendering only that patch keeps
        a frame at about 1.5x the cost of a plain one instead of 16x.

        Nothing outside that patch depends on the ball (TinyRenderer draws no shadows here), so
        while the arm stands where it stood at an earlier frame the rest is that frame's ball-free
        render again, pixel for pixel; ``cached=False`` renders it afresh (``render_cache_stats``)."""
        camera = self.cameras[camera_id]
        if ball_shift_px is None or not np.any(ball_shift_px):
            return self._frames.render(camera, self.ball_world(), cached)
        c = self._client
        pose = pybullet.getBasePositionAndOrientation(self.ball, physicsClientId=c)
        velocity = pybullet.getBaseVelocity(self.ball, physicsClientId=c)
        shown = camera.shifted_point(np.array(pose[0]), np.asarray(ball_shift_px, dtype=float))
        pybullet.resetBasePositionAndOrientation(self.ball, shown.tolist(), pose[1], physicsClientId=c)
        try:
            return self._frames.render(camera, shown, cached)
        finally:
            pybullet.resetBasePositionAndOrientation(self.ball, pose[0], pose[1], physicsClientId=c)
            pybullet.resetBaseVelocity(self.ball, velocity[0], velocity[1], physicsClientId=c)

    def render_cache_stats(self) -> dict[str, int]:
        """Frames whose ball-free part was a kept render (hits) or rendered afresh (misses)."""
        return self._frames.cache_stats()

    # -- lifetime --------------------------------------------------------------------------------

    def close(self) -> None:
        if self._client is not None and pybullet.isConnected(self._client):
            pybullet.disconnect(self._client)
        self._client = None

    def __enter__(self) -> Lab:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
