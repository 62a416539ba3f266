"""A state recorded once per physics step over a recent span, at any instant in between (linearly
interpolated): what the cameras need to draw a moving part at their own exposure times."""

from __future__ import annotations

from collections import deque

import numpy as np

__all__ = ["StepHistory"]

# An instant this close to a step (in steps) is that step: a tick's time summed step by step
# differs from ``i * dt_s`` by rounding.
_SNAP_STEPS = 1e-6


class StepHistory:
    """The last ``keep_s`` of one array recorded per physics step; record ``i`` is at ``i * dt_s``.

    Parameters
    ----------
    dt_s : float
        The physics step.
    keep_s : float
        How far back it is kept.
    """

    def __init__(self, dt_s: float, keep_s: float) -> None:
        if dt_s <= 0.0 or keep_s < 0.0:
            raise ValueError(f"need dt_s > 0 and keep_s >= 0, got {dt_s} and {keep_s}")
        self.dt_s, self.keep_s = dt_s, keep_s
        self._first = 0  # index of the oldest record kept
        self._values: deque[np.ndarray] = deque(maxlen=int(np.ceil(keep_s / dt_s)) + 1)

    def record(self, value: np.ndarray) -> None:
        """The next step's value."""
        if len(self._values) == self._values.maxlen:
            self._first += 1
        self._values.append(np.array(value, dtype=float))

    @property
    def last_t_s(self) -> float:
        """The time of the latest record."""
        if not self._values:
            raise ValueError("nothing recorded yet")
        return (self._first + len(self._values) - 1) * self.dt_s

    def at(self, t_s: float) -> np.ndarray:
        """The value at ``t_s``: before the first record (none dropped yet) the first; between two
        records linear; exactly a record where two equal ones meet (a still part stays bit for bit).

        Raises
        ------
        ValueError
            Nothing recorded, ``t_s`` older than what is kept, or after the latest record.
        """
        values = self._values
        if not values:
            raise ValueError("nothing recorded yet")
        last = self._first + len(values) - 1
        x = float(t_s) / self.dt_s
        if abs(x - round(x)) < _SNAP_STEPS:
            x = float(round(x))
        if x < self._first:
            if self._first > 0:
                raise ValueError(f"t = {t_s:.6f} s is older than the {self.keep_s:g} s kept")
            x = 0.0  # before the start: held where it started
        if x > last:
            raise ValueError(f"t = {t_s:.6f} s is after the last step recorded ({last * self.dt_s:.6f} s)")
        i = min(int(x), last)
        f = x - i
        j = i - self._first
        if f == 0.0 or np.array_equal(values[j], values[j + 1]):
            return values[j].copy()
        return (1.0 - f) * values[j] + f * values[j + 1]
