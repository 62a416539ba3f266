"""The lab's profiles, the thesis's lab and a real robot cell, as one set of switches (``CellConfig``);
what each part does is in docs/lab.md."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

import world_server.robot.urdf as robot
from protocol.conventions import Profile
from world_server.cell.layout import CAMERA_RATE_HZ
from world_server.cell.throws import Window
from world_server.robot.interpolator import JointLimits

__all__ = [
    "DEFAULT_PROFILE",
    "DRAG_CD_SPREAD",
    "HOME_Q_DEG",
    "CellConfig",
    "Profile",
    "REAL_LATENCY_S",
    "REAL_PHYSICS_HZ",
    "THESIS_PHYSICS_HZ",
]

THESIS_PHYSICS_HZ = 240
DRAG_CD_SPREAD = 0.15  # each throw's Cd uniform in (1 +- 0.15) of the nominal Cd: assumption
# With the gripper, 32 physics steps per 30 Hz frame: a 7 m/s ball moves 7.3 mm a step, inside
# Bullet's 20 mm speculative-contact margin, so it cannot pass a 12 mm finger unseen.
REAL_PHYSICS_HZ = 960
# Camera exposure to delivery (~1 frame) plus the robot controller's input cycle (docs/lab.md).
REAL_LATENCY_S = 0.060
# Where a real cell's arm waits for a throw, set up for its catch window: for the standard window
# the thesis's ready pose (the IK solution at that window's centre); for the extended one, whose
# crossings spread over a metre each way, the pose joint by joint in the middle (the median) of
# the best catches of its throws from the ready pose, so the arm has the least way to go to any
# of them (benchmarks/home_pose.py derives it).
_EXTENDED_HOME_Q_DEG = np.array([7.4, 35.4, 30.6, -15.6, -89.2, 6.9])
_EXTENDED_HOME_Q_DEG.setflags(write=False)
HOME_Q_DEG = {Window.STANDARD: robot.READY_Q_DEG, Window.EXTENDED: _EXTENDED_HOME_Q_DEG}


DEFAULT_PROFILE = Profile.REAL  # what every entry point runs unless told --profile thesis


@dataclass(frozen=True)
class CellConfig:
    """What the lab simulates. The defaults are the thesis profile.

    ``drag``: quadratic air drag on the ball, each throw's Cd drawn uniformly within ``drag_spread``
    (fraction) of nominal. ``latency_s``: frame capture to command effect. ``interpolator``: ruckig
    with ``limits`` instead of the per-axis speed clamp. ``gripper``: the palm and moving fingers,
    which the ball collides with, and the physical verdict. ``physics_hz``: physics rate, a
    multiple of the camera rate; None picks 960 Hz with the gripper, 240 Hz without.
    ``home_for_window``: the arm waits for each throw in its window's home pose (``HOME_Q_DEG``),
    as a cell set up for its work does; else in the thesis's start pose whatever the window.
    ``arm_windows``: a moved arm's ball-free frame is the last one with only the pixels the arm can
    cover re-rendered: the full render but at rare edge pixels (docs/lab.md).
    ``markers``: the gripper carries coloured spherical markers, visual only (real gripper only).
    """

    drag: bool = False
    drag_spread: float = DRAG_CD_SPREAD
    latency_s: float = 0.0
    interpolator: bool = False
    limits: JointLimits = JointLimits()
    gripper: bool = False
    window: Window = Window.STANDARD
    physics_hz: int | None = None
    home_for_window: bool = False
    arm_windows: bool = False
    markers: bool = False

    def __post_init__(self) -> None:
        if self.markers and not self.gripper:
            raise ValueError("gripper markers need the real gripper")
        if not (math.isfinite(self.drag_spread) and 0.0 <= self.drag_spread < 1.0):
            raise ValueError(f"drag spread must be in [0, 1), got {self.drag_spread}")
        if not (math.isfinite(self.latency_s) and 0.0 <= self.latency_s <= 1.0):
            raise ValueError(f"latency must be in [0, 1000] ms, got {1e3 * self.latency_s} ms")
        if not isinstance(self.window, Window):
            raise ValueError(f"window must be a Window, got {self.window!r}")
        if self.physics_hz is not None:
            steps = self.physics_hz / CAMERA_RATE_HZ
            if isinstance(self.physics_hz, bool) or not isinstance(self.physics_hz, int) or steps < 1 or steps % 1:
                raise ValueError(
                    f"physics rate must be a whole multiple of the {CAMERA_RATE_HZ:g} Hz camera rate, "
                    f"got {self.physics_hz!r}"
                )

    @classmethod
    def for_profile(cls, profile: Profile, **overrides) -> CellConfig:
        """The profile's defaults with ``overrides`` (field name -> value) applied."""
        if profile is Profile.REAL:
            base = cls(
                drag=True,
                latency_s=REAL_LATENCY_S,
                interpolator=True,
                gripper=True,
                window=Window.EXTENDED,
                home_for_window=True,
                arm_windows=True,
                markers=True,
            )
        elif profile is Profile.THESIS:
            base = cls()
        else:
            raise ValueError(f"profile must be a Profile, got {profile!r}")
        return dataclasses.replace(base, **overrides)

    @property
    def home_q_deg(self) -> np.ndarray:
        """Where the arm stands at each throw's release (deg): the home pose of the cell's window, or
        the thesis's start pose."""
        return HOME_Q_DEG[self.window] if self.home_for_window else robot.READY_Q_DEG

    @property
    def home_q_rad(self) -> np.ndarray:
        return np.deg2rad(self.home_q_deg)

    @property
    def rate_hz(self) -> int:
        """The physics rate in use."""
        if self.physics_hz is not None:
            return self.physics_hz
        return REAL_PHYSICS_HZ if self.gripper else THESIS_PHYSICS_HZ

    @property
    def steps_per_frame(self) -> int:
        return round(self.rate_hz / CAMERA_RATE_HZ)
