"""Tracking: search a window where the ball is predicted, falling back to the whole image unless the
window proves it found the full-frame centroid (``docs/catcher.md``, tracking window)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vision_controller.perception.color import (
    BallDetection,
    GreenThreshold,
    PixelBox,
    ball_detection,
    detect_ball,
    find_blobs,
    green_margin,
)

__all__ = ["BallTracker", "Tracked", "TrackerConfig", "detect_ball_in_window", "search_window"]

# The outside check samples every 4th row: about as fast as any other step on 320 x 240 frames
# (rows are read in place; the columns it then needs, few, are gathered).
_ROW_STEP = 4


@dataclass(frozen=True)
class TrackerConfig:
    """How large a window is searched around the predicted ball position."""

    # The blob reaches about one area-equivalent radius from its centroid, its rim pixels a
    # little beyond, and it grows as the ball approaches.
    radius_factor: float = 1.5
    # Constant velocity misses the image-plane acceleration: by up to a third of a frame's step on
    # the lab's throws, more after a lost frame.
    motion_fraction: float = 0.5
    margin_px: float = 3.0

    def __post_init__(self) -> None:
        for name in ("radius_factor", "motion_fraction", "margin_px"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")


@dataclass(frozen=True)
class Tracked:
    """One camera's detection and which search found it (the scene detector's ``SceneDetection``
    has the same ``uv`` and ``pixels``)."""

    detection: BallDetection | None
    windowed: bool  # True: found in the tracking window; False: the whole image was searched


def search_window(uv, half_px: float, shape: tuple[int, ...]) -> PixelBox | None:
    """The square of half side ``half_px`` around pixel ``uv`` = (u, v), cut to an image of ``shape``
    (h, w, ...); None if nothing of it is in the image."""
    u, v = (float(x) for x in uv)
    if not (math.isfinite(u) and math.isfinite(v) and math.isfinite(half_px)):
        raise ValueError(f"window centre and size must be finite, got {uv} and {half_px}")
    h, w = shape[:2]
    r0, r1 = max(math.floor(v - half_px), 0), min(math.ceil(v + half_px) + 1, h)
    c0, c1 = max(math.floor(u - half_px), 0), min(math.ceil(u + half_px) + 1, w)
    if r0 >= r1 or c0 >= c1:
        return None
    return PixelBox(r0, r1, c0, c1)


def _green_outside(pixels: np.ndarray, window: PixelBox, area: int, threshold: GreenThreshold) -> bool:
    """Whether a pixel outside ``window`` on every ``_ROW_STEP``-th row or on every k-th column,
    k = (area - 1) // (_ROW_STEP - 1) + 1, looks green: always, if a blob of ``area`` pixels or
    more lies wholly outside the window."""
    k = (area - 1) // (_ROW_STEP - 1) + 1
    m = threshold.min_margin
    rows = green_margin(pixels[::_ROW_STEP], threshold)
    rows[-(-window.r0 // _ROW_STEP) : -(-window.r1 // _ROW_STEP), window.c0 : window.c1] = 0
    if rows.max() >= m:
        return True
    columns = green_margin(pixels.take(range(0, pixels.shape[1], k), axis=1), threshold)  # a fast gather
    columns[window.r0 : window.r1, -(-window.c0 // k) : -(-window.c1 // k)] = 0
    return bool(columns.max() >= m)


def detect_ball_in_window(
    pixels: np.ndarray, window: PixelBox, threshold: GreenThreshold = GreenThreshold()
) -> BallDetection | None:
    """``detect_ball(pixels)``, found from ``window`` of the image; None when the window cannot tell
    (no ball there, a blob cut by the window, a tie, or room outside for a blob as large).

    A detection returned here equals the full-frame one bit for bit (see the module docstring).
    """
    blobs = find_blobs(pixels, threshold, window)
    # Plain Python on the few rows of stats: cheaper than numpy's per-call cost.
    stats = blobs.stats.tolist()[1:]
    if not stats:
        return None
    for x, y, w, h, _ in stats:
        if x == window.c0 or y == window.r0 or x + w == window.c1 or y + h == window.r1:
            return None
    areas = [s[4] for s in stats]
    largest = max(areas)
    if largest < threshold.min_pixels or areas.count(largest) > 1:
        return None
    if _green_outside(pixels, window, largest, threshold):
        return None
    return ball_detection(pixels, blobs, 1 + areas.index(largest), threshold)


@dataclass
class _Track:
    """One camera's last two detections (time, centroid (u, v)) and the last one's size."""

    t_s: list[float] = field(default_factory=list)
    uv: list[tuple[float, float]] = field(default_factory=list)
    radius_px: float = 0.0


class BallTracker:
    """Per-throw tracking state of any number of cameras, by camera id.

    ``config`` None searches every frame whole (the same results, for comparison). A frame whose
    time is not after the camera's last detection starts a new track (a new throw).
    """

    def __init__(self, config: TrackerConfig | None = TrackerConfig(), threshold: GreenThreshold = GreenThreshold()):
        self.config = config
        self.threshold = threshold
        self._tracks: dict[str, _Track] = {}

    def reset(self) -> None:
        self._tracks.clear()

    def forget_past(self, camera_id: str, t_s: float) -> None:
        """Drop ``camera_id``'s track if ``t_s`` is not after its last detection (a new throw)."""
        track = self._tracks.get(camera_id)
        if track is not None and t_s <= track.t_s[-1]:
            del self._tracks[camera_id]

    def last_uv(self, camera_id: str) -> tuple[float, float] | None:
        """Where ``camera_id``'s track last saw the ball, None without a track."""
        track = self._tracks.get(camera_id)
        return None if track is None else track.uv[-1]

    def radius_px(self, camera_id: str) -> float | None:
        """The area-equivalent radius of ``camera_id``'s last detection, None without a track."""
        track = self._tracks.get(camera_id)
        return None if track is None else track.radius_px

    def prediction(
        self, camera_id: str, t_s: float, predicted_uv: np.ndarray | None = None
    ) -> tuple[tuple[float, float], float] | None:
        """Where the ball is expected in ``camera_id``'s frame at ``t_s`` and the half side of the
        window to search around it, px; None: no prediction (search the whole image).

        ``predicted_uv`` replaces the constant-velocity prediction (it needs one detection, for
        the ball's size and the displacement the window must allow for); a non-finite one is no
        prediction.
        """
        track = self._tracks.get(camera_id)
        if self.config is None or track is None or t_s <= track.t_s[-1]:
            return None
        u, v = track.uv[-1]
        if predicted_uv is None:
            if len(track.t_s) < 2:
                return None
            (t0, t1), (u0, v0) = track.t_s, track.uv[0]
            scale = (t_s - t1) / (t1 - t0)
            du, dv = (u - u0) * scale, (v - v0) * scale
        else:
            du, dv = float(predicted_uv[0]) - u, float(predicted_uv[1]) - v
        c = self.config
        half_px = c.radius_factor * track.radius_px + c.motion_fraction * math.hypot(du, dv) + c.margin_px
        if not (math.isfinite(u + du) and math.isfinite(v + dv) and math.isfinite(half_px)):
            return None  # a prediction gone wrong (a caller's NaN): search the whole image
        return (u + du, v + dv), half_px

    def window(
        self, camera_id: str, t_s: float, shape: tuple[int, ...], predicted_uv: np.ndarray | None = None
    ) -> PixelBox | None:
        """Where to look in ``camera_id``'s frame at ``t_s`` (``prediction``'s square cut to an image
        of ``shape``); None: search the whole image."""
        predicted = self.prediction(camera_id, t_s, predicted_uv)
        return None if predicted is None else search_window(*predicted, shape)

    def detect(self, camera_id: str, t_s: float, pixels: np.ndarray, predicted_uv: np.ndarray | None = None) -> Tracked:
        """The ball in ``camera_id``'s frame captured at ``t_s``: in the window if it is provably
        there, else by the full-frame search (the same centroid either way)."""
        self.forget_past(camera_id, t_s)
        window = self.window(camera_id, t_s, pixels.shape, predicted_uv)
        detection = None if window is None else detect_ball_in_window(pixels, window, self.threshold)
        tracked = (
            Tracked(detection, True) if detection is not None else Tracked(detect_ball(pixels, self.threshold), False)
        )
        if tracked.detection is not None:
            self.record(camera_id, t_s, tracked.detection)
        return tracked

    def record(self, camera_id: str, t_s: float, detection: BallDetection) -> None:
        """``detection`` (any result with ``uv`` and ``pixels``) found in ``camera_id``'s frame at
        ``t_s``, after the camera's last: the next windows follow it."""
        track = self._tracks.get(camera_id)
        if track is None:
            track = self._tracks[camera_id] = _Track()
        track.t_s = [*track.t_s[-1:], float(t_s)]
        track.uv = [*track.uv[-1:], (float(detection.uv[0]), float(detection.uv[1]))]
        track.radius_px = math.sqrt(detection.pixels / math.pi)
