"""The messages the world server and the vision controller exchange, one frozen dataclass each, valid
by construction; units and frames in docs/protocol.md, "Conventions" and "Messages"."""

import json
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from protocol.calibration_task import TASKS
from protocol.conventions import DecisionStatus
from protocol.fields import Message, ProtocolError, check_intrinsics, check_rigid, spec, type_name
from protocol.reprs import bounded_repr

__all__ = [
    "CameraInfo",
    "ControllerInfo",
    "ControllerTrace",
    "GroundTruth",
    "Image",
    "JointCommand",
    "RobotState",
    "ThrowEvent",
]

_STATUS_VALUES = frozenset(s.value for s in DecisionStatus)


@dataclass(frozen=True, eq=False)
class CameraInfo(Message):
    """Calibration of one camera.

    ``K`` (pixels) and ``T_world_camera`` follow OpenCV's camera convention: camera axes x right,
    y down, z forward along the optical axis; image row 0 at the top, column 0 at the left;
    integer pixel coordinates (u, v) = (column, row) at pixel centres. ``T_world_camera`` is the
    camera's pose in the world: it maps points in the camera frame to world points (metres).

    Checked on construction: ``K`` is ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` with fx, fy > 0, and
    ``T_world_camera`` is rigid (rotation orthonormal within 1e-6 with determinant +1, last row
    ``[0, 0, 0, 1]``), so a calibration that exists can be triangulated with.

    Optional: ``nominal`` True when these are the drawing's and the lens datasheet's values (a cell
    with real cameras: the true ones differ, and the lens distorts), not a measurement; ``task`` what
    the world serves, ``"catch"`` (throws; also when absent) or ``"calibration"`` (a board and a
    robot-held target, ``protocol.CalibrationTask``).
    """

    SCHEMA: ClassVar[str] = "catchlab.CameraInfo"
    VERSION: ClassVar[int] = 1

    world_id: str = spec("id")
    camera_id: str = spec("id")
    width: int = spec("int", minimum=1)
    height: int = spec("int", minimum=1)
    K: np.ndarray = spec("array", shape=(3, 3))
    T_world_camera: np.ndarray = spec("array", shape=(4, 4))
    nominal: bool | None = spec("bool", optional=True)
    task: str | None = spec("str", optional=True)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_intrinsics("CameraInfo.K", self.K)
        if self.task is not None and self.task not in TASKS:
            raise ProtocolError(f"CameraInfo.task: expected one of {TASKS}, got {bounded_repr(self.task)}")
        check_rigid("CameraInfo.T_world_camera", self.T_world_camera)


@dataclass(frozen=True, eq=False)
class Image(Message):
    """One camera frame: ``height`` x ``width`` RGB pixels, row-major, row 0 at the top.

    ``frame`` is the frame index k of the throw (0 at release) and ``t_s`` its capture time in
    seconds of simulated time since release. Only the ``"rgb8"`` encoding exists: 3 bytes per
    pixel in R, G, B order, so ``data`` holds exactly ``height * width * 3`` bytes.
    """

    SCHEMA: ClassVar[str] = "catchlab.Image"
    VERSION: ClassVar[int] = 1

    world_id: str = spec("id")
    camera_id: str = spec("id")
    throw_id: int = spec("int")
    frame: int = spec("int")
    t_s: float = spec("float")
    encoding: str = spec("str")
    height: int = spec("int", minimum=1)
    width: int = spec("int", minimum=1)
    data: bytes = spec("bytes", repr=False)  # 230 kB of pixels make a useless repr

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.encoding != "rgb8":
            raise ProtocolError(f"Image.encoding: unsupported {bounded_repr(self.encoding)} (supports 'rgb8')")
        expected = self.height * self.width * 3
        if len(self.data) != expected:
            raise ProtocolError(
                f"Image.data: expected {expected} bytes ({self.height}x{self.width}x3), got {len(self.data)}"
            )

    def pixels(self) -> np.ndarray:
        """The pixels as a read-only ``(height, width, 3)`` uint8 view of ``data`` (RGB)."""
        return np.frombuffer(self.data, dtype=np.uint8).reshape(self.height, self.width, 3)

    @classmethod
    def from_pixels(
        cls, pixels: np.ndarray, *, world_id: str, camera_id: str, throw_id: int, frame: int, t_s: float
    ) -> "Image":
        """An ``rgb8`` image from an ``(height, width, 3)`` uint8 RGB array, row 0 at the top."""
        if not isinstance(pixels, np.ndarray):
            raise ProtocolError(f"Image.pixels: expected a uint8 array, got {type_name(pixels)}")
        if pixels.dtype != np.uint8 or pixels.ndim != 3 or pixels.shape[2] != 3:
            got = f"{pixels.dtype} {pixels.shape}"
            raise ProtocolError(f"Image.pixels: expected a uint8 array of shape (height, width, 3), got {got}")
        height, width, _ = pixels.shape
        return cls(
            world_id=world_id,
            camera_id=camera_id,
            throw_id=throw_id,
            frame=frame,
            t_s=t_s,
            encoding="rgb8",
            height=height,
            width=width,
            data=pixels.tobytes(),
        )


