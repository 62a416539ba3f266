"""Loop latency in simulated time: when each joint command takes effect, in physics step indices.
Lockstep and realtime rules: docs/lab.md ("Loop latency").
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Command", "CommandSchedule", "latency_steps"]


@dataclass(frozen=True)
class Command:
    """A validated joint command; ``q_rad`` None when it was rejected (it still answers its frame)."""

    throw_id: int
    frame: int
    q_rad: np.ndarray | None
    t_arrive_s: float | None = None
    t_close_s: float | None = None


def latency_steps(latency_s: float, dt_s: float) -> int:
    """Physics steps from a frame's capture to the first step at or after capture + ``latency_s``.

    Raises
    ------
    ValueError
        If the latency is negative or not finite, or the step not positive.
    """
    if not (math.isfinite(latency_s) and latency_s >= 0.0):
        raise ValueError(f"latency must be a finite number >= 0 s, got {latency_s}")
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise ValueError(f"physics step must be > 0 s, got {dt_s}")
    # The tolerance keeps a latency that is a whole number of steps (60 ms at 1000 Hz) on its step.
    return math.ceil(latency_s / dt_s - 1e-9)


class CommandSchedule:
    """Commands of one throw waiting for their effect step, and the answers lockstep still needs.

    Parameters
    ----------
    steps_per_frame : int
        Physics steps per camera frame: frame k is captured at step ``k * steps_per_frame``.
    delay_steps : int
        ``latency_steps(L, dt)``.
    """

    def __init__(self, steps_per_frame: int, delay_steps: int) -> None:
        if steps_per_frame < 1 or delay_steps < 0:
            raise ValueError(f"need steps_per_frame >= 1 and delay_steps >= 0, got {steps_per_frame}, {delay_steps}")
        self.steps_per_frame = steps_per_frame
        self.delay_steps = delay_steps
        self._pending: list[tuple[int, int, int, Command]] = []  # (effect step, frame, arrival order, command)
        self._added = 0
        self._expected: set[int] = set()  # frames whose answer lockstep waits for
        self.late = 0

    def effect_step(self, frame: int) -> int:
        """The step at which the answer to ``frame`` takes effect."""
        return frame * self.steps_per_frame + self.delay_steps

    def expect(self, frame: int) -> None:
        """Lockstep: the answer to ``frame`` must be in before its effect step is simulated."""
        self._expected.add(frame)

    def give_up(self, frame: int) -> None:
        """Lockstep: the answer to ``frame`` did not come in time; simulate on without it."""
        self._expected.discard(frame)

    def is_expected(self, frame: int) -> bool:
        """Whether lockstep still waits for the answer to ``frame``."""
        return frame in self._expected

    def missing_before(self, step: int) -> int | None:
        """The earliest expected frame whose answer is still missing and takes effect at or before
        ``step`` (so the world must wait for it before simulating ``step``), or None."""
        due = [frame for frame in self._expected if self.effect_step(frame) <= step]
        return min(due) if due else None

    def add(self, command: Command, now_step: int) -> int:
        """Schedule ``command``, received while step ``now_step`` is next to be simulated.

        Returns
        -------
        step : int
            Its effect step: ``effect_step(frame)``, or ``now_step`` when that has passed (a late
            command, applied at once and counted in ``late``).
        """
        step = self.effect_step(command.frame)
        if step < now_step:
            self.late += 1
            step = now_step
        self._expected.discard(command.frame)
        heapq.heappush(self._pending, (step, command.frame, self._added, command))
        self._added += 1
        return step

    def due(self, step: int) -> list[Command]:
        """The commands taking effect at (or, had a step been skipped, before) ``step``, in order."""
        out = []
        while self._pending and self._pending[0][0] <= step:
            out.append(heapq.heappop(self._pending)[3])
        return out
