"""What a world serving the calibration task offers a calibrating controller: the board it holds up to
each camera and the target its robot carries (docs/protocol.md, "The calibration task")."""

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from protocol.fields import Message, ProtocolError, spec
from protocol.reprs import bounded_repr

__all__ = ["TASKS", "CalibrationTask"]

TASKS = ("catch", "calibration")  # what a world serves: CameraInfo.task


@dataclass(frozen=True, eq=False)
class CalibrationTask(Message):
    """A calibration-task world's offer, as an integrator would write it on the cell's sheet.

    ``board_views``: how many views of the ChArUco board each camera has (asked for one by one on
    ``catch/<world>/calibration/board/<cam>/<view>``); the board: ``board_squares_x`` x
    ``board_squares_y`` squares of ``board_square_m`` with ArUco markers of ``board_marker_m``
    from OpenCV's dictionary ``board_dictionary`` (e.g. ``"DICT_4X4_100"``). The robot carries a
    target (the ball in the gripper), its centre at ``target_tool_m`` in the tool frame by the
    drawing (the true mount differs by ~1 mm) and its radius ``target_radius_m``; it reports its
    joints at ``robot_state_hz`` rounded to ``encoder_resolution_deg``.
    """

    SCHEMA: ClassVar[str] = "catchlab.CalibrationTask"
    VERSION: ClassVar[int] = 1

    world_id: str = spec("id")
    board_views: int = spec("int", minimum=1)
    board_squares_x: int = spec("int", minimum=2)
    board_squares_y: int = spec("int", minimum=2)
    board_square_m: float = spec("float", minimum=0.0)
    board_marker_m: float = spec("float", minimum=0.0)
    board_dictionary: str = spec("str")
    target_tool_m: np.ndarray = spec("array", shape=(3,))
    target_radius_m: float = spec("float", minimum=0.0)
    robot_state_hz: float = spec("float", minimum=0.0)
    encoder_resolution_deg: float = spec("float", minimum=0.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.0 < self.board_marker_m < self.board_square_m:
            raise ProtocolError(
                f"CalibrationTask.board_marker_m: expected 0 < marker < square ({self.board_square_m}), "
                f"got {self.board_marker_m}"
            )
        if not self.board_dictionary.startswith("DICT_"):
            raise ProtocolError(
                f"CalibrationTask.board_dictionary: expected an OpenCV ArUco dictionary name (DICT_...), "
                f"got {bounded_repr(self.board_dictionary)}"
            )
        if self.robot_state_hz <= 0.0:
            raise ProtocolError(f"CalibrationTask.robot_state_hz: expected > 0, got {self.robot_state_hz}")
