"""Construction applies the decoder's rules, and calibration (K's form, a rigid pose) is checked both ways."""

import numpy as np
import pytest
from protocol_samples import N_SAMPLES, f8, pack, random_intrinsics, random_pose, wire_map

from protocol import (
    CameraInfo,
    ControllerInfo,
    GroundTruth,
    Image,
    JointCommand,
    ProtocolError,
    RobotState,
    ThrowEvent,
    decode,
    encode,
)

# --- construction applies the same rules -------------------------------------------------------


BAD_IDS = ["", "a/b", "a*", "**", "$x", "a?b", "a#b", "a b", "tab\t", "nl\n", "\x00", "\ud800"]


@pytest.mark.parametrize("bad_id", BAD_IDS)
def test_rejects_bad_ids_on_construction(bad_id):
    with pytest.raises(ProtocolError, match=r"^CameraInfo.camera_id: "):
        CameraInfo("w", bad_id, 320, 240, np.eye(3), np.eye(4))
    with pytest.raises(ProtocolError, match=r"^CameraInfo.world_id: "):
        CameraInfo(bad_id, "cam2", 320, 240, np.eye(3), np.eye(4))


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: JointCommand(True, 0, np.zeros(6)), r"JointCommand.throw_id: expected int, got bool"),
        (
            lambda: JointCommand(np.bool_(True), 0, np.zeros(6)),
            r"JointCommand.throw_id: expected int, got bool",
        ),
        (lambda: JointCommand(0, 0, np.zeros(5)), r"JointCommand.q_deg: expected shape \(6,\), got \(5,\)"),
        (
            lambda: JointCommand(0, 0, np.zeros(6, bool)),
            r"JointCommand.q_deg: expected a real numeric array, got dtype bool",
        ),
        (
            lambda: JointCommand(0, 0, ["a"] * 6),
            r"JointCommand.q_deg: expected a real numeric array, got dtype <U1",
        ),
        (
            lambda: JointCommand(0, 0, np.zeros(6, complex)),
            r"JointCommand.q_deg: expected a real numeric array",
        ),
        (
            lambda: JointCommand(0, 0, [[1, 2], [3]]),
            r"JointCommand.q_deg: expected a numeric array, got list",
        ),
        (lambda: JointCommand(0, 0, [0, 0, 0, 0, 0, np.nan]), r"JointCommand.q_deg: non-finite value"),
        (lambda: JointCommand(0, 0, np.zeros(6), t_P_s=10**400), r"JointCommand.t_P_s: non-finite value"),
        (
            lambda: JointCommand(0, 0, np.zeros(6), t_P_s=np.float64("nan")),
            r"JointCommand.t_P_s: non-finite value",
        ),
        (
            lambda: CameraInfo("w", "c", 320, 240, np.eye(3), np.eye(3)),
            r"CameraInfo.T_world_camera: expected shape \(4, 4\), got \(3, 3\)",
        ),
        (
            lambda: CameraInfo("w", "c", 320.0, 240, np.eye(3), np.eye(4)),
            r"CameraInfo.width: expected int, got float",
        ),
        (lambda: RobotState(0, 0, True, np.zeros(6), np.eye(4)), r"RobotState.t_s: expected float, got bool"),
        (lambda: GroundTruth(0, 0, 0.0, np.zeros(3), None), r"GroundTruth.tcp_world: required, got None"),
        (
            lambda: ThrowEvent(0, "middle", 0, 0, 0, 0, 0, 0, 0),
            r"ThrowEvent.event: expected 'start' or 'end', got 'middle'",
        ),
        (
            lambda: ThrowEvent(0, "end", 0, 0, 0, 0, 0, 0, 0),
            r"ThrowEvent.reason: required when event is 'end'",
        ),
        (
            lambda: ThrowEvent(0, "end", 0, 0, 0, 0, 0, 0, 0, reason="ground", frames=3),
            r"ThrowEvent.caught: required when event is 'end'",
        ),
        (
            lambda: ThrowEvent(0, "end", 0, 0, 0, 0, 0, 0, 0, reason="ground", caught=False),
            r"ThrowEvent.frames: required when event is 'end'",
        ),
        (
            lambda: ThrowEvent(0, "start", 0, 0, 0, 0, 0, 0, 0, caught=1),
            r"ThrowEvent.caught: expected bool, got int",
        ),
        (
            lambda: ThrowEvent(0, "start", 0, 0, 0, 0, 0, 0, 0, miss_m=-0.1),
            r"ThrowEvent.miss_m: expected >= 0.0, got -0.1",
        ),
        (
            lambda: ThrowEvent(0, "start", 0, 0, 0, 0, 0, 0, 0, frames=-1),
            r"ThrowEvent.frames: expected >= 0, got -1",
        ),
        (
            lambda: ThrowEvent(0, "start", 0, 0, 0, 0, 0, 0, 0, reason="\udcff"),
            r"ThrowEvent.reason: not valid UTF-8",
        ),
        (
            lambda: Image("w", "c", 0, 0, 0.0, "rgb8", 2, 2, b"\0" * 11),
            r"Image.data: expected 12 bytes \(2x2x3\), got 11",
        ),
        (
            lambda: Image.from_pixels(np.zeros((2, 2, 3)), world_id="w", camera_id="c", throw_id=0, frame=0, t_s=0.0),
            r"Image.pixels: expected a uint8 array of shape \(height, width, 3\), got float64",
        ),
        (
            lambda: Image.from_pixels(
                np.zeros((2, 2, 4), np.uint8), world_id="w", camera_id="c", throw_id=0, frame=0, t_s=0.0
            ),
            r"Image.pixels: .*got uint8 \(2, 2, 4\)",
        ),
        (
            lambda: Image.from_pixels([[[0, 0, 0]]], world_id="w", camera_id="c", throw_id=0, frame=0, t_s=0.0),
            r"Image.pixels: expected a uint8 array, got list",
        ),
    ],
)
def test_construction_rejects(build, match):
    with pytest.raises(ProtocolError, match=match):
        build()


