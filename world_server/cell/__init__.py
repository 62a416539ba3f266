"""The cell as numbers: layout, profiles, throws and windows; the cell as built and its clutter."""

# the cell as built: the drawing plus one build's seeded errors, and its lenses
from .as_built import DEFAULT_CELL_SEED, AsBuiltCell, BuildTolerance, CameraError, build_cell, rotation_from_vector

# a lab, not a void: textures, a bench with a green object, a swinging cable, each throw's light
from .clutter import (
    BENCH,
    CABLE,
    GREEN_OBJECT,
    SURFACES,
    Box,
    Cylinder,
    Lighting,
    LightingConfig,
    Surface,
    SwingingCable,
    TextureKind,
    cable_for_throw,
    texture,
    throw_lighting,
)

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
from .profile import DRAG_CD_SPREAD, HOME_Q_DEG, REAL_LATENCY_S, REAL_PHYSICS_HZ, THESIS_PHYSICS_HZ, CellConfig, Profile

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
    "DRAG_CD_SPREAD",
    "HOME_Q_DEG",
    "CellConfig",
    "Profile",
    "REAL_LATENCY_S",
    "REAL_PHYSICS_HZ",
    "THESIS_PHYSICS_HZ",
    "DEFAULT_CELL_SEED",
    "AsBuiltCell",
    "BuildTolerance",
    "CameraError",
    "build_cell",
    "rotation_from_vector",
    "BENCH",
    "CABLE",
    "GREEN_OBJECT",
    "SURFACES",
    "Box",
    "Cylinder",
    "Lighting",
    "LightingConfig",
    "Surface",
    "SwingingCable",
    "TextureKind",
    "cable_for_throw",
    "texture",
    "throw_lighting",
]
