"""The world server's account of a run: its counters (timeouts, missed and late answers, dropped
frames), its stage times and realtime ledger (``timing``), its frame-to-command latencies, and
their plain JSON form (``WorldServer.run_stats``, written by ``--stats-file``)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from world_server.node.tick_log import TickLog
from world_server.node.timing import RealtimeLedger, StageTimes

__all__ = ["RunStats"]


@dataclass
class RunStats:
    command_timeouts: int = 0
    answers_missed: int = 0  # lockstep answers simulated past: timed out, or the controller went
    commands_late: int = 0
    throws_restarted: int = 0  # lockstep throws served again after their controller came back
    frames_dropped: int = 0
    render_s: list = field(default_factory=list)
    stages: StageTimes = field(default_factory=StageTimes)
    # Overruns dated by the machine-wide monotonic clock, which the soak benchmark's samples share.
    realtime: RealtimeLedger = field(default_factory=lambda: RealtimeLedger(clock=time.monotonic))
    # Frame-to-command latency: when each frame of the running throw had its last image put
    # (monotonic s), the frames whose first command was timed with that time (s), and all those times.
    published: dict = field(default_factory=dict)
    answered: dict = field(default_factory=dict)
    frame_to_command_s: list = field(default_factory=list)
    first_start: float | None = None  # perf_counter at the first throw's start
    last_end: float | None = None  # and at the last throw's end
    ticks: TickLog = field(init=False)  # realtime: every tick's and every taken command's account

    def __post_init__(self) -> None:
        self.ticks = TickLog(self.stages)

    def as_dict(self, throws: int, wall_s: float, realtime: bool, render_cache: dict[str, int]) -> dict:
        """The run's timing as plain JSON values: per-stage seconds, every frame-to-command
        latency (s), the realtime ledger, its dated overruns and the tick log (all None unless
        ``realtime``) and the render cache's use."""
        return {
            "throws": throws,
            "wall_s": wall_s,
            "command_timeouts": self.command_timeouts,
            "answers_missed": self.answers_missed,
            "throws_restarted": self.throws_restarted,
            # From the first throw's start to the last one's end: the world's time without its start-up.
            "serving_s": 0.0 if self.last_end is None else self.last_end - self.first_start,
            "stages": self.stages.as_dict(),
            "frame_to_command_s": list(self.frame_to_command_s),
            "realtime": self.realtime.as_dict() if realtime else None,
            "overruns": self.realtime.overruns_as_dict() if realtime else None,
            "tick_log": self.ticks.as_dict() if realtime else None,
            "render_cache": render_cache,
        }
