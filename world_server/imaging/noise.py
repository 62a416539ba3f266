"""Seeded measurement noise on what the world's cameras deliver (thesis 7.6): centroid shifts, pixel
noise, dropped frames; what each does is in docs/robot.md, "Measurement noise"."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["FrameNoise", "NoiseConfig", "add_pixel_noise"]


@dataclass(frozen=True)
class NoiseConfig:
    """The noise of a run: the ball's image shift (px) and the pixel noise (0..255 units), both
    Gaussian standard deviations, the chance a camera frame is lost, and the seed of all three."""

    centroid_sigma_px: float = 0.0
    pixel_sigma: float = 0.0
    drop_probability: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("centroid_sigma_px", "pixel_sigma"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"noise {name} must be finite, got {getattr(self, name)!r}")
        if self.centroid_sigma_px < 0 or self.pixel_sigma < 0:
            raise ValueError("noise standard deviations must be >= 0")
        if not 0.0 <= self.drop_probability < 1.0:
            raise ValueError(f"drop probability must be in [0, 1), got {self.drop_probability}")
        if self.seed < 0:
            raise ValueError(f"noise seed must be >= 0, got {self.seed}")


class FrameNoise:
    """The noise draws of one throw. Seeded by (seed, throw id), so a throw's noise does not depend
    on the throws before it; drawn in a fixed order per frame and camera, so runs repeat exactly."""

    def __init__(self, config: NoiseConfig, throw_id: int):
        self.config = config
        self._rng = np.random.default_rng([config.seed, throw_id])

    def draw(self) -> tuple[bool, np.ndarray]:
        """For one camera frame: (dropped, ball shift (du, dv) in pixels)."""
        dropped = bool(self._rng.random() < self.config.drop_probability)
        shift = (
            self._rng.normal(0.0, self.config.centroid_sigma_px, 2)
            if self.config.centroid_sigma_px > 0
            else np.zeros(2)
        )
        return dropped, shift

    def pixels(self, image: np.ndarray) -> np.ndarray:
        if self.config.pixel_sigma <= 0:
            return image
        return add_pixel_noise(image, self.config.pixel_sigma, self._rng)


def add_pixel_noise(image: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    noisy = image.astype(np.float64) + rng.normal(0.0, sigma, image.shape)
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
