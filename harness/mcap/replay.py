"""Replaying one side of a recording on Zenoh, standing in for the process(es) that published it,
and checking a live controller's commands against the recorded ones."""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

import protocol
from protocol import keys, transport

from ..settings import ReplaySettings, ReplaySide
from .check import LISTED, compare_commands, compare_settings
from .format import CONTROLLER_SIDE, WORLD_SIDE, RecordingError, key_of, recorded_options, world_of
from .reader import RecordedMessage, RecordingEnd, read_messages

__all__ = ["LISTED", "ReplayFailed", "ReplayResult", "replay"]

log = logging.getLogger("harness.mcap")

# zenoh-python runs each subscriber's callback on a thread of its own, so a controller sees
# messages of different subscriptions in publication order only if time separates them. The world
# renders for milliseconds between them; a lockstep replay pauses this long where the type changes.
_SETTLE_S = 0.003
# A replay loses nothing: publishing waits when the receiver's link is congested.
_BLOCK = zenoh.CongestionControl.BLOCK
_PUBLISHED = {
    ReplaySide.WORLD: WORLD_SIDE,
    ReplaySide.CONTROLLER: CONTROLLER_SIDE,
    ReplaySide.ALL: WORLD_SIDE + CONTROLLER_SIDE,
}
# The roles whose liveliness tokens a replay of each side declares, and the live peer it waits for.
_ROLES = {
    ReplaySide.WORLD: (keys.ROLE_WORLD,),
    ReplaySide.CONTROLLER: (keys.ROLE_CONTROLLER,),
    ReplaySide.ALL: (keys.ROLE_WORLD, keys.ROLE_CONTROLLER),
}
_PEER = {ReplaySide.WORLD: keys.ROLE_CONTROLLER, ReplaySide.CONTROLLER: keys.ROLE_WORLD}


class ReplayFailed(RuntimeError):
    """A replay could not run: its live counterpart never appeared or went away."""


@dataclass
class ReplayResult:
    """What a replay published and, with ``check``, how the live controller's commands compared.

    ``settings_differences``: the live controller's settings that differ from the recorded
    controller's, one line each (``settings_unchecked`` says why they could not be compared);
    ``missing``: frames published whose recorded command the live controller never answered;
    ``unrecorded``: live commands for frames with no recorded command (expected past the cut of a
    truncated file, a mismatch otherwise); ``mismatches``: the first few differences, described.
    """

    published: int = 0
    frames: int = 0
    wall_s: float = 0.0
    checked: bool = False
    settings_differences: list[str] = field(default_factory=list)
    settings_unchecked: str | None = None
    recorded_options: list[str] | None = None
    commands_compared: int = 0
    mismatch_count: int = 0
    mismatches: list[str] = field(default_factory=list)
    missing: list[tuple[int, int]] = field(default_factory=list)
    unrecorded: list[tuple[int, int]] = field(default_factory=list)
    interrupted: bool = False
    end: RecordingEnd | None = None

    @property
    def ok(self) -> bool:
        # Differing settings are said first, not counted: one that matters shows in the commands.
        return not (self.mismatch_count or self.missing or self.interrupted)


@dataclass
class _Plan:
    """A first pass over the recording: what there is to replay and what to compare against."""

    world_id: str
    infos: dict[str, protocol.CameraInfo]
    commands: dict[tuple[int, int], bytes]  # recorded JointCommand payload by (throw_id, frame)
    channels: set[tuple[type, str | None]]  # message type and camera id of what will be published
    cameras: set[str]  # the cameras with images: a frame is complete when all of them are in
    end: RecordingEnd
    controller_info: protocol.ControllerInfo | None  # the recorded controller's settings, the last told
    controller_options: list[str] | None  # the options the recorded controller was started with, if noted


