"""A lab, not a void, as data: the floor's and walls' textures (seeded images), a bench with a green
object that is not the ball, a swinging cable in view during throws, and each throw's lighting.

The world makes the bodies; this module only says what and where they are. The layout and its
reasons: docs/cameras.md.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from enum import Enum, auto

import cv2
import numpy as np

from world_server.cell.layout import GRAVITY_M_S2

__all__ = [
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

_TEXTURE_STREAM, _LIGHTING_STREAM, _CABLE_STREAM = 41, 42, 43


class TextureKind(Enum):
    """What a surface is made of."""

    CONCRETE = auto()  # the floor
    PLASTER = auto()  # the walls


@dataclass(frozen=True)
class Box:
    """A box: centre and half extents in the world frame (axis-aligned), m; colour RGBA 0..1 (white
    leaves a texture's colours as they are)."""

    center_m: tuple[float, float, float]
    half_extents_m: tuple[float, float, float]
    rgba: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)


@dataclass(frozen=True)
class Cylinder:
    """An upright cylinder: centre, radius and height, m; colour RGBA 0..1."""

    center_m: tuple[float, float, float]
    radius_m: float
    height_m: float
    rgba: tuple[float, float, float, float]


@dataclass(frozen=True)
class Surface:
    """A textured slab of the room (floor or wall) and what it is made of."""

    box: Box
    kind: TextureKind


# The room: the cameras stand at x = +1 looking along -x, the robot at x = -4; the back wall behind
# the robot is in both cameras' view, the side walls at the edges of their fields.
SURFACES = (
    Surface(Box((-2.5, 0.0, -0.005), (5.0, 3.5, 0.005)), TextureKind.CONCRETE),
    Surface(Box((-7.0, 0.0, 1.5), (0.05, 3.5, 1.5)), TextureKind.PLASTER),
    Surface(Box((-2.5, 3.5, 1.5), (5.0, 0.05, 1.5)), TextureKind.PLASTER),
    Surface(Box((-2.5, -3.5, 1.5), (5.0, 0.05, 1.5)), TextureKind.PLASTER),
)
# A grey bench beside the flight, in camera 2's view (cam3 sees it too), out of the ball's path.
BENCH = Box((-3.2, 1.0, 0.375), (0.4, 0.3, 0.375), (0.45, 0.42, 0.40, 1.0))
# A green mug on it: the ball's colour, a round top, the ball's size.
GREEN_OBJECT = Cylinder((-3.1, 0.9, 0.80), 0.04, 0.10, (0.05, 0.85, 0.10, 1.0))


