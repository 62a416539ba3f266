"""The world's Zenoh shell: server, publishing, command intake, journal, run stats, timing."""

# what a calibration-task world serves on query
from .calibration_offer import CalibrationOffer, calibration_task

# the world server's settings
# joint commands off the wire, checked
from .command_intake import accept_command
from .config import Task, WorldConfig

# what the world reports of a throw and a run
from .disturbance_options import add_disturbance_arguments, disturbance_options, disturbances_from_args
from .journal import end_event, end_line, joints_text, log_timing

# what the world puts on the wire
from .publishing import WorldPublisher, gripper_markers

# the run's counters
from .run_stats import RunStats

# the process
from .server import WorldServer, run

# where the wall time goes; realtime keeping
from .timing import LATE_FRAME_S, STAGES, RealtimeLedger, StageTimes, deadline_step

__all__ = [
    "gripper_markers",
    "add_disturbance_arguments",
    "disturbance_options",
    "disturbances_from_args",
    "CalibrationOffer",
    "calibration_task",
    "Task",
    "WorldConfig",
    "LATE_FRAME_S",
    "STAGES",
    "RealtimeLedger",
    "StageTimes",
    "deadline_step",
    "RunStats",
    "accept_command",
    "end_event",
    "end_line",
    "joints_text",
    "log_timing",
    "WorldPublisher",
    "WorldServer",
    "run",
]
