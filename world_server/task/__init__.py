"""The task: one throw step by step, and its judging."""

# the arm following commands through the latency and the interpolator
from .arm_drive import ArmDrive

# the calibration task's session: the arm holding the ball
from .calibration import (
    BOARD_VIEWS,
    ENCODER_RESOLUTION_DEG,
    MOUNT_TOLERANCE_M,
    ROBOT_STATE_HZ,
    TARGET_TOOL_M,
    CalibrationSession,
    HeldBall,
    JointReport,
    encoder_q_deg,
    mount_error_m,
)

# the geometric and the physical catch verdicts
# one throw in the lab, step by step
from .episode import Episode, ThrowResult
from .judge import (
    HOLD_S,
    FirstContact,
    GraspJudge,
    GraspVerdict,
    MissReason,
    PlaneCrossing,
    between_fingers,
    find_crossing,
)

# a state recorded per physics step, at any recent instant
from .step_history import StepHistory

__all__ = [
    "ArmDrive",
    "BOARD_VIEWS",
    "ENCODER_RESOLUTION_DEG",
    "MOUNT_TOLERANCE_M",
    "ROBOT_STATE_HZ",
    "TARGET_TOOL_M",
    "CalibrationSession",
    "HeldBall",
    "JointReport",
    "encoder_q_deg",
    "mount_error_m",
    "HOLD_S",
    "FirstContact",
    "GraspJudge",
    "GraspVerdict",
    "MissReason",
    "PlaneCrossing",
    "between_fingers",
    "find_crossing",
    "Episode",
    "ThrowResult",
    "StepHistory",
]
