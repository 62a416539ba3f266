"""What happens to a cell after its calibration, for a controller that corrects online to survive: a
knocked camera, a moved robot base, an arm whose kinematics differ from its model (docs/world.md,
"Disturbances"); seeded, parsed from the world's switches."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from protocol.conventions import CAMERA_IDS

__all__ = [
    "JOINT_OFFSET_RAD",
    "UPPER_ARM_ERROR_M",
    "ArmError",
    "CameraKnock",
    "Disturbances",
    "arm_error",
    "base_shift_m",
    "knock_transform",
    "parse_knock",
]

UPPER_ARM_ERROR_M = 0.001  # the kinematic error's link length: ~1 mm
JOINT_OFFSET_RAD = math.radians(0.1)  # and its joint offset, ~0.1 deg
_MAX_KNOCK_MM, _MAX_KNOCK_DEG, _MAX_SHIFT_MM = 200.0, 10.0, 200.0  # beyond: no knock, a rebuild
_KNOCK_STREAM, _BASE_STREAM, _ARM_STREAM = 60, 61, 62


@dataclass(frozen=True)
class CameraKnock:
    """From throw ``throw_id`` on, camera ``camera_id``'s true pose is moved by ``offset_mm`` and
    turned by ``rotation_deg`` (directions seeded, ``knock_transform``)."""

    camera_id: str
    throw_id: int
    offset_mm: float
    rotation_deg: float

    def __post_init__(self) -> None:
        if self.camera_id not in CAMERA_IDS:
            raise ValueError(f"knock: camera must be one of {', '.join(CAMERA_IDS)}, got {self.camera_id!r}")
        if isinstance(self.throw_id, bool) or not isinstance(self.throw_id, int) or self.throw_id < 0:
            raise ValueError(f"knock: throw must be an int >= 0, got {self.throw_id!r}")
        for name, value, top in (("MM", self.offset_mm, _MAX_KNOCK_MM), ("DEG", self.rotation_deg, _MAX_KNOCK_DEG)):
            if not (math.isfinite(value) and 0.0 <= value <= top):
                raise ValueError(f"knock: {name} must be in [0, {top:g}], got {value!r}")


def parse_knock(text: str) -> CameraKnock:
    """``CAM:THROW:MM:DEG`` (e.g. ``cam2:10:10:0.5``) as a CameraKnock; ValueError saying what is wrong."""
    parts = str(text).split(":")
    if len(parts) != 4:
        raise ValueError(f"knock: expected CAM:THROW:MM:DEG (e.g. cam2:10:10:0.5), got {text!r}")
    cam, throw, mm, deg = parts
    try:
        throw_id = int(throw)
    except ValueError:
        raise ValueError(f"knock: THROW must be an int >= 0, got {throw!r}") from None
    try:
        offset_mm, rotation_deg = float(mm), float(deg)
    except ValueError:
        raise ValueError(f"knock: MM and DEG must be numbers, got {mm!r} and {deg!r}") from None
    return CameraKnock(cam, throw_id, offset_mm, rotation_deg)


@dataclass(frozen=True)
class ArmError:
    """The world's arm against the drawing (and the controller's model): its upper arm longer by
    ``upper_arm_m`` and each joint's zero turned by ``joint_offsets_rad`` (6,)."""

    upper_arm_m: float = 0.0
    joint_offsets_rad: tuple[float, ...] = (0.0,) * 6


@dataclass(frozen=True)
class Disturbances:
    """The disturbances of a run: camera ``knocks``, the robot base shifted by ``base_shift_mm``
    in the floor plane, and the arm's ``kinematic_error``; none by default."""

    knocks: tuple[CameraKnock, ...] = ()
    base_shift_mm: float = 0.0
    kinematic_error: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.base_shift_mm) and 0.0 <= self.base_shift_mm <= _MAX_SHIFT_MM):
            raise ValueError(f"base shift must be in [0, {_MAX_SHIFT_MM:g}] mm, got {self.base_shift_mm!r}")
        if len({k.camera_id for k in self.knocks}) != len(self.knocks):
            raise ValueError("knock: at most one knock per camera")

    @property
    def any(self) -> bool:
        return bool(self.knocks) or self.base_shift_mm > 0.0 or self.kinematic_error


def _unit(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=n)
    return v / np.linalg.norm(v)


def knock_transform(knock: CameraKnock, seed: int) -> np.ndarray:
    """``T_camera_knocked`` (4, 4): the knocked camera's pose in its pose before the knock, the
    offset and the rotation axis drawn uniformly over directions (run ``seed``, the camera)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng([_KNOCK_STREAM, seed, CAMERA_IDS.index(knock.camera_id)])
    offset, axis = _unit(rng, 3), _unit(rng, 3)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(math.radians(knock.rotation_deg) * axis).as_matrix()
    T[:3, 3] = 1e-3 * knock.offset_mm * offset
    return T


def base_shift_m(shift_mm: float, cell_seed: int) -> np.ndarray:
    """The base's true offset (3,), world frame, m: ``shift_mm`` in a direction of the floor plane
    drawn from the cell seed (zero when ``shift_mm`` is 0)."""
    rng = np.random.default_rng([_BASE_STREAM, cell_seed])
    angle = rng.uniform(0.0, 2.0 * math.pi)
    return 1e-3 * shift_mm * np.array([math.cos(angle), math.sin(angle), 0.0])


def arm_error(cell_seed: int) -> ArmError:
    """The cell's arm's kinematic error: the upper arm ``UPPER_ARM_ERROR_M`` longer or shorter and
    one of joints 2, 3 off by ``JOINT_OFFSET_RAD`` either way (signs and joint from the cell seed)."""
    rng = np.random.default_rng([_ARM_STREAM, cell_seed])
    signs = rng.choice([-1.0, 1.0], 2)
    offsets = [0.0] * 6
    offsets[int(rng.integers(1, 3))] = float(signs[1] * JOINT_OFFSET_RAD)
    return ArmError(float(signs[0] * UPPER_ARM_ERROR_M), tuple(offsets))