def test_end_event_without_result_is_rejected_on_decode():
    start = wire_map(ThrowEvent(0, "start", 0.0, -1, 0, 1, 8, 0.3, 1.5))
    with pytest.raises(ProtocolError, match=r"ThrowEvent.reason: required when event is 'end'"):
        decode(pack({**start, "event": "end"}))
    with pytest.raises(ProtocolError, match=r"ThrowEvent.event: expected 'start' or 'end', got 'END'"):
        decode(pack({**start, "event": "END"}))


def test_protocol_error_is_a_value_error():
    assert issubclass(ProtocolError, ValueError)


# --- calibration: K's form and a rigid pose ------------------------------------------------------


def test_the_worlds_calibration_is_valid():
    from world_server.cell.layout import CAMERA_K, CAMERA_SIZE, T_WORLD_CAMERA

    for cam in CAMERA_K:
        info = CameraInfo("lab", cam, *CAMERA_SIZE, CAMERA_K[cam], T_WORLD_CAMERA[cam])
        assert decode(encode(info)) == info


def test_calibration_tolerates_float32_rounding():
    rng = np.random.default_rng(4)
    for _ in range(N_SAMPLES):
        K, T = random_intrinsics(rng), random_pose(rng)
        CameraInfo("w", "cam2", 320, 240, K.astype(np.float32), T.astype(np.float32))


def _with(matrix, index, value):
    m = np.array(matrix, dtype=float)
    m[index] = value
    return m


_K = np.array([[456.0, 0.0, 175.0], [0.0, 485.0, 113.0], [0.0, 0.0, 1.0]])
_ROT_Z = np.array([[0.0, -1.0, 0.0, 1.0], [1.0, 0.0, 0.0, 2.0], [0.0, 0.0, 1.0, 3.0], [0.0, 0.0, 0.0, 1.0]])


