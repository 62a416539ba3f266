"""Planning the catch: candidates, the choice, the per-frame decision."""

# isort: off
# catch candidates along the predicted flight
from .interception import CandidateTable, CatchCandidate, InterceptConfig, candidate_table, still_meets

# the cost of a candidate and the choice
from .catch_choice import choose, committed

# what one frame pair decides
from .decision import Decision

# isort: on

__all__ = [
    "CandidateTable",
    "CatchCandidate",
    "InterceptConfig",
    "candidate_table",
    "still_meets",
    "choose",
    "committed",
    "Decision",
]
