"""The vision controller's Zenoh process: calibration in, frame pairs paired by (throw, frame) and
answered by ``CatchPlanner``, joint commands out (``docs/catcher.md``, the process)."""

from __future__ import annotations

import dataclasses
import gc
import logging
import queue
import threading
import time
from collections import deque
from contextlib import ExitStack

import cv2
import zenoh

import protocol
from protocol import keys
from protocol.checks import check_frame_elapsed, check_frame_time, check_image_size, check_throw_id
from protocol.conventions import CAMERA_IDS, CAMERA_RATE_HZ
from protocol.fields import Rejection
from protocol.guard import RateLimitedLog, Rejections
from vision_controller.cameras.calibration_file import CalibrationFileError, CellCalibration, read_calibration
from vision_controller.config import Learning, Planner, Servo
from vision_controller.node.calibration_client import fetch_calibration, fetch_markers, rig_from
from vision_controller.node.config import ControllerConfig
from vision_controller.node.controller_info import serve_controller_info
from vision_controller.node.intake import Intake, WorldPresence
from vision_controller.node.outbox import Outbox
from vision_controller.node.robot_feedback import RobotFeedback
from vision_controller.node.trace import StageTimes, log_timing
from vision_controller.pipeline import CatchPlanner, Detected, StereoRig
from vision_controller.servo.observer import GripperMarkerModel

__all__ = ["VisionController", "run"]

log = logging.getLogger("vision_controller")

# A throw whose images stopped this long ago is over even if its end event was lost (realtime drops).
_IDLE_S = 1.0
# Images of the next throw that came before its start (or the current throw's end) are held this
# long, at most _EARLY_IMAGES of them.
_EARLY_S = 1.0
_EARLY_IMAGES = 4


