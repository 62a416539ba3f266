"""The real cell's gripper and the ball at the ball's first contact, for fig. 16
(docs/harness.md#the-gripper-at-the-contact)."""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
from matplotlib.patches import Circle, Polygon, Rectangle
from scipy.spatial import ConvexHull

import protocol
from vision_controller.arm.kinematics import forward
from vision_controller.arm.model import IRB2000
from world_server.cell.layout import BALL_RADIUS_M
from world_server.robot import urdf as robot

from ..catch import ball_at
from ..rundata import ThrowRecord
from .canvas import TRUE, note

__all__ = [
    "GripperMoment",
    "ball_path_tool",
    "closed_at",
    "contact_text",
    "draw_gripper_in_plane",
    "draw_gripper_views",
    "gripper_boxes_tool",
    "gripper_moment",
    "has_gripper",
    "tool_pose_at",
]

_PALM, _FINGER, _TOUCHED = "0.3", "0.6", "tab:red"
# A stroke this small is Bullet's settling of an open finger, not a close that has begun.
_OPEN_EPS = 1e-3


@dataclass(frozen=True)
class GripperMoment:
    """The gripper and the ball at one instant of a throw.

    ``what`` names the instant ("first contact", "crossing" or "last frame"), ``t_s`` is it in
    simulated seconds since release, ``T_world_tool`` the tool (TCP) pose then, ``closed`` the
    finger stroke (0 open .. 1 closed) and ``ball_world`` the ball centre (None without ground
    truth). ``state`` is the robot state it was carried forward from.
    """

    what: str
    t_s: float
    T_world_tool: np.ndarray
    closed: float
    ball_world: np.ndarray | None
    state: protocol.RobotState


def has_gripper(record: ThrowRecord) -> bool:
    """Whether the throw ran with the real cell's gripper (its robot states report the stroke)."""
    return any(s.gripper_closed is not None for s in record.states)


@functools.cache
def _housing_boxes_tool() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The gripper housing's and the palm's collision boxes in the tool frame (min corner, max
    corner), m, by link, read from the URDF the world loads: both hang off tool0 with no offset,
    and the tool frame is ``TOOL_LENGTH_M`` along tool0 z. (The housing's link also has the
    flange adapter, a cylinder 0.25 m behind the TCP, which is not drawn.)"""
    urdf = ET.fromstring(robot.urdf_text(real_gripper=True))
    boxes = {}
    for link in (robot.GRIPPER_LINK, robot.PALM_LINK):
        (collision,) = [
            c for c in urdf.findall(f"link[@name='{link}']/collision") if c.find("geometry/box") is not None
        ]
        centre = np.array(collision.find("origin").get("xyz").split(), dtype=float)
        centre[2] -= robot.TOOL_LENGTH_M
        size = np.array(collision.find("geometry/box").get("size").split(), dtype=float)
        boxes[link] = (centre - size / 2, centre + size / 2)
    return boxes


def gripper_boxes_tool(closed: float) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The boxes the ball can touch on the gripper in the tool frame at finger stroke ``closed``
    (0 open .. 1 closed), by link name (the housing ``GRIPPER_LINK``, the palm, the fingers):
    (min corner, max corner), each shape (3,), m."""
    if not 0.0 <= closed <= 1.0:
        raise ValueError(f"closed must be a stroke in [0, 1], got {closed!r}")
    inner = robot.FINGER_OPEN_Y_M - closed * robot.FINGER_STROKE_M
    outer = inner + robot.FINGER_THICKNESS_M
    half_width = 0.5 * robot.FINGER_WIDTH_M
    z = (robot.PALM_FACE_Z_M, robot.FINGER_TIP_Z_M)
    plus, minus = robot.FINGER_LINKS
    return {
        **_housing_boxes_tool(),
        plus: (np.array([-half_width, inner, z[0]]), np.array([half_width, outer, z[1]])),
        minus: (np.array([-half_width, -outer, z[0]]), np.array([half_width, -inner, z[1]])),
    }