@dataclass(frozen=True)
class SwingingCable:
    """A cable hanging from ``pivot_m`` with a weight at its end, swinging as a simple pendulum about
    the horizontal ``swing_axis``: angle ``amplitude_rad * sin(2 pi t / period + phase_rad)``.

    Attributes
    ----------
    pivot_m : (float, float, float)
        Where it hangs from, world frame, m.
    length_m, radius_m : float
        The cable's length and radius.
    amplitude_rad : float
        The swing's amplitude.
    phase_rad : float
        The swing's phase at t = 0 (drawn per throw, ``cable_for_throw``).
    swing_axis : (float, float, float)
        The unit axis it swings about, world frame.
    rgba : (float, float, float, float)
    """

    pivot_m: tuple[float, float, float] = (-5.5, -0.5, 2.8)
    length_m: float = 1.6
    radius_m: float = 0.015
    amplitude_rad: float = float(np.deg2rad(25.0))
    phase_rad: float = 0.0
    swing_axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    rgba: tuple[float, float, float, float] = (0.15, 0.15, 0.17, 1.0)

    @property
    def period_s(self) -> float:
        """The small-swing period of a simple pendulum, 2 pi sqrt(L / g)."""
        return 2.0 * math.pi * math.sqrt(self.length_m / GRAVITY_M_S2)

    def angle_rad(self, t_s: float) -> float:
        """The cable's angle from the vertical at time ``t_s``."""
        return self.amplitude_rad * math.sin(2.0 * math.pi * t_s / self.period_s + self.phase_rad)

    def pose_at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The cable's centre (3,) and orientation ``q_xyzw`` (4,) at time ``t_s``, for a cylinder whose
        axis is its local z (PyBullet's)."""
        half = 0.5 * self.angle_rad(t_s)
        axis = np.asarray(self.swing_axis, dtype=float)
        q_xyzw = np.append(axis * math.sin(half), math.cos(half))
        return 0.5 * (np.asarray(self.pivot_m) + self.end_at(t_s)), q_xyzw

    def end_at(self, t_s: float) -> np.ndarray:
        """Where the cable's weighted end is at time ``t_s``, world frame (3,)."""
        theta = self.angle_rad(t_s)
        axis = np.asarray(self.swing_axis, dtype=float)
        down = np.array([0.0, 0.0, -self.length_m])
        # Rodrigues for a vector perpendicular to the (horizontal) axis.
        swung = down * math.cos(theta) + np.cross(axis, down) * math.sin(theta)
        return np.asarray(self.pivot_m) + swung


# Behind the robot, against the back wall: in both cameras' view, behind the ball's flight.
CABLE = SwingingCable()


def cable_for_throw(seed: int, throw_id: int, cable: SwingingCable = CABLE) -> SwingingCable:
    """The cable of one throw: its swing's phase drawn uniformly, so each throw sees it elsewhere."""
    rng = np.random.default_rng([_CABLE_STREAM, seed, throw_id])
    return dataclasses.replace(cable, phase_rad=float(rng.uniform(0.0, 2.0 * math.pi)))


@dataclass(frozen=True)
class LightingConfig:
    """How the light changes from throw to throw (assumptions: doors, daylight, people in the way).

    Parameters
    ----------
    level_spread : float
        The light level is drawn uniformly in 1 +- this (e.g. 0.3: +-30 %).
    direction_spread_rad : float
        The light's direction is drawn within this angle of straight overhead.
    """

    level_spread: float = 0.3
    direction_spread_rad: float = float(np.deg2rad(30.0))

    def __post_init__(self) -> None:
        if not 0.0 <= self.level_spread < 1.0:
            raise ValueError(f"level_spread must be in [0, 1), got {self.level_spread}")
        if not 0.0 <= self.direction_spread_rad < math.pi / 2:
            raise ValueError(f"direction_spread_rad must be in [0, pi/2), got {self.direction_spread_rad}")


@dataclass(frozen=True, eq=False)
class Lighting:
    """One throw's light: its level relative to the reference (the sensor's ``lighting``) and the unit
    direction from the scene toward it, world frame (PyBullet's ``lightDirection``)."""

    level: float
    direction_world: np.ndarray


def throw_lighting(config: LightingConfig, seed: int, throw_id: int) -> Lighting:
    """One throw's lighting, drawn from its own stream: the level uniform in 1 +- the spread, the
    direction uniform over the cap of directions within the spread of overhead."""
    rng = np.random.default_rng([_LIGHTING_STREAM, seed, throw_id])
    level = float(rng.uniform(1.0 - config.level_spread, 1.0 + config.level_spread))
    cos_tilt = rng.uniform(math.cos(config.direction_spread_rad), 1.0)  # uniform on the cap's area
    azimuth = rng.uniform(0.0, 2.0 * math.pi)
    sin_tilt = math.sqrt(1.0 - cos_tilt * cos_tilt)
    direction = np.array([sin_tilt * math.cos(azimuth), sin_tilt * math.sin(azimuth), cos_tilt])
    return Lighting(level, direction)


def _value_noise(rng: np.random.Generator, size: tuple[int, int], cells: int) -> np.ndarray:
    """Smooth noise (H, W) in about -1..1: a random grid of ``cells`` across, cubic-interpolated."""
    w, h = size
    grid = rng.uniform(-1.0, 1.0, (max(2, cells * h // w), cells)).astype(np.float32)
    return cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)


def texture(kind: TextureKind, cell_seed: int, size: tuple[int, int] = (512, 512)) -> np.ndarray:
    """A surface's texture, an (H, W, 3) RGB uint8 image of ``size`` = (width, height), seeded by the
    cell (the room is built once): greys with a warm tint, never green.

    CONCRETE: mottled grey at three scales, dark speckles and seams every fifth of the texture (1 m
    slabs when it spans 5 m); PLASTER: off-white with a faint mottle and the joints of wall panels.
    """
    w, h = size
    if w < 16 or h < 16:
        raise ValueError(f"texture size must be at least 16x16 px, got {size}")
    rng = np.random.default_rng([_TEXTURE_STREAM, cell_seed, kind.value])
    if kind is TextureKind.CONCRETE:
        base, tint = 118.0, np.array([1.03, 1.0, 0.95], np.float32)
        mottle = 16 * _value_noise(rng, size, 6) + 9 * _value_noise(rng, size, 24) + 5 * _value_noise(rng, size, 96)
        shade = base + mottle - 60.0 * (rng.random((h, w)) < 0.004)
        seam_px = max(w // 5, 2)
    else:
        base, tint = 200.0, np.array([1.0, 0.98, 0.94], np.float32)
        shade = base + 6 * _value_noise(rng, size, 8) + 3 * _value_noise(rng, size, 64)
        seam_px = max(w // 4, 2)
    shade = shade.astype(np.float32)
    shade[:, ::seam_px] -= 35.0
    if kind is TextureKind.CONCRETE:
        shade[::seam_px, :] -= 35.0
    rgb = shade[..., None] * tint
    return np.clip(np.rint(rgb), 0, 255).astype(np.uint8)
