"""The loop latency, measured from when the robot says commands took effect (``docs/catcher.md``)."""

from __future__ import annotations

from collections import deque

import numpy as np

__all__ = ["LatencyEstimator"]


class LatencyEstimator:
    """Loop latency (s): ``prior_s`` until measured, then the median of the last ``window`` samples.

    Parameters
    ----------
    prior_s : float
        The latency assumed before any measurement, s (>= 0).
    window : int
        How many of the latest measurements the median is taken over.

    Raises
    ------
    ValueError
        If ``prior_s`` is negative or not finite, or ``window`` < 1.
    """

    def __init__(self, prior_s: float, window: int = 30) -> None:
        if not (np.isfinite(prior_s) and prior_s >= 0.0):
            raise ValueError(f"LatencyEstimator: prior_s must be a finite value >= 0, got {prior_s}")
        if window < 1:
            raise ValueError(f"LatencyEstimator: window must be >= 1, got {window}")
        self.prior_s = float(prior_s)
        self._samples: deque[float] = deque(maxlen=window)

    @property
    def samples(self) -> int:
        return len(self._samples)

    @property
    def value_s(self) -> float:
        return float(np.median(self._samples)) if self._samples else self.prior_s

    def add(self, frame_t_s: float, command_t_s: float) -> bool:
        """One report: the command answering the frame captured at ``frame_t_s`` took effect at
        ``command_t_s``. Returns whether it was used: negative or non-finite delays are not."""
        delay = command_t_s - frame_t_s
        if not (np.isfinite(delay) and delay >= 0.0):
            return False
        self._samples.append(float(delay))
        return True
