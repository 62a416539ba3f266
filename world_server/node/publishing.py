"""What the world server puts on the wire: the camera infos (put once, then served on query), each
frame tick's ground truth, robot state and camera images, and each throw's start and end events."""

from __future__ import annotations

import contextlib
import logging
import time

import numpy as np
import zenoh

import protocol
from protocol import keys, transport
from protocol.conventions import Clock, pack_send_time
from protocol.guard import Rejections
from world_server.cell.layout import CAMERA_IDS, CAMERA_RATE_HZ, T_WORLD_BASE
from world_server.cell.profile import CellConfig
from world_server.imaging.noise import FrameNoise
from world_server.lab import Lab
from world_server.node.calibration_offer import CalibrationOffer
from world_server.node.config import Task, WorldConfig
from world_server.node.journal import end_event, end_line
from world_server.node.run_stats import RunStats
from world_server.real_cameras import RealCameras
from world_server.robot.markers import MARKER_RADIUS_M, MARKERS
from world_server.task.calibration import CalibrationSession, encoder_q_deg
from world_server.task.episode import Episode, ThrowResult

__all__ = ["WorldPublisher", "gripper_markers"]

log = logging.getLogger("world_server")

# Frames' worth of puts a realtime world warms its links with (docs/speed.md): one round left the
# first image put after it as costly as ever, three rounds a frame period apart none of it.
_WARM_UP_FRAMES = 3


def gripper_markers(world_id: str) -> protocol.GripperMarkers:
    """The gripper's markers by their drawing (``robot.markers.MARKERS``), as the world serves them."""
    return protocol.GripperMarkers(
        world_id=world_id,
        names=[m.name for m in MARKERS],
        colors_rgb=[m.rgb for m in MARKERS],
        positions_tool_m=[m.position_tool_m for m in MARKERS],
        radius_m=MARKER_RADIUS_M,
    )


