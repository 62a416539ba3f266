"""The wire protocol between the world server and the vision controller: messages, codec, keys
(docs/protocol.md). ``protocol.transport``, which imports zenoh, is imported explicitly."""

from protocol import conventions, keys
from protocol.calibration_task import CalibrationTask
from protocol.camera_truth import CameraTruth, TrueCalibration
from protocol.codec import SCHEMAS, decode, encode
from protocol.conventions import DecisionStatus
from protocol.fields import Message, ProtocolError
from protocol.gripper_markers import GripperMarkers
from protocol.messages import (
    CameraInfo,
    ControllerInfo,
    ControllerTrace,
    GroundTruth,
    Image,
    JointCommand,
    RobotState,
    ThrowEvent,
)

__all__ = [
    "SCHEMAS",
    "CalibrationTask",
    "CameraInfo",
    "CameraTruth",
    "ControllerInfo",
    "ControllerTrace",
    "DecisionStatus",
    "GripperMarkers",
    "GroundTruth",
    "Image",
    "JointCommand",
    "Message",
    "ProtocolError",
    "RobotState",
    "ThrowEvent",
    "TrueCalibration",
    "decode",
    "encode",
    "conventions",
    "keys",
]