@dataclass(frozen=True, eq=False)
class JointCommand(Message):
    """The controller's joint targets answering image frame ``frame`` of throw ``throw_id``.

    ``q_deg`` are the six joint angles in degrees (the robot's unit). ``grasp_world`` (m) and
    ``t_P_s`` (s since release) are the predicted catch point and crossing time, and ``samples``
    the number of 3-D ball samples the prediction used, for logs and plots only.

    Optional, for a robot controller with an interpolator (the real cell): ``t_arrive_s`` asks to
    arrive at ``q_deg`` at that simulated time (s since release) rather than as fast as possible;
    ``t_close_s`` asks the gripper to start closing at that simulated time (None: stay open).
    """

    SCHEMA: ClassVar[str] = "catchlab.JointCommand"
    VERSION: ClassVar[int] = 1

    throw_id: int = spec("int")
    frame: int = spec("int")
    q_deg: np.ndarray = spec("array", shape=(6,))
    grasp_world: np.ndarray | None = spec("array", shape=(3,), optional=True)
    t_P_s: float | None = spec("float", optional=True)
    samples: int | None = spec("int", minimum=0, optional=True)
    t_arrive_s: float | None = spec("float", optional=True)
    t_close_s: float | None = spec("float", optional=True)


@dataclass(frozen=True, eq=False)
class RobotState(Message):
    """The robot's joint angles (degrees) and TCP pose in the world at simulated time ``t_s``, as
    its robot controller reports them.

    ``T_world_tool`` maps points in the tool (TCP) frame to world points (metres). In the real cell
    (and with real cameras) ``q_deg`` is what the encoders read (0.001 deg) and ``T_world_tool`` the
    robot model's forward kinematics of it on the drawing's base, not the true pose: a kinematic
    error or a moved base is not in it (``GroundTruth.tcp_world`` has the true grasp point). The optional
    counters are the world server's running totals of joint commands it rejected and of frames
    whose command did not arrive in time, for monitoring.

    Optional (the real cell): ``qd_deg_s`` the joint velocities (deg/s); ``command_frame`` the
    frame whose command the interpolator is following and ``command_t_s`` the simulated time it
    took effect (so a controller can measure the loop latency); ``on_time`` whether that command's
    ``t_arrive_s`` is being met (None when none was asked); ``gripper_closed`` the finger stroke,
    0 open to 1 closed.
    """

    SCHEMA: ClassVar[str] = "catchlab.RobotState"
    VERSION: ClassVar[int] = 1

    throw_id: int = spec("int")
    frame: int = spec("int")
    t_s: float = spec("float")
    q_deg: np.ndarray = spec("array", shape=(6,))
    T_world_tool: np.ndarray = spec("array", shape=(4, 4))
    commands_rejected: int | None = spec("int", minimum=0, optional=True)
    commands_timed_out: int | None = spec("int", minimum=0, optional=True)
    qd_deg_s: np.ndarray | None = spec("array", shape=(6,), optional=True)
    command_frame: int | None = spec("int", optional=True)
    command_t_s: float | None = spec("float", optional=True)
    on_time: bool | None = spec("bool", optional=True)
    gripper_closed: float | None = spec("float", minimum=0.0, optional=True)


