"""The lab of thesis chapter 3 as numbers: where the robot, the cameras and the catch plane are, the
thesis's camera poses converted once to OpenCV's axes (docs/world.md, "Frames and the cameras")."""

from __future__ import annotations

import numpy as np

from protocol.conventions import CAMERA_IDS

__all__ = [
    "BALL_RADIUS_M",
    "BALL_RGBA",
    "CAMERA_IDS",
    "CAMERA_K",
    "CAMERA_RATE_HZ",
    "CAMERA_SIZE",
    "CATCH_PLANE_X_M",
    "CATCH_RADIUS_M",
    "GRAVITY_M_S2",
    "T_WORLD_BASE",
    "T_WORLD_CAMERA",
    "nearest_rotation",
]

GRAVITY_M_S2 = 9.82  # thesis eq. 3
BALL_RADIUS_M = 0.03  # thesis 3.3
BALL_RGBA = (0.0, 1.0, 0.0, 1.0)  # the green ball of thesis 3.3
CATCH_PLANE_X_M = -3.0  # thesis 6.2: X_P = -3, 1 m in front of the robot
CATCH_RADIUS_M = 0.02  # ball centre within this of the grasp point at the crossing = caught
CAMERA_RATE_HZ = 30.0
CAMERA_SIZE = (320, 240)  # width, height in pixels


def nearest_rotation(m: np.ndarray) -> np.ndarray:
    """The rotation matrix nearest (Frobenius) to a 3x3 matrix ``m``."""
    m = np.asarray(m, dtype=float)
    if m.shape != (3, 3):
        raise ValueError(f"expected a 3x3 matrix, got shape {m.shape}")
    u, _, vt = np.linalg.svd(m)
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] *= -1
        r = u @ vt
    return r


def _pose(r: np.ndarray, t) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = r
    pose[:3, 3] = t
    return _read_only(pose)


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)  # the lab's constants: no caller can change them for every other
    return a


# Thesis 3.1, robot_Rt: the robot base at (-4, 0, 0), turned 25 degrees clockwise seen from above.
# Its printed rotation is Rz(-25 deg) to 4 digits; we use the exact angle.
_YAW = np.deg2rad(-25.0)
T_WORLD_BASE = _pose(
    np.array(
        [
            [np.cos(_YAW), -np.sin(_YAW), 0.0],
            [np.sin(_YAW), np.cos(_YAW), 0.0],
            [0.0, 0.0, 1.0],
        ]
    ),
    [-4.0, 0.0, 0.0],
)

# Thesis 3.2, cam2_transform / cam3_transform, in the virtual world's OpenGL-style convention.
_THESIS_CAMERA_TRANSFORM = {
    "cam2": np.array(
        [
            [0.2065, 0.0, 0.9785, 1.0],
            [0.9785, 0.0, -0.2065, -0.5],
            [0.0, 1.0, 0.0, 1.0],
        ]
    ),
    "cam3": np.array(
        [
            [-0.2533, 0.0, 0.9674, 1.0],
            [0.9674, 0.0, 0.2533, 0.5],
            [0.0, 1.0, 0.0, 1.0],
        ]
    ),
}
_GL_TO_CV = np.diag([1.0, -1.0, -1.0])

T_WORLD_CAMERA = {
    cam: _pose(nearest_rotation(rt[:, :3]) @ _GL_TO_CV, rt[:, 3]) for cam, rt in _THESIS_CAMERA_TRANSFORM.items()
}

# Thesis 3.2, cam2_K / cam3_K (pixels, for 320x240 images).
CAMERA_K = {
    "cam2": _read_only(np.array([[456.2578, 0.0, 175.5991], [0.0, 485.4411, 113.8451], [0.0, 0.0, 1.0]])),
    "cam3": _read_only(np.array([[629.6043, 0.0, 194.6277], [0.0, 657.8963, 152.6292], [0.0, 0.0, 1.0]])),
}
