"""The cameras' calibration from the world, taken only where every reply agrees, and the stereo rig
(from it, or from the cell's calibration file)."""

from __future__ import annotations

import time

import numpy as np
import zenoh

import protocol
from protocol import keys
from protocol.checks import agreed_calibration, check_key_ids
from protocol.conventions import CAMERA_IDS, projection
from protocol.fields import Rejection
from protocol.guard import Rejections
from vision_controller.cameras.calibration_file import CellCalibration
from vision_controller.cameras.rig import calibrated_cameras
from vision_controller.pipeline import StereoRig

__all__ = ["fetch_calibration", "fetch_markers", "rig_from"]


def rig_from(
    infos: dict[str, protocol.CameraInfo],
    calibration: CellCalibration | None = None,
    *,
    T_world_base: np.ndarray | None = None,
) -> StereoRig:
    """The rig of the world's cameras ``infos``: as they say, or as ``calibration`` measured them,
    placed by the controller's ``T_world_base`` (CalibrationFileError if it does not fit ``infos``)."""
    if calibration is None:
        a, b = (infos[cam] for cam in CAMERA_IDS)
        return StereoRig(a.camera_id, b.camera_id, projection(a.K, a.T_world_camera), projection(b.K, b.T_world_camera))
    sizes = {cam: (info.width, info.height) for cam, info in infos.items()}
    cameras = calibrated_cameras(calibration, T_world_base=T_world_base, sizes=sizes)
    a, b = (cameras[cam] for cam in CAMERA_IDS)
    return StereoRig(a.camera_id, b.camera_id, a.P, b.P, {cam: c.correction for cam, c in cameras.items()})


def fetch_calibration(
    session: zenoh.Session, world_id: str, *, timeout_s: float, rejections: Rejections
) -> dict[str, protocol.CameraInfo] | None:
    """Ask the world for both cameras' calibration; None if it has not answered within ``timeout_s``.

    Any session can answer the query: a camera's calibration is taken only from a round of replies
    that all agree on it (a conflicting reply is counted and the camera asked for again), and only
    from valid replies whose ids match their key and this world.
    """
    infos: dict[str, protocol.CameraInfo] = {}
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        replies = []
        # Every reply of every queryable: Zenoh's default consolidation would keep one per key,
        # whichever came last, and so hide a conflict (or pick the spoofer's).
        every = dict(target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE)
        for reply in session.get(keys.camera_infos(world_id), timeout=min(1.0, timeout_s), **every):
            if reply.ok is None:
                continue
            try:
                info = protocol.decode(reply.ok.payload.to_bytes(), expected=protocol.CameraInfo)
                check_key_ids(reply.ok.key_expr, info)
                if info.world_id != world_id or info.camera_id not in CAMERA_IDS:
                    raise protocol.ProtocolError(
                        f"CameraInfo of {info.world_id!r}/{info.camera_id!r}, not a camera of {world_id!r}",
                        Rejection.KEY_MISMATCH,
                    )
            except protocol.ProtocolError as exc:
                rejections.reject(exc.kind, "rejected camera info on %s: %s", reply.ok.key_expr, exc)
                continue
            replies.append(info)
        agreed, conflicts = agreed_calibration(replies)
        for conflict in conflicts:
            rejections.reject(Rejection.CALIBRATION, "rejected camera info: %s", conflict)
        for cam, info in agreed.items():
            infos.setdefault(cam, info)
        if all(cam in infos for cam in CAMERA_IDS):
            return infos
        time.sleep(0.05)  # the world may be coming up alongside
    return None


def fetch_markers(
    session: zenoh.Session, world_id: str, *, timeout_s: float, rejections: Rejections
) -> protocol.GripperMarkers | None:
    """Ask the world for its gripper's markers (a real cell's serves them); None if no valid
    reply for this world came within ``timeout_s``, or two replies disagreed."""
    key = keys.gripper_markers(world_id)
    deadline = time.monotonic() + timeout_s
    every = dict(target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE)
    while time.monotonic() < deadline:
        found = []
        for reply in session.get(key, timeout=min(1.0, timeout_s), **every):
            if reply.ok is None:
                continue
            try:
                markers = protocol.decode(reply.ok.payload.to_bytes(), expected=protocol.GripperMarkers)
                if markers.world_id != world_id:
                    raise protocol.ProtocolError(
                        f"GripperMarkers of {markers.world_id!r}, not {world_id!r}", Rejection.KEY_MISMATCH
                    )
            except protocol.ProtocolError as exc:
                rejections.reject(exc.kind, "rejected gripper markers on %s: %s", reply.ok.key_expr, exc)
                continue
            found.append(markers)
        if found:
            first = found[0]
            if all(protocol.encode(m) == protocol.encode(first) for m in found[1:]):
                return first
            rejections.reject(Rejection.CALIBRATION, "rejected gripper markers: %d replies disagree", len(found))
        time.sleep(0.05)
    return None
