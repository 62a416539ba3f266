"""The lab's cameras: pinhole models, rendering, measurement noise."""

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
]
