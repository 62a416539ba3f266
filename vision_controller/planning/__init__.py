"""Planning the catch: candidates, the choice, the per-frame decision."""

# catch candidates along the predicted flight
# the cost of a candidate and the choice
from .catch_choice import choose, choose_row, committed

# what one frame pair decides
from .decision import Decision
from .interception import CandidateTable, CatchCandidate, InterceptConfig, candidate_table, candidates, still_meets

__all__ = [
    "CandidateTable",
    "CatchCandidate",
    "InterceptConfig",
    "candidate_table",
    "candidates",
    "still_meets",
    "choose",
    "choose_row",
    "committed",
    "Decision",
]
