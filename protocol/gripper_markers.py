"""The markers a real cell's gripper carries, by their drawing: what a controller needs to find and
place them in its images (docs/protocol.md, "Gripper markers")."""

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from protocol.fields import Message, ProtocolError, spec

__all__ = ["GripperMarkers"]


@dataclass(frozen=True, eq=False)
class GripperMarkers(Message):
    """The gripper's N coloured spherical markers (LED-like balls on short stalks), as drawn.

    ``names``: one id per marker (N of them, distinct); ``colors_rgb``: shape (N, 3), each marker's
    colour as 8-bit RGB, whole numbers 0..255 (carried as floats, as every array is);
    ``positions_tool_m``: shape (N, 3), each marker's centre in the **tool (TCP) frame** of the arm
    model (``vision_controller.arm.kinematics.forward`` gives ``T_base_tool`` of that frame): the
    URDF's ``tcp`` link, the flange frame ``tool0`` moved ``tool_length`` (0.30 m) along its z, with
    tool0's axes: z the approach axis (out of the flange, the way the gripper points; the ball comes
    in along -z), x along base -z at home, y = z cross x; origin where a caught ball's centre sits.
    ``radius_m``: every marker's radius. The true mounts differ from these by ~1 mm; the world's
    ground truth has them.
    """

    SCHEMA: ClassVar[str] = "catchlab.GripperMarkers"
    VERSION: ClassVar[int] = 1

    world_id: str = spec("id")
    names: tuple[str, ...] = spec("ids")
    colors_rgb: np.ndarray = spec("array", shape=(None, 3))
    positions_tool_m: np.ndarray = spec("array", shape=(None, 3))
    radius_m: float = spec("float", minimum=0.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        n = len(self.names)
        if n == 0:
            raise ProtocolError("GripperMarkers.names: expected at least one marker, got none")
        if len(set(self.names)) != n:
            raise ProtocolError(f"GripperMarkers.names: expected distinct names, got {list(self.names)}")
        for name in ("colors_rgb", "positions_tool_m"):
            rows = getattr(self, name).shape[0]
            if rows != n:
                raise ProtocolError(f"GripperMarkers.{name}: expected {n} rows (one per name), got {rows}")
        colors = self.colors_rgb
        if np.any(colors != np.round(colors)) or colors.min() < 0 or colors.max() > 255:
            raise ProtocolError("GripperMarkers.colors_rgb: expected whole numbers 0..255")
        if self.radius_m <= 0.0:
            raise ProtocolError(f"GripperMarkers.radius_m: expected > 0, got {self.radius_m}")
