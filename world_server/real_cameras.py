"""The real cameras of a run: each frame rendered through the as-built camera at the wider size its
lens needs, the ball blurred over the exposure, the lens's distortion, the sensor, stamped by the
host at a free-running shutter's time; with each frame's ground truth (docs/cameras.md)."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pybullet

from world_server.cell.as_built import AsBuiltCell, build_cell
from world_server.cell.clutter import CABLE, LightingConfig, SwingingCable, cable_for_throw, throw_lighting
from world_server.cell.disturbances import CameraKnock, knock_transform
from world_server.cell.layout import (
    BALL_RADIUS_M,
    BALL_RGBA,
    CAMERA_IDS,
    CAMERA_K,
    CAMERA_RATE_HZ,
    CAMERA_SIZE,
    T_WORLD_BASE,
    T_WORLD_CAMERA,
)
from world_server.cell.throws import Throw
from world_server.imaging.ball_path import BallPath
from world_server.imaging.camera_model import CameraModelConfig, ShutterMode
from world_server.imaging.cameras import PinholeCamera
from world_server.imaging.distortion import LensRemap, distort_image, distort_pixels, lens_remap
from world_server.imaging.exposure import (
    average_subframes,
    smear_length_px,
    subframe_count,
    subframe_instants,
    sweep_region,
)
from world_server.imaging.layered_background import LayeredBackground
from world_server.imaging.rendering import BALL_SUPERSAMPLING, FrameRenderer
from world_server.imaging.sensor import SensorConfig, sensor_image, sensor_rng
from world_server.imaging.shutter import ShutterConfig, draw_clocks, stamp_rng
from world_server.physics.clutter_scene import add_clutter, pose_cable

if TYPE_CHECKING:
    from world_server.lab import Lab

__all__ = ["STAGES", "CameraFrame", "RealCameras"]

STAGES = ("render", "blur", "distortion", "sensor")
_RELEASE_STREAM = 44  # each throw's release instant on the cameras' clocks
_HIDDEN = (0.0, 0.0, 0.0, 0.0)  # TinyRenderer skips a fully transparent shape
_SLACK_PX = 2  # around a moving part's exact image: TinyRenderer's raster slack and rounding
# The cameras run from this long before each release (their frame numbers stay positive).
_CLOCK_LEAD_S = 1.0


@dataclass(frozen=True, eq=False)
class CameraFrame:
    """One camera frame and what it truly shows.

    ``pixels`` (240, 320, 3) uint8; ``stamp_s`` the host's stamp (the Image's ``t_s``);
    ``t_exposure_s`` the exposure's true middle and ``uv`` the ball centre's true (distorted)
    image, None behind the camera; ``in_view`` the ball's whole image lies in the frame;
    ``markers_uv`` (N, 2) the gripper markers' true (distorted) images, None without markers.
    """

    pixels: np.ndarray
    stamp_s: float
    t_exposure_s: float
    uv: np.ndarray | None
    in_view: bool
    markers_uv: np.ndarray | None = None


def _clocks() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def _transform(position, q_xyzw) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.reshape(pybullet.getMatrixFromQuaternion(q_xyzw), (3, 3))
    T[:3, 3] = position
    return T


class RealCameras:
    """The real cameras rendering ``lab``'s scene (adding the clutter to it and moving the robot base
    where the build put it).

    Parameters
    ----------
    lab : Lab
        The scene.
    config : CameraModelConfig
        Which parts are on.
    seed : int
        The run's seed (shutter clocks, each throw's lighting, cable and release instant, noise,
        the knocks' directions).
    knocks : tuple of CameraKnock
        Cameras knocked from a throw on (``apply_knocks``).
    """

    def __init__(self, lab: Lab, config: CameraModelConfig, seed: int, *, knocks: tuple[CameraKnock, ...] = ()) -> None:
        self.lab, self.config, self.seed = lab, config, seed
        self._knocks = {k.camera_id: k for k in knocks}
        self.cell: AsBuiltCell | None = build_cell(config.cell_seed) if config.cell_as_built else None
        width, height = CAMERA_SIZE
        self.true_cameras: dict[str, PinholeCamera] = {}
        self.dist_coeffs: dict[str, np.ndarray] = {}
        self._remap: dict[str, LensRemap | None] = {}
        self._render_cameras: dict[str, PinholeCamera] = {}
        lenses = (self.cell or build_cell(config.cell_seed)).dist_coeffs  # the lens is the build's either way
        for cam in CAMERA_IDS:
            K = self.cell.K[cam] if self.cell else CAMERA_K[cam]
            T = self.cell.T_world_camera[cam] if self.cell else T_WORLD_CAMERA[cam]
            self.dist_coeffs[cam] = lenses[cam] if config.distortion else np.zeros(5)
            self.true_cameras[cam] = PinholeCamera(cam, K, T, width, height)
            remap = lens_remap(K, self.dist_coeffs[cam], CAMERA_SIZE) if config.distortion else None
            self._remap[cam] = remap
            wide = (remap.render_K, *remap.render_size) if remap else (K, width, height)
            self._render_cameras[cam] = PinholeCamera(cam, wide[0], T, wide[1], wide[2])
        self.T_world_base = (self.cell.T_world_base if self.cell else T_WORLD_BASE).copy()
        self.T_world_base[:3, 3] += lab.base_shift_m  # a disturbance (the lab's base already has it)
        if self.cell is not None:
            self._move_base(self.cell.T_world_base)
        c = lab.client_id
        self._clutter = add_clutter(c, config.cell_seed) if config.distractors else None
        # In a textured room a full render is dear: the room is kept once, the arm laid over it per pose.
        if self._clutter is None:
            self._renderer = FrameRenderer(c, lab.ball, lab.robot, CAMERA_IDS, lab.cell.arm_windows)
        else:
            self._renderer = LayeredBackground(c, lab.robot, (lab.ball, self._clutter.cable))
        self._clocks = (
            draw_clocks(ShutterConfig(), run_seed=seed, cell_seed=config.cell_seed)
            if config.shutters is ShutterMode.FREE
            else None
        )
        self._sensor = SensorConfig()
        self._path: BallPath | None = None  # or any path with at(t_s) (a held ball)
        self._pose_arm: Callable[[float], None] | None = None
        self._cable: SwingingCable = CABLE
        self._lighting, self._release_s, self._throw_id = 1.0, 0.0, -1
        self.stage_s = dict.fromkeys(STAGES, 0.0)  # wall time
        self.stage_cpu_s = dict.fromkeys(STAGES, 0.0)  # this process's CPU time
        self.frames = 0

    def _move_base(self, T_world_base: np.ndarray) -> None:
        """Move the arm's fixed base from the drawing's pose to ``T_world_base``."""
        c, arm = self.lab.client_id, self.lab.robot
        T_now = _transform(*pybullet.getBasePositionAndOrientation(arm, physicsClientId=c))
        T_new = T_world_base @ np.linalg.inv(T_WORLD_BASE) @ T_now
        from scipy.spatial.transform import Rotation  # here: scipy.spatial costs every world ~0.4 s of start-up

        q_xyzw = Rotation.from_matrix(T_new[:3, :3]).as_quat().tolist()
        pybullet.resetBasePositionAndOrientation(arm, T_new[:3, 3].tolist(), q_xyzw, physicsClientId=c)

    # -- per throw -----------------------------------------------------------------------------

    def apply_knocks(self, throw_id: int) -> None:
        """Move every camera knocked at or before throw ``throw_id`` (once): its true pose, its
        render and its kept backgrounds follow."""
        for cam, knock in list(self._knocks.items()):
            if throw_id < knock.throw_id:
                continue
            del self._knocks[cam]
            T = self.true_cameras[cam].T_world_camera @ knock_transform(knock, self.seed)
            true, wide = self.true_cameras[cam], self._render_cameras[cam]
            self.true_cameras[cam] = PinholeCamera(cam, true.K, T, true.width, true.height)
            self._render_cameras[cam] = PinholeCamera(cam, wide.K, T, wide.width, wide.height)
            self._renderer.forget(cam)

    def throw_started(
        self,
        throw_id: int,
        throw: Throw,
        drag_k_per_m: float | None,
        *,
        pose_arm: Callable[[float], None] | None = None,
    ) -> None:
        """A throw was released: its ball path, light, cable swing and release instant; with
        ``pose_arm`` the arm drawn at each exposure (``follow``)."""
        self.follow(BallPath(throw, drag_k_per_m), throw_id=throw_id, pose_arm=pose_arm)

    def follow(self, path, *, throw_id: int, pose_arm: Callable[[float], None] | None = None) -> None:
        """From now on the ball moves along ``path`` (``path.at(t_s)``: its centre, world frame, ``t_s``
        s since the start of throw or session ``throw_id``), with that throw's light, cable swing and
        start instant. With ``pose_arm``, the arm is posed where it was at each instant rendered
        (``pose_arm(t_s)``: at the exposure's middle, and at each sub-frame's inside the ball's
        patch), so a moving arm is seen at its exposure; after each frame its joints are put back
        where the physics had them (``Lab.kept_joints``)."""
        self.apply_knocks(throw_id)
        self._throw_id = throw_id
        self._path, self._pose_arm = path, pose_arm
        self._lighting = throw_lighting(LightingConfig(), self.seed, throw_id).level
        self._cable = cable_for_throw(self.seed, throw_id)
        # The release is not synchronised with the cameras: it falls anywhere within a frame.
        rng = np.random.default_rng([_RELEASE_STREAM, self.seed, throw_id])
        self._release_s = _CLOCK_LEAD_S + float(rng.uniform(0.0, 1.0 / CAMERA_RATE_HZ))
        self._renderer.throw_started()

    def exposure(self, camera_id: str, frame: int, t_s: float) -> tuple[int, float, float]:
        """(camera frame, true exposure middle, host stamp), s since release, of the image ``camera_id``
        delivers at tick ``frame`` (time ``t_s``): the one whose stamp is due nearest the tick."""
        if self._clocks is None:
            return frame, t_s, t_s
        clock = self._clocks[camera_id]
        t_cam = t_s + self._release_s
        n = round((t_cam - clock.delay_s - clock.phase_s) / clock.period_s)
        rng = stamp_rng(self.seed, self._throw_id, CAMERA_IDS.index(camera_id), n)
        stamp = float(clock.host_stamp_s(n, rng)) - self._release_s
        return n, float(clock.exposure_mid_s(n)) - self._release_s, stamp

    def time_offset_s(self, camera_id: str) -> float | None:
        """The camera's true delay from an exposure's middle to its host stamp (None: synced shutters)."""
        return None if self._clocks is None else self._clocks[camera_id].delay_s

    def truth(self, camera_id: str, t_exposure_s: float) -> tuple[np.ndarray | None, bool]:
        """The ball centre's true image in the distorted frame at ``t_exposure_s`` (None behind the
        camera) and whether the ball's whole image is in the frame."""
        cam = self.true_cameras[camera_id]
        p = self._path.at(t_exposure_s)
        bounds = cam.sphere_bounds(p, BALL_RADIUS_M)
        if bounds is None:
            return None, False
        K, d = cam.K, self.dist_coeffs[camera_id]
        u, v = cam.project(p)
        u_min, v_min, u_max, v_max = bounds
        edge = distort_pixels(np.array([[u_min, v], [u_max, v], [u, v_min], [u, v_max]]), K, d)
        w, h = cam.width, cam.height
        in_view = bool(np.all((edge >= 0.0) & (edge <= [w - 1.0, h - 1.0])))
        return distort_pixels(np.array([u, v]), K, d), in_view

    # -- frames --------------------------------------------------------------------------------

    def render(self, camera_id: str, frame: int, t_s: float) -> CameraFrame:
        """The image camera ``camera_id`` delivers at tick ``frame`` (time ``t_s``), with its truth."""
        n, t_mid, stamp = self.exposure(camera_id, frame, t_s)
        lab, c = self.lab, self.lab.client_id
        lab.T_world_tool()  # writes the arm's posed joints into Bullet; the ball is placed by the patches
        pose = pybullet.getBasePositionAndOrientation(lab.ball, physicsClientId=c)
        velocity = pybullet.getBaseVelocity(lab.ball, physicsClientId=c)
        with lab.kept_joints() if self._pose_arm is not None else contextlib.nullcontext():
            try:
                image = self._ideal_render(camera_id, t_mid)
            finally:
                pybullet.resetBasePositionAndOrientation(lab.ball, pose[0], pose[1], physicsClientId=c)
                pybullet.resetBaseVelocity(lab.ball, velocity[0], velocity[1], physicsClientId=c)
            markers_uv = self._markers_uv(camera_id, t_mid)
        started = _clocks()
        remap = self._remap[camera_id]
        if remap is not None:
            image = distort_image(image, remap)
        self._add("distortion", started)
        started = _clocks()
        if self.config.sensor:
            rng = sensor_rng(self.seed, self._throw_id, CAMERA_IDS.index(camera_id), n)
            image = sensor_image(image, self._sensor, self.config.exposure_s, self._lighting, rng)
        self._add("sensor", started)
        self.frames += 1
        uv, in_view = self.truth(camera_id, t_mid)
        return CameraFrame(image, stamp, t_mid, uv, in_view, markers_uv)

    def _markers_uv(self, camera_id: str, t_mid: float) -> np.ndarray | None:
        """The markers' true images at the exposure's middle (the arm where it is drawn then)."""
        if self._pose_arm is not None:
            self._pose_arm(t_mid)
        markers = self.lab.markers_world()
        if markers is None:
            return None
        cam = self.true_cameras[camera_id]
        return distort_pixels(cam.project(markers), cam.K, self.dist_coeffs[camera_id])

    def _ideal_render(self, camera_id: str, t_mid: float) -> np.ndarray:
        """The wide ideal render at ``t_mid``: the kept still background, the cable's patch, the
        ball's patch averaged over the exposure's sub-frames."""
        started = _clocks()
        camera, c, ball = self._render_cameras[camera_id], self.lab.client_id, self.lab.ball
        clutter = self._clutter
        if self._pose_arm is not None:
            self._pose_arm(t_mid)
        image = self._renderer.background(camera)
        if clutter is not None:
            pose_cable(c, clutter.cable, self._cable, t_mid)
            region = self._cable_region(camera, t_mid)
            if region is not None:
                pybullet.changeVisualShape(ball, -1, rgbaColor=_HIDDEN, physicsClientId=c)
                try:
                    camera.render_supersampled(pybullet, c, image, region, 1)
                finally:
                    pybullet.changeVisualShape(ball, -1, rgbaColor=BALL_RGBA, physicsClientId=c)
        exposure_s, path = self.config.exposure_s, self._path
        half = 0.5 * exposure_s
        count = 1
        if self.config.blur:
            uv_open, uv_close = camera.project(path.at(t_mid - half)), camera.project(path.at(t_mid + half))
            count = subframe_count(smear_length_px(uv_open, uv_close))
        instants = subframe_instants(t_mid, exposure_s, count)
        region = sweep_region(*(camera.region_around(path.at(t), BALL_RADIUS_M) for t in instants[[0, -1]]))
        if region is None:
            self._add("render", started)
            return image
        u0, v0, u1, v1 = region
        scratch = image.copy()

        def patch_at(t: float) -> np.ndarray:
            if self._pose_arm is not None:
                self._pose_arm(t)
            pybullet.resetBasePositionAndOrientation(ball, path.at(t).tolist(), [0, 0, 0, 1], physicsClientId=c)
            camera.render_supersampled(pybullet, c, scratch, region, BALL_SUPERSAMPLING)
            return scratch[v0:v1, u0:u1]

        self._add("render", started)
        started = _clocks()
        patch = average_subframes(patch_at, instants)
        image[v0:v1, u0:u1] = np.rint(patch).astype(np.uint8)
        # One patch render is what any frame costs; the others, and their average, are the blur's.
        self._add("render", started, 1.0 / count)
        self._add("blur", started, (count - 1.0) / count)
        return image

    def _cable_region(self, camera: PinholeCamera, t_s: float) -> tuple[int, int, int, int] | None:
        """The pixel box holding the cable's image at ``t_s`` (None out of view or behind)."""
        cable = self._cable
        ends = np.array([cable.pivot_m, cable.end_at(t_s)])
        depth = camera.depth(ends)
        if np.any(depth <= cable.radius_m):
            return None
        uv = camera.project(ends)
        r_px = max(camera.K[0, 0], camera.K[1, 1]) * cable.radius_m / float(depth.min() - cable.radius_m)
        pad = r_px + _SLACK_PX
        u0, v0 = max(int(np.floor(uv[:, 0].min() - pad)), 0), max(int(np.floor(uv[:, 1].min() - pad)), 0)
        u1 = min(int(np.ceil(uv[:, 0].max() + pad)) + 1, camera.width)
        v1 = min(int(np.ceil(uv[:, 1].max() + pad)) + 1, camera.height)
        if u1 <= u0 or v1 <= v0:
            return None
        return u0, v0, u1, v1

    def _add(self, stage: str, started: tuple[float, float], share: float = 1.0) -> None:
        wall, cpu = _clocks()
        self.stage_s[stage] += share * (wall - started[0])
        self.stage_cpu_s[stage] += share * (cpu - started[1])

    def cache_stats(self) -> dict[str, int]:
        """The still background's reuse (``rendering.FrameRenderer.cache_stats``)."""
        return self._renderer.cache_stats()

    def stage_ms_per_frame(self, cpu: bool = False) -> dict[str, float]:
        """Mean time per camera frame of each stage so far, ms: wall time, or (``cpu``) CPU time."""
        return {k: 1e3 * v / max(self.frames, 1) for k, v in (self.stage_cpu_s if cpu else self.stage_s).items()}
