"""The lab's cameras: pinhole models, rendering, measurement noise, and the real-camera model."""

# the ball's free flight at any instant, for exposures between physics steps
from .ball_path import BallPath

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

# each real camera's views of the board, on demand
from .board_views import BoardViews

# which camera model the world renders through, and its parts' switches
from .camera_model import DEFAULT_EXPOSURE_S, CameraMode, CameraModelConfig, ShutterMode, Switch, check_camera_values

# pinhole cameras through PyBullet's renderer
from .cameras import PinholeCamera, opengl_projection, opengl_view

# Brown-Conrady lens distortion of points and of frames
from .distortion import LensRemap, distort_image, distort_normalized, distort_pixels, lens_remap, undistort_pixels

# exposure blur from sub-frame renders
from .exposure import average_subframes, smear_length_px, subframe_count, subframe_instants, sweep_region

# a cluttered room's still background: the room once, the arm laid over it by depth
from .layered_background import LayeredBackground

# measurement noise on what the cameras deliver
from .noise import FrameNoise, NoiseConfig, add_pixel_noise

# a camera's frame over a cached still background
from .rendering import BALL_SUPERSAMPLING, FrameRenderer, arm_box, ball_confined

# a colour sensor as the EMVA 1288 linear model
from .sensor import SensorConfig, ShotNoise, demosaic, expose, mosaic, sensor_image, sensor_rng, standard_normal

# free-running shutters and the host's stamps
from .shutter import CameraClock, ShutterConfig, draw_clocks, stamp_rng

__all__ = [
    "BoardViews",
    "BallPath",
    "DEFAULT_EXPOSURE_S",
    "CameraMode",
    "CameraModelConfig",
    "ShutterMode",
    "Switch",
    "check_camera_values",
    "LayeredBackground",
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
    "SensorConfig",
    "ShotNoise",
    "demosaic",
    "expose",
    "mosaic",
    "sensor_image",
    "sensor_rng",
    "standard_normal",
    "LensRemap",
    "distort_image",
    "distort_normalized",
    "distort_pixels",
    "lens_remap",
    "undistort_pixels",
    "average_subframes",
    "smear_length_px",
    "subframe_count",
    "subframe_instants",
    "sweep_region",
    "CameraClock",
    "ShutterConfig",
    "draw_clocks",
    "stamp_rng",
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