def _plan(path: Path, side: ReplaySide) -> _Plan:
    worlds: set[str] = set()
    infos, commands, channels, cameras, count, controller_info = {}, {}, set(), set(), 0, None
    published = _PUBLISHED[side]
    with read_messages(path) as stream:
        for recorded in stream:
            worlds.add(world_of(path, recorded.topic))
            message = recorded.message
            if isinstance(message, protocol.CameraInfo):
                infos[message.camera_id] = message
            if isinstance(message, protocol.JointCommand):
                commands.setdefault((message.throw_id, message.frame), recorded.payload)
            if isinstance(message, protocol.Image):
                cameras.add(message.camera_id)
            if isinstance(message, protocol.ControllerInfo):
                controller_info = message
            if isinstance(message, published):
                count += 1
                channels.add((type(message), getattr(message, "camera_id", None)))
        end = stream.end
        options = recorded_options(stream.metadata).get(keys.ROLE_CONTROLLER)
    if len(worlds) > 1:
        raise RecordingError(f"{path}: holds several worlds ({', '.join(sorted(worlds))}); a replay needs one")
    if count == 0:
        raise RecordingError(f"{path}: no {side.value}-side messages to replay")
    return _Plan(worlds.pop(), infos, commands, channels, cameras, end, controller_info, options)


