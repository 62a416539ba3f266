"""Measurement noise the world can add to what its cameras deliver (thesis 7.6), seeded.

The controller is never told: it sees only the images.

- centroid noise: each camera sees the ball displaced in its image by a Gaussian (du, dv) pixels
  (the thesis's experiment, which added noise to the image coordinates). The world renders the
  ball, for that camera only, at the point of the same depth whose projection is shifted by
  (du, dv); the physics is untouched.
- pixel noise: Gaussian noise of standard deviation ``pixel_sigma`` (in 0..255 units) on every
  channel of every pixel, rounded and clipped to uint8.
- dropped frames: each camera frame is lost (never published) with probability ``drop_probability``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FrameNoise", "NoiseConfig", "add_pixel_noise"]


@dataclass(frozen=True)
class NoiseConfig:
    centroid_sigma_px: float = 0.0
    pixel_sigma: float = 0.0
    drop_probability: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.centroid_sigma_px < 0 or self.pixel_sigma < 0:
            raise ValueError("noise standard deviations must be >= 0")
        if not 0.0 <= self.drop_probability < 1.0:
            raise ValueError(f"drop probability must be in [0, 1), got {self.drop_probability}")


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