class VisionController:
    """One world served: the loop over the intake's messages, answering each frame pair once. A
    context manager: its subscriptions and liveliness token go when it is left."""

    def __init__(
        self,
        session: zenoh.Session,
        rig: StereoRig,
        config: ControllerConfig,
        stop: threading.Event,
        *,
        infos: dict[str, protocol.CameraInfo],
        rejections: Rejections,
        calibration: CellCalibration | None = None,
        markers: protocol.GripperMarkers | None = None,
    ):
        self.session = session
        self.config = config
        self.stop = stop
        pipeline = config.pipeline
        if calibration is None:  # the nominal cameras: a weak prior, the lenses and time offsets learnt
            pipeline = dataclasses.replace(pipeline, servo_loop=pipeline.servo_loop.nominal())
        self.planner = CatchPlanner(rig, pipeline)
        if markers is not None:
            self.planner.set_markers(GripperMarkerModel(markers.colors_rgb, markers.positions_tool_m, markers.radius_m))
        self.times = StageTimes()
        self.rejections = rejections
        self._infos = infos  # the world's calibration: images must match its sizes
        self._calibration = calibration  # the file's, which the rig was built from if given
        # Pairs waiting for their other half: each image searched as it came (while the world
        # renders the other camera's), camera id -> (image, what was found).
        self._pending: dict[tuple[int, int], dict[str, tuple[protocol.Image, Detected]]] = {}
        self._throw_id: int | None = None
        self._last_frame = -1
        self._answered: set[int] = set()  # frames of this throw answered (a pair never twice)
        self._throw_wall = self._last_image_wall = 0.0  # when this throw started, and its last image
        self._ended: int | None = None  # the id of the throw whose end event came last
        self._early: deque[tuple[float, protocol.Image]] = deque()  # next throw's images, held
        self._uses_state = pipeline.planner is Planner.INTERCEPT
        self.feedback = RobotFeedback(pipeline.latency_s)
        self._ready: list[tuple[int, int, dict, float]] = []  # pairs waiting for their robot state
        w = config.world_id
        self._world_lost = False
        # Whether the world's liveliness token is here: only then do throws start. It was when the
        # calibration came; the subscriber below says when it goes (and comes back).
        self._world_present = True
        with ExitStack() as stack:  # all undeclared again if one fails
            self._outbox = stack.enter_context(Outbox(session, w, rejections))
            self.intake = stack.enter_context(
                Intake(session, w, rejections, self._check_image, robot_states=self._uses_state)
            )
            stack.enter_context(serve_controller_info(session, config, calibration))
            # Declared last: a world that sees the token may rely on the subscriptions above.
            stack.enter_context(session.liveliness().declare_token(keys.liveliness(w, keys.ROLE_CONTROLLER)))
            self._resources = stack.pop_all()

    def __enter__(self) -> VisionController:
        return self

    def __exit__(self, *exc) -> None:
        self._resources.close()
        self.rejections.flush()

    def _reject(self, exc: protocol.ProtocolError, what: str) -> None:
        self.rejections.reject(exc.kind, "rejected %s: %s", what, exc)

    # -- the loop --------------------------------------------------------------------------------

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                message = self.intake.get(timeout=0.02 if self._ready else 0.1)
            except queue.Empty:
                self._answer_ready()
                continue
            if isinstance(message, WorldPresence):
                self._on_world_presence(message.alive)
            elif isinstance(message, protocol.ThrowEvent):
                self._on_throw_event(message)
            elif isinstance(message, protocol.RobotState):
                self._on_robot_state(message)
            else:
                self._on_image(message)
            self._answer_ready()

    def _on_robot_state(self, state: protocol.RobotState) -> None:
        try:
            check_frame_time(state.frame, state.t_s)
            check_throw_id(state.throw_id, self._throw_id)
        except protocol.ProtocolError as exc:
            if exc.kind is not Rejection.STALE:  # the last throw's states trail into the next one
                self._reject(exc, f"robot state of throw {state.throw_id} frame {state.frame}")
            return
        self.feedback.add(state, self._throw_id)

    def _on_world_presence(self, alive: bool) -> None:
        self._world_present = alive
        if not alive:
            log.warning("world lost: dropping the throw in progress")
            self._world_lost = True
            self._throw_id = None
            self._pending.clear()
            self.planner.reset()
        elif self._world_lost:
            # A world that comes back may have been restarted: take its calibration afresh.
            infos = fetch_calibration(
                self.session,
                self.config.world_id,
                timeout_s=self.config.calibration_timeout_s,
                rejections=self.rejections,
            )
            if infos is None:
                log.error("world is back but sent no calibration; keeping the previous one")
            else:
                try:
                    self.planner.rig = _rig(infos, self._calibration, self.config)
                    self._infos = infos
                except CalibrationFileError as exc:
                    log.error("world is back with other cameras: %s; keeping the previous ones", exc)
            self._world_lost = False
            log.info("world back: starting afresh")
        if alive:
            self._replay_early()  # images that came before the world's token

    def _start_throw(self, throw_id: int, *, again: bool = False) -> None:
        if again:
            self._ready.clear()  # answers to the voided attempt would pass for the new one's
        else:
            # A pair of the last throw still waiting for its other half will not get it: answer it
            # now. (Not on the throw's end event: Zenoh runs each subscription's callback on its
            # own thread, so that event may overtake the throw's last image.)
            self._answer_incomplete(before_frame=None)
            self._answer_ready(force=True)
        self._throw_id = throw_id
        self._last_frame = -1
        self._answered.clear()
        self._throw_wall = self._last_image_wall = time.monotonic()
        self._pending.clear()
        self.feedback.start_throw(throw_id, forget_latency=self.config.pipeline.learning is Learning.PER_THROW)
        self.planner.reset()

    def _may_start_next(self) -> bool:
        """Whether the next throw may begin: none runs, the current one ended, or it went quiet.

        Any session can publish a start event or an image of the next throw; believing one while
        the current throw runs would drop that throw (and stall a lockstep world waiting for it).
        """
        return self._world_present and (self._throw_id is None or self._ended == self._throw_id or self._idle())

    def _idle(self) -> bool:
        return time.monotonic() - self._last_image_wall > _IDLE_S

    def _starts(self, throw_id: int) -> bool:
        """``check_throw_id`` against the current throw, unless that went quiet: then any other
        throw may follow (a restarted world counts from 0 again; an id a spoofer made current
        holds only while it keeps sending)."""
        if self._throw_id is not None and throw_id != self._throw_id and throw_id >= 0 and self._idle():
            return True
        return check_throw_id(throw_id, self._throw_id)

    def _on_throw_event(self, event: protocol.ThrowEvent) -> None:
        what = f"{event.event} event of throw {event.throw_id}"
        try:
            starts = self._starts(event.throw_id)
        except protocol.ProtocolError as exc:
            if not (event.event == "end" and exc.kind is Rejection.STALE):  # a late end changes nothing
                self._reject(exc, what)
            return
        if event.event == "end":
            if not starts:
                self._ended = event.throw_id
                self._replay_early()  # the next throw's images that came first may start it now
            log.info("throw %d ended: %s", event.throw_id, event.reason)
            return
        if starts:
            if not self._may_start_next():
                self._reject(
                    protocol.ProtocolError(f"throw {self._throw_id} is still running", Rejection.UNEXPECTED), what
                )
                return
            self._start_throw(event.throw_id)
        elif self._ended != event.throw_id:
            # A lockstep world serves a throw again from its release when it lost this controller
            # mid-throw (docs/world.md); whatever this controller made of the voided attempt goes.
            log.warning("throw %d started again by the world: starting it afresh", event.throw_id)
            self._start_throw(event.throw_id, again=True)
        log.info("throw %d started", event.throw_id)
        self._replay_early()

    def _replay_early(self) -> None:
        """Take the held images again, oldest first: they start their throw now, are held on, or
        (held longer than _EARLY_S) are rejected."""
        held, now = list(self._early), time.monotonic()
        self._early.clear()
        for received, image in held:
            if now - received > _EARLY_S:
                self._reject_held(image)
            else:
                self._on_image(image, received)

    def _hold_early(self, image: protocol.Image, received: float) -> None:
        if len(self._early) == _EARLY_IMAGES:
            self._reject_held(self._early.popleft()[1])
        self._early.append((received, image))

    def _reject_held(self, image: protocol.Image) -> None:
        exc = protocol.ProtocolError(f"throw {image.throw_id} did not start while it was held", Rejection.THROW_ID)
        self._reject(exc, f"image {image.camera_id} of throw {image.throw_id} frame {image.frame}")

    def _check_image(self, image: protocol.Image) -> bool:
        """Whether ``image`` fits this session (its camera's calibration, its frame's time, the
        throw in progress); True if it starts the next throw. ProtocolError says why not."""
        if image.camera_id not in self._infos:
            raise protocol.ProtocolError(f"unknown camera {image.camera_id!r}", Rejection.UNKNOWN_CAMERA)
        check_image_size(image, self._infos[image.camera_id])
        # A free-running camera's stamp is the host's, within a frame period of its tick (docs/protocol.md).
        check_frame_time(image.frame, image.t_s, tolerance_s=1.0 / CAMERA_RATE_HZ)
        starts = self._starts(image.throw_id)
        if self._throw_id is not None:
            # The time this throw has run, as far as this controller can vouch: the frames it
            # answered (lockstep runs no faster) or the wall clock since it started (realtime).
            elapsed_s = (
                0.0 if starts else max((self._last_frame + 1) / CAMERA_RATE_HZ, time.monotonic() - self._throw_wall)
            )
            check_frame_elapsed(image.frame, elapsed_s)
        return starts

    def _on_image(self, image: protocol.Image, received: float | None = None) -> None:
        try:
            starts = self._check_image(image)
        except protocol.ProtocolError as exc:
            self._reject(exc, f"image {image.camera_id} of throw {image.throw_id} frame {image.frame}")
            return
        if starts:
            if not self._may_start_next():
                self._hold_early(image, time.monotonic() if received is None else received)
                return
            self._start_throw(image.throw_id)
            self._replay_early()  # held images of this throw are older frames: first
        self._last_image_wall = time.monotonic()
        if image.frame in self._answered:
            return  # a pair already answered
        # Frames arrive in order per camera: a newer frame means an older pair lost its other half.
        self._answer_incomplete(before_frame=image.frame)
        pair = self._pending.setdefault((image.throw_id, image.frame), {})
        if image.camera_id in pair:
            return  # that camera's image of this frame came already: the tracker has seen it
        joints = None
        if self.planner.servo is not None:
            # The arm as it was during the exposure: the stamp less the camera's offset (calibrated or learnt).
            t_exposure_s = self.planner.servo.exposure_time_s(image.camera_id, image.t_s)
            joints = self.feedback.joints_at(image.throw_id, t_exposure_s)
        pair[image.camera_id] = (image, self.planner.detect(image.camera_id, image.t_s, image.pixels(), joints=joints))
        if len(pair) == len(CAMERA_IDS):
            self._answer(image.throw_id, image.frame, pair)

    def _answer_incomplete(self, before_frame: int | None) -> None:
        """Answer the pending pairs older than ``before_frame`` (all if None) with what they have."""
        for throw_id, frame in sorted(k for k in self._pending if before_frame is None or k[1] < before_frame):
            self._answer(throw_id, frame, self._pending[(throw_id, frame)])

    def _answer(self, throw_id: int, frame: int, pair: dict[str, tuple[protocol.Image, Detected]]) -> None:
        for key in [k for k in self._pending if k[1] <= frame]:
            del self._pending[key]
        self._answered.add(frame)
        self._last_frame = max(self._last_frame, frame)
        if self._uses_state:
            self._ready.append((throw_id, frame, pair, time.monotonic() + self.config.state_wait_s))
            self._answer_ready()
        else:
            self._publish_answer(throw_id, frame, pair)

    def _answer_ready(self, force: bool = False) -> None:
        """Answer the waiting pairs, in order, whose robot state is in (or waited long enough);
        all of them when ``force``d (a new throw starts: the robot's states of this one are in)."""
        while self._ready:
            throw_id, frame, pair, deadline = self._ready[0]
            waiting = self.feedback.seen < (throw_id, frame) and time.monotonic() < deadline
            if waiting and not force and not self.stop.is_set():
                return
            self._ready.pop(0)
            self.feedback.fold(self._throw_id, frame, self.planner)
            self._publish_answer(throw_id, frame, pair)

    def _publish_answer(self, throw_id: int, frame: int, pair: dict[str, tuple[protocol.Image, Detected]]) -> None:
        t_s = next(iter(pair.values()))[0].t_s
        self.feedback.frame_t_s[frame] = t_s
        # IK branches are chosen nearest the joints last commanded, where the robot is heading;
        # the intercept planner knows where that is from its own replay of its commands.
        latency_s = self.feedback.latency.value_s if self._uses_state else None
        decision = self.planner.step_found(t_s, {cam: found for cam, (_, found) in pair.items()}, latency_s=latency_s)
        self.times.add(self.planner.timings)
        self._outbox.publish(throw_id, frame, t_s, decision, self.planner.timings)


