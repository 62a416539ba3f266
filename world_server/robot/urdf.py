"""The world's arm as a URDF: an ASEA/ABB IRB 2000-class 6-axis arm with the thesis's gripper or the
real cell's palm and fingers, and its numbers. Frames, conventions and sources: docs/lab.md ("The arm model").
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from world_server.robot.markers import MARKER_RADIUS_M

__all__ = [
    "A1_M",
    "A2_M",
    "BASE_LINK",
    "B_M",
    "C1_M",
    "C2_M",
    "C3_M",
    "C4_M",
    "FINGER_CLOSED_Y_M",
    "FINGER_JOINTS",
    "FINGER_LINKS",
    "FINGER_OPEN_Y_M",
    "FINGER_STROKE_M",
    "FINGER_THICKNESS_M",
    "FINGER_TIP_Z_M",
    "FINGER_WIDTH_M",
    "GRIPPER_LINK",
    "GRIPPER_LINKS",
    "GRIPPER_STROKE_S",
    "GRIP_FORCE_N",
    "JOINT_ACC_RAD_S2",
    "JOINT_JERK_RAD_S3",
    "JOINT_LIMITS_RAD",
    "JOINT_NAMES",
    "JOINT_SPEED_RAD_S",
    "PALM_FACE_Z_M",
    "PALM_LINK",
    "READY_Q_DEG",
    "READY_Q_RAD",
    "TCP_LINK",
    "TOOL0_LINK",
    "TOOL_LENGTH_M",
    "URDF_FILENAME",
    "urdf_text",
    "write_urdf",
]

# Geometry of the IRB 2000 in MRcore (mhernando/MRCore, src/sim/manipulators/aseairb2000sim.cpp).
A1_M = 0.0  # shoulder (joint 2) forward offset from joint 1's axis: none in that model
A2_M = 0.125  # wrist line above the elbow axis at home
B_M = 0.0  # lateral offset of the wrist line
C1_M = 0.78  # shoulder height above the floor
C2_M = 0.71  # upper arm, joint 2 to joint 3
C3_M = 0.85  # forearm, elbow to wrist centre along the wrist line
C4_M = 0.15  # wrist centre to flange
TOOL_LENGTH_M = 0.30  # flange to grasp point: thesis 6.3, gripper_length = 300 mm

JOINT_NAMES = ("joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6")
BASE_LINK = "base_link"
TOOL0_LINK = "tool0"
GRIPPER_LINK = "gripper"
TCP_LINK = "tcp"
PALM_LINK = "palm"
FINGER_LINKS = ("finger_plus", "finger_minus")  # inner faces at +y_tool / -y_tool
FINGER_JOINTS = ("finger_plus_slide", "finger_minus_slide")
GRIPPER_LINKS = (GRIPPER_LINK, PALM_LINK, *FINGER_LINKS)  # what a caught ball may touch
URDF_FILENAME = "irb2000_gripper.urdf"

# MRcore's joint ranges: +-pi, +-5pi/9, +-pi/3, +-10pi/9, +-2pi/3, +-10pi/9.
JOINT_LIMITS_RAD = np.deg2rad(
    [
        [-180.0, 180.0],
        [-100.0, 100.0],
        [-60.0, 60.0],
        [-200.0, 200.0],
        [-120.0, 120.0],
        [-200.0, 200.0],
    ]
)
JOINT_LIMITS_RAD.setflags(write=False)
# MRcore's "ficha tecnica" (datasheet) maximum axis speeds, 150 150 150 360 360 450 deg/s.
JOINT_SPEED_RAD_S = np.deg2rad([150.0, 150.0, 150.0, 360.0, 360.0, 450.0])
JOINT_SPEED_RAD_S.setflags(write=False)
# Assumptions for an arm of this class (docs/lab.md): axis accelerations, and jerks ten
# times those per second (each axis reaches full acceleration in 0.1 s).
JOINT_ACC_RAD_S2 = np.array([12.0, 12.0, 12.0, 30.0, 30.0, 40.0])
JOINT_ACC_RAD_S2.setflags(write=False)
JOINT_JERK_RAD_S3 = 10.0 * JOINT_ACC_RAD_S2
JOINT_JERK_RAD_S3.setflags(write=False)

# The real cell's gripper, in the tool frame (origin at the TCP, z = approach). The TCP
# is where the ball's centre sits when it rests on the palm, so the palm face is a ball radius
# behind it. The finger paddles stand either side along y_tool; their inner faces move from
# FINGER_OPEN_Y_M to FINGER_CLOSED_Y_M (1 mm into the ball each side: the grip) in GRIPPER_STROKE_S.
PALM_FACE_Z_M = -0.030
FINGER_TIP_Z_M = 0.070
FINGER_WIDTH_M = 0.080  # along x_tool
FINGER_THICKNESS_M = 0.012  # along y_tool
FINGER_OPEN_Y_M = 0.065
FINGER_CLOSED_Y_M = 0.029
FINGER_STROKE_M = FINGER_OPEN_Y_M - FINGER_CLOSED_Y_M
GRIPPER_STROKE_S = 0.060
GRIP_FORCE_N = 40.0  # each finger's drive force: assumption (a small pneumatic parallel gripper)

# Ready pose: the front / elbow-up / noflip IK solution that puts the grasp point at the centre of
# the catch window (world X = -3, Y = -0.1, Z = 0.8) with the thesis 6.3 gripper orientation,
# rounded to 0.01 deg. Hard-coded because the world must not import the controller's IK;
# tests/world/test_robot_model.py checks it against that IK.
READY_Q_DEG = np.array([14.70, 3.65, 57.98, -11.67, -62.13, 5.52])
READY_Q_DEG.setflags(write=False)
READY_Q_RAD = np.deg2rad(READY_Q_DEG)
READY_Q_RAD.setflags(write=False)

# Placeholders, not from a source: the world moves the arm kinematically, so torque is not modelled.
_EFFORT_NM = (3000.0, 3000.0, 2000.0, 300.0, 300.0, 150.0)

_MATERIALS = {
    "abb_orange": (1.0, 0.45, 0.0, 1.0),
    "grey": (0.55, 0.55, 0.58, 1.0),
    "dark": (0.12, 0.12, 0.13, 1.0),
}

_Y_AXIS_RPY = (-np.pi / 2, 0.0, 0.0)  # turns a URDF cylinder's z axis onto y
_X_AXIS_RPY = (0.0, np.pi / 2, 0.0)  # turns a URDF cylinder's z axis onto x


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def _origin(parent: ET.Element, xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> None:
    ET.SubElement(parent, "origin", xyz=_fmt(xyz), rpy=_fmt(rpy))


def _shape(link: ET.Element, kind: str, size, material: str, xyz, rpy=(0.0, 0.0, 0.0)) -> None:
    """One primitive used as both visual and collision geometry."""
    for tag in ("visual", "collision"):
        element = ET.SubElement(link, tag)
        _origin(element, xyz, rpy)
        geometry = ET.SubElement(element, "geometry")
        if kind == "box":
            ET.SubElement(geometry, "box", size=_fmt(size))
        else:
            radius, length = size
            ET.SubElement(geometry, "cylinder", radius=repr(float(radius)), length=repr(float(length)))
        if tag == "visual":
            ET.SubElement(element, "material", name=material)


def _link(robot: ET.Element, name: str, mass_kg: float, com=(0.0, 0.0, 0.0), box=(0.1, 0.1, 0.1)):
    """A link whose inertia is that of a solid box ``box`` of ``mass_kg`` at ``com``."""
    link = ET.SubElement(robot, "link", name=name)
    inertial = ET.SubElement(link, "inertial")
    _origin(inertial, com)
    ET.SubElement(inertial, "mass", value=repr(float(mass_kg)))
    x, y, z = box
    i = mass_kg / 12.0
    ET.SubElement(
        inertial,
        "inertia",
        ixx=repr(i * (y * y + z * z)),
        iyy=repr(i * (x * x + z * z)),
        izz=repr(i * (x * x + y * y)),
        ixy="0.0",
        ixz="0.0",
        iyz="0.0",
    )
    return link


def _joint(robot: ET.Element, name: str, parent: str, child: str, xyz, rpy=(0.0, 0.0, 0.0), axis=None, offset_rad=0.0):
    """A revolute joint about ``axis`` (with limits from the constants) or, without one, fixed; a
    revolute joint's zero turned by ``offset_rad`` about its axis (a kinematic error)."""
    joint = ET.SubElement(robot, "joint", name=name, type="revolute" if axis else "fixed")
    if axis and offset_rad:
        rpy = tuple(offset_rad * float(a) for a in axis)  # one principal axis: rpy is that rotation
    _origin(joint, xyz, rpy)
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)
    if axis:
        j = JOINT_NAMES.index(name)
        ET.SubElement(joint, "axis", xyz=_fmt(axis))
        ET.SubElement(
            joint,
            "limit",
            lower=repr(float(JOINT_LIMITS_RAD[j, 0])),
            upper=repr(float(JOINT_LIMITS_RAD[j, 1])),
            effort=repr(_EFFORT_NM[j]),
            velocity=repr(float(JOINT_SPEED_RAD_S[j])),
        )


