"""The controller's message intake: one subscription to the world's keys, decoded and checked,
into one inbox, in the order the link delivered them (``docs/catcher.md``, the process)."""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass

import zenoh

import protocol
from protocol import keys
from protocol.checks import check_key_ids
from protocol.conventions import unpack_send_time
from protocol.guard import Inbox, Rejections

__all__ = ["Intake", "WorldPresence"]

# Inbox lanes: a flood of one kind pushes out only older messages of that kind. Lockstep never has
# more than a frame pair in flight; realtime wants the newest frames anyway.
_INBOX = {protocol.Image: 8, protocol.RobotState: 16, protocol.ThrowEvent: 16, "presence": 4}


@dataclass(frozen=True)
class WorldPresence:
    """The world's liveliness token came (``alive``) or went."""

    alive: bool


class Intake:
    """The subscriptions to world ``world_id``'s images, throw events, robot states (only when
    ``robot_states``) and liveliness token, feeding one inbox. ``check_image`` is the controller's
    check of an image against its state (raises ``ProtocolError``), run on the callback's thread.
    A context manager: the subscriptions are undeclared when it is left."""

    def __init__(
        self,
        session: zenoh.Session,
        world_id: str,
        rejections: Rejections,
        check_image: Callable[[protocol.Image], object],
        *,
        robot_states: bool,
    ):
        self.rejections = rejections
        self._check_image = check_image
        # World put -> here, per accepted image, from the send-time attachment (the newest 10^5).
        self.latency_s: deque[float] = deque(maxlen=100_000)
        self._inbox: Inbox = Inbox(_INBOX)
        w = world_id
        self._images = zenoh.KeyExpr(keys.camera_images(w))
        self._kinds = {keys.throw_event(w): protocol.ThrowEvent}
        if robot_states:
            self._kinds[keys.robot_state(w)] = protocol.RobotState
        with ExitStack() as stack:  # both undeclared again if one fails
            # Only the remote world's: never this session's own commands and traces.
            stack.enter_context(
                session.declare_subscriber(keys.everything(w), self._on_sample, allowed_origin=zenoh.Locality.REMOTE)
            )
            stack.enter_context(
                session.liveliness().declare_subscriber(
                    keys.liveliness(w, keys.ROLE_WORLD), self._on_world_token, history=True
                )
            )
            self._subscriptions = stack.pop_all()

    def __enter__(self) -> Intake:
        return self

    def __exit__(self, *exc) -> None:
        self._subscriptions.close()

    def get(self, timeout: float):
        """The oldest message in (a ``WorldPresence`` for the world's token); ``queue.Empty`` if
        none came within ``timeout`` s."""
        return self._inbox.get(timeout=timeout)

    def _decode(self, sample: zenoh.Sample, cls):
        try:
            message = protocol.decode(sample.payload.to_bytes(), expected=cls)
            if cls is protocol.Image:
                check_key_ids(sample.key_expr, message)
                # Checked here too, against the loop's state as it is now, so that a flood of
                # implausible images never takes the inbox's places from the world's.
                self._check_image(message)
            return message
        except protocol.ProtocolError as exc:
            self.rejections.reject(exc.kind, "rejected %s on %s: %s", cls.__name__, sample.key_expr, exc)
            return None

    def _kind(self, key: zenoh.KeyExpr) -> type | None:
        """The message type a key carries for this controller; None: not one it reads."""
        cls = self._kinds.get(str(key))
        if cls is None and self._images.intersects(key):
            cls = protocol.Image
        return cls

    def _on_sample(self, sample: zenoh.Sample) -> None:
        cls = self._kind(sample.key_expr)
        if cls is None:
            return
        message = self._decode(sample, cls)
        if message is None:
            return
        attachment = sample.attachment
        sent_ns = None if attachment is None else unpack_send_time(attachment.to_bytes())
        if sent_ns is not None:
            self.latency_s.append((time.time_ns() - sent_ns) * 1e-9)
        self._inbox.put(message, cls)

    def _on_world_token(self, sample: zenoh.Sample) -> None:
        self._inbox.put(WorldPresence(alive=sample.kind == zenoh.SampleKind.PUT), "presence")

    def dropped(self) -> dict[str, int]:
        """Messages the full inbox pushed out, per kind."""
        return {getattr(lane, "__name__", lane): n for lane, n in self._inbox.dropped().items()}
