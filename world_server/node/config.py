"""The world server's settings: its id and clock, how long it waits for whom, its noise and its cell."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from protocol import keys
from protocol.conventions import Clock
from world_server.cell.disturbances import Disturbances
from world_server.cell.profile import DEFAULT_PROFILE, CellConfig
from world_server.imaging.camera_model import CameraModelConfig
from world_server.imaging.noise import NoiseConfig

__all__ = ["Task", "WorldConfig"]


class Task(Enum):
    """What a world serves: throws to catch, or a board and a held target to calibrate with."""

    CATCH = "catch"
    CALIBRATION = "calibration"


@dataclass(frozen=True)
class WorldConfig:
    """What one world server runs: its parts' own configs (``noise``, ``cell``) check themselves."""

    world_id: str = "lab"
    clock: Clock = Clock.LOCKSTEP
    command_timeout_s: float = 2.0  # lockstep: wait this long for the answer to a frame
    controller_timeout_s: float = 60.0  # wait this long for a controller to appear (or return)
    command_watchdog_s: float = 0.25  # realtime: hold the robot still when commands stop coming
    max_flight_s: float = 3.0
    noise: NoiseConfig = NoiseConfig()
    cell: CellConfig = CellConfig.for_profile(DEFAULT_PROFILE)
    cameras: CameraModelConfig = CameraModelConfig()  # ideal pinholes, or real cameras (docs/cameras.md)
    seed: int = 0  # of the per-throw drag coefficients
    first_throw_id: int = 0  # the id of the first throw served (a shard of a longer list)
    # Begin the first throw only once an observer's token is there too (keys.ROLE_OBSERVER), within
    # controller_timeout_s: a follower started alongside must not miss the run's first messages.
    await_observer: bool = False
    task: Task = Task.CATCH
    session_limit_s: float = 1200.0  # the calibration task: its session ends after this much simulated time
    disturbances: Disturbances = Disturbances()  # after calibration: knocked cameras, a moved base, the arm's error

    def __post_init__(self) -> None:
        if not isinstance(self.clock, Clock):
            raise ValueError(f"clock must be a Clock, got {self.clock!r}")
        if not isinstance(self.task, Task):
            raise ValueError(f"task must be a Task, got {self.task!r}")
        if self.task is Task.CALIBRATION and not self.cameras.real:
            raise ValueError("the calibration task needs real cameras (--cameras real)")
        d = self.disturbances
        if d.any and not self.cell.gripper:
            raise ValueError("disturbances (--knock-camera, --base-shift, --kinematic-error) need the real cell")
        if d.knocks and not self.cameras.real:
            raise ValueError("--knock-camera needs real cameras (--cameras real)")
        if self.task is Task.CALIBRATION and (d.knocks or d.base_shift_mm):
            raise ValueError("--knock-camera and --base-shift disturb a calibrated cell: not in the calibration task")
        keys.check_chunk(self.world_id, "world id")
        for name in (
            "command_timeout_s",
            "session_limit_s",
            "controller_timeout_s",
            "command_watchdog_s",
            "max_flight_s",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        for name, value in (("seed", self.seed), ("first throw id", self.first_throw_id)):
            if value < 0:
                raise ValueError(f"{name} must be >= 0, got {value}")
