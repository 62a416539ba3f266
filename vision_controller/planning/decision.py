"""What the per-frame pipeline decides for one frame pair: the command, why, and what it saw."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from protocol.conventions import DecisionStatus
from vision_controller.estimation.prediction import Crossing
from vision_controller.estimation.regression import ThrowEstimate

__all__ = ["Decision"]


@dataclass(frozen=True, eq=False)
class Decision:
    """What to command for one frame pair, and why."""

    q_deg: np.ndarray
    samples: int  # 3-D samples of this throw so far
    status: DecisionStatus  # PREDICTED, or why the last command (the ready pose at first) was kept
    crossing: Crossing | None = None  # the prediction this command serves, if any
    estimate: ThrowEstimate | None = None  # this frame pair's identification, if any
    p_world: np.ndarray | None = None  # this frame pair's triangulated ball, if seen by both
    uv: dict = field(default_factory=dict)  # camera id -> (2,) centroid, for cameras that saw it
    detail: str = ""  # free text for people (which grasp point, which limit); no code compares it
    # Planner INTERCEPT: arrive at q_deg at t_arrive_s, start closing the fingers at t_close_s.
    t_arrive_s: float | None = None
    t_close_s: float | None = None
    # Estimator DRAG: the estimated drag coefficient (1/m); planner INTERCEPT: the 1-sigma lateral
    # uncertainty of the catch point (m) and the loop latency the decision assumed (s).
    drag_k_per_m: float | None = None
    catch_sigma_m: float | None = None
    latency_s: float | None = None
    # Servo CLOSED: camera id -> the correction (6,) its projection carried, rotation vector (rad)
    # and translation (m) in its calibrated frame (``servo.PoseCorrection.xi``).
    servo_correction: dict = field(default_factory=dict)
    # With the nominal calibration: camera id -> the lens (k1, focal_rel, k2) and the time offset (s) learnt.
    servo_lens: dict = field(default_factory=dict)
    servo_time_offset_s: dict = field(default_factory=dict)
    # Camera id -> True if the ball was found in its tracking window, False if the image was searched whole.
    window: dict = field(default_factory=dict)
