"""The scene detector: the ball among the green things that move (a green background per camera),
chosen by size and by the track's prediction, its blur fitted as a capsule (``docs/catcher.md``,
scene detector)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from vision_controller.perception.background import BackgroundConfig, GreenBackground
from vision_controller.perception.color import (
    Blobs,
    GreenThreshold,
    PixelBox,
    blob_rim,
    coverage_weights,
    find_blobs,
)
from vision_controller.perception.tracking import BallTracker, Tracked, TrackerConfig, search_window

# The coverage weights look 2 px beyond the blob (4-connected steps): no background green may lie there.
_RIM_PX = 2
_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))

__all__ = ["SceneConfig", "SceneDetection", "SceneDetector", "Smear", "fit_smear", "moving_candidates"]


@dataclass(frozen=True)
class SceneConfig:
    """The scene detector's settings beyond the colour threshold and the tracking window."""

    background: BackgroundConfig = BackgroundConfig()
    # A candidate whose radius is off the track's last by more than this factor is not the ball:
    # between two frames the ball's image grows or shrinks by a fraction of it.
    size_ratio: float = 2.0
    # A blob thinner than this (its capsule's radius, px) is a colour fringe along an edge.
    min_radius_px: float = 0.8

    def __post_init__(self) -> None:
        if not (math.isfinite(self.size_ratio) and self.size_ratio > 1.0):
            raise ValueError(f"size_ratio must be finite and > 1, got {self.size_ratio}")
        if not (math.isfinite(self.min_radius_px) and self.min_radius_px >= 0.0):
            raise ValueError(f"min_radius_px must be finite and >= 0, got {self.min_radius_px}")


@dataclass(frozen=True)
class Smear:
    """The ball's blur in one image: how far its image moved while the shutter was open (px) and
    along which unit direction (du, dv); the sign is the track's motion where one is known."""

    length_px: float
    direction: np.ndarray


@dataclass(frozen=True)
class SceneDetection:
    """The ball as the scene detector found it: ``uv`` (2,) the sub-pixel centre at mid-exposure,
    ``pixels`` the blob's size, ``radius_px`` the capsule's radius, ``smear`` its length and
    direction, ``candidates`` how many moving green blobs the search weighed."""

    uv: np.ndarray
    pixels: int
    radius_px: float
    smear: Smear
    candidates: int


def fit_smear(weight: np.ndarray, r0: int, c0: int) -> tuple[np.ndarray, float, Smear]:
    """Centre, radius and smear of the ball whose coverage ``weight`` (h, w) lies at (c0, r0).

    A disc of radius r swept uniformly over L has variance r^2 / 4 across the motion and
    r^2 / 4 + L^2 / 12 along it (the second moments of the weights): the centre is the ball at
    mid-exposure, the major axis the motion.
    """
    if weight.ndim != 2 or not weight.size:
        raise ValueError(f"expected an (h, w) weight image, got shape {weight.shape}")
    total = float(weight.sum())
    if not total > 0.0:
        raise ValueError("the weights cover nothing")
    h, w = weight.shape
    u, v = np.arange(c0, c0 + w, dtype=float), np.arange(r0, r0 + h, dtype=float)[:, None]
    uv = np.array([(weight * u).sum() / total, (weight * v).sum() / total])
    du, dv = u - uv[0], v - uv[1]
    suu, suv, svv = (
        (weight * du * du).sum() / total,
        (weight * du * dv).sum() / total,
        (weight * dv * dv).sum() / total,
    )
    # The 2 x 2 covariance's eigenvalues and its major axis in closed form.
    mean, half = 0.5 * (suu + svv), math.hypot(0.5 * (suu - svv), suv)
    along, across = mean + half, mean - half
    angle = 0.5 * math.atan2(2.0 * suv, suu - svv)
    direction = np.array([math.cos(angle), math.sin(angle)])
    if direction[0] < 0.0 or (direction[0] == 0.0 and direction[1] < 0.0):
        direction = -direction
    return uv, 2.0 * math.sqrt(max(across, 0.0)), Smear(math.sqrt(max(12.0 * (along - across), 0.0)), direction)


@dataclass(frozen=True)
class _Candidate:
    label: int
    area: int
    uv: np.ndarray  # the blob's plain centroid, for gating


def moving_candidates(
    pixels: np.ndarray, blobs: Blobs, background: GreenBackground, threshold: GreenThreshold, *, windowed: bool
) -> list[_Candidate] | None:
    """The blobs of ``blobs`` that may be the ball: big enough, wholly in the image, on no green
    of the background (nor within the centroid's rim of it: a ball crossing a green thing is cut
    by it); while the background is not ``settled``, mostly off its green. None when ``windowed``
    (``blobs`` found in a window, ``blobs.box``) and a blob touches the window's edge: the window
    cannot tell what it is."""
    height, width = pixels.shape[:2]
    b = blobs.box
    candidates = []
    for label, (x, y, w, h, area) in enumerate(blobs.stats.tolist()[1:], start=1):
        if area < threshold.min_pixels:
            continue
        if windowed and (x == b.c0 or y == b.r0 or x + w == b.c1 or y + h == b.r1):
            return None
        if x == 0 or y == 0 or x + w == width or y + h == height:
            continue  # cut by the frame
        rim, blob = blob_rim(blobs, label, pixels.shape)
        static = background.static(rim)
        if background.settled:
            grown = cv2.dilate(blob.view(np.uint8), _CROSS, iterations=_RIM_PX).view(bool)
            if (static & grown).any():
                continue
        elif 2 * np.count_nonzero(static & blob) > area:
            # Still learning, the background holds the ball's first places too: a blob mostly
            # off its green has moved.
            continue
        candidates.append(_Candidate(label, area, np.array([x + 0.5 * (w - 1), y + 0.5 * (h - 1)])))
    return candidates


