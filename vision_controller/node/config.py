"""The controller process's settings: which world, how long to wait for it, the cameras' calibration
and the pipeline it runs."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from protocol import keys
from vision_controller.config import PlannerConfig, Profile, pipeline_for

__all__ = ["ControllerConfig"]


@dataclass(frozen=True)
class ControllerConfig:
    """The process around the pipeline; the defaults serve the real cell with its catcher."""

    world_id: str = "lab"
    calibration_timeout_s: float = 30.0
    state_wait_s: float = 0.25  # intercept: how long a frame pair may wait for its robot state
    pipeline: PlannerConfig = pipeline_for(Profile.REAL)
    # The cell's calibration file (docs/calibration.md); None: the world's CameraInfo, as it says.
    calibration: Path | None = None

    def __post_init__(self) -> None:
        keys.check_chunk(self.world_id, "world id")
        if not (np.isfinite(self.calibration_timeout_s) and self.calibration_timeout_s > 0):
            raise ValueError(f"calibration timeout must be a finite number of s > 0, got {self.calibration_timeout_s}")
        if not self.state_wait_s >= 0:
            raise ValueError(f"state_wait_s must be >= 0, got {self.state_wait_s}")
        if not isinstance(self.pipeline, PlannerConfig):
            raise ValueError(f"pipeline must be a PlannerConfig, got {self.pipeline!r}")
        if self.calibration is not None and not isinstance(self.calibration, Path):
            raise ValueError(f"calibration must be a Path or None, got {self.calibration!r}")
