"""The cell as numbers: layout, profiles, throws and windows."""

# where the robot, the cameras and the catch plane are
from .layout import (
    BALL_RADIUS_M,
    BALL_RGBA,
    CAMERA_IDS,
    CAMERA_K,
    CAMERA_RATE_HZ,
    CAMERA_SIZE,
    CATCH_PLANE_X_M,
    CATCH_RADIUS_M,
    GRAVITY_M_S2,
    T_WORLD_BASE,
    T_WORLD_CAMERA,
    nearest_rotation,
)

# the thesis's lab and the real cell as one set of switches
from .profile import (
    DEFAULT_PROFILE,
    DRAG_CD_SPREAD,
    HOME_Q_DEG,
    REAL_LATENCY_S,
    REAL_PHYSICS_HZ,
    THESIS_PHYSICS_HZ,
    CellConfig,
    Profile,
)

# throws in the thesis's parametrisation, and windows
from .throws import (
    EXTENDED_WINDOW,
    STANDARD_WINDOW,
    WINDOWS,
    CatchWindow,
    Throw,
    Window,
    crossing,
    generate_throws,
    load_throws,
    position,
    seen_whole,
    velocity,
)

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
    "EXTENDED_WINDOW",
    "STANDARD_WINDOW",
    "WINDOWS",
    "CatchWindow",
    "Throw",
    "Window",
    "crossing",
    "generate_throws",
    "load_throws",
    "position",
    "seen_whole",
    "velocity",
    "DEFAULT_PROFILE",
    "DRAG_CD_SPREAD",
    "HOME_Q_DEG",
    "CellConfig",
    "Profile",
    "REAL_LATENCY_S",
    "REAL_PHYSICS_HZ",
    "THESIS_PHYSICS_HZ",
]
