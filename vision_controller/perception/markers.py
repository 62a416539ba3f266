"""The gripper's coloured markers in an image: each one by its colour's chromaticity in a window
around its predicted pixel, its coverage-weighted centroid and uncertainty (``docs/servo.md``)."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import cv2
import numpy as np

from vision_controller.perception.tracking import search_window

__all__ = ["MarkerConfig", "MarkerDetections", "MarkerStatus", "detect_markers", "marker_score"]


class MarkerStatus(enum.Enum):
    """What the search for one marker found."""

    FOUND = "found"
    OUTSIDE = "outside"  # its window is not in the image
    NOT_FOUND = "not-found"  # nothing of its colour near the prediction
    CUT = "cut"  # its blob reaches the window's or the image's edge (the centroid would be pulled)
    SIZE = "size"  # its blob is far smaller or larger than the marker's image (occluded, or not it)
    AMBIGUOUS = "ambiguous"  # two blobs of its colour near the prediction


@dataclass(frozen=True)
class MarkerConfig:
    """How markers are searched and weighed.

    A pixel's colour is measured as its chromaticity offset from grey, ``(rgb - mean) / (r + g + b +
    dark_dn)`` (a ratio, so exposure and the light's level change it little); its ``score`` for a
    marker is the projection on the marker colour's own offset, 1 for the marker's colour, 0 for
    grey, with the part across that direction counted against it.
    """

    margin_px: float = 6.0  # the window's half side beyond the marker's radius
    dark_dn: float = 30.0  # keeps the ratio of dark, noisy pixels near 0
    min_score: float = 0.45  # a pixel this like the marker's colour is the marker's
    across_weight: float = 2.0  # how much a colour off the marker's direction costs its score
    min_fill: float = 0.35  # the blob's coverage over the marker's predicted disc, at least
    max_fill: float = 3.0  # and at most (a disc blurred over a few px grows)
    ambiguous_ratio: float = 0.3  # a second blob this heavy against the first makes it ambiguous
    sigma_floor_px: float = 0.15  # a complete marker's centroid error (shading, the mosaic)

    def __post_init__(self) -> None:
        for name in ("margin_px", "dark_dn", "min_score", "across_weight", "min_fill", "max_fill", "sigma_floor_px"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if not self.min_fill < self.max_fill:
            raise ValueError(f"min_fill {self.min_fill} must be below max_fill {self.max_fill}")
        if not 0.0 < self.ambiguous_ratio <= 1.0:
            raise ValueError(f"ambiguous_ratio must be in (0, 1], got {self.ambiguous_ratio}")


@dataclass(frozen=True, eq=False)
class MarkerDetections:
    """One image searched for N markers, slot = marker: ``uv`` (N, 2) raw image pixels and
    ``sigma_px`` (N,) their 1-sigma error per axis (NaN where not found), ``status`` (N,) why."""

    uv: np.ndarray
    sigma_px: np.ndarray
    status: tuple[MarkerStatus, ...]

    @property
    def found(self) -> np.ndarray:
        """(N,) bool, the markers found."""
        return np.array([s is MarkerStatus.FOUND for s in self.status], dtype=bool)


def _direction(color_rgb: np.ndarray) -> np.ndarray:
    """A colour's (3,) chromaticity offset from grey, ``(rgb - mean) / (r + g + b)``."""
    return (color_rgb - color_rgb.mean()) / max(float(color_rgb.sum()), 1.0)


def marker_score(pixels: np.ndarray, color_rgb, dark_dn: float = 30.0, across_weight: float = 2.0) -> np.ndarray:
    """(h, w) float32: how much each pixel of ``pixels`` (h, w, 3) uint8 looks like ``color_rgb`` (3,).

    1 for the colour itself (whatever its brightness, up to ``dark_dn``), 0 for grey, about the
    covered share for a pixel the marker covers partly; negative for other colours.
    """
    if pixels.ndim != 3 or pixels.shape[2] != 3 or pixels.dtype != np.uint8:
        raise ValueError(f"expected an (h, w, 3) uint8 image, got {pixels.shape} {pixels.dtype}")
    color = np.asarray(color_rgb, dtype=np.float32)
    if color.shape != (3,) or not np.all(np.isfinite(color)) or np.ptp(color) < 1.0:
        raise ValueError(f"expected a coloured (not grey) RGB triple, got {color_rgb!r}")
    target = _direction(color)
    norm2 = float(target @ target)
    p = pixels.astype(np.float32)
    # Per pixel: r + g + b, the projection on the target, and |rgb|^2 (cv2.transform: one pass each).
    sums = cv2.transform(p, np.array([[1, 1, 1], (target / norm2).tolist()], np.float32))
    total, along = sums[..., 0], sums[..., 1]
    square = cv2.transform(p * p, np.ones((1, 3), np.float32))
    scale = 1.0 / (total + np.float32(dark_dn))
    along *= scale
    # |offset from grey|^2 = |rgb|^2 - total^2 / 3, scaled like the projection
    offset2 = (square - total * total / np.float32(3.0)) * (scale * scale)
    across = np.sqrt(np.maximum(offset2 / np.float32(norm2) - along * along, 0.0))
    return along - np.float32(across_weight) * across


def detect_markers(
    pixels: np.ndarray,
    *,
    uv_predicted: np.ndarray,
    colors_rgb: np.ndarray,
    radius_px: np.ndarray,
    margin_px: np.ndarray | None = None,
    config: MarkerConfig = MarkerConfig(),
) -> MarkerDetections:
    """Find each of N markers near where it is predicted in ``pixels``.

    Only a square around each prediction is looked at (half side: the marker's radius plus
    ``config.margin_px``), so the cost is a few small windows, whatever the image.

    Parameters
    ----------
    pixels : ndarray, shape (h, w, 3), uint8
        The camera's image (raw: distorted, as it came).
    uv_predicted : array-like, shape (N, 2)
        Where each marker's centre is expected in that image, pixels (column, row).
    colors_rgb : array-like, shape (N, 3)
        Each marker's colour, 0..255.
    radius_px : array-like, shape (N,)
        Each marker's expected image radius, pixels.
    margin_px : array-like, shape (N,), optional
        Each window's half side beyond the radius (default: ``config.margin_px``): how far off
        the prediction may be.
    config : MarkerConfig

    Returns
    -------
    MarkerDetections
        Per marker its sub-pixel centroid, its uncertainty and its status.

    Raises
    ------
    ValueError
        If the shapes disagree, or a value is not finite.
    """
    uv_predicted = np.asarray(uv_predicted, dtype=float)
    colors_rgb = np.asarray(colors_rgb, dtype=float)
    radius_px = np.asarray(radius_px, dtype=float)
    n = len(uv_predicted)
    if uv_predicted.shape != (n, 2) or colors_rgb.shape != (n, 3) or radius_px.shape != (n,):
        raise ValueError(
            f"expected uv_predicted (N, 2), colors_rgb (N, 3), radius_px (N,), got {uv_predicted.shape},"
            f" {colors_rgb.shape}, {radius_px.shape}"
        )
    if not (np.all(np.isfinite(uv_predicted)) and np.all(np.isfinite(radius_px)) and np.all(radius_px > 0)):
        raise ValueError("uv_predicted and radius_px must be finite, radius_px > 0")
    margin_px = (
        np.full(n, config.margin_px) if margin_px is None else np.broadcast_to(np.asarray(margin_px, float), (n,))
    )
    uv = np.full((n, 2), np.nan)
    sigma = np.full(n, np.nan)
    status = []
    for i in range(n):
        found, s = _detect_one(pixels, uv_predicted[i], colors_rgb[i], float(radius_px[i]), float(margin_px[i]), config)
        if s is MarkerStatus.FOUND:
            uv[i], sigma[i] = found
        status.append(s)
    return MarkerDetections(uv, sigma, tuple(status))


def _detect_one(
    pixels: np.ndarray, uv0: np.ndarray, color: np.ndarray, radius_px: float, margin_px: float, config: MarkerConfig
) -> tuple[tuple[np.ndarray, float] | None, MarkerStatus]:
    box = search_window(uv0, radius_px + margin_px, pixels.shape)
    if box is None:
        return None, MarkerStatus.OUTSIDE
    score = marker_score(pixels[box.r0 : box.r1, box.c0 : box.c1], color, config.dark_dn, config.across_weight)
    mask = (score >= config.min_score).astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if count <= 1:
        return None, MarkerStatus.NOT_FOUND
    weight = np.clip(score, 0.0, 1.0)
    masses = np.bincount(labels.ravel(), weights=weight.ravel(), minlength=count)[1:]
    order = np.argsort(masses)[::-1]
    best = 1 + int(order[0])
    if count > 2 and masses[order[1]] >= config.ambiguous_ratio * masses[order[0]]:
        return None, MarkerStatus.AMBIGUOUS
    x, y, w, h, _ = stats[best].tolist()
    height, width = score.shape
    if x == 0 or y == 0 or x + w == width or y + h == height:
        return None, MarkerStatus.CUT
    # The blob and its 1 px rim, where the marker covers pixels partly: their scores over the
    # surroundings' (a tinted room scores a little) are the coverage.
    blob = cv2.dilate((labels == best).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    # (the mean of the rest, each clipped below the threshold: a cheap robust level)
    rest = ~blob
    ground = float(np.clip(score[rest], 0.0, config.min_score).mean()) if rest.any() else 0.0
    ground = min(ground, 0.5 * config.min_score)
    w_blob = np.where(blob, np.clip((score - ground) / (1.0 - ground), 0.0, 1.0), 0.0)
    mass = float(w_blob.sum())
    fill = mass / (math.pi * radius_px**2)
    if not config.min_fill <= fill <= config.max_fill:
        return None, MarkerStatus.SIZE
    rows, cols = np.nonzero(w_blob)
    wts = w_blob[rows, cols]
    uv = np.array([box.c0 + (wts * cols).sum() / mass, box.r0 + (wts * rows).sum() / mass])
    # A marker partly hidden has its centroid pulled by up to its radius times the share hidden.
    sigma = math.hypot(config.sigma_floor_px, radius_px * max(0.0, 1.0 - fill) / 2.0)
    return (uv, sigma), MarkerStatus.FOUND
