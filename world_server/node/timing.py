"""Where the world server's wall time goes (stage times) and how well it keeps the realtime clock
(``RealtimeLedger``); the two promises it counts are in docs/world.md, "Where the wall time goes"."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

__all__ = ["LATE_FRAME_S", "STAGES", "RealtimeLedger", "StageTimes", "deadline_step"]

STAGES = ("physics", "render", "publish", "wait")
LATE_FRAME_S = 0.005


class StageTimes:
    """Seconds spent per stage (``STAGES``), the frame ticks they were spent over, and the ticks
    that published a frame (after the ball first touches the real gripper the world simulates on
    without frames).

    ``clock`` times the ``timed`` blocks (seconds); ``add`` takes durations measured elsewhere.
    """

    def __init__(self, clock: Callable[[], float] = time.perf_counter) -> None:
        self.seconds = dict.fromkeys(STAGES, 0.0)
        self.ticks = 0
        self.frames = 0
        self._clock = clock

    @contextlib.contextmanager
    def timed(self, stage: str) -> Iterator[None]:
        """Add the time the block takes (by ``clock``) to ``stage``, also when it raises."""
        started = self._clock()
        try:
            yield
        finally:
            self.add(stage, self._clock() - started)

    def add(self, stage: str, seconds: float) -> None:
        if stage not in self.seconds:
            raise ValueError(f"stage must be one of {', '.join(STAGES)}, got {stage!r}")
        self.seconds[stage] += seconds

    def as_dict(self) -> dict:
        return {"ticks": self.ticks, "frames": self.frames, "seconds": dict(self.seconds)}


def deadline_step(frame: int, effect_step: int, steps_per_frame: int) -> int:
    """The last physics step before whose simulation a realtime world can take the command answering
    ``frame`` (effect step ``effect_step``) and still apply it on time; never before the first step of
    the tick after ``frame`` (frame's own steps are simulated right after it is published). The world
    takes commands before every step, so a command taken at a tick's start is late exactly when that
    tick is past the one whose steps hold this step.
    """
    if steps_per_frame < 1 or frame < 0 or effect_step < 0:
        raise ValueError(
            f"need frame >= 0, effect_step >= 0, steps_per_frame >= 1, got {frame}, {effect_step}, {steps_per_frame}"
        )
    return max(effect_step, (frame + 1) * steps_per_frame)


@dataclass
class RealtimeLedger:
    """Realtime overruns of one run: frames published and late, commands taken and late, and the
    largest lag of a frame behind its slot (s).

    With a ``clock`` it also dates each overrun, to find what held it back: ``late_frames`` holds
    ``(started_s, lag_s)``, when the late frame's publishing started (the clock's reading) and how
    far behind its slot; ``late_commands`` holds ``(taken_s, ticks_late)``, late by steps counted
    in frame ticks.
    """

    frames: int = 0
    frames_late: int = 0
    max_frame_lag_s: float = 0.0
    commands: int = 0
    commands_late: int = 0
    clock: Callable[[], float] | None = field(default=None, repr=False, compare=False)
    late_frames: list[tuple[float, float]] = field(default_factory=list)
    late_commands: list[tuple[float, int]] = field(default_factory=list)

    def frame_started(self, lag_s: float) -> None:
        """A frame's publishing started ``lag_s`` after its slot (just now, by ``clock``)."""
        self.frames += 1
        self.max_frame_lag_s = max(self.max_frame_lag_s, lag_s)
        if lag_s > LATE_FRAME_S:
            self.frames_late += 1
            if self.clock is not None:
                self.late_frames.append((self.clock(), lag_s))

    def command_taken(self, step: int, deadline: int, steps_per_frame: int) -> bool:
        """A command was taken before simulating physics step ``step`` (its ``deadline_step`` is
        ``deadline``), just now by ``clock``; returns whether it was late. A late one is dated
        with the frame ticks it was late by, a started one counting whole."""
        self.commands += 1
        late = step > deadline
        self.commands_late += late
        if late and self.clock is not None:
            self.late_commands.append((self.clock(), -(-(step - deadline) // steps_per_frame)))
        return late

    def as_dict(self) -> dict:
        return {
            "frames": self.frames,
            "frames_late": self.frames_late,
            "max_frame_lag_s": self.max_frame_lag_s,
            "commands": self.commands,
            "commands_late": self.commands_late,
        }

    def overruns_as_dict(self) -> dict:
        """The dated overruns (none without a ``clock``) as plain JSON values: ``frames`` of
        ``{"started_s", "lag_s"}``, ``commands`` of ``{"taken_s", "ticks_late"}``. Kept apart from
        ``as_dict``, whose fields are counts that add up across worlds."""
        return {
            "frames": [{"started_s": t, "lag_s": lag} for t, lag in self.late_frames],
            "commands": [{"taken_s": t, "ticks_late": n} for t, n in self.late_commands],
        }
