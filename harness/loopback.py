"""One loopback run: the world server and the vision controller as separate OS processes over Zenoh,
started, watched and stopped (docs/harness.md#the-loopback-run)."""

from __future__ import annotations

import contextlib
import json
import logging
import queue
import shutil
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import zenoh

import protocol
from protocol import keys, transport
from vision_controller.cameras.calibration_file import read_calibration

from .calibration import check_calibration_file, controller_calibration
from .processes import RunFailed, loopback_endpoint, start_module, stop, tail
from .rundata import KEEP_IMAGE_FRAME, RunData, ThrowRecord
from .settings import CONTROLLER, WORLD, RunSettings

__all__ = ["RunFailed", "run_loopback"]

log = logging.getLogger("harness.loopback")

# After the last throw's end, keep reading this long once the world has exited: the controller's
# answers to the last frames may still be on their way.
_DRAIN_S = 0.2
_POLL_S = 0.05  # how often the run looks at its processes while no traffic comes
_EXIT_GRACE_S = 1.0  # after a process exited early, what it sent may still arrive this long
# Connecting to the world before it listens: retry every 20 ms (Zenoh's default backs off from 1 s).
_PROMPT_RETRY = "#retry_period_init_ms=20;retry_period_max_ms=100;retry_period_increase_factor=1"


def run_loopback(
    settings: RunSettings,
    on_throw: Callable[[ThrowRecord], None] | None = None,
    cancel: threading.Event | None = None,
) -> RunData:
    """Run the world and a controller as ``settings`` say until the world has served all its
    throws; ``on_throw(record)`` after each one. With ``settings.record`` every message of the
    world's keys is also recorded there (MCAP), with ``settings.view`` shown in Rerun.

    Raises ``RunFailed`` when a process exits early, nothing happens for
    ``settings.stall_timeout_s`` or ``cancel`` is set; ValueError for a throws file that cannot be read.
    The processes' logs go to ``settings.log_dir``; without one, to a temporary folder that is
    removed after a run that completed and kept, named in the error, after one that failed.
    """
    expected = settings.expected_throws
    check_calibration_file(settings.calibration)
    if settings.log_dir is not None:
        return _run(settings, expected=expected, log_dir=Path(settings.log_dir), on_throw=on_throw, cancel=cancel)
    log_dir = Path(tempfile.mkdtemp(prefix="catchlab-"))
    try:
        data = _run(settings, expected=expected, log_dir=log_dir, on_throw=on_throw, cancel=cancel)
    except RunFailed as exc:
        raise RunFailed(f"{exc}\n(the processes' logs: {log_dir})") from exc
    shutil.rmtree(log_dir, ignore_errors=True)
    return data


def _run(
    settings: RunSettings,
    *,
    expected: int,
    log_dir: Path,
    on_throw: Callable[[ThrowRecord], None] | None,
    cancel: threading.Event | None,
) -> RunData:
    log_dir.mkdir(parents=True, exist_ok=True)
    world_id, endpoint = settings.world_id, loopback_endpoint()
    data = RunData(settings=settings.report_settings())
    started_wall = time.monotonic()
    stats_path = log_dir / "world-stats.json"
    world_options = settings.process_args(WORLD)
    # The calibration first, so a --controller-arg given to the run still wins.
    calibration = controller_calibration(settings.calibration, world_options, log_dir)
    controller_options = [*calibration, *settings.process_args(CONTROLLER)]
    if calibration:  # ["--calibration", path]: kept, to judge the rays' cameras against the truth
        data.calibration = read_calibration(calibration[1])
    # The world and the controller start together (their start-up is most of a short run's time);
    # the world waits for the controller and for this harness's observer token before its first
    # throw, and the peers that connect to it before it listens retry every few ms.
    world_args = ("--world", world_id, "--listen", endpoint, *settings.throw_args(), "--await-observer")
    world = start_module(
        "world_server",
        *world_args,
        *("--stats-file", str(stats_path)),
        *world_options,
        log_path=log_dir / "world.log",
    )
    processes = {"world server": (world, log_dir / "world.log")}
    try:
        to_world, own = endpoint + _PROMPT_RETRY, loopback_endpoint()
        # The controller links to this session directly (a peer does not forward one peer's samples
        # to another), as one of its connect endpoints: a link lost on a stalled machine is made
        # again within 0.1 s, as the world's is, not left to the world's gossip.
        controller = start_module(
            "vision_controller",
            *("--world", world_id, "--connect", to_world, "--connect", own + _PROMPT_RETRY, *controller_options),
            log_path=log_dir / "controller.log",
        )
        processes["vision controller"] = (controller, log_dir / "controller.log")
        config = transport.zenoh_config(connect=[to_world], listen=[own])
        with zenoh.open(config) as session, contextlib.ExitStack() as stack:
            if settings.record is not None:
                from .mcap.recorder import Recorder

                started_with = {
                    keys.ROLE_WORLD: [*settings.throw_args(), *world_options],
                    keys.ROLE_CONTROLLER: controller_options,
                }
                recorder = Recorder(settings.record, session, world_id, settings=data.settings, options=started_with)
                stack.enter_context(recorder)
            if settings.view is not None:
                from .view.live import LiveView  # rerun-sdk: the optional extra catchlab[view]

                stack.enter_context(LiveView(session, world_id, settings.view))
            arrived: queue.SimpleQueue = queue.SimpleQueue()

            def on_sample(sample: zenoh.Sample) -> None:
                arrived.put(sample.payload.to_bytes())

            for key in keys.everything_but_images(world_id):
                stack.callback(session.declare_subscriber(key, on_sample).undeclare)
            images = _KeptImages(session.declare_subscriber(keys.camera_images(world_id), on_sample))
            stack.callback(images.release)
            _await_peers(session, world_id, processes, settings.stall_timeout_s)
            for reply in session.get(keys.camera_infos(world_id), timeout=5.0):
                if reply.ok is not None:
                    data.add(protocol.decode(reply.ok.payload.to_bytes(), expected=protocol.CameraInfo))
            # Both peers' links are up and every subscription above is declared on them: the world
            # may begin.
            stack.callback(session.liveliness().declare_token(keys.liveliness(world_id, keys.ROLE_OBSERVER)).undeclare)
            _follow(
                arrived,
                data,
                expected=expected,
                processes=processes,
                stall_timeout_s=settings.stall_timeout_s,
                on_throw=on_throw,
                cancel=cancel,
                images=images,
            )
            if controller.poll() is None:
                controller.terminate()  # its work is done: let it shut down while this session does
        if world.wait(settings.stall_timeout_s) != 0:
            raise RunFailed(f"world server exited with code {world.returncode}:\n{tail(log_dir / 'world.log')}")
        data.world_stats = _read_stats(stats_path)
    except subprocess.TimeoutExpired as exc:
        raise RunFailed("world server did not exit after its last throw") from exc
    finally:
        for proc, _ in processes.values():
            stop(proc)
    data.wall_s = time.monotonic() - started_wall
    return data