class WorldPublisher:
    """The world's publishers and its camera-info queryable on one session, undeclared by ``close``
    (or on leaving its ``with`` block).

    Parameters
    ----------
    session : zenoh.Session
        The open session.
    lab : Lab
        The scene whose state and frames go out.
    config : WorldConfig
        The world's id, clock (lockstep blocks when congested, realtime drops) and cell.
    stats : RunStats
        Where render times, dropped frames, stage times and each frame's put time are counted.
    rejections : Rejections
        The commands rejected so far, reported in every robot state.
    """

    def __init__(
        self, session: zenoh.Session, *, lab: Lab, config: WorldConfig, stats: RunStats, rejections: Rejections
    ) -> None:
        self.session = session
        self.lab = lab
        self.config = config
        self.stats = stats
        self.rejections = rejections
        # The thesis's lab publishes exactly what it always did; any real-cell part adds its fields.
        self._real_fields = config.cell != CellConfig(window=config.cell.window)
        w = config.world_id
        # Real cameras: the controller is told the drawing's cameras, flagged nominal; the truth
        # goes out on keys of its own, for judges only.
        knocks = config.disturbances.knocks
        self._cameras = RealCameras(lab, config.cameras, config.seed, knocks=knocks) if config.cameras.real else None
        self._nominal = {"nominal": True} if self._cameras else {}
        # The real cell's robot reports as a robot controller does: encoder-rounded joints and its
        # model's tool pose of them on the drawing's base; the thesis's reports the true pose.
        self._controller_reports = config.cell.gripper or self._cameras is not None
        calibrating = config.task is Task.CALIBRATION
        if calibrating:
            self._nominal["task"] = config.task.value
        self._camera_throw = None
        self._session_params: dict[str, float] = {}  # the calibration session's start, for its end event
        self._infos = {
            cam: protocol.CameraInfo(
                world_id=w,
                camera_id=cam,
                width=c.width,
                height=c.height,
                K=c.K,
                T_world_camera=c.T_world_camera,
                **self._nominal,
            )
            for cam, c in lab.cameras.items()
        }
        block = config.clock is Clock.LOCKSTEP  # lockstep must lose nothing; realtime drops when congested
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        with contextlib.ExitStack() as handles:

            def publisher(key: str) -> zenoh.Publisher:
                return handles.enter_context(session.declare_publisher(key, congestion_control=cc))

            self._pub_image = {cam: publisher(keys.camera_image(w, cam)) for cam in CAMERA_IDS}
            self._pub_state = publisher(keys.robot_state(w))
            self._pub_truth = publisher(keys.truth(w))
            # Realtime drops even events rather than block: a blocked put behind a dead link would
            # freeze the clock (and the robot watchdog) until the link's lease runs out.
            self._pub_event = publisher(keys.throw_event(w))
            self._pub_warm_up = publisher(keys.warm_up(w))
            self._warm_up_bytes = 0  # the largest message's size, once ``warm_up`` has encoded one
            if self._cameras is not None:
                self._pub_camera_truth = {cam: publisher(keys.camera_truth(w, cam)) for cam in CAMERA_IDS}
            handles.enter_context(transport.serve_camera_infos(session, w, self._infos))
            self._markers = gripper_markers(w) if lab.marker_positions_tool_m is not None else None
            if self._markers is not None:
                key, payload = keys.gripper_markers(w), protocol.encode(self._markers)
                handles.enter_context(session.declare_queryable(key, lambda query: query.reply(key, payload)))
            self._offer = None
            if calibrating:
                self._offer = handles.enter_context(
                    CalibrationOffer(session, world_id=w, cameras=self._cameras, seed=config.seed)
                )
            self._handles = handles.pop_all()

    def __enter__(self) -> WorldPublisher:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def put_camera_infos(self) -> None:
        """Put every camera's info once (peers that join later query it), and with real cameras
        their true calibrations (again at every throw's start)."""
        w = self.config.world_id
        for cam, info in self._infos.items():
            self.session.put(keys.camera_info(w, cam), protocol.encode(info))
        if self._offer is not None:
            self._offer.put_task()
        if self._markers is not None:
            self.session.put(keys.gripper_markers(w), protocol.encode(self._markers))
        self._put_true_calibrations()

    def _put_true_calibrations(self, throw_id: int | None = None) -> None:
        """The cameras' truth (real cameras); with a disturbance on, at a throw's start also that
        throw's (its id and the base's offset; with ideal cameras the drawing's cameras)."""
        rig, w, disturbed = self._cameras, self.config.world_id, self.config.disturbances.any
        if rig is None and not (disturbed and throw_id is not None):
            return
        if rig is not None:
            cameras, T_world_base = rig.true_cameras, rig.T_world_base
        else:
            cameras, T_world_base = self.lab.cameras, T_WORLD_BASE.copy()
            T_world_base[:3, 3] += self.lab.base_shift_m
        per_throw = dict(throw_id=throw_id, base_offset_m=self.lab.base_shift_m) if disturbed else {}
        for cam, c in cameras.items():
            true = protocol.TrueCalibration(
                world_id=w,
                camera_id=cam,
                cell_seed=self.config.cameras.cell_seed,
                width=c.width,
                height=c.height,
                K=c.K,
                T_world_camera=c.T_world_camera,
                dist_coeffs=np.zeros(5) if rig is None else rig.dist_coeffs[cam],
                T_world_base=T_world_base,
                time_offset_s=None if rig is None else rig.time_offset_s(cam),
                **per_throw,
            )
            self.session.put(keys.true_calibration(w, cam), protocol.encode(true))

    @property
    def cameras(self) -> RealCameras | None:
        """The real cameras (None: ideal ones)."""
        return self._cameras

    def _put_camera_truth(self, cam: str, throw_id: int, frame: int, shot) -> None:
        """What camera ``cam``'s image of ``frame`` truly shows (``real_cameras.CameraFrame`` ``shot``)."""
        truth = protocol.CameraTruth(
            world_id=self.config.world_id,
            camera_id=cam,
            throw_id=throw_id,
            frame=frame,
            t_exposure_s=shot.t_exposure_s,
            in_view=shot.in_view,
            uv=shot.uv,
            markers_uv=shot.markers_uv,
        )
        self._pub_camera_truth[cam].put(protocol.encode(truth))

    def render_cache_stats(self) -> dict[str, int]:
        """The still background's reuse, by whichever cameras render."""
        return self.lab.render_cache_stats() if self._cameras is None else self._cameras.cache_stats()

    def camera_stage_ms(self, cpu: bool = False) -> dict[str, float] | None:
        """Real cameras: each imaging stage's mean time per camera frame, ms (wall, or ``cpu`` this
        process's CPU time); None with ideal ones."""
        return None if self._cameras is None else self._cameras.stage_ms_per_frame(cpu)

    def warm_up(self) -> None:
        """Before the first throw: the renderer's first calls and the first frame's kept render
        (``Lab.warm_up``), the robot controller's model arm made, and an image message made and
        encoded, so that their one-off costs (~60 ms of CPU time, ~10,000 page faults in the real
        cell) fall on no frame (docs/speed.md, "Which frames are late, and why")."""
        self.lab.warm_up()
        if self._controller_reports:  # the robot controller's model arm: a PyBullet client of its own
            self.lab.reported_T_world_tool(self.config.cell.home_q_rad)
        sizes = []
        for cam, info in self._infos.items():
            pixels = np.zeros((info.height, info.width, 3), dtype=np.uint8)
            image = protocol.Image.from_pixels(
                pixels, world_id=info.world_id, camera_id=cam, throw_id=0, frame=0, t_s=0.0
            )
            sizes.append(len(protocol.encode(image)))
        self._warm_up_bytes = max(sizes)

    def warm_up_links(self) -> None:
        """Realtime, once the peers are linked: ``_WARM_UP_FRAMES`` frames' worth of image-sized
        puts on the warm-up key, a frame period apart, which the peers' subscriptions to every key
        of the world take and nobody decodes. The first large puts after a pause touch fresh pages
        of Zenoh's buffers on both ends (~2,800 page faults and ~9 ms in the world's first image
        put); put here, they hold back no frame."""
        payload = bytes(self._warm_up_bytes)
        for _ in range(_WARM_UP_FRAMES):
            for _cam in CAMERA_IDS:
                self._pub_warm_up.put(payload)
            time.sleep(1.0 / CAMERA_RATE_HZ)

    def publish_start(self, throw_id: int, **params) -> None:
        """The throw's start event, with its release parameters ``params``; a throw started again
        (lockstep, after its controller came back) has its cameras start it again too."""
        self._camera_throw = None
        if self._cameras is not None:
            self._cameras.apply_knocks(throw_id)  # the truth put next is the knocked camera's
        self._put_true_calibrations(throw_id)
        self._pub_event.put(protocol.encode(protocol.ThrowEvent(throw_id=throw_id, event="start", t_s=0.0, **params)))

    def publish_tick(self, throw_id: int, frame: int, episode: Episode, noise: FrameNoise) -> bool:
        """Publish truth, robot state and the camera frames of one tick; False if a frame was lost."""
        lab, w, t_s = self.lab, self.config.world_id, episode.t_s
        tick_started, render_s = time.perf_counter(), 0.0
        T_world_tool = lab.T_world_tool()
        self._pub_truth.put(
            protocol.encode(
                protocol.GroundTruth(
                    throw_id=throw_id,
                    frame=frame,
                    t_s=t_s,
                    ball_world=lab.ball_world(),
                    tcp_world=T_world_tool[:3, 3],
                    drag_k_per_m=episode.drag_k_per_m,
                    markers_world=lab.markers_world(),
                )
            )
        )
        real = {}
        if self._real_fields:
            real = dict(
                qd_deg_s=np.rad2deg(episode.qd_rad_s),
                command_frame=episode.command_frame,
                command_t_s=episode.command_t_s,
                on_time=episode.on_time,
                gripper_closed=lab.gripper_closed() if self.config.cell.gripper else None,
            )
        q_deg, T_reported = np.rad2deg(episode.q_rad), T_world_tool
        if self._controller_reports:
            q_deg = encoder_q_deg(episode.q_rad)
            T_reported = lab.reported_T_world_tool(np.deg2rad(q_deg))
        self._pub_state.put(
            protocol.encode(
                protocol.RobotState(
                    throw_id=throw_id,
                    frame=frame,
                    t_s=t_s,
                    q_deg=q_deg,
                    T_world_tool=T_reported,
                    commands_rejected=self.rejections.total(),
                    commands_timed_out=self.stats.command_timeouts,
                    **real,
                )
            )
        )
        complete = True
        rig = self._cameras
        if rig is not None and self._camera_throw != throw_id:
            # The arm drawn where it was at each camera's exposure, from the joints of each step.
            rig.throw_started(
                throw_id,
                episode.throw,
                episode.drag_k_per_m,
                pose_arm=lambda t: lab.show_joints(episode.drawn_joints_at(t)),
            )
            self._camera_throw = throw_id
        for cam in CAMERA_IDS:
            dropped, shift_px = noise.draw()
            started = time.perf_counter()
            if rig is None:
                pixels, stamp_s = noise.pixels(lab.render(cam, shift_px)), t_s
            else:
                shot = rig.render(cam, frame, t_s)
                pixels, stamp_s = noise.pixels(shot.pixels), shot.stamp_s
                self._put_camera_truth(cam, throw_id, frame, shot)
            self.stats.render_s.append(time.perf_counter() - started)
            render_s += self.stats.render_s[-1]
            if dropped:
                complete = False
                self.stats.frames_dropped += 1
                continue
            image = protocol.Image.from_pixels(
                pixels, world_id=w, camera_id=cam, throw_id=throw_id, frame=frame, t_s=stamp_s
            )
            payload = protocol.encode(image)
            # Set before the put: the answer may come back before the put returns.
            self.stats.published[(throw_id, frame)] = time.monotonic()
            # The wall-clock send time rides along as a Zenoh attachment (outside the message),
            # so a receiver on a host with the same clock can measure the transport latency.
            self._pub_image[cam].put(payload, attachment=pack_send_time())
        if not complete:
            self.stats.published.pop((throw_id, frame), None)  # answered only at the next frame
        self.stats.stages.add("render", render_s)
        self.stats.stages.add("publish", time.perf_counter() - tick_started - render_s)
        return complete

    # -- the calibration task ------------------------------------------------------------------

    def publish_session_start(self, session: CalibrationSession) -> None:
        """The calibration session's start (a ThrowEvent of throw 0 with the held ball's start as
        its release point, at rest), the cameras set to follow the held ball."""
        lab, held = self.lab, session.held
        self._cameras.follow(held, throw_id=session.throw_id, pose_arm=lambda t: lab.set_joints(held.q_at(t)))
        self._camera_throw = session.throw_id
        self._put_true_calibrations()
        x0, y0, z0 = session.ball_world.tolist()
        self._session_params = dict(x0=x0, y0=y0, z0=z0, v0=0.0, theta=0.0, phi=0.0)
        event = protocol.ThrowEvent(throw_id=session.throw_id, event="start", t_s=0.0, **self._session_params)
        self._pub_event.put(protocol.encode(event))

    def publish_session_tick(self, frame: int, session: CalibrationSession) -> None:
        """Truth, the robot's reports since the last tick, then each camera's truth and image."""
        w, throw_id, t_s = self.config.world_id, session.throw_id, session.t_s
        tick_started, render_s = time.perf_counter(), 0.0
        T_world_tool = session.T_world_tool()
        truth = protocol.GroundTruth(
            throw_id=throw_id,
            frame=frame,
            t_s=t_s,
            ball_world=session.ball_world,
            tcp_world=T_world_tool[:3, 3],
            markers_world=self.lab.markers_world(),
        )
        self._pub_truth.put(protocol.encode(truth))
        counters = dict(commands_rejected=self.rejections.total(), commands_timed_out=self.stats.command_timeouts)
        for report in session.take_reports():
            state = protocol.RobotState(
                throw_id=throw_id,
                frame=frame,
                t_s=report.t_s,
                q_deg=report.q_deg,
                T_world_tool=report.T_world_tool,
                qd_deg_s=report.qd_deg_s,
                command_frame=session.command_frame,
                command_t_s=session.command_t_s,
                on_time=session.on_time,
                **counters,
            )
            self._pub_state.put(protocol.encode(state))
        for cam in CAMERA_IDS:
            started = time.perf_counter()
            shot = self._cameras.render(cam, frame, t_s)
            self.stats.render_s.append(time.perf_counter() - started)
            render_s += self.stats.render_s[-1]
            self._put_camera_truth(cam, throw_id, frame, shot)
            image = protocol.Image.from_pixels(
                shot.pixels, world_id=w, camera_id=cam, throw_id=throw_id, frame=frame, t_s=shot.stamp_s
            )
            self.stats.published[(throw_id, frame)] = time.monotonic()
            self._pub_image[cam].put(protocol.encode(image), attachment=pack_send_time())
        self.stats.stages.add("render", render_s)
        self.stats.stages.add("publish", time.perf_counter() - tick_started - render_s)

    def publish_session_end(self, session: CalibrationSession, reason: str) -> None:
        """The session's end event: ``reason`` ``calibration_done`` or ``session_limit``."""
        event = protocol.ThrowEvent(
            throw_id=session.throw_id,
            event="end",
            t_s=session.t_s,
            reason=reason,
            caught=False,
            frames=session.frames,
            **self._session_params,
        )
        self._pub_event.put(protocol.encode(event))
        log.info("calibration session ended (%s) after %d frames, %.1f s", reason, session.frames, session.t_s)

    def publish_end(self, throw_id: int, outcome: ThrowResult, episode: Episode, **params) -> None:
        self._pub_event.put(protocol.encode(end_event(throw_id, outcome, **params)))
        log.info("%s", end_line(throw_id, outcome, episode))

    def close(self) -> None:
        """Undeclare the queryable and the publishers."""
        self._handles.close()
