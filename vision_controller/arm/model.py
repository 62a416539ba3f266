"""The controller's own description of the arm: OPW geometry, limits, base pose, IK branch, gripper.

The parameters and where they come from: ``docs/robot.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "ANY_BRANCH",
    "FRONT_NOFLIP",
    "ArmGeometry",
    "ArmLimits",
    "ArmModel",
    "IKBranch",
    "GRIPPER",
    "GripperSpec",
    "IRB2000",
    "IRB2000_LIMITS",
    "R_WORLD_TOOL_GRASP",
    "T_WORLD_BASE",
    "grasp_pose_world",
]


@dataclass(frozen=True)
class ArmGeometry:
    """OPW parameters in metres and joint ranges in radians (ranges as 6-tuples).

    ``c1`` shoulder height, ``a1`` its forward offset from joint 1's axis, ``c2`` upper arm,
    ``c3`` forearm to the wrist centre, ``a2`` wrist line above the elbow axis at home, ``b``
    lateral offset, ``c4`` wrist centre to flange, ``tool_length`` flange to grasp point.
    """

    a1: float
    a2: float
    b: float
    c1: float
    c2: float
    c3: float
    c4: float
    tool_length: float
    q_min: tuple[float, ...]
    q_max: tuple[float, ...]

    def __post_init__(self) -> None:
        for name in ("q_min", "q_max"):
            value = tuple(float(v) for v in np.asarray(getattr(self, name), dtype=float).ravel())
            if len(value) != 6:
                raise ValueError(f"ArmGeometry.{name}: expected 6 joint values, got {len(value)}")
            object.__setattr__(self, name, value)
        if any(lo >= hi for lo, hi in zip(self.q_min, self.q_max)):
            raise ValueError(f"ArmGeometry: q_min {self.q_min} not below q_max {self.q_max}")


# ASEA/ABB IRB 2000 as modelled in MRcore (github.com/mhernando/MRCore,
# src/sim/manipulators/aseairb2000sim.cpp): link lengths, and joint ranges
# +-180, +-100, +-60, +-200, +-120, +-200 deg. The 300 mm gripper is thesis 6.3's.
IRB2000 = ArmGeometry(
    a1=0.0,
    a2=0.125,
    b=0.0,
    c1=0.78,
    c2=0.71,
    c3=0.85,
    c4=0.15,
    tool_length=0.30,
    q_min=tuple(np.deg2rad([-180.0, -100.0, -60.0, -200.0, -120.0, -200.0])),
    q_max=tuple(np.deg2rad([180.0, 100.0, 60.0, 200.0, 120.0, 200.0])),
)


@dataclass(frozen=True)
class ArmLimits:
    """The robot controller's per-joint limits (rad/s, rad/s^2, rad/s^3), as 6-tuples."""

    velocity_rad_s: tuple[float, ...]
    acceleration_rad_s2: tuple[float, ...]
    jerk_rad_s3: tuple[float, ...]

    def __post_init__(self) -> None:
        for name in ("velocity_rad_s", "acceleration_rad_s2", "jerk_rad_s3"):
            value = tuple(float(v) for v in np.asarray(getattr(self, name), dtype=float).ravel())
            if len(value) != 6 or not all(np.isfinite(v) and v > 0 for v in value):
                raise ValueError(f"ArmLimits.{name}: expected 6 positive values, got {value}")
            object.__setattr__(self, name, value)


# The datasheet the controller plans with (the same numbers as the real cell's interpolator,
# docs/robot.md): MRcore's axis speeds 150 150 150 360 360 450 deg/s; accelerations 12 12 12 30 30
# 40 rad/s^2 and jerks ten times those, stated assumptions for an arm of this class.
_ACCELERATION_RAD_S2 = (12.0, 12.0, 12.0, 30.0, 30.0, 40.0)
IRB2000_LIMITS = ArmLimits(
    velocity_rad_s=tuple(np.deg2rad([150.0, 150.0, 150.0, 360.0, 360.0, 450.0])),
    acceleration_rad_s2=_ACCELERATION_RAD_S2,
    jerk_rad_s3=tuple(10.0 * a for a in _ACCELERATION_RAD_S2),
)


