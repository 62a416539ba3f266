"""What a recording holds: channels, message counts, time spans, throws and their results."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import protocol

from .format import recorded_options
from .reader import RecordingEnd, read_messages

__all__ = ["ChannelStats", "Inspection", "ThrowOutcome", "inspect"]


@dataclass(frozen=True)
class ChannelStats:
    topic: str
    schema_name: str
    messages: int
    payload_bytes: int


@dataclass(frozen=True)
class ThrowOutcome:
    """A throw seen in a recording; the result fields are None when its end was not recorded."""

    throw_id: int
    caught: bool | None
    miss_m: float | None
    reason: str | None
    frames: int | None
    # The real cell's: the first link the ball touched, why a miss missed (None in the thesis's lab).
    contact_link: str | None = None
    miss_reason: str | None = None
    real_cell: bool = False


@dataclass(frozen=True)
class Inspection:
    """What a recording holds. Times: receive (log) time in ns since the epoch, simulated in s."""

    path: Path
    file_bytes: int
    channels: tuple[ChannelStats, ...]
    messages: int
    log_start_ns: int | None
    log_end_ns: int | None
    sim_start_s: float | None
    sim_end_s: float | None
    throws: tuple[ThrowOutcome, ...]
    last_log_ns: int | None  # receive time of the last intact message, in file order
    end: RecordingEnd
    controller_settings: dict | None = None  # the recorded controller's ControllerInfo, the last told
    options: dict[str, list[str]] | None = None  # each process's start options, by role, where noted


def inspect(path: str | Path) -> Inspection:
    """Channels, counts, time spans, throws and results of a recording; reads a cut file up to the cut."""
    counts: Counter = Counter()
    sizes: Counter = Counter()
    log_times, sim_times = [], []
    throws: dict[int, ThrowOutcome] = {}
    last_log_ns = controller_settings = None
    with read_messages(path) as stream:
        for recorded in stream:
            channel = (recorded.topic, recorded.schema_name)
            counts[channel] += 1
            sizes[channel] += len(recorded.payload)
            log_times.append(recorded.log_time_ns)
            last_log_ns = recorded.log_time_ns
            message = recorded.message
            if isinstance(message, protocol.ControllerInfo):
                controller_settings = message.settings
            if getattr(message, "t_s", None) is not None:
                sim_times.append(message.t_s)
            if isinstance(message, protocol.ThrowEvent):
                if message.event == "start":
                    throws.setdefault(message.throw_id, ThrowOutcome(message.throw_id, None, None, None, None))
                else:
                    throws[message.throw_id] = ThrowOutcome(
                        *(message.throw_id, message.caught, message.miss_m, message.reason, message.frames),
                        contact_link=message.contact_link,
                        miss_reason=message.miss_reason,
                        real_cell=message.caught_geometric is not None,
                    )
        end = stream.end
        options = recorded_options(stream.metadata) or None
    return Inspection(
        path=Path(path),
        file_bytes=end.file_bytes,
        channels=tuple(ChannelStats(t, s, counts[(t, s)], sizes[(t, s)]) for t, s in sorted(counts)),
        messages=sum(counts.values()),
        log_start_ns=min(log_times, default=None),
        log_end_ns=max(log_times, default=None),
        sim_start_s=min(sim_times, default=None),
        sim_end_s=max(sim_times, default=None),
        throws=tuple(throws[i] for i in sorted(throws)),
        last_log_ns=last_log_ns,
        end=end,
        controller_settings=controller_settings,
        options=options,
    )