@dataclass(frozen=True, eq=False)
class ThrowEvent(Message):
    """Start or end of a throw, with its parameters in the thesis's symbols (eqs. 1-3).

    ``x0, y0, z0`` (m) is the release point, ``v0`` (m/s) the release speed, ``theta`` the angle of
    the trajectory on the xz plane and ``phi`` on the xy plane (radians). The result fields are
    None on ``"start"``; ``"end"`` carries at least ``reason``, ``caught`` and ``frames``.
    ``crossing_world`` is the true ball centre where it crosses the catch plane, ``tcp_world`` the
    grasp point at that instant and ``miss_m`` their distance.

    Optional on ``"end"`` (the real cell, where ``caught`` is the physical verdict): ``caught_geometric``
    the thesis's verdict (within 20 mm at the plane), ``miss_reason`` why a miss missed (``passed``,
    ``bounced_out``, ``hit_finger``, ``hit_arm``, ``dropped``, ``ground`` ...), and the ball's first
    contact with the robot: link name, simulated time and relative speed (m/s).
    """

    SCHEMA: ClassVar[str] = "catchlab.ThrowEvent"
    VERSION: ClassVar[int] = 1

    throw_id: int = spec("int")
    event: str = spec("str")
    t_s: float = spec("float")
    x0: float = spec("float")
    y0: float = spec("float")
    z0: float = spec("float")
    v0: float = spec("float")
    theta: float = spec("float")
    phi: float = spec("float")
    reason: str | None = spec("str", optional=True)
    caught: bool | None = spec("bool", optional=True)
    miss_m: float | None = spec("float", minimum=0.0, optional=True)
    crossing_world: np.ndarray | None = spec("array", shape=(3,), optional=True)
    tcp_world: np.ndarray | None = spec("array", shape=(3,), optional=True)
    t_cross_s: float | None = spec("float", optional=True)
    frames: int | None = spec("int", minimum=0, optional=True)
    caught_geometric: bool | None = spec("bool", optional=True)
    miss_reason: str | None = spec("str", optional=True)
    contact_link: str | None = spec("str", optional=True)
    contact_t_s: float | None = spec("float", optional=True)
    contact_speed_m_s: float | None = spec("float", minimum=0.0, optional=True)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.event not in ("start", "end"):
            raise ProtocolError(f"ThrowEvent.event: expected 'start' or 'end', got {bounded_repr(self.event)}")
        if self.event == "end":
            for name in ("reason", "caught", "frames"):
                if getattr(self, name) is None:
                    raise ProtocolError(f"ThrowEvent.{name}: required when event is 'end'")


@dataclass(frozen=True, eq=False)
class GroundTruth(Message):
    """The true ball centre and grasp point (world, m) at frame ``frame``: for judging, not control.

    ``drag_k_per_m`` is the throw's true drag coefficient k of ``a = g - k |v| v`` (1/m), None in vacuum.
    ``markers_world`` (N, 3): the gripper markers' true centres (world, m, in ``GripperMarkers``
    order), None without markers.
    """

    SCHEMA: ClassVar[str] = "catchlab.GroundTruth"
    VERSION: ClassVar[int] = 1

    throw_id: int = spec("int")
    frame: int = spec("int")
    t_s: float = spec("float")
    ball_world: np.ndarray = spec("array", shape=(3,))
    tcp_world: np.ndarray = spec("array", shape=(3,))
    drag_k_per_m: float | None = spec("float", minimum=0.0, optional=True)
    markers_world: np.ndarray | None = spec("array", shape=(None, 3), optional=True)


