"""Recording one world's Zenoh traffic into an MCAP file, safe against a killed recorder."""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import zenoh
from mcap.writer import CompressionType, Writer

import protocol
from protocol import keys

from ..settings import RecordSettings
from .format import (
    CHUNK_SIZE,
    MESSAGE_ENCODING,
    METADATA_NAME,
    SCHEMA_ENCODING,
    RecordingError,
    publish_time_ns,
    schema_data,
)

__all__ = ["Recorder", "record"]

log = logging.getLogger("harness.mcap")

_QUERY_TIMEOUT_S = 2.0
_CLOSE = object()


class Recorder:
    """Records every sample of ``catch/<world>/**`` on ``session`` into the MCAP file ``path``.

    Zenoh's callbacks only queue (receive time, key, payload); one writer thread decodes, writes
    and flushes the file after each message, so every chunk the writer completes is on disk at
    once: a killed recorder loses only the chunk it was filling. Payloads that are not valid
    protocol messages are counted in ``skipped`` and logged, not recorded. The world publishes
    its camera calibration once at start-up, likely before a recorder connects, so whenever a
    world's liveliness token appears the recorder also asks its queryable and records the replies
    (unless identical to the last calibration recorded on that key); likewise the controller's
    settings (``ControllerInfo``) whenever a controller's token appears.

    The file's metadata holds the world id, ``settings`` (how the run was made) and, if given,
    ``options`` (each process's command-line options, by role). Use as a context manager, or call
    ``close()``: it drains the queue and finishes the file.
    """

    def __init__(
        self,
        path: str | Path,
        session: zenoh.Session,
        world_id: str,
        *,
        settings: Mapping | None = None,
        options: Mapping[str, Sequence[str]] | None = None,
    ):
        self.path = Path(path)
        self.world_id = keys.check_chunk(world_id, "world id")
        self._warm_up = zenoh.KeyExpr(keys.warm_up(self.world_id))
        self.messages = 0
        self.skipped = 0
        self.failed: BaseException | None = None
        self._session = session
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._schemas: dict[type, int] = {}
        self._channels: dict[tuple[str, type], int] = {}
        self._last_reply: dict[str, bytes] = {}
        self._closed = False
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "wb")
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot write: {exc.strerror}") from None
        self._writer = Writer(self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        self._writer.start()
        metadata = {"world_id": self.world_id, "settings": json.dumps(dict(settings or {}))}
        if options is not None:  # the options each process was started with, by role
            metadata["options"] = json.dumps({role: list(args) for role, args in options.items()})
        self._writer.add_metadata(METADATA_NAME, metadata)
        self._file.flush()
        self._thread = threading.Thread(target=self._drain, name="recorder", daemon=True)
        self._thread.start()
        self._subscriber = self._world_watch = self._controller_watch = None
        try:
            self._subscriber = session.declare_subscriber(keys.everything(self.world_id), self._on_sample)
            self._world_watch = self._watch(keys.ROLE_WORLD, keys.camera_infos(self.world_id))
            self._controller_watch = self._watch(keys.ROLE_CONTROLLER, keys.controller_info(self.world_id))
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # Zenoh's threads: no work beyond queueing, so the network never waits for the disk.
    def _on_sample(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT and sample.key_expr != self._warm_up:  # no message: not kept
            self._queue.put((time.time_ns(), str(sample.key_expr), sample.payload.to_bytes(), False))

    def _watch(self, role: str, ask: str):
        """Whenever a process of ``role`` appears, ask its queryable ``ask`` (on the writer thread)."""

        def on_token(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                self._queue.put(ask)

        key = keys.liveliness(self.world_id, role)
        return self._session.liveliness().declare_subscriber(key, on_token, history=True)

    def _drain(self) -> None:
        while (item := self._queue.get()) is not _CLOSE:
            if self.failed is not None:
                continue  # keep emptying the queue so memory does not grow; close() reports
            try:
                if isinstance(item, str):
                    self._ask(item)
                else:
                    self._write(*item)
            except Exception as exc:  # noqa: BLE001 - disk full and the like end the recording, not the process
                log.error("recording to %s failed: %s", self.path, exc)
                self.failed = exc

    def _ask(self, key: str) -> None:
        for reply in self._session.get(key, timeout=_QUERY_TIMEOUT_S):
            if reply.ok is not None:
                self._write(time.time_ns(), str(reply.ok.key_expr), reply.ok.payload.to_bytes(), True)

    def _channel(self, topic: str, cls: type[protocol.Message]) -> int:
        if cls not in self._schemas:
            self._schemas[cls] = self._writer.register_schema(cls.SCHEMA, SCHEMA_ENCODING, schema_data(cls))
        if (topic, cls) not in self._channels:
            self._channels[(topic, cls)] = self._writer.register_channel(topic, MESSAGE_ENCODING, self._schemas[cls])
        return self._channels[(topic, cls)]

    def _write(self, received_ns: int, topic: str, payload: bytes, is_reply: bool) -> None:
        try:
            message = protocol.decode(payload)
        except protocol.ProtocolError as exc:
            self.skipped += 1
            log.warning("not recorded: %s on %s: %s", "reply" if is_reply else "sample", topic, exc)
            return
        if isinstance(message, (protocol.CameraInfo, protocol.ControllerInfo)):
            if is_reply and self._last_reply.get(topic) == payload:
                return
            self._last_reply[topic] = payload
        channel = self._channel(topic, type(message))
        self._writer.add_message(
            channel, log_time=received_ns, data=payload, publish_time=publish_time_ns(message, received_ns)
        )
        self._file.flush()
        self.messages += 1

    def close(self) -> None:
        """Stop recording, write what is queued and finish the file (summary and footer).

        RecordingError if writing failed on the way; the file then holds what was written before.
        """
        if self._closed:
            return
        self._closed = True
        for declaration in (self._controller_watch, self._world_watch, self._subscriber):
            if declaration is not None:
                declaration.undeclare()
        self._queue.put(_CLOSE)
        self._thread.join()
        try:
            if self.failed is None:
                self._writer.finish()
        finally:
            self._file.close()
        log.info("recorded %d messages to %s (%d skipped)", self.messages, self.path, self.skipped)
        if self.failed is not None:
            raise RecordingError(f"{self.path}: recording failed: {self.failed}")


def record(zenoh_config: zenoh.Config, settings: RecordSettings, stop: threading.Event | None = None) -> int:
    """Record as ``settings`` say until ``stop`` is set or the duration has passed.

    Returns the exit code, 0; the file is finished either way. RecordingError if the file cannot
    be written.
    """
    stop = stop if stop is not None else threading.Event()
    deadline = None if settings.duration_s is None else time.monotonic() + settings.duration_s
    with (
        zenoh.open(zenoh_config) as session,
        Recorder(settings.path, session, settings.world_id, settings=settings.run_settings) as recorder,
    ):
        log.info("recording %s into %s", keys.everything(settings.world_id), settings.path)
        while not stop.is_set() and recorder.failed is None:
            if deadline is not None and time.monotonic() >= deadline:
                break
            stop.wait(0.1)
    return 0
