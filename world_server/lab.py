"""The PyBullet lab: ground, arm, ball and the two cameras, headless, stepped at the physics rate.
How it drives the arm, flies the ball and steps contacts: docs/lab.md ("The lab's stepping").
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator

import numpy as np
import pybullet

import world_server.physics.scene as scene
import world_server.robot.urdf as robot
from world_server.cell.disturbances import ArmError, Disturbances, arm_error, base_shift_m
from world_server.cell.layout import CAMERA_IDS, CAMERA_K, CAMERA_SIZE, GRAVITY_M_S2, T_WORLD_CAMERA
from world_server.cell.profile import THESIS_PHYSICS_HZ, CellConfig
from world_server.cell.throws import Throw, velocity
from world_server.imaging.cameras import PinholeCamera
from world_server.imaging.rendering import FrameRenderer
from world_server.physics.contacts import BallContacts, Contact
from world_server.physics.drag import BALL_MASS_KG, rk4_flight
from world_server.physics.model_arm import ModelArm
from world_server.robot.markers import MARKERS, true_marker_positions_tool_m

__all__ = ["Lab", "PHYSICS_HZ", "REST_SPEED_M_S", "make_cameras"]

PHYSICS_HZ = THESIS_PHYSICS_HZ
# Big enough that no ball contact slows a driven joint noticeably (they are reset every step).
_ARM_MOTOR_FORCE = 1e6
_REACH_M = 3.0  # farther than any point of the robot is from any of its joint axes
REST_SPEED_M_S = 1e-3  # a ball and fingers slower than this on every axis are at rest


def make_cameras() -> dict[str, PinholeCamera]:
    width, height = CAMERA_SIZE
    return {cam: PinholeCamera(cam, CAMERA_K[cam], T_WORLD_CAMERA[cam], width, height) for cam in CAMERA_IDS}


class Lab:
    """One PyBullet DIRECT client holding the scene. Close it when done (or use ``with``).

    Parameters
    ----------
    cell : CellConfig
        What to simulate; the default is the thesis's lab.
    cell_seed : int
        Which build of the cell: the gripper markers' mounts (``cell.markers``), the base shift's
        direction and the arm's kinematic error.
    disturbances : Disturbances
        The arm's: ``base_shift_mm`` and ``kinematic_error`` (its knocks are the cameras').
    """

    def __init__(
        self, cell: CellConfig = CellConfig(), *, cell_seed: int = 1, disturbances: Disturbances = Disturbances()
    ) -> None:
        self.cell = cell
        self._model: ModelArm | None = None  # the robot controller's arm, made when first asked for
        self.arm_error = arm_error(cell_seed) if disturbances.kinematic_error else ArmError()
        self.base_shift_m = base_shift_m(disturbances.base_shift_mm, cell_seed)
        # The markers' true centres in the tool frame, (N, 3); None without markers.
        self.marker_positions_tool_m = true_marker_positions_tool_m(cell_seed) if cell.markers else None
        self.dt_s = 1.0 / cell.rate_hz
        self.cameras = make_cameras()
        self._client = pybullet.connect(pybullet.DIRECT)
        c = self._client
        pybullet.setGravity(0.0, 0.0, -GRAVITY_M_S2, physicsClientId=c)
        pybullet.setTimeStep(self.dt_s, physicsClientId=c)

        self._ground = scene.add_ground(c)
        self.ball = scene.add_ball(c)
        markers = (
            ()
            if self.marker_positions_tool_m is None
            else tuple((m.name, m.rgb, p) for m, p in zip(MARKERS, self.marker_positions_tool_m))
        )
        self.robot = scene.load_arm(
            c,
            cell.gripper,
            markers=markers,
            upper_arm_error_m=self.arm_error.upper_arm_m,
            joint_offsets_rad=self.arm_error.joint_offsets_rad,
            base_shift_m=self.base_shift_m,
        )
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
        self._ahead: tuple[np.ndarray, np.ndarray] | None = None  # the ghost's next steps, integrated
        self._ahead_i = 0
        self._drag_k: float | None = None
        self._free = False  # the ball's state is written from the ghost
        self._stale = False  # free and far: Bullet's ball not yet written from the ghost
        self._far_left = 0  # steps the ball cannot touch anything in
        self._drive: tuple[np.ndarray, np.ndarray] | None = None  # joint motion for the next step
        self._closing = False
        self._posed: tuple[list, list] | None = None  # joint state not yet written (pose_joints)
        self.last_step_clear = False  # the last step was one of the ghost's alone
        self._touching: list[Contact] = []
        self._frames = FrameRenderer(c, self.ball, self.robot, self.cameras, cell.arm_windows)
        self.set_joints(cell.home_q_rad)

    # -- state -----------------------------------------------------------------------------------

    def set_joints(self, q_rad: np.ndarray, qd_rad_s: np.ndarray | None = None) -> None:
        """Put the arm's joints at ``q_rad`` (moving at ``qd_rad_s``; default at rest)."""
        self.pose_joints(q_rad, qd_rad_s)
        self._write_joints()

    def pose_joints(self, q_rad: np.ndarray, qd_rad_s: np.ndarray | None = None) -> None:
        """``set_joints``, written into Bullet only when the lab next steps, renders or reads the
        arm (a step of the ghost alone leaves the arm unwritten)."""
        q = np.asarray(q_rad, dtype=float).reshape(-1, 1).tolist()
        qd = (
            [[0.0]] * len(self._joints)
            if qd_rad_s is None
            else np.asarray(qd_rad_s, dtype=float).reshape(-1, 1).tolist()
        )
        self._posed = (q, qd)

    def _write_joints(self) -> None:
        if self._posed is not None:
            q, qd = self._posed
            self._posed = None
            pybullet.resetJointStatesMultiDof(self.robot, self._joints, q, qd, physicsClientId=self._client)

    def drive_joints(self, q_rad: np.ndarray, qd_rad_s: np.ndarray) -> None:
        """Put the joints at ``q_rad`` moving at ``qd_rad_s``, and hold that velocity through the
        next step (so the links carry their motion into any contact). Applied when the next step
        simulates contacts; a step in which the ball is far from everything needs no arm dynamics."""
        self._drive = (np.asarray(q_rad, dtype=float), np.asarray(qd_rad_s, dtype=float))

    def _apply_drive(self) -> np.ndarray | None:
        """Set the driven joint motion for the step; the joint velocities, or None if none was given."""
        if self._drive is None:
            return None
        q, qd = self._drive
        self._drive = None
        self.set_joints(q, qd)  # over any posed state: the step starts here
        pybullet.setJointMotorControlArray(
            self.robot,
            self._joints,
            pybullet.VELOCITY_CONTROL,
            targetVelocities=qd.tolist(),
            forces=[_ARM_MOTOR_FORCE] * len(self._joints),
            physicsClientId=self._client,
        )
        return qd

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
        self._hold_fingers_open()
        self._drive_fingers(0.0)
        self._closing = False

    def _hold_fingers_open(self) -> None:
        if self._fingers:
            n = len(self._fingers)
            pybullet.resetJointStatesMultiDof(
                self.robot, self._fingers, [[0.0]] * n, [[0.0]] * n, physicsClientId=self._client
            )

    def set_finger_stroke(self, stroke_m: float) -> None:
        """Put both fingers ``stroke_m`` in from open, at rest (a held target, no physics stepped)."""
        if self._fingers:
            n = len(self._fingers)
            pybullet.resetJointStatesMultiDof(
                self.robot, self._fingers, [[float(stroke_m)]] * n, [[0.0]] * n, physicsClientId=self._client
            )

    def close_gripper(self) -> None:
        """Start closing: each finger moves in at the stroke speed until it meets the ball (and
        then presses with the grip force) or the closed stop."""
        self._drive_fingers(robot.FINGER_STROKE_M)
        self._closing = True

    def finger_stroke_m(self) -> float:
        """How far the fingers have moved in from open (mean of the two), m; 0 without gripper."""
        if not self._fingers:
            return 0.0
        states = pybullet.getJointStates(self.robot, self._fingers, physicsClientId=self._client)
        return sum(s[0] for s in states) / len(states)

    def gripper_closed(self) -> float:
        """The finger stroke, 0 open .. 1 closed."""
        return float(np.clip(self.finger_stroke_m() / robot.FINGER_STROKE_M, 0.0, 1.0))

    def finger_positions_m(self) -> np.ndarray:
        """Each finger joint's position, shape (n,), m from open; empty without the gripper."""
        states = (
            pybullet.getJointStates(self.robot, self._fingers, physicsClientId=self._client) if self._fingers else []
        )
        return np.array([s[0] for s in states])

    def show_joints(self, positions: np.ndarray) -> None:
        """Put the arm's joints and then the fingers' at ``positions`` (6 + n,), at rest: a pose to
        draw (``kept_joints`` puts the simulated state back)."""
        positions = np.asarray(positions, dtype=float)
        self.set_joints(positions[:6])
        if self._fingers:
            n = len(self._fingers)
            rows = positions[6 : 6 + n].reshape(-1, 1).tolist()
            pybullet.resetJointStatesMultiDof(
                self.robot, self._fingers, rows, [[0.0]] * n, physicsClientId=self._client
            )

    @contextlib.contextmanager
    def kept_joints(self) -> Iterator[None]:
        """Within the block the joints may be posed for drawing; on leaving it every joint's
        position and velocity is what it was (bit for bit), so the physics goes on undisturbed."""
        self._write_joints()
        c, joints = self._client, self._joints + self._fingers
        states = pybullet.getJointStates(self.robot, joints, physicsClientId=c)
        try:
            yield
        finally:
            q, qd = [[s[0]] for s in states], [[s[1]] for s in states]
            pybullet.resetJointStatesMultiDof(self.robot, joints, q, qd, physicsClientId=c)

    def markers_world(self) -> np.ndarray | None:
        """The gripper markers' true centres now, shape (N, 3), world frame, m; None without markers."""
        if self.marker_positions_tool_m is None:
            return None
        T = self.T_world_tool()
        return self.marker_positions_tool_m @ T[:3, :3].T + T[:3, 3]

    def T_world_tool(self) -> np.ndarray:
        self._write_joints()
        state = pybullet.getLinkState(
            self.robot, self._tcp_link, computeForwardKinematics=True, physicsClientId=self._client
        )
        pose = np.eye(4)
        pose[:3, :3] = np.reshape(pybullet.getMatrixFromQuaternion(state[5]), (3, 3))
        pose[:3, 3] = state[4]
        return pose

    def reported_T_world_tool(self, q_rad: np.ndarray) -> np.ndarray:
        """The tool pose (4, 4) the robot's controller reports at joints ``q_rad`` (6,): its model's
        forward kinematics (the drawing's arm, without this arm's kinematic error) on the drawing's
        base, wherever the base truly stands; bit for bit ``T_world_tool`` of an undisturbed arm
        on the drawing's base."""
        if self._model is None:
            self._model = ModelArm(self.cell.gripper)
        return self._model.T_world_tool(q_rad)

    def ball_world(self) -> np.ndarray:
        if self._stale:
            return self._ghost[0].copy()
        pos, _ = pybullet.getBasePositionAndOrientation(self.ball, physicsClientId=self._client)
        return np.array(pos)

    def ball_velocity(self) -> np.ndarray:
        if self._stale:
            return self._ghost[1].copy()
        v, _ = pybullet.getBaseVelocity(self.ball, physicsClientId=self._client)
        return np.array(v)

    def _sync_ball(self) -> None:
        """Write the free ball's state (the ghost's) into Bullet, if steps far from everything left it out."""
        if self._stale:
            p, v = self._ghost
            pybullet.resetBasePositionAndOrientation(self.ball, p.tolist(), [0, 0, 0, 1], physicsClientId=self._client)
            pybullet.resetBaseVelocity(self.ball, v.tolist(), [0, 0, 0], physicsClientId=self._client)
            self._stale = False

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
        self._ahead, self._ahead_i, self._stale, self._far_left = None, 0, False, 0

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
        """One physics step (and the ghost's), then the ball's contacts (``touching``).

        While the ball flies free and cannot reach any surface within the next camera frame's steps
        (``contacts.BallContacts.clear_of``), a step is the ghost's RK4 step alone (Bullet steps only
        to move closing fingers); otherwise Bullet steps it, with the gripper in substeps while the
        ball may reach a surface (``contacts.BallContacts.substeps``)."""
        c = self._client
        self.last_step_clear = False
        if self._ghost is None:
            self._apply_drive()
            self._write_joints()
            pybullet.stepSimulation(physicsClientId=c)
            return
        if self._free and self._far_left == 0:
            self._far_left = self._steps_clear()
        if self._far_left > 0:
            self._far_left -= 1
            if self._closing:  # nothing to touch, but the fingers move under their motors
                self._apply_drive()
                self._write_joints()
                pybullet.stepSimulation(physicsClientId=c)
            self._drive = None
            self._advance_ghost()
            self._stale, self._touching, self.last_step_clear = True, [], True
            return
        self._sync_ball()
        qd = self._apply_drive()
        self._write_joints()
        k = self._drag_k or 0.0
        v_before = self.ball_velocity()
        substeps = 1
        if self.cell.gripper:
            substeps = self._contacts.substeps(self.ball_world(), v_before, self.dt_s, self._surface_speed(qd))
        if substeps > 1:
            pybullet.setTimeStep(self.dt_s / substeps, physicsClientId=c)
        touching: dict[str, Contact] = {}
        for _ in range(substeps):
            if self._drag_k is not None and not self._free:
                (vx, vy, vz), _ = pybullet.getBaseVelocity(self.ball, physicsClientId=c)
                p, _ = pybullet.getBasePositionAndOrientation(self.ball, physicsClientId=c)
                f = -BALL_MASS_KG * k * math.sqrt(vx * vx + vy * vy + vz * vz)
                pybullet.applyExternalForce(
                    self.ball, -1, (f * vx, f * vy, f * vz), p, pybullet.WORLD_FRAME, physicsClientId=c
                )
            pybullet.stepSimulation(physicsClientId=c)
            for contact in self._contacts.touching(v_before):
                touching.setdefault(contact.link, contact)
        if substeps > 1:
            pybullet.setTimeStep(self.dt_s, physicsClientId=c)
        self._touching = list(touching.values())
        self._advance_ghost()
        if not self._closing and not self._touching:
            self._hold_fingers_open()  # exactly open: the motor holding them lets them creep
        if self._free:
            if self._touching:
                self._free = False  # a contact acted on the ball this step: Bullet's state stands
            else:
                p, v = self._ghost
                pybullet.resetBasePositionAndOrientation(self.ball, p.tolist(), [0, 0, 0, 1], physicsClientId=c)
                pybullet.resetBaseVelocity(self.ball, v.tolist(), [0, 0, 0], physicsClientId=c)

    def at_rest(self) -> bool:
        """Whether the ball, off its free flight, and the fingers move slower than ``REST_SPEED_M_S``."""
        if self._free or self._ghost is None:
            return False
        c = self._client
        v, _ = pybullet.getBaseVelocity(self.ball, physicsClientId=c)
        fingers = pybullet.getJointStates(self.robot, self._fingers, physicsClientId=c) if self._fingers else []
        return max(map(abs, v)) < REST_SPEED_M_S and all(abs(s[1]) < REST_SPEED_M_S for s in fingers)

    def step_at_rest(self) -> None:
        """One step of a scene at rest (``at_rest``, the arm still, nothing commanded to change),
        left as it is: only the ghost moves; ``touching`` stays what it was."""
        self._drive = None
        self._advance_ghost()

    def _integrate_ahead(self) -> None:
        """Integrate the ghost's next camera frame of steps when the last is used up."""
        if self._ahead is None or self._ahead_i == len(self._ahead[0]):
            p, v = self._ghost
            self._ahead, self._ahead_i = rk4_flight(p, v, self._drag_k or 0.0, self.dt_s, self.cell.steps_per_frame), 0

    def _surface_speed(self, qd_rad_s: np.ndarray | None) -> float | None:
        """A bound on the speed of every point of the robot in the coming step (m/s): each joint
        turns it at most its rate times the arm's reach, and the fingers slide; None unknown."""
        if qd_rad_s is None:
            return None
        states = pybullet.getJointStates(self.robot, self._fingers, physicsClientId=self._client)
        return _REACH_M * float(np.sum(np.abs(qd_rad_s))) + max((abs(s[1]) for s in states), default=0.0)

    def _advance_ghost(self) -> None:
        self._integrate_ahead()
        self._ghost = [self._ahead[0][self._ahead_i], self._ahead[1][self._ahead_i]]
        self._ahead_i += 1

    def _steps_clear(self) -> int:
        """How many of the next steps the free ball cannot touch anything in: the rest of the
        ghost's integrated frame if it is clear of every surface all along, else 0."""
        self._integrate_ahead()
        self._sync_ball()
        self._write_joints()
        path = self._ahead[0][self._ahead_i :]
        if self._contacts.clear_of(self._ghost[0], path, self.dt_s, self.cell.gripper):
            return len(path)
        return 0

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
        pixels (same depth), the ball's physical state being restored afterwards. The ball's patch is
        supersampled and, while the arm stands where it stood, the rest is a kept ball-free render
        (docs/lab.md, "Camera frames"); ``cached=False`` renders it afresh (``render_cache_stats``)."""
        camera = self.cameras[camera_id]
        self._sync_ball()
        self._write_joints()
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

    def warm_up(self) -> None:
        """Before the first throw: every camera's ball-free render with the arm where it stands kept,
        as a throw's first frame keeps it, and the renderer's first calls made
        (``FrameRenderer.warm_up``); no pixel of any frame changes."""
        self._write_joints()
        for camera in self.cameras.values():
            self._frames.warm_up(camera)

    # -- lifetime --------------------------------------------------------------------------------

    def close(self) -> None:
        if self._model is not None:
            self._model.close()
        if self._client is not None and pybullet.isConnected(self._client):
            pybullet.disconnect(self._client)
        self._client = None

    def __enter__(self) -> Lab:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
