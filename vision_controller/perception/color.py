"""Feature point extraction (thesis 5.1): the green ball by chromaticity, its coverage-weighted
centroid (``docs/catcher.md``, colour detector)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = [
    "BallDetection",
    "Blobs",
    "GreenThreshold",
    "PixelBox",
    "ball_detection",
    "blob_rim",
    "coverage_weights",
    "detect_ball",
    "find_blobs",
    "green_margin",
    "largest_blob",
    "segment_green",
]


@dataclass(frozen=True)
class GreenThreshold:
    min_green: int = 60  # darker than this is shadow, not ball
    min_margin: int = 40  # green must exceed red and blue by this much
    min_pixels: int = 4  # fewer is a speck, not a ball

    def __post_init__(self) -> None:
        if not 0 <= self.min_green <= 255:
            raise ValueError(f"min_green must be in 0..255, got {self.min_green}")
        # A margin of 0 or less would let grey (and any colour with green on top) pass as ball.
        if not 1 <= self.min_margin <= 255:
            raise ValueError(f"min_margin must be in 1..255, got {self.min_margin}")
        if self.min_pixels < 1:
            raise ValueError(f"min_pixels must be >= 1, got {self.min_pixels}")


_RIM_PX = 2  # how far outside the blob partly covered rim pixels are looked for
_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))  # scipy.ndimage's default structure
_SQUARE_3 = np.ones((3, 3), np.uint8)
_SQUARE_5 = np.ones((5, 5), np.uint8)


@dataclass(frozen=True)
class BallDetection:
    uv: np.ndarray  # (2,) sub-pixel centroid, pixel-centre coordinates
    pixels: int


@dataclass(frozen=True)
class PixelBox:
    """Rows ``r0 <= v < r1`` and columns ``c0 <= u < c1`` of an image."""

    r0: int
    r1: int
    c0: int
    c1: int


@dataclass(frozen=True, eq=False)
class Blobs:
    """The green blobs (8-connected components) found in ``box`` of an image.

    ``labels`` (box rows, box columns) int32: 0 background, k blob k. ``stats`` (n + 1, 5) int32:
    OpenCV's [x, y, width, height, area] per label, row 0 the background, x and y in image pixels.
    """

    box: PixelBox
    labels: np.ndarray
    stats: np.ndarray

    @property
    def count(self) -> int:
        return len(self.stats) - 1


def _check_image(pixels: np.ndarray) -> None:
    if pixels.ndim != 3 or pixels.shape[2] != 3 or pixels.dtype != np.uint8:
        raise ValueError(f"expected an (h, w, 3) uint8 image, got {pixels.shape} {pixels.dtype}")


def green_margin(pixels: np.ndarray, threshold: GreenThreshold = GreenThreshold()) -> np.ndarray:
    """(h, w) uint8: each pixel's green margin g - max(r, b, min_green - min_margin), clamped at 0.

    It is >= ``threshold.min_margin`` exactly where the pixel looks like the ball (g >= min_green,
    g - r and g - b >= min_margin): min_margin >= 1, so a difference clamped at 0 never passes. The
    result is a strided view into a fresh array, writable.

    Computed on each row's interleaved bytes, so no channel is copied out and nothing is widened:
    at byte 3u of a row, ``max(row[3u], row[3u + 2])`` is max(r, b) of pixel u and ``row[3u + 1]``
    its green.
    """
    h, w = pixels.shape[:2]
    rows = pixels.reshape(h, 3 * w)  # a view whenever each row's pixels are contiguous
    rb = cv2.max(rows[:, :-2], rows[:, 2:])
    cv2.max(rb, max(threshold.min_green - threshold.min_margin, 0), dst=rb)
    margin = cv2.subtract(rows[:, 1:-1], rb)
    # The bytes at 3u + 1 and 3u + 2 mix neighbouring pixels' channels: keep only 3u.
    return margin[:, ::3]


def _green_mask(pixels: np.ndarray, threshold: GreenThreshold) -> np.ndarray:
    """(h, w) uint8, 1 where the pixel looks like the ball."""
    margin = np.ascontiguousarray(green_margin(pixels, threshold))
    return cv2.threshold(margin, threshold.min_margin - 1, 1, cv2.THRESH_BINARY)[1]


def segment_green(pixels: np.ndarray, threshold: GreenThreshold = GreenThreshold()) -> np.ndarray:
    """Binary mask (h, w) bool of the pixels that look like the ball."""
    _check_image(pixels)
    return _green_mask(pixels, threshold).view(bool)


def _label(mask: np.ndarray, box: PixelBox) -> Blobs:
    _, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    stats[:, cv2.CC_STAT_LEFT] += box.c0
    stats[:, cv2.CC_STAT_TOP] += box.r0
    return Blobs(box, labels, stats)


def find_blobs(pixels: np.ndarray, threshold: GreenThreshold = GreenThreshold(), box: PixelBox | None = None) -> Blobs:
    """The green blobs in ``box`` of the image, or in the whole image when ``box`` is None.

    With ``box``, a blob touching the box's edge may continue outside it. Without, only the box
    bounding every green pixel is labelled (the same blobs, numbered in the same order: OpenCV scans
    rows in pairs, so that box starts on a row of the image's parity).
    """
    _check_image(pixels)
    if box is not None:
        return _label(_green_mask(pixels[box.r0 : box.r1, box.c0 : box.c1], threshold), box)
    mask = _green_mask(pixels, threshold)
    x, y, w, h = cv2.boundingRect(mask)
    if w == 0:
        return Blobs(PixelBox(0, 0, 0, 0), np.zeros((0, 0), np.int32), np.zeros((1, 5), np.int32))
    box = PixelBox(y - y % 2, y + h, x, x + w)
    return _label(np.ascontiguousarray(mask[box.r0 : box.r1, box.c0 : box.c1]), box)


def largest_blob(blobs: Blobs) -> int | None:
    """Label of the largest blob (the first so numbered, on a tie), None if there is none."""
    if blobs.count == 0:
        return None
    return 1 + int(np.argmax(blobs.stats[1:, cv2.CC_STAT_AREA]))


def ball_detection(
    pixels: np.ndarray, blobs: Blobs, label: int, threshold: GreenThreshold = GreenThreshold()
) -> BallDetection | None:
    """The ball as blob ``label`` of ``blobs`` shows it, or None for a speck or a ball cut by the image.

    A blob touching the image border is a ball cut by the frame; its centroid would be pulled
    inward, so it counts as a lost sample rather than a wrong one. The blob must lie wholly in
    ``blobs.box`` (true of every blob of a whole-image search).
    """
    x, y, w, h, area = blobs.stats[label].tolist()
    if area < threshold.min_pixels:
        return None
    height, width = pixels.shape[:2]
    if x == 0 or y == 0 or x + w == width or y + h == height:
        return None
    rim, blob = blob_rim(blobs, label, (height, width))
    return BallDetection(
        uv=_coverage_centroid(pixels[rim.r0 : rim.r1, rim.c0 : rim.c1], blob, rim.r0, rim.c0), pixels=area
    )


def blob_rim(blobs: Blobs, label: int, shape: tuple[int, ...]) -> tuple[PixelBox, np.ndarray]:
    """The box of blob ``label`` grown by the 2 px rim the coverage weights look at (cut to an image
    of ``shape``), and the blob's (h, w) bool mask in it. The blob must lie wholly in ``blobs.box``."""
    x, y, w, h, _ = blobs.stats[label].tolist()
    height, width = shape[:2]
    r0, r1 = max(y - _RIM_PX, 0), min(y + h + _RIM_PX, height)
    c0, c1 = max(x - _RIM_PX, 0), min(x + w + _RIM_PX, width)
    blob = np.zeros((r1 - r0, c1 - c0), bool)
    b = blobs.box
    rows, cols = slice(max(r0, b.r0), min(r1, b.r1)), slice(max(c0, b.c0), min(c1, b.c1))
    blob[rows.start - r0 : rows.stop - r0, cols.start - c0 : cols.stop - c0] = (
        blobs.labels[rows.start - b.r0 : rows.stop - b.r0, cols.start - b.c0 : cols.stop - b.c0] == label
    )
    return PixelBox(r0, r1, c0, c1), blob


def detect_ball(pixels: np.ndarray, threshold: GreenThreshold = GreenThreshold()) -> BallDetection | None:
    """Centroid of the largest green blob, or None when the ball is not (wholly) in view."""
    blobs = find_blobs(pixels, threshold)
    best = largest_blob(blobs)
    return None if best is None else ball_detection(pixels, blobs, best, threshold)


def _coverage_centroid(pixels: np.ndarray, blob: np.ndarray, r0: int, c0: int) -> np.ndarray:
    """Coverage-weighted centroid of ``blob`` in the box ``pixels`` whose top-left pixel is (c0, r0).

    The very values of the float formulation with scipy.ndimage that tests/controller/test_color_detector.py keeps as
    the reference, a few times faster on a ball's box: the margins g - max(r, b) are taken on the
    interleaved bytes and clamped at 0, which changes no weight (the blob's pixels are green, so
    their margins are positive; a negative margin's weight is clipped to 0 either way); OpenCV's
    erosion with a 4-connected cross and a 0 border is scipy's default; a maximum filter's reflected
    border only repeats pixels already inside its window; and the weights, in [0, 1], are masked by
    multiplying and raised to 1 inside by a maximum, as the reference assigns them.
    """
    weight = coverage_weights(pixels, blob)
    h, w = blob.shape
    total = weight.sum()
    return np.array(
        [(weight * np.arange(c0, c0 + w)).sum() / total, (weight * np.arange(r0, r0 + h)[:, None]).sum() / total]
    )


def coverage_weights(pixels: np.ndarray, blob: np.ndarray) -> np.ndarray:
    """(h, w) float64 in [0, 1]: how much of each pixel of the box ``pixels`` the ball of ``blob``
    (h, w) bool covers; 1 inside the blob, its green margin against that of the nearest fully covered
    pixels on the rim up to 2 px outside, 0 beyond (``_coverage_centroid``)."""
    h, w = blob.shape
    rows = pixels.reshape(h, 3 * w)
    margin = cv2.subtract(rows[:, 1:-1], cv2.max(rows[:, :-2], rows[:, 2:]))[:, ::3]
    blob_u8 = blob.view(np.uint8)
    interior = cv2.erode(blob_u8, _CROSS, borderType=cv2.BORDER_CONSTANT, borderValue=0).view(bool)
    # The margin a fully covered pixel would show here: that of the nearest inner pixels.
    full = cv2.dilate(np.where(interior, margin, 0), _SQUARE_5)
    full = np.where(full > 0, full, cv2.dilate(np.where(blob, margin, 0), _SQUARE_3))
    weight = np.minimum(margin / np.maximum(full, 1), 1.0)  # in [0, 1]: the margins are >= 0
    weight *= cv2.dilate(blob_u8, _CROSS, iterations=_RIM_PX)  # 0 beyond the blob grown by the rim
    np.maximum(weight, interior, out=weight)  # 1 inside it
    return weight
