"""Finding the ball in an image."""

# the colour detector: the green ball's centroid
from .color import (
    BallDetection,
    Blobs,
    GreenThreshold,
    PixelBox,
    ball_detection,
    detect_ball,
    find_blobs,
    green_margin,
    largest_blob,
    segment_green,
)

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
    "detect_ball",
    "find_blobs",
    "green_margin",
    "largest_blob",
    "segment_green",
    "BallTracker",
    "Tracked",
    "TrackerConfig",
    "detect_ball_in_window",
    "search_window",
    "detect_target",
]
