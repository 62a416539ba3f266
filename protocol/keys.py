"""Zenoh key expressions of the protocol, all under ``catch/<world>/`` (docs/protocol.md, "Keys"): plain
strings built here, every id checked to be one key chunk."""

from __future__ import annotations

from protocol.reprs import bounded_repr

__all__ = [
    "MAX_ID_CHARS",
    "PREFIX",
    "ROLE_CONTROLLER",
    "ROLE_OBSERVER",
    "ROLE_WORLD",
    "camera_image",
    "camera_images",
    "camera_info",
    "camera_infos",
    "board_view",
    "board_views",
    "calibration_task",
    "camera_truth",
    "camera_truths",
    "check_chunk",
    "controller_info",
    "controller_trace",
    "everything",
    "everything_but_images",
    "gripper_markers",
    "liveliness",
    "parse_board_view",
    "parse_camera",
    "robot_command",
    "robot_state",
    "throw_event",
    "true_calibration",
    "true_calibrations",
    "truth",
    "warm_up",
]

PREFIX = "catch"

# Roles for liveliness(): each process declares a token under its own role.
ROLE_WORLD = "world"
ROLE_CONTROLLER = "controller"
# A follower that must hear a run from its first message (the loopback harness): a world started
# with --await-observer begins its first throw only once such a token is there.
ROLE_OBSERVER = "observer"

_FORBIDDEN = frozenset("/*$?#")
MAX_ID_CHARS = 256  # an id is a name, not a payload: this bounds what checking one costs


def check_chunk(value: object, what: str) -> str:
    """``value`` if it is usable as one key chunk, else ValueError naming ``what`` and the value."""
    if not isinstance(value, str):
        raise ValueError(f"{what}: expected str, got {type(value).__name__}")
    if not value:
        raise ValueError(f"{what}: empty")
    if len(value) > MAX_ID_CHARS:
        raise ValueError(f"{what}: {bounded_repr(value)} is longer than {MAX_ID_CHARS} characters")
    for c in value:
        if c in _FORBIDDEN or c.isspace() or not c.isprintable():
            raise ValueError(f"{what}: {bounded_repr(value)} is not one Zenoh key chunk (contains {c!r})")
    return value


def _world(world: str) -> str:
    return f"{PREFIX}/{check_chunk(world, 'world id')}"


def camera_image(world: str, cam: str) -> str:
    """``catch/<world>/camera/<cam>/image``: that camera's Image messages."""
    return f"{_world(world)}/camera/{check_chunk(cam, 'camera id')}/image"


def camera_info(world: str, cam: str) -> str:
    """``catch/<world>/camera/<cam>/info``: that camera's CameraInfo."""
    return f"{_world(world)}/camera/{check_chunk(cam, 'camera id')}/info"


def camera_images(world: str) -> str:
    """``catch/<world>/camera/*/image``: the images of every camera."""
    return f"{_world(world)}/camera/*/image"


def camera_infos(world: str) -> str:
    """``catch/<world>/camera/*/info``: the CameraInfo of every camera."""
    return f"{_world(world)}/camera/*/info"


def robot_command(world: str) -> str:
    """``catch/<world>/robot/command``: JointCommand, controller to world."""
    return f"{_world(world)}/robot/command"


def robot_state(world: str) -> str:
    """``catch/<world>/robot/state``: RobotState, world to anyone."""
    return f"{_world(world)}/robot/state"


def throw_event(world: str) -> str:
    """``catch/<world>/throw/event``: ThrowEvent start/end."""
    return f"{_world(world)}/throw/event"


def controller_trace(world: str) -> str:
    """``catch/<world>/controller/trace``: ControllerTrace, the controller's per-frame-pair findings."""
    return f"{_world(world)}/controller/trace"


def controller_info(world: str) -> str:
    """``catch/<world>/controller/info``: ControllerInfo, the controller's settings (a queryable)."""
    return f"{_world(world)}/controller/info"


def truth(world: str) -> str:
    """``catch/<world>/truth``: GroundTruth, for judging and logs."""
    return f"{_world(world)}/truth"


