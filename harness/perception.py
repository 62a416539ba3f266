"""Per-frame perception judged from the world's camera truth, which the controller never sees: its
detections (the per-frame trace's centroids) against the ball's true image (docs/report.md, "detection")."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from protocol.conventions import CAMERA_IDS

from .rundata import ThrowRecord

__all__ = ["MATCH_RADIUS_PX", "detection_summary"]

# A detection farther than this from the ball's true image centre is not the ball (a false detection):
# about the radius of the ball's image near the catch plane, plus its blur.
MATCH_RADIUS_PX = 8.0


def detection_summary(records: Iterable[ThrowRecord]) -> dict | None:
    """Recall, false detections per frame and centroid error over every camera frame the controller
    judged (a frame pair it traced) that has camera truth; None when no frame has any (ideal cameras).

    A frame whose ball is wholly in view counts toward recall, found if a detection lies within
    ``MATCH_RADIUS_PX`` of the true centre; any detection farther than that (or with the ball behind
    the camera) is false; one near a partly visible ball is neither.
    """
    frames = visible = found = false = 0
    errors: list[float] = []
    for record in records:
        truth = {(t.frame, t.camera_id): t for t in record.camera_truth}
        if not truth:
            continue
        for trace in record.traces:
            for cam in CAMERA_IDS:
                true = truth.get((trace.frame, cam))
                if true is None:
                    continue
                frames += 1
                uv = getattr(trace, f"uv_{cam}")
                distance = None if uv is None or true.uv is None else float(np.linalg.norm(uv - true.uv))
                near = distance is not None and distance <= MATCH_RADIUS_PX
                if true.in_view:
                    visible += 1
                    if near:
                        found += 1
                        errors.append(distance)
                if uv is not None and not near:
                    false += 1
    if frames == 0:
        return None
    return {
        "frames": frames,
        "visible": visible,
        "found": found,
        "false": false,
        "recall": found / visible if visible else None,
        "false_per_frame": false / frames,
        "centroid_error_px": {
            "median": float(np.median(errors)) if errors else None,
            "p99": float(np.percentile(errors, 99)) if errors else None,
        },
        "match_radius_px": MATCH_RADIUS_PX,
    }
