"""A camera's slowly adapting picture of where its scene is green: a green thing that stays is
background, never a ball candidate (``docs/catcher.md``, scene detector)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from vision_controller.perception.color import PixelBox

__all__ = ["BackgroundConfig", "GreenBackground"]

_SQUARE_3 = np.ones((3, 3), np.uint8)


@dataclass(frozen=True)
class BackgroundConfig:
    """How the green background is learnt.

    A pixel counts green when ``(g - max(r, b)) / (r + g + b + dark_dn) > green_chroma``: a ratio,
    so a change of the light's level does not change it. Its share of green frames is averaged
    over the frames with ``learning_rate`` (the first ``1 / learning_rate`` frames equally, so the
    model is usable from the second frame); above ``static_level`` it is background.
    """

    learning_rate: float = 0.05  # a green thing standing still is background after ~14 frames
    static_level: float = 0.5
    green_chroma: float = 0.12  # the ball's green is ~0.5; grey, orange and the room's tints < 0.05
    dark_dn: float = 30.0  # keeps the ratio of dark, noisy pixels near 0
    decimation: int = 2  # kept on an area-averaged image of every 2nd row and column
    guard_px: int = 4  # around a detected ball nothing is learnt (its blur and colour fringes)

    def __post_init__(self) -> None:
        for name in ("learning_rate", "static_level"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 < value < 1.0):
                raise ValueError(f"{name} must be in (0, 1), got {value}")
        for name in ("green_chroma", "dark_dn"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if not (isinstance(self.decimation, int) and 1 <= self.decimation <= 8):
            raise ValueError(f"decimation must be an integer in 1..8, got {self.decimation!r}")
        if not (isinstance(self.guard_px, int) and self.guard_px >= 0):
            raise ValueError(f"guard_px must be an integer >= 0, got {self.guard_px!r}")


class GreenBackground:
    """One camera's green background: ``update`` with each frame, ``static`` for a box of it.

    Before the first frame nothing is known (``ready`` False); ``static`` then marks nothing.
    """

    def __init__(self, config: BackgroundConfig = BackgroundConfig()) -> None:
        self.config = config
        self.frames = 0
        self._level: np.ndarray | None = None  # (h / d, w / d) float32: share of green frames
        self._static: np.ndarray | None = None  # (h / d, w / d) bool, grown by a decimated pixel

    @property
    def ready(self) -> bool:
        return self._static is not None

    @property
    def settled(self) -> bool:
        """Whether the first ``1 / learning_rate`` frames, weighed equally, are behind: what was
        green in the very first frames (the ball's first places among it) has faded below
        ``static_level`` unless it stayed."""
        return self.frames * self.config.learning_rate >= 1.0

    def green(self, pixels: np.ndarray) -> np.ndarray:
        """(h / d, w / d) float32, 1 where the decimated image ``pixels`` (h, w, 3) uint8 is green."""
        c = self.config
        h, w = pixels.shape[:2]
        small = cv2.resize(pixels, (w // c.decimation, h // c.decimation), interpolation=cv2.INTER_AREA)
        r, g, b = cv2.split(small)
        margin = cv2.subtract(g, cv2.max(r, b), dtype=cv2.CV_32F)
        total = cv2.add(cv2.add(r, g, dtype=cv2.CV_32F), b, dtype=cv2.CV_32F)
        limit = cv2.addWeighted(total, c.green_chroma, total, 0.0, c.green_chroma * c.dark_dn)
        return np.divide(cv2.compare(margin, limit, cv2.CMP_GT), np.float32(255.0), dtype=np.float32)

    def update(self, pixels: np.ndarray, keep_out: PixelBox | None = None) -> None:
        """Learn the frame ``pixels`` (h, w, 3) uint8, all but ``keep_out`` (image pixels; grown by
        ``guard_px``): where the ball was found is not background."""
        c = self.config
        green = self.green(pixels)
        if self._level is None or self._level.shape != green.shape:
            self._level, self.frames = np.zeros_like(green), 0
        rate = max(c.learning_rate, 1.0 / (self.frames + 1))
        mask = None
        if keep_out is not None:
            d, g = c.decimation, c.guard_px
            mask = np.ones(green.shape, np.uint8)
            mask[
                max((keep_out.r0 - g) // d, 0) : (keep_out.r1 + g) // d + 1,
                max((keep_out.c0 - g) // d, 0) : (keep_out.c1 + g) // d + 1,
            ] = 0
        cv2.accumulateWeighted(green, self._level, rate, mask=mask)
        self.frames += 1
        static = (self._level > c.static_level).astype(np.uint8)
        self._static = cv2.dilate(static, _SQUARE_3).view(bool)

    def static(self, box: PixelBox) -> np.ndarray:
        """(rows, columns) bool of ``box`` (image pixels): True where the background is green."""
        shape = (box.r1 - box.r0, box.c1 - box.c0)
        if self._static is None:
            return np.zeros(shape, bool)
        d = self.config.decimation
        rows = np.minimum(np.arange(box.r0, box.r1) // d, self._static.shape[0] - 1)
        cols = np.minimum(np.arange(box.c0, box.c1) // d, self._static.shape[1] - 1)
        return self._static[rows[:, None], cols]