def camera_truth(world: str, cam: str) -> str:
    """``catch/<world>/truth/camera/<cam>``: CameraTruth, each frame's true exposure time and ball image."""
    return f"{_world(world)}/truth/camera/{check_chunk(cam, 'camera id')}"


def camera_truths(world: str) -> str:
    """``catch/<world>/truth/camera/*``: the CameraTruth of every camera."""
    return f"{_world(world)}/truth/camera/*"


def true_calibration(world: str, cam: str) -> str:
    """``catch/<world>/truth/camera/<cam>/calibration``: TrueCalibration, the camera as built."""
    return f"{camera_truth(world, cam)}/calibration"


def true_calibrations(world: str) -> str:
    """``catch/<world>/truth/camera/*/calibration``: the TrueCalibration of every camera."""
    return f"{camera_truths(world)}/calibration"


def calibration_task(world: str) -> str:
    """``catch/<world>/calibration/task``: CalibrationTask, what a calibration-task world serves (a queryable)."""
    return f"{_world(world)}/calibration/task"


def gripper_markers(world: str) -> str:
    """``catch/<world>/robot/markers``: GripperMarkers, the gripper's markers by their drawing (a real
    cell's world serves it as a queryable)."""
    return f"{_world(world)}/robot/markers"


def board_view(world: str, cam: str, view: int) -> str:
    """``catch/<world>/calibration/board/<cam>/<view>``: a queryable answering with an Image of the
    board's view ``view`` (0, 1, ...) in camera ``cam``."""
    if not isinstance(view, int) or isinstance(view, bool) or view < 0:
        raise ValueError(f"board view: expected an int >= 0, got {bounded_repr(view)}")
    return f"{_world(world)}/calibration/board/{check_chunk(cam, 'camera id')}/{view}"


def board_views(world: str) -> str:
    """``catch/<world>/calibration/board/*/*``: every board view of every camera (the world's queryable)."""
    return f"{_world(world)}/calibration/board/*/*"


def parse_board_view(key: object) -> tuple[str, str, int]:
    """``(world, cam, view)`` of a board view key; ValueError if it is not one."""
    parts = str(key).split("/")
    if len(parts) != 6 or parts[0] != PREFIX or parts[2:4] != ["calibration", "board"]:
        raise ValueError(f"not a board view key: {bounded_repr(str(key))}")
    if not parts[5].isdigit() or len(parts[5]) > 9:
        raise ValueError(f"board view key: view {bounded_repr(parts[5])} is not an int >= 0")
    return check_chunk(parts[1], "world id"), check_chunk(parts[4], "camera id"), int(parts[5])


def warm_up(world: str) -> str:
    """``catch/<world>/warmup``: bytes a realtime world puts before its first throw, to touch
    Zenoh's buffers on its links before a frame waits for them; no message, and nobody decodes them."""
    return f"{_world(world)}/warmup"


def everything(world: str) -> str:
    """``catch/<world>/**``: every key of the world, e.g. for a recorder."""
    return f"{_world(world)}/**"


def everything_but_images(world: str) -> tuple[str, ...]:
    """Every key of the world but the camera images: what a follower that needs no pixels subscribes
    to, so the world's largest puts are not sent to it at all."""
    return (
        camera_infos(world),
        robot_command(world),
        robot_state(world),
        throw_event(world),
        controller_trace(world),
        controller_info(world),
        truth(world),
        camera_truths(world),
        true_calibrations(world),
        calibration_task(world),
        gripper_markers(world),
    )


def liveliness(world: str, role: str) -> str:
    """``catch/<world>/alive/<role>``: the liveliness token of a process."""
    return f"{_world(world)}/alive/{check_chunk(role, 'role')}"


def parse_camera(key: object) -> tuple[str, str]:
    """``(world, cam)`` of a camera image or info key (a str or a ``zenoh.KeyExpr``).

    ValueError if ``key`` is not ``catch/<world>/camera/<cam>/image`` or ``.../info`` with valid ids.
    """
    parts = str(key).split("/")
    if len(parts) != 5 or parts[0] != PREFIX or parts[2] != "camera" or parts[4] not in ("image", "info"):
        raise ValueError(f"not a camera image or info key: {bounded_repr(str(key))}")
    return check_chunk(parts[1], "world id"), check_chunk(parts[3], "camera id")