def _rig(
    infos: dict[str, protocol.CameraInfo], calibration: CellCalibration | None, config: ControllerConfig
) -> StereoRig:
    """The rig from the file's cameras (placed by the arm model's base pose) or the world's."""
    return rig_from(infos, calibration, T_world_base=config.pipeline.arm.T_world_base)


def run(zenoh_config: zenoh.Config, config: ControllerConfig, stop: threading.Event) -> int:
    """Serve one world until stopped; return the process exit code (2: no usable calibration)."""
    rejections = Rejections(RateLimitedLog(log))
    # A 320x240 image's search is too small to share out: OpenCV's worker threads would only
    # compete with the world for the cores (the same pixels either way).
    cv2.setNumThreads(1)
    calibration = None
    if config.calibration is not None:
        try:
            calibration = read_calibration(config.calibration)
        except CalibrationFileError as exc:
            log.error("%s", exc)
            return 2
    with zenoh.open(zenoh_config) as session:
        log.info("fetching calibration of %s from world %r", ", ".join(CAMERA_IDS), config.world_id)
        infos = fetch_calibration(
            session, config.world_id, timeout_s=config.calibration_timeout_s, rejections=rejections
        )
        if infos is None:
            log.error(
                "no camera calibration from world %r within %.0f s", config.world_id, config.calibration_timeout_s
            )
            return 2
        if any(info.task == "calibration" for info in infos.values()):
            log.error("world %r serves the calibration task: run `vision-controller calibrate`", config.world_id)
            return 2
        try:
            rig = _rig(infos, calibration, config)
        except CalibrationFileError as exc:
            log.error("%s: %s", config.calibration, exc)
            return 2
        if calibration is not None:
            log.info("catching with the calibration %s of %s", config.calibration, calibration.date)
        elif any(info.nominal for info in infos.values()):
            log.warning(
                "catching with nominal calibration: the world's drawing and datasheet values (no --calibration)"
            )
        markers = None
        if config.pipeline.servo is Servo.CLOSED:
            markers = fetch_markers(
                session, config.world_id, timeout_s=config.calibration_timeout_s, rejections=rejections
            )
            if markers is None:
                log.error("servo closed, but world %r serves no gripper markers", config.world_id)
                return 2
            log.info("servo closed: looking for %d gripper markers (%s)", len(markers.names), ", ".join(markers.names))
        with VisionController(
            session, rig, config, stop, infos=infos, rejections=rejections, calibration=calibration, markers=markers
        ) as controller:
            gc.freeze()  # the set-up's objects stay: later collections need not walk them again
            log.info("ready")
            try:
                controller.run()
            finally:
                gc.unfreeze()  # so that what the set-up made is freed at exit (ruckig's bindings check)
        log_timing(log, controller.times, controller.intake.latency_s)
        if (servo := controller.planner.servo) is not None:
            log.info(
                "servo: %d last-frame commands moved by the gripper's measured offset", controller.planner.servo_offsets
            )
            for cam, (images, found, taught) in servo.counts.items():
                c = servo.correction(cam)
                log.info(
                    "servo %s: %d markers found in %d images, %d taught; correction %.2f deg, %.1f mm, "
                    "chi-square per dof %.1f (%s)",
                    cam,
                    found,
                    images,
                    taught,
                    c.rotation_deg,
                    1e3 * c.translation_m,
                    c.significance,
                    "applied" if servo.applied(cam) is c else "held: within its noise",
                )
                if c.learns_lens:
                    log.info("servo %s: lens k1 %.3f, k2 %.3f, focal %+.2f %%", cam, c.k1, c.k2, 100.0 * c.focal_rel)
                if (offset := servo.time_offset(cam)) is not None:
                    log.info(
                        "servo %s: time offset %.1f +- %.1f ms (%d moving frames)",
                        cam,
                        1e3 * offset.offset_s,
                        1e3 * offset.sigma_s,
                        offset.frames,
                    )
        if (latency := controller.feedback.latency).samples:
            log.info("loop latency %.1f ms (%d reports)", 1e3 * latency.value_s, latency.samples)
        if rejected := rejections.counts():
            log.info("rejected messages: %s", rejected)
        if dropped := controller.intake.dropped():
            log.info("inbox full, oldest dropped: %s", dropped)
    return 0