@pytest.mark.parametrize(
    "K, T, match",
    [
        (np.zeros((3, 3)), np.eye(4), r"^CameraInfo.K: K\[2,2\] must be 1, got 0.0$"),
        (_with(_K, (1, 0), 1e-3), np.eye(4), r"^CameraInfo.K: not upper triangular"),
        (_with(_K, (2, 0), 0.5), np.eye(4), r"^CameraInfo.K: not upper triangular"),
        (_with(_K, (2, 1), -1.0), np.eye(4), r"^CameraInfo.K: not upper triangular"),
        (_with(_K, (2, 2), 2.0), np.eye(4), r"^CameraInfo.K: K\[2,2\] must be 1, got 2.0$"),
        (_with(_K, (0, 0), 0.0), np.eye(4), r"^CameraInfo.K: focal lengths must be positive, got fx=0.0, fy=485.0$"),
        (_with(_K, (1, 1), -485.0), np.eye(4), r"^CameraInfo.K: focal lengths must be positive"),
        (_with(_K, (0, 2), np.inf), np.eye(4), r"^CameraInfo.K: non-finite value$"),
        (
            _K,
            np.zeros((4, 4)),
            r"^CameraInfo.T_world_camera: last row must be \[0, 0, 0, 1\], got \[0.0, 0.0, 0.0, 0.0\]$",
        ),
        (_K, _with(_ROT_Z, (3, 0), 1e-3), r"^CameraInfo.T_world_camera: last row must be"),
        (_K, _with(np.eye(4), (3, 3), 2.0), r"^CameraInfo.T_world_camera: last row must be"),
        (_K, _with(_ROT_Z, (0, 0), 1e-4), r"^CameraInfo.T_world_camera: rotation is not orthonormal"),
        (_K, np.diag([2.0, 1.0, 1.0, 1.0]), r"^CameraInfo.T_world_camera: rotation is not orthonormal"),
        (_K, np.diag([1e300, 1.0, 1.0, 1.0]), r"^CameraInfo.T_world_camera: rotation is not orthonormal"),
        (_K, np.diag([0.0, 0.0, 0.0, 1.0]), r"^CameraInfo.T_world_camera: rotation is not orthonormal"),
        (_K, np.diag([-1.0, 1.0, 1.0, 1.0]), r"^CameraInfo.T_world_camera: rotation is a reflection \(det < 0\)$"),
        (_K, _with(np.eye(4), (1, 3), np.nan), r"^CameraInfo.T_world_camera: non-finite value$"),
    ],
)
def test_calibration_rejects(K, T, match):
    with pytest.raises(ProtocolError, match=match):
        CameraInfo("w", "cam2", 320, 240, K, T)
    wire = wire_map(CameraInfo("w", "cam2", 320, 240, _K, _ROT_Z))
    wire.update(K=f8((3, 3), K), T_world_camera=f8((4, 4), T))
    with pytest.raises(ProtocolError, match=match):
        decode(pack(wire))


def test_calibration_accepts_skew_and_any_translation():
    K = _with(_K, (0, 1), -3.5)
    T = _with(_ROT_Z, (0, 3), -1e6)
    assert CameraInfo("w", "cam2", 320, 240, K, T).K[0, 1] == -3.5


@pytest.mark.parametrize("text", ["[1, 2]", "not json", '"a string"', ""])
def test_controller_info_rejects_settings_that_are_not_a_json_object(text):
    with pytest.raises(ProtocolError, match=r"^ControllerInfo.settings_json: expected a JSON object"):
        ControllerInfo("w", text)
    wire = wire_map(ControllerInfo("w", "{}"))
    wire["settings_json"] = text
    with pytest.raises(ProtocolError, match=r"^ControllerInfo.settings_json: expected a JSON object"):
        decode(pack(wire))
