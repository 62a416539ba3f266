"""Visual servoing: the gripper seen by the cameras, and each camera's place learnt from it."""

# the gripper's markers where the kinematics put them, and its pose from their images
# each camera's correction, learnt online from the markers
from .correction import (
    CorrectionConfig,
    CorrectionUpdate,
    PoseCorrection,
    corrected_intrinsics,
    corrected_projection,
    lens_projection,
    split_projection,
    update_correction,
)
from .gripper_pose import ToolPose, marker_points, project_points, projection_jacobian, rotation, skew, solve_tool_pose

# each camera's time offset, learnt from the moving arm's markers
from .time_offset import TimeOffsetConfig, TimeOffsetEstimate, TimeOffsetLearner

__all__ = [
    "ToolPose",
    "marker_points",
    "project_points",
    "projection_jacobian",
    "rotation",
    "skew",
    "solve_tool_pose",
    "CorrectionConfig",
    "CorrectionUpdate",
    "PoseCorrection",
    "corrected_intrinsics",
    "corrected_projection",
    "lens_projection",
    "split_projection",
    "update_correction",
    "TimeOffsetConfig",
    "TimeOffsetEstimate",
    "TimeOffsetLearner",
]
