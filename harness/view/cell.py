"""The cell as the view draws it once: axes, ground, catch plane, the arm, the cameras
(docs/harness.md#the-static-cell)."""

from __future__ import annotations

import tempfile
import xml.etree.ElementTree as ET

import numpy as np
import rerun as rr

import protocol
from world_server.cell.layout import CATCH_PLANE_X_M, T_WORLD_BASE
from world_server.cell.throws import STANDARD_WINDOW
from world_server.robot import urdf as robot

__all__ = [
    "ARM_FRAME_PREFIX",
    "RERUN_PIXEL_OFFSET",
    "arm_entity",
    "finger_joint_value",
    "log_arm",
    "log_camera",
    "log_cell",
]

ARM_FRAME_PREFIX = "arm/"  # the URDF's link frames in Rerun: "arm/base_link", "arm/tcp", ...
RERUN_PIXEL_OFFSET = 0.5

_IMAGE_PLANE_M = 0.6  # depth at which each camera's image is drawn inside its frustum
_WORLD_FRAME = "tf#/world"  # Rerun's implicit frame of the entity "world"
_PLANE = (120, 160, 255)  # RGB


def _pose(T: np.ndarray, **frames) -> rr.Transform3D:
    return rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3], **frames)


def arm_entity() -> str:
    """The entity of the arm's URDF geometry: ``world/<robot name>`` (its links' shapes below it)."""
    return f"world/{ET.fromstring(robot.urdf_text()).get('name')}"


def finger_joint_value(joint: rr.urdf.UrdfJoint, closed: float) -> float:
    """The position of a finger joint for a gripper ``closed`` fraction (0 open .. 1 closed):
    the URDF's finger slides run from open at ``limit_lower`` to closed at ``limit_upper``."""
    closed = min(max(closed, 0.0), 1.0)
    return joint.limit_lower + closed * (joint.limit_upper - joint.limit_lower)


def log_cell(rec: rr.RecordingStream) -> None:
    """The parts of the cell no message carries: axes, ground, catch plane (the arm follows
    with the first robot state)."""
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(
        "world/ground",
        rr.Boxes3D(centers=[[-2.0, 0.0, -0.005]], half_sizes=[[3.5, 2.0, 0.005]], colors=[(70, 70, 75)]),
        static=True,
    )
    _log_catch_plane(rec)


def _log_catch_plane(rec: rr.RecordingStream) -> None:
    def rectangle(y, z):
        (y0, y1), (z0, z1) = y, z
        x = CATCH_PLANE_X_M
        return [[x, y0, z0], [x, y1, z0], [x, y1, z1], [x, y0, z1], [x, y0, z0]]

    rec.log(
        "world/catch_plane",
        rr.LineStrips3D(
            [rectangle((-1.0, 0.5), (0.0, 1.6)), rectangle(STANDARD_WINDOW.y_m, STANDARD_WINDOW.z_m)],
            radii=[0.004, 0.008],
            colors=[_PLANE, _PLANE],
            labels=[f"catch plane X = {CATCH_PLANE_X_M:g} m", "catch window"],
            show_labels=False,
        ),
        static=True,
    )


def log_arm(rec: rr.RecordingStream, real_gripper: bool) -> tuple[list[rr.urdf.UrdfJoint], list[rr.urdf.UrdfJoint]]:
    """Log the arm from the world's URDF, its mount and its TCP axes.

    Returns the arm's joints in ``robot.JOINT_NAMES`` order and the finger joints in
    ``robot.FINGER_JOINTS`` order (none for the rigid gripper), to move them with.
    """
    with tempfile.TemporaryDirectory(prefix="catchlab-view-") as folder:
        tree = rr.urdf.UrdfTree.from_file_path(
            robot.write_urdf(folder, real_gripper=real_gripper),
            entity_path_prefix="world",  # one path part: Rerun escapes a "/" in it
            frame_prefix=ARM_FRAME_PREFIX,
            static_transform_entity_path="world/arm/tf_static",
        )
        tree.log_urdf_to_recording(rec)
    joints = {joint.name: joint for joint in tree.joints()}
    arm_joints = [joints[name] for name in robot.JOINT_NAMES]
    finger_joints = [joints[name] for name in robot.FINGER_JOINTS] if real_gripper else []
    rec.log(
        "world/arm/mount",
        _pose(T_WORLD_BASE, parent_frame=_WORLD_FRAME, child_frame=ARM_FRAME_PREFIX + robot.BASE_LINK),
        static=True,
    )
    rec.log(
        "world/arm/tcp_axes",
        rr.CoordinateFrame(ARM_FRAME_PREFIX + robot.TCP_LINK),
        rr.TransformAxes3D(0.12),
        static=True,
    )
    return arm_joints, finger_joints


def log_camera(rec: rr.RecordingStream, info: protocol.CameraInfo) -> None:
    """Log one camera as a pinhole at ``world/<camera_id>``, posed by its ``T_world_camera``."""
    K = np.array(info.K)
    K[:2, 2] += RERUN_PIXEL_OFFSET
    rec.log(
        f"world/{info.camera_id}",
        _pose(np.asarray(info.T_world_camera)),
        rr.Pinhole(
            image_from_camera=K,
            resolution=[info.width, info.height],
            camera_xyz=rr.ViewCoordinates.RDF,  # OpenCV's camera axes, as CameraInfo states
            image_plane_distance=_IMAGE_PLANE_M,
        ),
        static=True,
    )
