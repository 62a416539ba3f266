"""Finding the ball in an image."""

# the scene detector's background: where each camera's room is green
from .background import BackgroundConfig, GreenBackground

# the colour detector: the green ball's centroid
from .color import (
    BallDetection,
    Blobs,
    GreenThreshold,
    PixelBox,
    ball_detection,
    blob_rim,
    coverage_weights,
    detect_ball,
    find_blobs,
    green_margin,
    largest_blob,
    segment_green,
)

# the gripper's coloured markers near where they are predicted
from .markers import MarkerConfig, MarkerDetections, MarkerStatus, detect_markers, marker_score

# the scene detector: the ball among the green things that move
from .scene import SceneConfig, SceneDetection, SceneDetector, Smear, fit_smear, moving_candidates

# the robot-held calibration target: the green blob nearest where it is expected
from .target import detect_target

# the tracking window: look where the ball is predicted
from .tracking import BallTracker, Tracked, TrackerConfig, detect_ball_in_window, search_window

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
    "BackgroundConfig",
    "GreenBackground",
    "SceneConfig",
    "SceneDetection",
    "SceneDetector",
    "Smear",
    "fit_smear",
    "moving_candidates",
    "BallTracker",
    "Tracked",
    "TrackerConfig",
    "detect_ball_in_window",
    "search_window",
    "detect_target",
    "MarkerConfig",
    "MarkerDetections",
    "MarkerStatus",
    "detect_markers",
    "marker_score",
]
