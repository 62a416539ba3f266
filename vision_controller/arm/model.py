"""The controller's own description of the arm, as the thesis's invkin2400.m carried one.

The controller never imports ``world_server``; tests cross-check these numbers against the world's
URDF. Geometry follows the ortho-parallel (OPW) parameters of Brandstötter, Angerer and Hofbaur
(2014), measured in the ABB home pose (see ``docs/robot.md``):

- ``c1`` shoulder (joint 2) height above the floor, ``a1`` its forward offset from joint 1's axis;
- ``c2`` upper arm, joint 2 to joint 3, vertical at home;
- ``c3`` forearm, from the elbow along the wrist line to the wrist centre, horizontal at home;
- ``a2`` height of the wrist line above the elbow axis at home (positive = above, as on ABB arms;
  opw_kinematics writes the same arm with a negative ``a2`` because its zero pose is upright);
- ``b`` lateral offset of the wrist line from the arm plane;
- ``c4`` wrist centre to the flange; ``tool_length`` flange to the grasp point along tool z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "ArmGeometry",
    "ArmLimits",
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
    """OPW parameters in metres and joint ranges in radians (ranges as 6-tuples)."""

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