def _slide(robot: ET.Element, name: str, parent: str, child: str, xyz, axis) -> None:
    """A finger's prismatic joint: 0 open, ``FINGER_STROKE_M`` closed, along ``axis``."""
    joint = ET.SubElement(robot, "joint", name=name, type="prismatic")
    _origin(joint, xyz)
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)
    ET.SubElement(joint, "axis", xyz=_fmt(axis))
    velocity = FINGER_STROKE_M / GRIPPER_STROKE_S
    ET.SubElement(
        joint, "limit", lower="0.0", upper=repr(FINGER_STROKE_M), effort=repr(GRIP_FORCE_N), velocity=repr(velocity)
    )


def _real_gripper(robot: ET.Element) -> None:
    """The real cell's palm and finger paddles (docs/lab.md), placed in tool0 coordinates: the tool
    frame is tool0 moved ``TOOL_LENGTH_M`` along z."""
    palm_back = 0.22  # tool0 z where the gripper housing ends
    palm_front = TOOL_LENGTH_M + PALM_FACE_Z_M
    palm = _link(robot, PALM_LINK, 0.3, (0.0, 0.0, 0.5 * (palm_back + palm_front)), (0.08, 0.16, 0.05))
    _shape(
        palm, "box", (FINGER_WIDTH_M, 0.16, palm_front - palm_back), "dark", (0.0, 0.0, 0.5 * (palm_back + palm_front))
    )
    _joint(robot, "palm_mount", GRIPPER_LINK, PALM_LINK, (0.0, 0.0, 0.0))
    length = FINGER_TIP_Z_M - PALM_FACE_Z_M
    centre_z = 0.5 * (FINGER_TIP_Z_M + PALM_FACE_Z_M)
    for side, link, joint in zip((1.0, -1.0), FINGER_LINKS, FINGER_JOINTS):
        # The finger's frame sits on its inner face at the TCP's height when open.
        paddle = (0.0, side * 0.5 * FINGER_THICKNESS_M, centre_z)
        finger = _link(robot, link, 0.1, paddle, (FINGER_WIDTH_M, FINGER_THICKNESS_M, length))
        _shape(finger, "box", (FINGER_WIDTH_M, FINGER_THICKNESS_M, length), "grey", paddle)
        _slide(robot, joint, GRIPPER_LINK, link, (0.0, side * FINGER_OPEN_Y_M, TOOL_LENGTH_M), (0.0, -side, 0.0))


