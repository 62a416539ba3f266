"""The arm's joint speeds and accelerations over one throw against the interpolator's limits
(docs/harness.md#joint-motion)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

import protocol
from world_server.robot import urdf as robot

from ..rundata import ThrowRecord
from .canvas import figure, legend, note, save

__all__ = ["JointMotion", "draw_joint_motion", "joint_motion", "joint_motion_figure"]

_LIMIT_STYLE = dict(color="k", ls="--", lw=1.0)


@dataclass(frozen=True)
class JointMotion:
    """One throw's joint speeds and accelerations, SI units.

    ``t_speed_s`` (N,) and ``speed_rad_s`` (N, 6): the joint velocities and when; ``t_acc_s``
    (M,) and ``acc_rad_s2`` (M, 6): the accelerations, at the middle of each interval; ``reported``
    says whether the speeds are the robot's reported ones (True) or differences of its angles.
    """

    t_speed_s: np.ndarray
    speed_rad_s: np.ndarray
    t_acc_s: np.ndarray
    acc_rad_s2: np.ndarray
    reported: bool


def _rate(t_s: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Differences of ``values`` (N, 6) over ``t_s`` (N,), at the interval middles."""
    dt = np.diff(t_s)
    return 0.5 * (t_s[1:] + t_s[:-1]), np.diff(values, axis=0) / dt[:, None]


def joint_motion(states: list[protocol.RobotState]) -> JointMotion:
    """The joint speeds and accelerations of a throw's robot states (in time order; a state not
    later than the one before it is dropped, it adds no interval)."""
    kept: list[protocol.RobotState] = []
    for state in states:
        if not kept or state.t_s > kept[-1].t_s:
            kept.append(state)
    t_s = np.array([s.t_s for s in kept], dtype=float)
    reported = bool(kept) and all(s.qd_deg_s is not None for s in kept)
    if reported:
        t_speed, speed = t_s, np.deg2rad(np.array([s.qd_deg_s for s in kept]))
    elif len(kept) >= 2:
        t_speed, speed = _rate(t_s, np.deg2rad(np.array([s.q_deg for s in kept])))
    else:
        t_speed, speed = np.zeros(0), np.zeros((0, 6))
    if len(t_speed) >= 2:
        t_acc, acc = _rate(t_speed, speed)
    else:
        t_acc, acc = np.zeros(0), np.zeros((0, 6))
    return JointMotion(t_speed, speed.reshape(-1, 6), t_acc, acc.reshape(-1, 6), reported)


def _events(ax, record: ThrowRecord) -> None:
    """Vertical lines at the gripper's close, the ball's first contact and its crossing."""
    end = record.end
    closes = sorted({c.t_close_s for c in record.commands if c.t_close_s is not None})
    if closes:
        ax.axvline(closes[-1], color="tab:purple", ls="-.", lw=1.0, label=f"close commanded ({closes[-1]:.3f} s)")
    if end is not None and end.contact_t_s is not None:
        ax.axvline(end.contact_t_s, color="tab:red", ls="-", lw=1.0, label=f"first contact ({end.contact_t_s:.3f} s)")
    if end is not None and end.t_cross_s is not None:
        ax.axvline(end.t_cross_s, color="0.4", ls=":", lw=1.2, label=f"crossing X = −3 ({end.t_cross_s:.3f} s)")


def _panel(ax, *, t_s: np.ndarray, values: np.ndarray, limits: np.ndarray, unit: str, scale: float) -> None:
    """Each joint's ``values`` as a percentage of its limit, labelled with the limit (in ``unit``,
    the SI limit times ``scale``) and the joint's peak."""
    percent = 100.0 * values / limits
    for j in range(6):
        peak = float(np.abs(percent[:, j]).max())
        label = f"joint {j + 1}: limit {scale * limits[j]:g} {unit}, peak {peak:.0f} %"
        ax.plot(t_s, percent[:, j], ".-", color=f"C{j}", lw=1.2, ms=5, label=label)
    ax.axhline(100.0, **_LIMIT_STYLE)
    ax.axhline(-100.0, **_LIMIT_STYLE)
    top = max(115.0, 1.08 * float(np.abs(percent).max()))
    ax.set_ylim(-top, top)


def draw_joint_motion(record: ThrowRecord, *, title: str, path: Path, written: list[Path]) -> None:
    """``joint_motion_figure`` saved as ``path``."""
    save(joint_motion_figure(record, title), path, written)


def joint_motion_figure(record: ThrowRecord, title: str) -> Figure:
    """Joint speeds (top) and accelerations (bottom) of ``record``'s throw as percentages of their
    limits, one line per joint labelled ``joint N: ...``, with the gripper's close, the first
    contact and the crossing marked."""
    motion = joint_motion(record.states)
    fig, axes = figure(2, 1, (12, 8.2))
    speed_ax, acc_ax = axes[0][0], axes[1][0]
    speed_limits, acc_limits = robot.JOINT_SPEED_RAD_S, robot.JOINT_ACC_RAD_S2
    if len(motion.t_speed_s):
        _panel(
            speed_ax,
            t_s=motion.t_speed_s,
            values=motion.speed_rad_s,
            limits=speed_limits,
            unit="°/s",
            scale=float(np.rad2deg(1.0)),
        )
    else:
        note(speed_ax, "fewer than two robot states: no joint speed")
    if len(motion.t_acc_s):
        _panel(acc_ax, t_s=motion.t_acc_s, values=motion.acc_rad_s2, limits=acc_limits, unit="rad/s²", scale=1.0)
    else:
        note(acc_ax, "fewer than three robot states: no joint acceleration")
    how = "reported by the robot (RobotState.qd_deg_s)" if motion.reported else "differences of the joint angles"
    speed_ax.set_title(f"Joint speeds, {how}")
    acc_ax.set_title("Joint accelerations: differences of the speeds over each frame (the frame's mean)")
    speed_ax.set_ylabel("speed / axis speed limit (%)")
    acc_ax.set_ylabel("acceleration / limit (%)")
    for ax in (speed_ax, acc_ax):
        _events(ax, record)
        ax.plot([], [], **_LIMIT_STYLE, label="± limit")
        ax.set_xlabel("t (s since release)")
        ax.grid(alpha=0.3)
        legend(ax, loc="center left", bbox_to_anchor=(1.01, 0.5))
    limits = "limits: the axis speeds and the real cell's interpolator accelerations (world_server.robot.urdf)"
    fig.suptitle(f"{title}\nsampled at the camera frames (30 Hz); {limits}")
    return fig
