"""The controller's model of the arm: geometry, kinematics, branch choice, motion and grasp."""

# isort: off
# the arm's description: geometry, limits, base pose, IK branch, gripper
from .model import (
    ANY_BRANCH,
    FRONT_NOFLIP,
    GRIPPER,
    IRB2000,
    IRB2000_LIMITS,
    R_WORLD_TOOL_GRASP,
    T_WORLD_BASE,
    ArmGeometry,
    ArmLimits,
    ArmModel,
    GripperSpec,
    IKBranch,
    grasp_pose_world,
)

# closed-form forward and inverse kinematics
from .kinematics import (
    COS_SLACK,
    R_BASE_TOOL_HOME,
    SINGULAR_SIN_Q5,
    elbow_psi,
    forward,
    forward_many,
    inverse,
    joint_vector,
    wrap_to_pi,
    wrist_in_arm_plane,
)

# choosing the joints to command among the IK branches
from .ik_selection import (
    NO_SOLUTION_IN_BRANCH,
    NO_SOLUTION_ON_ARM_BRANCH,
    NO_SOLUTION_WITHIN_LIMITS,
    OK,
    UNREACHABLE,
    IKResult,
    branch_of,
    select,
    solve,
    solve_many,
    within_limits,
)

# how the arm moves under the commands sent (jerk-limited model)
from .motion import CommandedMotion, JointState

# how the gripper meets the ball: pose, timing, uncertainty
from .grasp import approach_pose_world, approach_poses_world, close_time, meeting, meeting_uncertainty, meetings

# isort: on

__all__ = [
    "ANY_BRANCH",
    "FRONT_NOFLIP",
    "GRIPPER",
    "IRB2000",
    "IRB2000_LIMITS",
    "R_WORLD_TOOL_GRASP",
    "T_WORLD_BASE",
    "ArmGeometry",
    "ArmLimits",
    "ArmModel",
    "GripperSpec",
    "IKBranch",
    "grasp_pose_world",
    "COS_SLACK",
    "R_BASE_TOOL_HOME",
    "SINGULAR_SIN_Q5",
    "elbow_psi",
    "forward",
    "forward_many",
    "inverse",
    "joint_vector",
    "wrap_to_pi",
    "wrist_in_arm_plane",
    "NO_SOLUTION_IN_BRANCH",
    "NO_SOLUTION_ON_ARM_BRANCH",
    "NO_SOLUTION_WITHIN_LIMITS",
    "OK",
    "UNREACHABLE",
    "IKResult",
    "branch_of",
    "select",
    "solve",
    "solve_many",
    "within_limits",
    "CommandedMotion",
    "JointState",
    "approach_pose_world",
    "approach_poses_world",
    "close_time",
    "meeting",
    "meeting_uncertainty",
    "meetings",
]
