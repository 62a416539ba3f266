"""The robot-held calibration target (the green ball in the gripper) in an image: the green blob
nearest where the target is expected, its coverage-weighted centroid (docs/calibration.md)."""

from __future__ import annotations

import cv2
import numpy as np

from vision_controller.perception.color import BallDetection, GreenThreshold, ball_detection, find_blobs
from vision_controller.perception.tracking import search_window

__all__ = ["detect_target"]


def detect_target(
    pixels: np.ndarray, uv_expected, half_px: float, threshold: GreenThreshold = GreenThreshold()
) -> BallDetection | None:
    """The target near ``uv_expected`` = (u, v): the green blob in the square of half side
    ``half_px`` around it whose box centre is nearest it, or None when there is none, it is a
    speck, or it is cut by the image or the square (its centroid would be pulled inward).

    Another green thing in view (a mug on a bench) is passed over unless it is nearer the
    expected pixel than the target.
    """
    box = search_window(uv_expected, half_px, pixels.shape)
    if box is None:
        return None
    blobs = find_blobs(pixels, threshold, box)
    if blobs.count == 0:
        return None
    x, y, w, h = (blobs.stats[1:, k].astype(float) for k in range(4))
    centre = np.column_stack([x + (w - 1) / 2.0, y + (h - 1) / 2.0])
    label = 1 + int(np.argmin(np.linalg.norm(centre - np.asarray(uv_expected, dtype=float), axis=1)))
    bx, by, bw, bh = blobs.stats[label, : cv2.CC_STAT_AREA].tolist()
    height, width = pixels.shape[:2]
    cut_by_box = (bx == box.c0 > 0) or (by == box.r0 > 0) or (bx + bw == box.c1 < width) or (by + bh == box.r1 < height)
    return None if cut_by_box else ball_detection(pixels, blobs, label, threshold)