def _read_stats(path: Path) -> dict | None:
    """The world's timing file, None (logged) if it wrote none or it does not parse."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        log.warning("no world timing from %s: %s", path, exc)
        return None


class _KeptImages:
    """The run's image subscription, held until the frames kept for the figures are in."""

    def __init__(self, subscriber: zenoh.Subscriber) -> None:
        self._subscriber: zenoh.Subscriber | None = subscriber

    def update(self, data: RunData) -> None:
        """Undeclare once the first throw's kept frame has every camera, or that throw has ended."""
        if self._subscriber is None or data.first_throw is None or not data.cameras:
            return
        record = data.throws.get(data.first_throw)
        if record is not None and (
            record.end is not None or len(record.images.get(KEEP_IMAGE_FRAME, {})) >= len(data.cameras)
        ):
            self.release()

    def release(self) -> None:
        if self._subscriber is not None:
            self._subscriber.undeclare()
            self._subscriber = None


def _follow(
    arrived: queue.SimpleQueue,
    data: RunData,
    *,
    expected: int,
    processes: dict[str, tuple[subprocess.Popen, Path]],
    stall_timeout_s: float,
    on_throw: Callable[[ThrowRecord], None] | None,
    cancel: threading.Event | None,
    images: _KeptImages,
) -> None:
    """File what arrives until all ``expected`` throws ended, the world exited and the drain passed."""
    world, _ = processes["world server"]
    last_progress = time.monotonic()
    drain_until = None
    exited_s: dict[str, float] = {}  # when each process was first seen exited
    while drain_until is None or time.monotonic() < drain_until:
        if cancel is not None and cancel.is_set():
            raise RunFailed(f"stopped after {len(data.finished)} of {expected} throws")
        try:
            payload = arrived.get(timeout=_POLL_S)
        except queue.Empty:
            payload = None
        now = time.monotonic()
        if payload is not None:
            last_progress = now
            try:
                message = protocol.decode(payload)
            except protocol.ProtocolError as exc:
                log.warning("passed over a message that does not decode: %s", exc)
                continue
            ended = data.add(message)
            images.update(data)
            if ended is not None and on_throw is not None:
                on_throw(ended)
        if drain_until is None and len(data.finished) >= expected and world.poll() is not None:
            drain_until = now + _DRAIN_S
        if payload is not None:
            continue
        for name, (proc, log_path) in processes.items():
            if proc.poll() is None or len(data.finished) >= expected:
                continue
            # Its last messages may still be on their way: an early exit fails the run once they
            # had time to come.
            if now - exited_s.setdefault(name, now) > _EXIT_GRACE_S:
                raise RunFailed(
                    f"{name} exited with code {proc.returncode} after {len(data.finished)} of "
                    f"{expected} throws; log tail:\n{tail(log_path)}"
                )
        if now - last_progress > stall_timeout_s:
            if len(data.finished) >= expected:
                raise RunFailed("world server did not exit after its last throw")
            raise RunFailed(f"no traffic for {stall_timeout_s:.0f} s after {len(data.finished)} throws")


def _await_peers(
    session: zenoh.Session, world_id: str, processes: dict[str, tuple[subprocess.Popen, Path]], timeout_s: float
) -> None:
    """Block until this session sees the world's and the controller's liveliness tokens: it is
    linked to both, so none of their messages goes unheard."""
    deadline = time.monotonic() + timeout_s
    for role, name in ((keys.ROLE_WORLD, "world server"), (keys.ROLE_CONTROLLER, "vision controller")):
        present = threading.Event()

        def on_token(sample: zenoh.Sample, present: threading.Event = present) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                present.set()

        watch = session.liveliness().declare_subscriber(keys.liveliness(world_id, role), on_token, history=True)
        try:
            proc, log_path = processes[name]
            while not present.wait(_POLL_S / 5):
                if proc.poll() is not None:
                    raise RunFailed(f"{name} exited with code {proc.returncode}:\n{tail(log_path)}")
                if time.monotonic() > deadline:
                    raise RunFailed(f"{name} did not come up within {timeout_s:.0f} s")
        finally:
            watch.undeclare()
