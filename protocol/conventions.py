"""Facts both processes and the harness share beyond the messages, each kept here once: camera ids, the
cell profiles, the pinhole projection, the controller's stage names and decision statuses, the send-time attachment."""

from __future__ import annotations

import enum
import struct
import time

import numpy as np

__all__ = [
    "CAMERA_IDS",
    "CAMERA_RATE_HZ",
    "Clock",
    "STAGES",
    "DecisionStatus",
    "Profile",
    "pack_send_time",
    "projection",
    "project",
    "unpack_send_time",
]

# The thesis's two cameras (chapter 3.2), by the names the thesis gives them.
CAMERA_IDS = ("cam2", "cam3")
# Their frame rate: frame k of a throw is captured at t_s = k / CAMERA_RATE_HZ after release.
CAMERA_RATE_HZ = 30.0

# The controller's pipeline stages, in the order ControllerTrace.stage_ms lists them.
STAGES = ("segmentation", "triangulation", "identification", "prediction", "ik", "frame_pair")


class Clock(enum.Enum):
    """How the world keeps time: ``LOCKSTEP`` waits for each frame's answer (reproducible),
    ``REALTIME`` runs at the cameras' 30 Hz against the wall clock."""

    LOCKSTEP = "lockstep"
    REALTIME = "realtime"


class Profile(enum.Enum):
    """The cell a run simulates and serves: the thesis's virtual lab, or a real robot cell with its
    catcher (docs/lab.md); the world and the controller take the same choice."""

    THESIS = "thesis"
    REAL = "real"


class DecisionStatus(enum.Enum):
    """Why the controller commanded what it did for one frame pair (ControllerTrace.status).

    The wire carries ``value``; any free text (which grasp point, which joint) goes in ``detail``.
    """

    PREDICTED = "predicted"
    COLLECTING_SAMPLES = "collecting samples"
    SAMPLE_LOST = "sample lost"
    TRIANGULATION_DEGENERATE = "triangulation degenerate"
    IDENTIFICATION_DEGENERATE = "identification degenerate"
    NO_CROSSING_AHEAD = "no crossing ahead"
    UNREACHABLE = "unreachable"
    TOO_LATE = "too late"

    @property
    def is_prediction(self) -> bool:
        return self is DecisionStatus.PREDICTED


def projection(K: np.ndarray, T_world_camera: np.ndarray) -> np.ndarray:
    """The 3x4 camera matrix P = K [R | t] mapping homogeneous world points to homogeneous pixels.

    Parameters
    ----------
    K : array-like, shape (3, 3)
        Intrinsics (pixels), OpenCV axes: x right, y down, z forward.
    T_world_camera : array-like, shape (4, 4)
        The camera's pose: maps camera points to world points (m). ``[R | t]`` is its inverse.

    Returns
    -------
    P : ndarray, shape (3, 4)
    """
    K = np.asarray(K, dtype=float)
    T_world_camera = np.asarray(T_world_camera, dtype=float)
    R = T_world_camera[:3, :3]
    t = T_world_camera[:3, 3]
    return K @ np.hstack([R.T, (-R.T @ t)[:, None]])


def project(P: np.ndarray, p_world: np.ndarray) -> np.ndarray:
    """Pixels ``(..., 2)`` (u = column, v = row) of world points ``(..., 3)`` under camera matrix P."""
    p_world = np.asarray(p_world, dtype=float)
    h = p_world @ P[:, :3].T + P[:, 3]
    return h[..., :2] / h[..., 2:3]


_SEND_TIME = struct.Struct("<q")


def pack_send_time(now_ns: int | None = None) -> bytes:
    """The attachment a publisher puts beside a message: its wall-clock send time (ns, int64 LE)."""
    return _SEND_TIME.pack(time.time_ns() if now_ns is None else now_ns)


def unpack_send_time(raw: bytes) -> int | None:
    """The send time (ns) of an attachment, None if it is not one."""
    if len(raw) != _SEND_TIME.size:
        return None
    return _SEND_TIME.unpack(raw)[0]
