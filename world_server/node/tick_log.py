"""A realtime world's account of every frame tick and every command it took, to tell which frames
and commands were late and what held them back (docs/speed.md, "Which frames are late, and why").

Each tick keeps when its work started against its slot, its stages' wall time, the main thread's
CPU time and involuntary context switches, and the process's page faults (Zenoh's threads
included: the first large puts touch fresh buffers). A frame that starts late was held back by
the ticks before it: their work is in their rows.
"""

from __future__ import annotations

import resource
import time
from collections.abc import Callable

from world_server.node.timing import STAGES, StageTimes

__all__ = ["COMMAND_FIELDS", "TICK_FIELDS", "TickLog"]

TICK_FIELDS = (
    "throw_id",
    "tick",
    "frame",  # the frame it published, -1 when it published none (the grip test after contact)
    "lag_s",  # the tick's start behind its slot
    *(f"{stage}_s" for stage in STAGES if stage != "wait"),
    "work_s",  # wall time from the tick's start to its wait
    "cpu_s",  # the main thread's CPU time over that
    "process_cpu_s",  # every thread's
    "minflt",  # the process's minor page faults over that
    "majflt",
    "nivcsw",  # the main thread's involuntary context switches over that
)
COMMAND_FIELDS = ("throw_id", "frame", "tick", "step", "deadline_step", "latency_s")


def _counters() -> tuple[float, float, int, int, int]:
    me, thread = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_THREAD)
    return time.thread_time(), time.process_time(), me.ru_minflt, me.ru_majflt, thread.ru_nivcsw


class TickLog:
    """Rows of ``TICK_FIELDS``, one per tick between ``begin`` and ``end``, and of
    ``COMMAND_FIELDS``, one per command taken (``latency_s`` from the frame's last image put to
    the command's arrival, None if the frame was not published whole; late when ``step`` >
    ``deadline_step``, ``timing.deadline_step``).

    ``clock`` is the wall clock of ``work_s`` (seconds).
    """

    def __init__(self, stages: StageTimes, clock: Callable[[], float] = time.perf_counter) -> None:
        self.ticks: list[tuple] = []
        self.commands: list[tuple] = []
        self._stages = stages
        self._clock = clock
        self._open: tuple | None = None

    def begin(self, throw_id: int, tick: int, frame: int, lag_s: float) -> None:
        """A tick's work starts, ``lag_s`` behind its slot."""
        if self._open is not None:
            raise ValueError(f"tick {self._open[0][1]} of throw {self._open[0][0]} has not ended")
        seconds = tuple(self._stages.seconds[s] for s in STAGES if s != "wait")
        self._open = ((throw_id, tick, frame, lag_s), seconds, self._clock(), _counters())

    def end(self) -> None:
        """The tick's work is done (its wait for the next slot follows)."""
        if self._open is None:
            raise ValueError("no tick has begun")
        head, seconds, started, counters = self._open
        now_seconds = (self._stages.seconds[s] for s in STAGES if s != "wait")
        stage_s = tuple(after - before for after, before in zip(now_seconds, seconds))
        deltas = tuple(after - before for after, before in zip(_counters(), counters))
        self.ticks.append((*head, *stage_s, self._clock() - started, *deltas))
        self._open = None

    def command_taken(
        self, throw_id: int, frame: int, tick: int, step: int, deadline_step: int, latency_s: float | None
    ) -> None:
        """A command answering ``frame`` taken in ``tick`` before simulating ``step`` (late when
        past ``deadline_step``), ``latency_s`` after the frame's last image was put."""
        self.commands.append((throw_id, frame, tick, step, deadline_step, latency_s))

    def as_dict(self) -> dict:
        """Plain JSON values: ``ticks`` and ``commands``, each a list of field-name dicts."""
        return {
            "ticks": [dict(zip(TICK_FIELDS, row)) for row in self.ticks],
            "commands": [dict(zip(COMMAND_FIELDS, row)) for row in self.commands],
        }
