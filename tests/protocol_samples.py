"""Random valid messages and raw wire maps, shared by the protocol tests (codec, rejections, fuzz)."""

import json

import msgpack
import numpy as np

from protocol import (
    SCHEMAS,
    CalibrationTask,
    CameraInfo,
    CameraTruth,
    ControllerInfo,
    ControllerTrace,
    GripperMarkers,
    GroundTruth,
    Image,
    JointCommand,
    RobotState,
    ThrowEvent,
    TrueCalibration,
    encode,
)
from protocol.calibration_task import TASKS

__all__ = [
    "ALL_TYPES",
    "N_SAMPLES",
    "f8",
    "joint_command_wire",
    "pack",
    "random_intrinsics",
    "random_message",
    "random_pose",
    "wire_map",
]

N_SAMPLES = 50


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))  # Haar-uniform
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def random_pose(rng: np.random.Generator) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = random_rotation(rng)
    T[:3, 3] = rng.normal(size=3)
    return T


def random_intrinsics(rng: np.random.Generator) -> np.ndarray:
    fx, fy = rng.uniform(100, 2000, 2)
    return np.array([[fx, rng.normal(), rng.uniform(0, 640)], [0.0, fy, rng.uniform(0, 480)], [0.0, 0.0, 1.0]])


def _maybe(rng, value):
    return value if rng.random() < 0.5 else None