def _state_before(states: list[protocol.RobotState], t_s: float) -> int:
    """Index of the last state at or before ``t_s`` (the first state when all are later)."""
    times = np.array([s.t_s for s in states])
    return max(0, int(np.searchsorted(times, t_s, side="right")) - 1)


def _joint_rates(states: list[protocol.RobotState], i: int) -> tuple[np.ndarray, np.ndarray]:
    """Joint velocity (rad/s) and acceleration (rad/s²) at state ``i``: the reported velocity (a
    difference of angles where none was reported) and its change since the state before."""

    def velocity(k: int) -> np.ndarray:
        if states[k].qd_deg_s is not None:
            return np.deg2rad(states[k].qd_deg_s)
        if k == 0:
            return np.zeros(6)
        dt = states[k].t_s - states[k - 1].t_s
        return np.deg2rad(states[k].q_deg - states[k - 1].q_deg) / dt if dt > 0 else np.zeros(6)

    qd = velocity(i)
    if i == 0 or states[i].t_s <= states[i - 1].t_s:
        return qd, np.zeros(6)
    return qd, (qd - velocity(i - 1)) / (states[i].t_s - states[i - 1].t_s)


def tool_pose_at(states: list[protocol.RobotState], t_s: float) -> tuple[np.ndarray, int]:
    """The tool pose ``T_world_tool`` (4, 4) at ``t_s``, carried forward from the last robot state
    at or before it, and that state's index.

    The joints move on with the reported velocity and acceleration; the arm's forward kinematics
    turn that into the tool's motion relative to the reported pose; at the state's own time (or
    before the first state) it is the reported pose.

    Raises
    ------
    ValueError
        If ``states`` is empty.
    """
    if not states:
        raise ValueError("tool_pose_at: no robot state")
    i = _state_before(states, t_s)
    state = states[i]
    tau = max(0.0, t_s - state.t_s)
    if tau == 0.0:
        return state.T_world_tool.copy(), i
    q0 = np.deg2rad(state.q_deg)
    qd, qdd = _joint_rates(states, i)
    q = q0 + qd * tau + 0.5 * qdd * tau**2
    T_tool0_tool = np.linalg.inv(forward(IRB2000, q0)) @ forward(IRB2000, q)
    return state.T_world_tool @ T_tool0_tool, i


def closed_at(state: protocol.RobotState, t_close_s: float | None, t_s: float) -> float:
    """The finger stroke (0 open .. 1 closed) at ``t_s`` from ``state``'s: a close under way goes
    on at the stroke rate (``GRIPPER_STROKE_S`` for the whole stroke), an open gripper starts
    closing at ``t_close_s`` (the close time of the command the arm follows; None: stays open)."""
    closed = state.gripper_closed or 0.0
    if closed > _OPEN_EPS:
        start = state.t_s
    elif t_close_s is not None:
        start = max(state.t_s, t_close_s)
    else:
        return float(closed)
    return float(np.clip(closed + max(0.0, t_s - start) / robot.GRIPPER_STROKE_S, 0.0, 1.0))


def gripper_moment(record: ThrowRecord) -> GripperMoment | None:
    """The gripper and the ball at the ball's first contact with the robot, or else where the ball
    crossed the catch plane, or else at the last frame; None without robot states."""
    if not record.states:
        return None
    end = record.end
    if end is not None and end.contact_t_s is not None:
        what, t_s = "first contact", end.contact_t_s
    elif end is not None and end.t_cross_s is not None:
        what, t_s = "crossing", end.t_cross_s
    else:
        what, t_s = "last frame", record.states[-1].t_s
    T_world_tool, i = tool_pose_at(record.states, t_s)
    state = record.states[i]
    t_close_s = next((c.t_close_s for c in record.commands if c.frame == state.command_frame), None)
    return GripperMoment(what, t_s, T_world_tool, closed_at(state, t_close_s, t_s), ball_at(record.truth, t_s), state)