@dataclass(frozen=True)
class GripperSpec:
    """The 300 mm gripper's datasheet, in the tool (TCP) frame: z the approach axis, the ball
    coming in along -z; the TCP is where the ball's centre sits when it rests on the palm.

    Two finger paddles along +-y_tool reach from the palm face (``palm_z_m``) to ``finger_tip_z_m``;
    ``finger_width_m`` wide along x_tool; their inner faces at +-``open_half_gap_m`` open and
    +-``closed_half_gap_m`` shut, ``stroke_s`` after the close command's start time.
    """

    palm_z_m: float = -0.030
    finger_tip_z_m: float = 0.070
    finger_width_m: float = 0.080
    open_half_gap_m: float = 0.065
    closed_half_gap_m: float = 0.029
    stroke_s: float = 0.060


GRIPPER = GripperSpec()

# Thesis 3.1, robot_Rt: base at (-4, 0, 0) turned 25 degrees clockwise seen from above; the printed
# 4-digit rotation is Rz(-25 deg), which we use exactly.
_YAW = np.deg2rad(-25.0)
T_WORLD_BASE = np.array(
    [
        [np.cos(_YAW), -np.sin(_YAW), 0.0, -4.0],
        [np.sin(_YAW), np.cos(_YAW), 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
T_WORLD_BASE.setflags(write=False)

# Thesis 6.3, the gripper Rt: tool z (approach) along world +x, facing the incoming ball;
# tool x down.
R_WORLD_TOOL_GRASP = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
R_WORLD_TOOL_GRASP.setflags(write=False)


@dataclass(frozen=True)
class IKBranch:
    """Which IK branch to accept: front/back, elbow up/down, wrist noflip/flip (``docs/robot.md``).

    ``None`` accepts either side of that choice.
    """

    front: bool | None = True
    elbow_up: bool | None = True
    noflip: bool | None = True

    def accepts(self, other: IKBranch) -> bool:
        """Whether the fully specified branch ``other`` is one of those this one accepts."""
        return all(
            want is None or want == got
            for want, got in (
                (self.front, other.front),
                (self.elbow_up, other.elbow_up),
                (self.noflip, other.noflip),
            )
        )

    @property
    def specified(self) -> bool:
        """Whether every choice is made (no ``None``)."""
        return None not in (self.front, self.elbow_up, self.noflip)


FRONT_NOFLIP = IKBranch()  # the thesis's invkin2400(..., front, noflip, ...)
ANY_BRANCH = IKBranch(front=None, elbow_up=None, noflip=None)


def _rows(T: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in np.asarray(T, dtype=float))


@dataclass(frozen=True)
class ArmModel:
    """The arm a plan is made for: its geometry and joint ranges, the robot controller's limits,
    the base's pose in the world (``T_world_base`` rows) and the IK branch commanded."""

    geometry: ArmGeometry = IRB2000
    limits: ArmLimits = IRB2000_LIMITS
    T_world_base_rows: tuple[tuple[float, ...], ...] = _rows(T_WORLD_BASE)
    branch: IKBranch = FRONT_NOFLIP

    def __post_init__(self) -> None:
        rows = _rows(self.T_world_base_rows)
        if np.shape(rows) != (4, 4) or not np.all(np.isfinite(rows)):
            raise ValueError(f"ArmModel.T_world_base_rows: expected a finite 4x4 transform, got {rows}")
        if not self.branch.specified:
            raise ValueError(f"ArmModel.branch: expected a fully specified IK branch, got {self.branch}")
        object.__setattr__(self, "T_world_base_rows", rows)

    @property
    def T_world_base(self) -> np.ndarray:
        """The base's pose in the world, shape (4, 4)."""
        return np.array(self.T_world_base_rows)

    @property
    def T_base_world(self) -> np.ndarray:
        return np.linalg.inv(self.T_world_base)


def grasp_pose_world(p_world) -> np.ndarray:
    """The thesis 6.3 grasp pose: the grasp point at a world point, tool z along world +x.

    Parameters
    ----------
    p_world : array-like, shape (3,)
        Grasp point, world frame, m.

    Returns
    -------
    T_world_tool : ndarray, shape (4, 4)

    Raises
    ------
    ValueError
        If ``p_world`` does not have shape (3,).
    """
    p = np.asarray(p_world, dtype=float)
    if p.shape != (3,):
        raise ValueError(f"grasp_pose_world: expected p_world of shape (3,), got {p.shape}")
    T_world_tool = np.eye(4)
    T_world_tool[:3, :3] = R_WORLD_TOOL_GRASP
    T_world_tool[:3, 3] = p
    return T_world_tool