def _markers(robot: ET.Element, markers) -> None:
    """The gripper's markers, visual only (no collision shape: nothing touches them), each a link of
    its own on tool0 centred on its mount: ``markers`` is ``(name, rgb 0..255, position_tool_m)``."""
    for name, rgb, position_tool_m in markers:
        material = f"marker_{name}"
        ET.SubElement(ET.SubElement(robot, "material", name=material), "color", rgba=_fmt([*np.divide(rgb, 255), 1]))
        link = _link(robot, material, 1e-4, box=(0.05, 0.05, 0.05))
        visual = ET.SubElement(link, "visual")
        _origin(visual)
        ET.SubElement(ET.SubElement(visual, "geometry"), "sphere", radius=repr(MARKER_RADIUS_M))
        ET.SubElement(visual, "material", name=material)
        x, y, z = (float(v) for v in position_tool_m)
        _joint(robot, f"{material}_mount", TOOL0_LINK, material, (x, y, z + TOOL_LENGTH_M))


def urdf_text(
    real_gripper: bool = False,
    *,
    markers=(),
    upper_arm_error_m: float = 0.0,
    joint_offsets_rad=(0.0,) * 6,
) -> str:
    """The arm and gripper as URDF text (metres, radians); with ``real_gripper`` the real cell's
    palm and moving fingers instead of the thesis's rigid gripper. ``markers``: the gripper's
    markers as mounted, ``(name, rgb, position_tool_m)`` each (``robot.markers``; real gripper
    only); ``upper_arm_error_m`` and ``joint_offsets_rad`` (6,): the arm's kinematic errors
    against the drawing (its upper arm longer by that, each joint's zero turned by that)."""
    if markers and not real_gripper:
        raise ValueError("gripper markers need the real gripper")
    robot = ET.Element("robot", name="irb2000_gripper")
    for name, rgba in _MATERIALS.items():
        ET.SubElement(ET.SubElement(robot, "material", name=name), "color", rgba=_fmt(rgba))

    # Fixed pedestal; its inertial sits at the link frame so PyBullet's base pose is the base frame.
    base = _link(robot, BASE_LINK, 200.0, box=(0.6, 0.6, 0.25))
    _shape(base, "cylinder", (0.30, 0.25), "abb_orange", (0.0, 0.0, 0.125))

    # Turret (joint 1) carrying the shoulder housing around joint 2's axis.
    link_1 = _link(robot, "link_1", 60.0, (A1_M, 0.0, 0.5 * C1_M), (0.4, 0.4, C1_M))
    _shape(link_1, "cylinder", (0.22, 0.35), "abb_orange", (0.0, 0.0, 0.425))
    _shape(link_1, "box", (0.32, 0.28, 0.32), "abb_orange", (A1_M, 0.0, C1_M - 0.06))
    _shape(link_1, "cylinder", (0.09, 0.12), "dark", (A1_M, -0.20, C1_M), _Y_AXIS_RPY)

    # Upper arm beside the shoulder housing, joint 2 to joint 3.
    link_2 = _link(robot, "link_2", 25.0, (0.0, 0.2, 0.5 * C2_M), (0.14, 0.12, C2_M))
    _shape(link_2, "box", (0.14, 0.10, C2_M + 0.14), "abb_orange", (0.0, 0.19, 0.5 * C2_M))

    # Elbow housing with the rear counterweight; the wrist line is A2_M above the elbow axis.
    link_3 = _link(robot, "link_3", 30.0, (0.0, 0.0, A2_M), (0.6, 0.2, 0.25))
    _shape(link_3, "cylinder", (0.09, 0.34), "abb_orange", (0.0, 0.07, 0.0), _Y_AXIS_RPY)
    _shape(link_3, "box", (0.56, 0.20, 0.24), "abb_orange", (0.02, 0.0, A2_M))

    # Forearm tube (joint 4 turns it) ending in the wrist fork at the wrist centre.
    j4_x = 0.30  # where joint 4 sits along the wrist line; any point on the line gives the same arm
    tube = C3_M - j4_x
    link_4 = _link(robot, "link_4", 10.0, (0.5 * tube, 0.0, 0.0), (tube, 0.14, 0.14))
    _shape(
        link_4,
        "cylinder",
        (0.07, tube - 0.07),
        "abb_orange",
        (0.5 * (tube - 0.07), 0.0, 0.0),
        _X_AXIS_RPY,
    )
    for side in (-1.0, 1.0):
        _shape(link_4, "box", (0.14, 0.03, 0.12), "abb_orange", (tube - 0.02, side * 0.075, 0.0))

    # Wrist housing around joint 5.
    link_5 = _link(robot, "link_5", 4.0, (0.05, 0.0, 0.0), (0.12, 0.1, 0.1))
    _shape(link_5, "cylinder", (0.055, 0.115), "grey", (0.0, 0.0, 0.0), _Y_AXIS_RPY)
    _shape(
        link_5,
        "cylinder",
        (0.045, C4_M - 0.02),
        "grey",
        (0.5 * (C4_M - 0.02), 0.0, 0.0),
        _X_AXIS_RPY,
    )

    # Turning disc (joint 6); its face is the flange.
    link_6 = _link(robot, "link_6", 0.5, (-0.01, 0.0, 0.0), (0.02, 0.1, 0.1))
    _shape(link_6, "cylinder", (0.05, 0.02), "dark", (-0.01, 0.0, 0.0), _X_AXIS_RPY)

    _link(robot, TOOL0_LINK, 1e-3, box=(0.01, 0.01, 0.01))  # frame only
    # Gripper in tool0 coordinates (z = approach): adapter, palm, and two fingers either side of the
    # grasp point at z = TOOL_LENGTH_M, 90 mm apart for the 60 mm ball.
    gripper = _link(robot, GRIPPER_LINK, 3.0, (0.0, 0.0, 0.15), (0.08, 0.16, 0.3))
    _shape(gripper, "cylinder", (0.045, 0.05), "dark", (0.0, 0.0, 0.025))
    _shape(gripper, "box", (0.08, 0.16, 0.17), "dark", (0.0, 0.0, 0.135))
    if real_gripper:
        _real_gripper(robot)
    else:
        for side in (-1.0, 1.0):
            finger_xyz = (0.0, side * 0.055, TOOL_LENGTH_M - 0.02)
            _shape(gripper, "box", (0.04, 0.02, 0.12), "grey", finger_xyz)
    _link(robot, TCP_LINK, 1e-3, box=(0.01, 0.01, 0.01))

    off = [float(v) for v in joint_offsets_rad]
    _joint(robot, "joint_1", BASE_LINK, "link_1", (0.0, 0.0, 0.0), axis=(0, 0, 1), offset_rad=off[0])
    _joint(robot, "joint_2", "link_1", "link_2", (A1_M, 0.0, C1_M), axis=(0, 1, 0), offset_rad=off[1])
    _joint(
        robot, "joint_3", "link_2", "link_3", (0.0, 0.0, C2_M + upper_arm_error_m), axis=(0, 1, 0), offset_rad=off[2]
    )
    _joint(robot, "joint_4", "link_3", "link_4", (j4_x, B_M, A2_M), axis=(1, 0, 0), offset_rad=off[3])
    _joint(robot, "joint_5", "link_4", "link_5", (tube, 0.0, 0.0), axis=(0, 1, 0), offset_rad=off[4])
    _joint(robot, "joint_6", "link_5", "link_6", (C4_M, 0.0, 0.0), axis=(1, 0, 0), offset_rad=off[5])
    # tool0 = Ry(+90 deg) of the wrist axes: z along the forearm, x along base -z at home.
    _joint(robot, "flange", "link_6", TOOL0_LINK, (0.0, 0.0, 0.0), (0.0, np.pi / 2, 0.0))
    _joint(robot, "gripper_mount", TOOL0_LINK, GRIPPER_LINK, (0.0, 0.0, 0.0))
    _joint(robot, "grasp_point", TOOL0_LINK, TCP_LINK, (0.0, 0.0, TOOL_LENGTH_M))
    _markers(robot, markers)  # last: every other link keeps its index

    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def write_urdf(directory, real_gripper: bool = False, **build) -> Path:
    """Write ``urdf_text(real_gripper, **build)`` to ``directory/URDF_FILENAME`` (directory created if
    missing)."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / URDF_FILENAME
    path.write_text(urdf_text(real_gripper, **build))
    return path
