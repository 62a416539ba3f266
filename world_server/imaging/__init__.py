"""The lab's cameras: pinhole models, rendering, measurement noise."""

# a ChArUco calibration board as a camera sees it
from .board import (
    BOARD_DICTIONARY,
    BOARD_MARKER_M,
    BOARD_SQUARE_M,
    BOARD_SQUARES,
    PixelRays,
    board_corners_px,
    board_poses,
    make_board,
    pixel_rays,
    render_board,
)

# pinhole cameras through PyBullet's renderer
from .cameras import PinholeCamera, opengl_projection, opengl_view

# measurement noise on what the cameras deliver
from .noise import FrameNoise, NoiseConfig, add_pixel_noise

# a camera's frame over a cached still background
from .rendering import BALL_SUPERSAMPLING, FrameRenderer, arm_box, ball_confined

__all__ = [
    "PinholeCamera",
    "opengl_projection",
    "opengl_view",
    "BALL_SUPERSAMPLING",
    "FrameRenderer",
    "arm_box",
    "ball_confined",
    "FrameNoise",
    "NoiseConfig",
    "add_pixel_noise",
    "BOARD_DICTIONARY",
    "BOARD_MARKER_M",
    "BOARD_SQUARE_M",
    "BOARD_SQUARES",
    "PixelRays",
    "board_corners_px",
    "board_poses",
    "make_board",
    "pixel_rays",
    "render_board",
]
