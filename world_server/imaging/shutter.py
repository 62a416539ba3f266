"""Free-running shutters: each camera's own clock (rate, phase, drift), the true exposure times, which
are ground truth only, and the host's stamps (exposure middle + transport delay + jitter).

The numbers and their sources: docs/cameras.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from world_server.cell.layout import CAMERA_IDS, CAMERA_RATE_HZ

__all__ = ["CameraClock", "ShutterConfig", "draw_clocks", "stamp_rng"]

_CLOCK_STREAM = 30  # a run's clocks, apart from the other streams seeded by the run seed
_STAMP_STREAM = 31  # each frame's stamp jitter
_CAMERA_STREAM = 32  # a cell's cameras' drift and delay, seeded by the cell seed


@dataclass(frozen=True)
class ShutterConfig:
    """How a run's free-running cameras are drawn.

    Parameters
    ----------
    rate_hz : float
        Nominal frame rate.
    drift_ppm_max : float
        Each camera's clock runs fast or slow by a drift drawn uniformly in +-this (crystals: tens
        of ppm, ~100 ppm at worst).
    delay_s_range : (float, float)
        Each camera's transport delay, from the exposure's middle to the host's stamp, drawn
        uniformly in this range per run (an assumption: tens of ms, read-out plus transport).
    jitter_sigma_s : float
        Standard deviation of each stamp's jitter around that delay (an assumption: ~1 ms).
    """

    rate_hz: float = CAMERA_RATE_HZ
    drift_ppm_max: float = 50.0
    delay_s_range: tuple[float, float] = (0.020, 0.060)
    jitter_sigma_s: float = 0.001

    def __post_init__(self) -> None:
        if self.rate_hz <= 0:
            raise ValueError(f"rate_hz must be > 0, got {self.rate_hz}")
        if not 0.0 <= self.drift_ppm_max < 1e6:
            raise ValueError(f"drift_ppm_max must be in [0, 1e6), got {self.drift_ppm_max}")
        low, high = self.delay_s_range
        if not 0.0 <= low <= high:
            raise ValueError(f"delay_s_range must be (low, high) with 0 <= low <= high, got {self.delay_s_range}")
        if self.jitter_sigma_s < 0:
            raise ValueError(f"jitter_sigma_s must be >= 0, got {self.jitter_sigma_s}")


@dataclass(frozen=True)
class CameraClock:
    """One camera's shutter in a run: frame ``n`` is exposed around ``phase_s + n * period_s``.

    Attributes
    ----------
    camera_id : str
    period_s : float
        The true frame period, the nominal one shortened by the drift.
    phase_s : float
        The true middle of frame 0's exposure, in [0, nominal period).
    drift_ppm : float
        How fast the camera's clock runs, ppm.
    delay_s : float
        Transport delay from an exposure's middle to the host's stamp.
    jitter_sigma_s : float
        The stamps' jitter around that delay.
    """

    camera_id: str
    period_s: float
    phase_s: float
    drift_ppm: float
    delay_s: float
    jitter_sigma_s: float

    def exposure_mid_s(self, frame):
        """The true middle of frame ``frame``'s exposure (ground truth only), s; ``frame`` may be an array."""
        return self.phase_s + np.asarray(frame) * self.period_s

    def frames_between(self, t0_s: float, t1_s: float) -> range:
        """The frames whose exposure middles fall in [t0_s, t1_s)."""
        first = max(math.ceil((t0_s - self.phase_s) / self.period_s), 0)
        end = max(math.ceil((t1_s - self.phase_s) / self.period_s), first)
        return range(first, end)

    def host_stamp_s(self, frame, rng: np.random.Generator):
        """The time the host stamps frame ``frame`` (``frame`` may be an array): its exposure's middle
        plus the transport delay plus a Gaussian jitter drawn from ``rng`` (``stamp_rng``)."""
        mid = self.exposure_mid_s(frame)
        return mid + self.delay_s + self.jitter_sigma_s * rng.standard_normal(np.shape(mid))


def draw_clocks(
    config: ShutterConfig, *, run_seed: int, cell_seed: int, camera_ids: Sequence[str] = CAMERA_IDS
) -> dict[str, CameraClock]:
    """Each camera's clock in a run of seed ``run_seed`` in the cell of ``cell_seed``: drift and delay
    are the camera's and its link's (drawn per cell, uniform in their ranges, so a calibration of the
    cell measures them for every run), the phase is where it happened to start (per run, uniform
    over a frame). A camera's clock is drawn from its own streams (by its index in ``CAMERA_IDS``),
    so it does not depend on which other cameras are drawn.

    Raises
    ------
    ValueError
        If a camera id is not one of ``CAMERA_IDS``.
    """
    nominal_s = 1.0 / config.rate_hz
    clocks = {}
    for cam in camera_ids:
        if cam not in CAMERA_IDS:
            raise ValueError(f"unknown camera {cam!r}; expected one of {CAMERA_IDS}")
        index = CAMERA_IDS.index(cam)
        phase_s = float(np.random.default_rng([_CLOCK_STREAM, run_seed, index]).uniform(0.0, nominal_s))
        camera = np.random.default_rng([_CAMERA_STREAM, cell_seed, index])
        drift_ppm = float(camera.uniform(-config.drift_ppm_max, config.drift_ppm_max))
        delay_s = float(camera.uniform(*config.delay_s_range))
        period_s = nominal_s / (1.0 + drift_ppm * 1e-6)
        clocks[cam] = CameraClock(cam, period_s, phase_s, drift_ppm, delay_s, config.jitter_sigma_s)
    return clocks


def stamp_rng(seed: int, throw_id: int, camera_index: int, frame: int) -> np.random.Generator:
    """The stamp jitter stream of one camera frame."""
    return np.random.default_rng([_STAMP_STREAM, seed, throw_id, camera_index, frame])