def ball_path_tool(record: ThrowRecord) -> np.ndarray:
    """The ball centre in the tool frame at each frame with both a ground truth and a robot state,
    (N, 3), m: the ball's path as the gripper saw it coming."""
    poses = {s.frame: s.T_world_tool for s in record.states}
    rows = [np.linalg.inv(poses[g.frame]) @ np.append(g.ball_world, 1.0) for g in record.truth if g.frame in poses]
    return np.array(rows).reshape(-1, 4)[:, :3]


def contact_text(end: protocol.ThrowEvent | None) -> str:
    """One line on the ball's first contact and the verdicts."""
    if end is None:
        return "unfinished throw: no verdict"
    if end.contact_link is not None:
        speed = "" if end.contact_speed_m_s is None else f", {end.contact_speed_m_s:.2f} m/s relative"
        contact = f"first contact: {end.contact_link} at t = {end.contact_t_s:.3f} s{speed}"
    else:
        contact = "no contact with the robot"
    verdict = "caught" if end.caught else f"missed ({end.miss_reason or end.reason})"
    if end.caught_geometric is not None:
        verdict += f"; thesis's geometric verdict: {'caught' if end.caught_geometric else 'missed'}"
    return f"{contact}; {verdict}"


def _corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The 8 corners (8, 3) of the box from ``lo`` to ``hi``."""
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def _edge(link: str, touched: str | None) -> dict:
    return {"ec": _TOUCHED, "lw": 2.0} if link == touched else {"ec": "k", "lw": 0.6}


def draw_gripper_in_plane(ax, moment: GripperMoment, touched: str | None) -> None:
    """The palm and fingers at ``moment`` seen along world X (the catch plane's Y, Z axes, m), the
    link the ball first touched edged red, and the ball there."""
    for link, (lo, hi) in gripper_boxes_tool(moment.closed).items():
        corners = (moment.T_world_tool @ np.hstack([_corners(lo, hi), np.ones((8, 1))]).T)[1:3].T
        outline = corners[ConvexHull(corners).vertices]
        colour = _FINGER if link in robot.FINGER_LINKS else _PALM
        ax.add_patch(Polygon(outline, closed=True, fc=colour, alpha=0.55, zorder=2, **_edge(link, touched)))
    label = f"gripper at the {moment.what} (t = {moment.t_s:.3f} s, {100 * moment.closed:.0f} % closed)"
    ax.plot([], [], "s", color=_FINGER, ms=8, label=label)
    if moment.ball_world is not None:
        ball = Circle(moment.ball_world[1:], BALL_RADIUS_M, fill=False, ec=TRUE, lw=1.5, zorder=4)
        ax.add_patch(ball)
        ax.plot(*moment.ball_world[1:], "+", color=TRUE, ms=9, mew=1.5, zorder=4, label=f"ball at the {moment.what}")


def _finger_outline(ax, side: int, *, closed: float, h: int, v: int, **style) -> None:
    """One finger's outline at stroke ``closed`` on the axes of tool coordinates ``h``, ``v`` (mm)."""
    link = robot.FINGER_LINKS[0 if side > 0 else 1]
    lo, hi = (1e3 * c for c in gripper_boxes_tool(closed)[link])
    ax.add_patch(Rectangle((lo[h], lo[v]), hi[h] - lo[h], hi[v] - lo[v], fill=False, **style))


def _tool_view(ax, record: ThrowRecord, *, moment: GripperMoment, h: int, v: int) -> None:
    """The gripper in tool coordinates ``h`` (horizontal) and ``v`` (vertical), mm: the links at
    ``moment``, the fingers' open and closed outlines, the ball's path relative to the gripper and
    the ball at ``moment``."""
    touched = None if record.end is None else record.end.contact_link
    boxes = gripper_boxes_tool(moment.closed)
    for link, (lo, hi) in boxes.items():
        lo, hi = 1e3 * lo, 1e3 * hi
        colour = _FINGER if link in robot.FINGER_LINKS else _PALM
        patch = Rectangle((lo[h], lo[v]), hi[h] - lo[h], hi[v] - lo[v], fc=colour, alpha=0.7, **_edge(link, touched))
        ax.add_patch(patch)
    for side in (1, -1):
        _finger_outline(ax, side, closed=0.0, h=h, v=v, ec="0.45", ls="--", lw=0.8)
        _finger_outline(ax, side, closed=1.0, h=h, v=v, ec="0.45", ls=":", lw=0.8)
    ax.plot([], [], "s", color=_FINGER, ms=8, label=f"fingers, {100 * moment.closed:.0f} % closed")
    ax.plot([], [], "--", color="0.45", lw=0.8, label="open")
    ax.plot([], [], ":", color="0.45", lw=0.8, label="closed")
    if touched in boxes:
        ax.plot([], [], "s", mfc="none", mec=_TOUCHED, mew=2, ms=8, label=f"touched first: {touched}")
    # The view frames the gripper, widened to the ball at the moment when it is further out.
    hand = [boxes[link] for link in (robot.PALM_LINK, *robot.FINGER_LINKS)]
    lo_all = 1e3 * np.min([lo for lo, _ in hand], axis=0) - 40.0
    hi_all = 1e3 * np.max([hi for _, hi in hand], axis=0) + 40.0
    hi_all[2] += 120.0  # room for the incoming ball in front of the fingers (+z_tool)
    path = 1e3 * ball_path_tool(record)
    if len(path):
        ax.plot(path[:, h], path[:, v], ".-", color=TRUE, lw=0.8, ms=5, label="ball centre per frame (tool frame)")
    if moment.ball_world is not None:
        r_mm = 1e3 * BALL_RADIUS_M
        centre = 1e3 * (np.linalg.inv(moment.T_world_tool) @ np.append(moment.ball_world, 1.0))[:3]
        if len(path):
            # From the last frame the ball and the gripper were carried forward to the moment.
            ax.plot([path[-1, h], centre[h]], [path[-1, v], centre[v]], ":", color=TRUE, lw=1.2)
        ax.add_patch(Circle((centre[h], centre[v]), r_mm, fc=TRUE, alpha=0.25, ec=TRUE, lw=1.5, zorder=4))
        ax.plot(centre[h], centre[v], "+", color=TRUE, ms=9, mew=1.5, zorder=5, label=f"ball at the {moment.what}")
        lo_all = np.minimum(lo_all, centre - r_mm - 10.0)
        hi_all = np.maximum(hi_all, centre + r_mm + 10.0)
    ax.set_xlim(lo_all[h], hi_all[h])
    ax.set_ylim(lo_all[v], hi_all[v])
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)