@dataclass(frozen=True, eq=False)
class ControllerTrace(Message):
    """What the controller saw and concluded for one frame pair, for reports and plots.

    ``uv_cam2`` / ``uv_cam3``: the ball's centroid in each image (pixels), None when not found;
    ``p_world``: its triangulated centre (m), None unless both saw it; ``samples``: 3-D samples of
    the throw so far; ``estimate``: the identified throw ``[x0, y0, z0, v0, theta, phi]`` (m, m/s,
    rad); ``grasp_world`` / ``t_P_s``: the prediction commanded; ``status``: a
    ``DecisionStatus`` value, "predicted" or why the last command was kept, with free text in
    ``detail``; ``stage_ms``: time spent per stage (segmentation, triangulation,
    identification, prediction, ik, whole frame pair), 0 for stages not run;
    ``messages_rejected``: the controller's running total of input messages it dropped as invalid.

    Optional: ``window_cam2`` / ``window_cam3`` True when the ball was found in the window around
    its predicted position (tracking), False when the whole image was searched; and, from a
    drag-aware catcher, the estimated drag coefficient ``drag_k_per_m`` (1/m), the 1-sigma
    uncertainty of the catch point ``catch_sigma_m`` (m), the loop latency it assumes
    ``latency_s`` (s) and the gripper close time it commanded ``t_close_s`` (s since release);
    from a closed servo loop, ``correction_cam2`` / ``correction_cam3`` the correction of each
    camera's calibrated pose the throw's rays used: rotation vector (rad) then translation (m), in
    that camera's frame (its true pose taken as ``exp(correction) @ T_camera_world``); with the
    nominal calibration, ``lens_cam2`` / ``lens_cam3`` the lens it learnt, (k1, the focal lengths'
    relative error), ``lens_k2_cam2`` / ``lens_k2_cam3`` its k2, and ``time_offset_cam2_s`` /
    ``time_offset_cam3_s`` the time offset (s).
    """

    SCHEMA: ClassVar[str] = "catchlab.ControllerTrace"
    VERSION: ClassVar[int] = 1

    throw_id: int = spec("int")
    frame: int = spec("int")
    t_s: float = spec("float")
    samples: int = spec("int", minimum=0)
    status: str = spec("str")
    stage_ms: np.ndarray = spec("array", shape=(6,))
    uv_cam2: np.ndarray | None = spec("array", shape=(2,), optional=True)
    uv_cam3: np.ndarray | None = spec("array", shape=(2,), optional=True)
    p_world: np.ndarray | None = spec("array", shape=(3,), optional=True)
    estimate: np.ndarray | None = spec("array", shape=(6,), optional=True)
    grasp_world: np.ndarray | None = spec("array", shape=(3,), optional=True)
    t_P_s: float | None = spec("float", optional=True)
    messages_rejected: int | None = spec("int", minimum=0, optional=True)
    detail: str | None = spec("str", optional=True)
    window_cam2: bool | None = spec("bool", optional=True)
    window_cam3: bool | None = spec("bool", optional=True)
    drag_k_per_m: float | None = spec("float", optional=True)
    catch_sigma_m: float | None = spec("float", minimum=0.0, optional=True)
    latency_s: float | None = spec("float", optional=True)
    t_close_s: float | None = spec("float", optional=True)
    correction_cam2: np.ndarray | None = spec("array", shape=(6,), optional=True)
    correction_cam3: np.ndarray | None = spec("array", shape=(6,), optional=True)
    lens_cam2: np.ndarray | None = spec("array", shape=(2,), optional=True)
    lens_cam3: np.ndarray | None = spec("array", shape=(2,), optional=True)
    time_offset_cam2_s: float | None = spec("float", optional=True)
    time_offset_cam3_s: float | None = spec("float", optional=True)
    lens_k2_cam2: float | None = spec(
        "float", optional=True
    )  # added after lens_cam2: kept apart, so older traces decode
    lens_k2_cam3: float | None = spec("float", optional=True)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.status not in _STATUS_VALUES:
            raise ProtocolError(f"ControllerTrace.status: unknown status {bounded_repr(self.status)}")


@dataclass(frozen=True, eq=False)
class ControllerInfo(Message):
    """The settings that decide a controller's commands, so a recording and a replay can say which ran.

    ``settings_json``: a JSON object, each setting by name (its value a JSON scalar, a list, or a
    nested object of the same). Names and values are the controller's; a reader compares them and
    shows them, nothing more. Served by the controller's queryable ``catch/<world>/controller/info``.
    """

    SCHEMA: ClassVar[str] = "catchlab.ControllerInfo"
    VERSION: ClassVar[int] = 1

    world_id: str = spec("id")
    settings_json: str = spec("str")

    def __post_init__(self) -> None:
        super().__post_init__()
        try:
            settings = json.loads(self.settings_json)
        except ValueError:
            settings = None
        if not isinstance(settings, dict):
            raise ProtocolError(
                f"ControllerInfo.settings_json: expected a JSON object, got {bounded_repr(self.settings_json)}"
            )

    @property
    def settings(self) -> dict:
        """``settings_json`` decoded."""
        return json.loads(self.settings_json)
