"""View a running world: a passive subscriber of ``catch/<world>/**`` feeding the scene
(docs/harness.md#live-view)."""

from __future__ import annotations

import logging
import queue
import threading
import time

import zenoh

import protocol
from protocol import keys

from .output import ViewOutput, close_recording, open_recording
from .scene import Scene

__all__ = ["DRAIN_S", "LiveView", "main_live"]

log = logging.getLogger("harness.view")

# After the last awaited throw's end, keep listening this long: the controller's answer to the
# last frame pair may still be on its way.
DRAIN_S = 0.5
_CALIBRATION_TIMEOUT_S = 2.0
_ASK_CALIBRATION = object()
_CLOSE = object()


class LiveView:
    """Streams the traffic of world ``world_id`` on ``session`` into a view sent to ``output``.

    ``throws_ended`` counts the throw ends logged; ``undecodable`` the payloads that were not
    protocol messages (logged, passed over); ``failed`` holds the error that stopped the logging
    thread, if one did (the subscription stays, the view stops updating). Use as a context
    manager, or call ``close()``: it logs what is still queued and finishes the stream.
    """

    def __init__(self, session: zenoh.Session, world_id: str, output: ViewOutput):
        self.world_id = keys.check_chunk(world_id, "world id")
        self._warm_up = zenoh.KeyExpr(keys.warm_up(self.world_id))
        self.throws_ended = 0
        self.undecodable = 0
        self.failed: BaseException | None = None
        self._session = session
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._ended = threading.Condition()
        self.rec = open_recording(output, name=f"world {world_id} (live)")
        self.scene = Scene(self.rec)
        self.scene.log_cell()
        self._thread = threading.Thread(target=self._drain, name="live-view", daemon=True)
        self._thread.start()
        self._declared = []
        try:
            self._declared.append(session.declare_subscriber(keys.everything(self.world_id), self._on_sample))
            self._declared.append(
                session.liveliness().declare_subscriber(
                    keys.liveliness(self.world_id, keys.ROLE_WORLD), self._on_world, history=True
                )
            )
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # Zenoh's threads: no work beyond queueing.
    def _on_sample(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT and sample.key_expr != self._warm_up:  # no message to show
            self._queue.put(sample.payload.to_bytes())

    def _on_world(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._queue.put(_ASK_CALIBRATION)

    def _drain(self) -> None:
        while (item := self._queue.get()) is not _CLOSE:
            if self.failed is not None:
                continue
            try:
                if item is _ASK_CALIBRATION:
                    self._ask_calibration()
                else:
                    self._log(item)
            except Exception as exc:  # noqa: BLE001 - a broken view must not take the run down with it
                self.failed = exc
                log.exception("live view stopped logging")

    def _ask_calibration(self) -> None:
        for reply in self._session.get(keys.camera_infos(self.world_id), timeout=_CALIBRATION_TIMEOUT_S):
            if reply.ok is not None:
                self._log(reply.ok.payload.to_bytes())

    def _log(self, payload: bytes) -> None:
        try:
            message = protocol.decode(payload)
        except protocol.ProtocolError as exc:
            self.undecodable += 1
            log.warning("passed over a payload that is no protocol message: %s", exc)
            return
        self.scene.log(message)
        if isinstance(message, protocol.ThrowEvent) and message.event == "end":
            with self._ended:
                self.throws_ended += 1
                self._ended.notify_all()

    def wait_for_throws(self, count: int, stop: threading.Event, timeout_s: float | None = None) -> bool:
        """Block until ``count`` throw ends were logged (True), ``stop`` is set or the timeout passes."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        with self._ended:
            while self.throws_ended < count and not stop.is_set() and self.failed is None:
                if deadline is not None and time.monotonic() >= deadline:
                    return False
                self._ended.wait(0.1)
        return self.throws_ended >= count

    def close(self) -> None:
        for declaration in self._declared:
            declaration.undeclare()
        self._declared = []
        if self._thread.is_alive():
            self._queue.put(_CLOSE)
            self._thread.join()
        close_recording(self.rec)


def main_live(
    zenoh_config: zenoh.Config,
    world_id: str,
    output: ViewOutput,
    *,
    exit_after_throws: int | None = None,
    stop: threading.Event | None = None,
) -> LiveView:
    """``catchlab view --world W``: view the world ``world_id`` live until ``stop`` is set
    (Ctrl-C) or, with ``exit_after_throws``, until that many throws have ended. Returns the
    closed view (its counters say what it saw)."""
    if exit_after_throws is not None and exit_after_throws < 1:
        raise ValueError(f"exit_after_throws: expected at least 1, got {exit_after_throws}")
    stop = stop if stop is not None else threading.Event()
    with zenoh.open(zenoh_config) as session, LiveView(session, world_id, output) as view:
        log.info("viewing %s", keys.everything(world_id))
        if exit_after_throws is None:
            stop.wait()
        elif view.wait_for_throws(exit_after_throws, stop):
            stop.wait(DRAIN_S)
    return view