def random_message(rng: np.random.Generator, cls: type):
    """A valid message of ``cls`` with random contents, optional fields sometimes None."""
    throw_id, frame = int(rng.integers(0, 10_000)), int(rng.integers(0, 300))
    t_s = float(rng.uniform(0.0, 2.0))
    if cls is CameraInfo:
        return CameraInfo(
            world_id=f"w{rng.integers(100)}",
            camera_id=f"cam{rng.integers(10)}",
            width=int(rng.integers(1, 640)),
            height=int(rng.integers(1, 480)),
            K=random_intrinsics(rng),
            T_world_camera=random_pose(rng),
            nominal=_maybe(rng, bool(rng.random() < 0.5)),
            task=_maybe(rng, str(rng.choice(TASKS))),
        )
    if cls is CalibrationTask:
        square = float(rng.uniform(0.01, 0.1))
        return CalibrationTask(
            world_id=f"w{rng.integers(100)}",
            board_views=int(rng.integers(1, 60)),
            board_squares_x=int(rng.integers(2, 20)),
            board_squares_y=int(rng.integers(2, 20)),
            board_square_m=square,
            board_marker_m=square * float(rng.uniform(0.3, 0.9)),
            board_dictionary=str(rng.choice(["DICT_4X4_100", "DICT_5X5_250"])),
            target_tool_m=rng.normal(0, 0.05, 3),
            target_radius_m=float(rng.uniform(0.01, 0.1)),
            robot_state_hz=float(rng.uniform(30, 1000)),
            encoder_resolution_deg=float(rng.uniform(0, 1e-3)),
        )
    if cls is GripperMarkers:
        n = int(rng.integers(1, 6))
        return GripperMarkers(
            world_id=f"w{rng.integers(100)}",
            names=[f"m{i}" for i in range(n)],
            colors_rgb=rng.integers(0, 256, (n, 3)),
            positions_tool_m=rng.normal(0, 0.1, (n, 3)),
            radius_m=float(rng.uniform(0.005, 0.05)),
        )
    if cls is TrueCalibration:
        return TrueCalibration(
            world_id=f"w{rng.integers(100)}",
            camera_id=f"cam{rng.integers(10)}",
            cell_seed=int(rng.integers(0, 100)),
            width=int(rng.integers(1, 640)),
            height=int(rng.integers(1, 480)),
            K=random_intrinsics(rng),
            T_world_camera=random_pose(rng),
            dist_coeffs=rng.normal(0, 0.1, 5),
            T_world_base=random_pose(rng),
            time_offset_s=_maybe(rng, float(rng.uniform(0.0, 0.1))),
        )
    if cls is CameraTruth:
        return CameraTruth(
            world_id=f"w{rng.integers(100)}",
            camera_id=f"cam{rng.integers(10)}",
            throw_id=throw_id,
            frame=frame,
            t_exposure_s=t_s,
            in_view=bool(rng.random() < 0.5),
            uv=_maybe(rng, rng.uniform(0, 320, 2)),
        )
    if cls is Image:
        h, w = int(rng.integers(1, 40)), int(rng.integers(1, 40))
        pixels = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
        return Image.from_pixels(
            pixels, world_id=f"w{rng.integers(100)}", camera_id="cam2", throw_id=throw_id, frame=frame, t_s=t_s
        )
    if cls is JointCommand:
        return JointCommand(
            throw_id,
            frame,
            rng.uniform(-180, 180, 6),
            grasp_world=_maybe(rng, rng.normal(size=3)),
            t_P_s=_maybe(rng, float(rng.uniform(0, 2))),
            samples=_maybe(rng, int(rng.integers(0, 30))),
        )
    if cls is RobotState:
        return RobotState(
            throw_id,
            frame,
            t_s,
            rng.uniform(-180, 180, 6),
            rng.normal(size=(4, 4)),
            commands_rejected=_maybe(rng, int(rng.integers(0, 10))),
            commands_timed_out=_maybe(rng, int(rng.integers(0, 10))),
        )
    if cls is ThrowEvent:
        params = dict(zip(("x0", "y0", "z0", "v0", "theta", "phi"), rng.normal(size=6).tolist()))
        if rng.random() < 0.5:
            return ThrowEvent(throw_id, "start", 0.0, **params)
        return ThrowEvent(
            throw_id,
            "end",
            t_s,
            **params,
            reason=str(rng.choice(["crossed", "ground", "controller_lost"])),
            caught=bool(rng.random() < 0.5),
            frames=int(rng.integers(0, 100)),
            miss_m=_maybe(rng, float(rng.uniform(0, 1))),
            crossing_world=_maybe(rng, rng.normal(size=3)),
            tcp_world=_maybe(rng, rng.normal(size=3)),
            t_cross_s=_maybe(rng, float(rng.uniform(0, 2))),
        )
    if cls is GroundTruth:
        return GroundTruth(throw_id, frame, t_s, rng.normal(size=3), rng.normal(size=3))
    if cls is ControllerTrace:
        return ControllerTrace(
            throw_id,
            frame,
            t_s,
            samples=int(rng.integers(0, 30)),
            status=str(rng.choice(["predicted", "sample lost"])),
            stage_ms=rng.uniform(0, 5, 6),
            uv_cam2=_maybe(rng, rng.uniform(0, 320, 2)),
            uv_cam3=_maybe(rng, rng.uniform(0, 320, 2)),
            p_world=_maybe(rng, rng.normal(size=3)),
            estimate=_maybe(rng, rng.normal(size=6)),
            grasp_world=_maybe(rng, rng.normal(size=3)),
            t_P_s=_maybe(rng, float(rng.uniform(0, 1))),
        )
    if cls is ControllerInfo:
        settings = {"estimator": str(rng.choice(["thesis", "drag"])), "latency_s": float(rng.uniform(0, 0.1))}
        return ControllerInfo("lab", json.dumps(settings))
    raise AssertionError(cls)


ALL_TYPES = list(SCHEMAS.values())


def wire_map(msg) -> dict:
    return msgpack.unpackb(encode(msg), raw=False)


def pack(wire: dict) -> bytes:
    return msgpack.packb(wire, use_bin_type=True)


def joint_command_wire(**changes) -> dict:
    wire = wire_map(JointCommand(3, 7, np.arange(6.0), grasp_world=[1.0, 2.0, 3.0], t_P_s=0.5))
    wire.update(changes)
    return wire


def f8(shape, values=None, dtype="<f8") -> dict:
    values = np.zeros(shape) if values is None else np.asarray(values, dtype=float)
    return {"dtype": dtype, "shape": list(shape), "data": values.astype(dtype).tobytes()}
