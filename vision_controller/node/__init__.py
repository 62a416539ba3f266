"""The controller's Zenoh shell: calibration in, frame pairs in, joint commands out."""

# isort: off
# the process and its settings
from .config import ControllerConfig
from .controller import VisionController, run

# vision-controller calibrate: the cell's calibration against a calibration-task world
from .calibrate import CalibrateConfig, CalibrateOutcome, format_summary, run_calibration

# the cameras' calibration from the world
from .calibration_client import fetch_calibration, rig_from

# the settings that decide the commands, for recorders and replay checks
from .controller_info import controller_info, serve_controller_info

# decoded, checked subscriptions into one inbox
from .intake import Intake, WorldPresence

# commands and traces out
from .outbox import Outbox

# what the robot's states report back
from .robot_feedback import RobotFeedback

# the per-frame trace message and stage timings
from .trace import StageTimes, log_timing, trace_message

# isort: on

__all__ = [
    "ControllerConfig",
    "VisionController",
    "run",
    "CalibrateConfig",
    "CalibrateOutcome",
    "format_summary",
    "run_calibration",
    "fetch_calibration",
    "rig_from",
    "controller_info",
    "serve_controller_info",
    "Intake",
    "WorldPresence",
    "Outbox",
    "RobotFeedback",
    "StageTimes",
    "log_timing",
    "trace_message",
]
