"""The task: one throw step by step, and its judging."""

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

__all__ = [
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
]