class _Arrivals:
    """Messages of a live peer by (throw_id, frame), first payload kept, with a way to wait for one."""

    def __init__(self, cls: type[protocol.Message]):
        self.cls = cls
        self.payloads: dict[tuple[int, int], bytes] = {}
        self._changed = threading.Condition()

    def on_sample(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        try:
            message = protocol.decode(payload, expected=self.cls)
        except protocol.ProtocolError as exc:  # it will show as a frame never answered
            log.warning("live %s on %s rejected: %s", self.cls.__name__, sample.key_expr, exc)
            return
        with self._changed:
            self.payloads.setdefault((message.throw_id, message.frame), payload)
            self._changed.notify_all()

    def wait_for(self, key: tuple[int, int], timeout_s: float, stop: threading.Event) -> bool:
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while key not in self.payloads and not stop.is_set():
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._changed.wait(min(remaining, 0.1))
            return key in self.payloads

    def wait_quiet(self, wanted: set[tuple[int, int]], timeout_s: float, stop: threading.Event) -> None:
        """Until every ``wanted`` key arrived, or nothing new arrived for ``timeout_s``."""
        with self._changed:
            while not wanted <= self.payloads.keys() and not stop.is_set():
                before = len(self.payloads)
                self._changed.wait(timeout_s)
                if len(self.payloads) == before:
                    return


def _compare(result: ReplayResult, plan: _Plan, live: _Arrivals, published: set[tuple[int, int]]) -> None:
    found = compare_commands(plan.commands, live.payloads, published, truncated=plan.end.truncated)
    result.checked = True
    result.commands_compared, result.missing, result.unrecorded = found.compared, found.missing, found.unrecorded
    result.mismatch_count, result.mismatches = len(found.problems), found.problems[:LISTED]


def _compare_settings(result: ReplayResult, plan: _Plan, session: zenoh.Session, world: str) -> None:
    result.settings_differences, result.settings_unchecked = compare_settings(plan.controller_info, session, world)
    result.recorded_options = plan.controller_options
    if result.settings_differences:
        log.warning("the live controller's settings differ: %s", "; ".join(result.settings_differences))


class _Replayer:
    """The Zenoh side of one replay: it stands in for the processes whose side it replays.

    It declares their liveliness tokens and, for the world side, a queryable serving the recorded
    calibration; it subscribes to what the live counterpart answers, and paces the publishing.
    """

    def __init__(self, session: zenoh.Session, plan: _Plan, settings: ReplaySettings, stop: threading.Event):
        world = settings.world_id or plan.world_id
        self.session, self.plan, self.side, self.world = session, plan, settings.side, world
        self.speed, self.stop, self.answer_timeout_s = settings.speed, stop, settings.answer_timeout_s
        self.commands = _Arrivals(protocol.JointCommand)  # the live controller's, world side
        self.images = _Arrivals(protocol.Image)  # the live world's, controller side
        self.published_frames: set[tuple[int, int]] = set()
        self._publishers = {
            (cls, cam): session.declare_publisher(key_of(world, cls, cam), congestion_control=_BLOCK)
            for cls, cam in plan.channels
        }
        self._declared = []
        if self.side is not ReplaySide.CONTROLLER:
            infos = {cam: dataclasses.replace(info, world_id=world) for cam, info in plan.infos.items()}
            self._declared.append(transport.serve_camera_infos(session, world, infos))
        if self.side is not ReplaySide.WORLD and plan.controller_info is not None:
            info = protocol.encode(dataclasses.replace(plan.controller_info, world_id=world))
            key = keys.controller_info(world)
            self._declared.append(session.declare_queryable(key, lambda query: query.reply(key, info)))
        self.peer = _PEER.get(self.side)  # the role of the live counterpart; ALL feeds passive subscribers
        if self.side is ReplaySide.WORLD:
            self._declared.append(session.declare_subscriber(keys.robot_command(world), self.commands.on_sample))
        elif self.side is ReplaySide.CONTROLLER:
            self._declared.append(session.declare_subscriber(keys.camera_images(world), self.images.on_sample))
            self._declared.append(session.declare_subscriber(keys.throw_event(world), self._on_event))
        self._ended: set[int] = set()  # controller side: throws the live world has ended
        self._ended_changed = threading.Condition()
        # Tokens last: a peer that sees them may rely on everything above.
        self._declared += [
            session.liveliness().declare_token(keys.liveliness(world, role)) for role in _ROLES[self.side]
        ]
        # Pacing state.
        self._first_log_ns: int | None = None
        self._t0 = 0.0
        self._pending: tuple[int, int] | None = None  # world side: a complete frame awaiting its answer
        self._images_out: dict[tuple[int, int], set[str]] = {}
        self._previous: type | None = None  # world side: the type published last
        self._last_image: tuple[int, int] | None = None  # controller side: the latest recorded image

    def _on_event(self, sample: zenoh.Sample) -> None:
        try:
            event = protocol.decode(sample.payload.to_bytes(), expected=protocol.ThrowEvent)
        except protocol.ProtocolError:
            return
        if event.event == "end":
            with self._ended_changed:
                self._ended.add(event.throw_id)
                self._ended_changed.notify_all()

    def wait_for_peer(self, timeout_s: float) -> None:
        if self.peer is None:
            what = f"a subscriber of {keys.everything(self.world)}"
            ready = lambda: any(p.matching_status.matching for p in self._publishers.values())
        else:
            what = f"the {self.peer} ({keys.liveliness(self.world, self.peer)})"
            ready = lambda: transport.is_alive(self.session, self.world, self.peer)
        deadline = time.monotonic() + timeout_s
        while not ready() and not self.stop.is_set():
            if time.monotonic() >= deadline:
                raise ReplayFailed(f"{what} did not appear within {timeout_s:.0f} s")
            self.stop.wait(0.1)

    def await_answer(self, frame: tuple[int, int], arrivals: _Arrivals) -> None:
        if arrivals.wait_for(frame, self.answer_timeout_s, self.stop) or self.stop.is_set():
            return
        if not transport.is_alive(self.session, self.world, self.peer):
            raise ReplayFailed(f"the live {self.peer} went away at throw {frame[0]} frame {frame[1]}")
        log.warning(
            "no live %s for throw %d frame %d within %.1f s", arrivals.cls.__name__, *frame, self.answer_timeout_s
        )

    def see(self, message: protocol.Message) -> None:
        """Note a recorded message of either side, before it is published or passed over."""
        if isinstance(message, protocol.Image):
            self._last_image = (message.throw_id, message.frame)

    def _pace(self, recorded: RecordedMessage, frame: tuple[int, int] | None) -> None:
        message = recorded.message
        if self.speed is not None:
            if self._first_log_ns is None:
                self._first_log_ns, self._t0 = recorded.log_time_ns, time.monotonic()
            due = self._t0 + (recorded.log_time_ns - self._first_log_ns) / 1e9 / self.speed
            self.stop.wait(max(0.0, due - time.monotonic()))
        elif self.side is ReplaySide.WORLD:
            if self._pending is not None and not (isinstance(message, protocol.Image) and frame == self._pending):
                self.await_answer(self._pending, self.commands)
                self._pending = None
                self._previous = None  # the answer shows the controller took everything before it
            elif self._previous is not None and type(message) is not self._previous:
                self.stop.wait(_SETTLE_S)
            self._previous = type(message)
        elif (
            self.side is ReplaySide.CONTROLLER
            and isinstance(message, protocol.JointCommand)
            and self._last_image is not None
        ):
            # The recorded controller sent this command once it had seen that image (for a pair
            # with a camera missing, the next frame's): so must the live world have.
            self.await_answer(self._last_image, self.images)

    def publish(self, recorded: RecordedMessage) -> None:
        message = recorded.message
        frame = (message.throw_id, message.frame) if hasattr(message, "frame") else None
        self._pace(recorded, frame)
        payload = recorded.payload
        if isinstance(message, (protocol.Image, protocol.CameraInfo)) and message.world_id != self.world:
            payload = protocol.encode(dataclasses.replace(message, world_id=self.world))
        self._publishers[(type(message), getattr(message, "camera_id", None))].put(payload)
        if frame is not None:
            self.published_frames.add(frame)
        if isinstance(message, protocol.Image) and self.speed is None and self.side is ReplaySide.WORLD:
            cameras = self._images_out.setdefault(frame, set())
            cameras.add(message.camera_id)
            # As the lockstep world does: wait only after a complete set of images, since the
            # controller answers a frame with a camera missing only once it sees the next one.
            if frame in self.plan.commands and cameras == self.plan.cameras:
                self._pending = frame

    def finish(self) -> None:
        if self._pending is not None:
            self.await_answer(self._pending, self.commands)
        if self.side is ReplaySide.CONTROLLER and self.plan.commands:
            # Standing in for the controller, leave only once the live world has finished the
            # last throw: withdrawing the token earlier would make it end that throw as lost.
            last_throw = max(throw for throw, _ in self.plan.commands)
            with self._ended_changed:
                self._ended_changed.wait_for(
                    lambda: last_throw in self._ended or self.stop.is_set(), timeout=self.answer_timeout_s
                )

    def close(self) -> None:
        for declaration in self._declared:
            declaration.undeclare()


def replay(zenoh_config: zenoh.Config, settings: ReplaySettings, stop: threading.Event | None = None) -> ReplayResult:
    """Republish one side of a recording on Zenoh as ``settings`` say, until done or ``stop``.

    Lockstep (``speed`` None), as the lockstep world does, each complete set of a frame's images
    is followed by a wait (up to ``answer_timeout_s``) for the live controller's command answering
    it; each recorded command waits until the live world has published the image recorded last
    before it.

    The replayer stands in for the processes it replays (their liveliness tokens; for the world
    side, a queryable serving the recorded calibration) and waits up to ``peer_timeout_s`` for its
    live counterpart before publishing: the controller's token for the world side, the world's for
    the controller side, any subscriber for both. ``check`` compares the live controller's
    commands with the recorded ones.

    RecordingError for a file that cannot be replayed, ReplayFailed when the peer never appears
    or goes away.
    """
    path = Path(settings.path)
    stop = stop if stop is not None else threading.Event()
    plan = _plan(path, settings.side)
    published = _PUBLISHED[settings.side]
    result = ReplayResult(end=plan.end)
    with zenoh.open(zenoh_config) as session:
        replayer = _Replayer(session, plan, settings, stop)
        try:
            replayer.wait_for_peer(settings.peer_timeout_s)
            if settings.check:
                _compare_settings(result, plan, session, replayer.world)
            started = time.monotonic()  # wall_s and frames/s measure the replay, not the wait for a peer
            with read_messages(path) as stream:
                for recorded in stream:
                    if stop.is_set():
                        break
                    replayer.see(recorded.message)
                    if isinstance(recorded.message, published):
                        replayer.publish(recorded)
                        result.published += 1
            replayer.finish()
            if settings.check:
                wanted = plan.commands.keys() & replayer.published_frames
                replayer.commands.wait_quiet(wanted, settings.answer_timeout_s, stop)
                _compare(result, plan, replayer.commands, replayer.published_frames)
            result.interrupted = stop.is_set()
            result.frames = len(replayer.published_frames)
            result.wall_s = time.monotonic() - started
        finally:
            replayer.close()
    log.info("replayed %d messages (%d frames) of %s in %.1f s", result.published, result.frames, path, result.wall_s)
    return result