class SceneDetector:
    """The scene detector of any number of cameras, by camera id: each camera's green background
    outlives throws (``reset`` forgets the tracks only), its track follows the ball in a window.

    With no track, the largest moving green blob is the ball (before the throw is seen, the
    moving candidates are the hypotheses); with one, the candidate of a plausible size nearest
    the predicted position, in the window first, else in the whole image.
    """

    def __init__(
        self,
        tracking: TrackerConfig | None = TrackerConfig(),
        threshold: GreenThreshold = GreenThreshold(),
        config: SceneConfig = SceneConfig(),
    ) -> None:
        self.threshold, self.config = threshold, config
        self._tracks = BallTracker(tracking, threshold)
        self._backgrounds: dict[str, GreenBackground] = {}

    def reset(self) -> None:
        """A new throw: the tracks are forgotten, the backgrounds kept."""
        self._tracks.reset()

    def background(self, camera_id: str) -> GreenBackground:
        """``camera_id``'s green background (a new one for a camera not seen yet)."""
        if camera_id not in self._backgrounds:
            self._backgrounds[camera_id] = GreenBackground(self.config.background)
        return self._backgrounds[camera_id]

    def detect(self, camera_id: str, t_s: float, pixels: np.ndarray) -> Tracked:
        """The ball in ``camera_id``'s frame captured at ``t_s`` (None: not found), then the frame
        learnt by the camera's background (but where the ball was found)."""
        if pixels.ndim != 3 or pixels.shape[2] != 3 or pixels.dtype != np.uint8:
            raise ValueError(f"expected an (h, w, 3) uint8 image, got {pixels.shape} {pixels.dtype}")
        background = self.background(camera_id)
        self._tracks.forget_past(camera_id, t_s)
        found, windowed, rim = None, False, None
        if background.ready:
            predicted = self._tracks.prediction(camera_id, t_s)
            window = None if predicted is None else search_window(*predicted, pixels.shape)
            if window is not None:
                blobs = find_blobs(pixels, self.threshold, window)
                found, rim = self._search(camera_id, pixels, blobs, predicted, windowed=True)
                windowed = found is not None
            if found is None:
                found, rim = self._search(
                    camera_id, pixels, find_blobs(pixels, self.threshold), predicted, windowed=False
                )
        background.update(pixels, keep_out=rim)
        if found is not None:
            self._tracks.record(camera_id, t_s, found)
        return Tracked(found, windowed)

    def _search(
        self, camera_id: str, pixels: np.ndarray, blobs: Blobs, predicted, *, windowed: bool
    ) -> tuple[SceneDetection | None, PixelBox | None]:
        """The ball among ``blobs`` and its rim box, or (None, None)."""
        candidates = moving_candidates(pixels, blobs, self.background(camera_id), self.threshold, windowed=windowed)
        if not candidates:
            return None, None
        expected_px = self._tracks.radius_px(camera_id)
        if expected_px is not None:
            ratio = self.config.size_ratio
            candidates = [c for c in candidates if 1.0 / ratio <= math.sqrt(c.area / math.pi) / expected_px <= ratio]
            if not candidates:
                return None, None
        if predicted is None:
            best = max(candidates, key=lambda c: c.area)  # the first so large, on a tie
        else:
            centre = np.asarray(predicted[0], dtype=float)
            best = min(candidates, key=lambda c: float(np.hypot(*(c.uv - centre))))
        rim, blob = blob_rim(blobs, best.label, pixels.shape)
        patch = pixels[rim.r0 : rim.r1, rim.c0 : rim.c1]
        weight = coverage_weights(patch, blob)
        uv, radius_px, smear = fit_smear(weight, rim.r0, rim.c0)
        if radius_px < self.config.min_radius_px:
            return None, None
        smear = self._oriented(camera_id, uv, smear)
        return SceneDetection(uv, best.area, radius_px, smear, len(candidates)), rim

    def _oriented(self, camera_id: str, uv: np.ndarray, smear: Smear) -> Smear:
        """``smear`` pointing the way the ball went since the camera's last detection."""
        last = self._tracks.last_uv(camera_id)
        if last is None:
            return smear
        if float(np.dot(uv - np.asarray(last), smear.direction)) < 0.0:
            return Smear(smear.length_px, -smear.direction)
        return smear