def draw_gripper_views(side_ax, front_ax, *, record: ThrowRecord, moment: GripperMoment | None) -> None:
    """The gripper and the ball in the tool frame: from the side (z_tool, the approach axis, across;
    y_tool, the fingers' axis, up) and along the approach axis, as the ball sees it (y_tool across,
    x_tool down)."""
    if moment is None:
        for ax in (side_ax, front_ax):
            note(ax, "no robot state: the gripper cannot be placed")
        return
    _tool_view(side_ax, record, moment=moment, h=2, v=1)
    side_ax.set_xlabel("z_tool (mm): approach axis, the ball comes in along −z")
    side_ax.set_ylabel("y_tool (mm): the fingers close along it")
    side_ax.set_title(f"Gripper from the side at the {moment.what}")
    # One legend for both views, under them: the views keep their equal aspect at any size.
    handles, labels = side_ax.get_legend_handles_labels()
    side_ax.figure.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=8)
    _tool_view(front_ax, record, moment=moment, h=1, v=0)
    front_ax.invert_yaxis()  # seen from the ball, with y_tool to the right, x_tool points down
    front_ax.set_xlabel("y_tool (mm)")
    front_ax.set_ylabel("x_tool (mm, down)")
    front_ax.set_title("Along the approach axis (palm behind the fingers)")
