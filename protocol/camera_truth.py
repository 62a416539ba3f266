"""Ground truth about the cameras of a cell with real cameras: each camera's true calibration and, per
frame, its true exposure time and the ball's true image (docs/protocol.md, "Camera truth"); for judging,
never an input to control."""

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from protocol.fields import Message, check_intrinsics, check_rigid, spec

__all__ = ["CameraTruth", "TrueCalibration"]


@dataclass(frozen=True, eq=False)
class TrueCalibration(Message):
    """One camera as built: what its ``CameraInfo`` would say were it measured exactly.

    ``K`` (pixels), ``T_world_camera`` (OpenCV camera axes, maps camera to world points, m) and
    ``dist_coeffs``, OpenCV's plumb bob ``(k1, k2, p1, p2, k3)`` of the lens; ``T_world_base`` the
    robot base's true pose (the same in every camera's message). Optional: ``time_offset_s`` the
    camera's true delay from an exposure's middle to the host's stamp (None with synced shutters).
    """

    SCHEMA: ClassVar[str] = "catchlab.TrueCalibration"
    VERSION: ClassVar[int] = 1

    world_id: str = spec("id")
    camera_id: str = spec("id")
    cell_seed: int = spec("int", minimum=0)
    width: int = spec("int", minimum=1)
    height: int = spec("int", minimum=1)
    K: np.ndarray = spec("array", shape=(3, 3))
    T_world_camera: np.ndarray = spec("array", shape=(4, 4))
    dist_coeffs: np.ndarray = spec("array", shape=(5,))
    T_world_base: np.ndarray = spec("array", shape=(4, 4))
    time_offset_s: float | None = spec("float", optional=True)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_intrinsics("TrueCalibration.K", self.K)
        check_rigid("TrueCalibration.T_world_camera", self.T_world_camera)
        check_rigid("TrueCalibration.T_world_base", self.T_world_base)


@dataclass(frozen=True, eq=False)
class CameraTruth(Message):
    """What camera ``camera_id``'s image of frame ``frame`` truly shows.

    ``t_exposure_s``: the true middle of its exposure, s since release (the image's ``t_s`` is the
    host's stamp); ``uv``: the ball centre's true image in the distorted frame (pixels, the Image's
    convention), None when the ball is behind the camera; ``in_view``: the ball's whole image lies
    inside the frame; ``markers_uv`` (N, 2): the gripper markers' centres' true images in the
    distorted frame (``GripperMarkers`` order; the arm as drawn in that image), None without markers.
    """

    SCHEMA: ClassVar[str] = "catchlab.CameraTruth"
    VERSION: ClassVar[int] = 1

    world_id: str = spec("id")
    camera_id: str = spec("id")
    throw_id: int = spec("int")
    frame: int = spec("int")
    t_exposure_s: float = spec("float")
    in_view: bool = spec("bool")
    uv: np.ndarray | None = spec("array", shape=(2,), optional=True)
    markers_uv: np.ndarray | None = spec("array", shape=(None, 2), optional=True)
