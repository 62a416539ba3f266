"""Pipelines side by side on the same seeded throws, condition by condition (``catchlab compare``;
docs/harness.md#compare)."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from protocol.conventions import CAMERA_RATE_HZ
from vision_controller.config import Detector, Estimator, Planner, PlannerConfig, Servo
from world_server.cell.disturbances import parse_knock
from world_server.cell.profile import Profile
from world_server.cell.throws import Window
from world_server.imaging.camera_model import CameraMode, Switch

from .calibration import MEASURED, NOMINAL
from .camera_settings import CAMERA_PARTS
from .evaluation import evaluate
from .rundata import ThrowRecord
from .settings import RunSettings

__all__ = [
    "CATCHER",
    "THESIS_PIPELINE",
    "TIME_TO_CATCH_EDGES_S",
    "VARIED",
    "Cell",
    "CompareResult",
    "CompareSettings",
    "Condition",
    "NO_DISTURBANCE",
    "Pipeline",
    "compare",
    "conditions",
    "disturbance_settings",
    "error_by_time_to_catch",
]

# The RunSettings fields each cell sets itself (condition and pipeline): not options of the comparison.
VARIED = (
    "profile",
    "window",
    "centroid_noise_px",
    "drop_frames",
    "estimator",
    "planner",
    "cameras",
    "calibration",
    "detector",
    "servo",
    "knock_camera",
    "base_shift_mm",
    "kinematic_error",
)
NO_DISTURBANCE = "none"
# Bins of the time left, at a prediction's frame, until the ball crosses the catch plane (s).
TIME_TO_CATCH_EDGES_S = (0.0, 0.1, 0.2, 0.3, 0.4, math.inf)


@dataclass(frozen=True)
class Pipeline:
    """An estimator and a planner, written ``estimator+planner`` (``drag+intercept``), and optionally
    the servo loop, ``estimator+planner+servo`` (``drag+intercept+closed``; without it the
    controller's default, open)."""

    estimator: Estimator
    planner: Planner
    servo: Servo | None = None

    @property
    def name(self) -> str:
        servo = "" if self.servo is None else f"+{self.servo.value}"
        return f"{self.estimator.value}+{self.planner.value}{servo}"

    @classmethod
    def parse(cls, text: str) -> Pipeline:
        """ValueError unless ``text`` is ``ESTIMATOR+PLANNER[+SERVO]`` with known names."""
        parts = text.strip().split("+")
        try:
            if len(parts) not in (2, 3):
                raise ValueError
            servo = Servo(parts[2]) if len(parts) == 3 else None
            return cls(Estimator(parts[0]), Planner(parts[1]), servo)
        except ValueError:
            estimators = "|".join(e.value for e in Estimator)
            planners = "|".join(p.value for p in Planner)
            servos = "|".join(v.value for v in Servo)
            raise ValueError(
                f"pipeline {text!r}: expected {estimators} + {planners} [+ {servos}], e.g. drag+intercept+closed"
            ) from None


def disturbance_settings(text: str) -> dict:
    """The run settings of a disturbance written as ``catchlab compare --disturbances`` takes it:
    ``none``, ``knock-camera=CAM:THROW:MM:DEG``, ``base-shift=MM`` or ``kinematic-error``; ValueError
    saying what is wrong (the world checks the values' ranges)."""
    name, _, value = str(text).strip().partition("=")
    if name == NO_DISTURBANCE and not value:
        return {}
    if name == "knock-camera":
        parse_knock(value)
        return {"knock_camera": value}
    if name == "base-shift":
        try:
            return {"base_shift_mm": float(value)}
        except ValueError:
            raise ValueError(f"disturbance {text!r}: base-shift=MM takes a number of mm") from None
    if name == "kinematic-error" and not value:
        return {"kinematic_error": Switch.ON}
    raise ValueError(
        f"disturbance {text!r}: expected none, knock-camera=CAM:THROW:MM:DEG, base-shift=MM or kinematic-error"
    )


THESIS_PIPELINE = Pipeline(Estimator.THESIS, Planner.PLANE)
CATCHER = Pipeline(Estimator.DRAG, Planner.INTERCEPT)


@dataclass(frozen=True)
class Condition:
    profile: Profile
    window: Window
    centroid_noise_px: float = 0.0
    drop_frames: float = 0.0
    cameras: CameraMode = CameraMode.IDEAL
    calibration: str = MEASURED  # harness.calibration: measured, nominal, truth or a file's path
    detector: Detector = Detector.COLOR
    disturbance: str = NO_DISTURBANCE  # as disturbance_settings takes it

    def __post_init__(self) -> None:
        disturbance_settings(self.disturbance)

    @property
    def label(self) -> str:
        parts = [self.profile.value, self.window.value]
        if self.cameras is not CameraMode.IDEAL:
            parts.append(f"{self.cameras.value} cameras")
        if self.cameras is not CameraMode.IDEAL:
            parts.append(f"{self.calibration} calibration")
        if self.detector is not Detector.COLOR:
            parts.append(f"{self.detector.value} detector")
        if self.centroid_noise_px:
            parts.append(f"{self.centroid_noise_px:g} px")
        if self.drop_frames:
            parts.append(f"{100 * self.drop_frames:g} % lost")
        if self.disturbance != NO_DISTURBANCE:
            parts.append(self.disturbance)
        return ", ".join(parts)


def conditions(
    *,
    profiles: Sequence[Profile],
    windows: Sequence[Window],
    noise_px: Sequence[float],
    drops: Sequence[float],
    cameras: Sequence[CameraMode] = (CameraMode.IDEAL,),
    calibrations: Sequence[str] = (MEASURED,),
    detectors: Sequence[Detector] = (Detector.COLOR,),
    disturbances: Sequence[str] = (NO_DISTURBANCE,),
) -> tuple[Condition, ...]:
    """Every combination, cameras by cameras, calibration by calibration, detector by detector,
    profile by profile, window by window, then noise, then frame loss, then disturbance; ideal
    cameras only with the first of measured or nominal given (their camera info is the truth,
    which both then take) and never with the truth."""
    exact = [k for k in calibrations if k in (MEASURED, NOMINAL)][:1]
    grid = itertools.product(cameras, calibrations, detectors, profiles, windows, noise_px, drops, disturbances)
    return tuple(
        Condition(p, w, float(n), float(d), c, k, detector, disturbance)
        for c, k, detector, p, w, n, d, disturbance in grid
        if c is not CameraMode.IDEAL or k in exact
    )


@dataclass(frozen=True)
class CompareSettings:
    """``run`` gives the throws, seed, jobs and the processes' other settings; each cell replaces
    its profile, window, noise, frame loss, estimator and planner (and writes no report of its own)."""

    run: RunSettings
    conditions: tuple[Condition, ...]
    pipelines: tuple[Pipeline, ...] = (THESIS_PIPELINE, CATCHER)
    report: Path | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "conditions", tuple(self.conditions))
        object.__setattr__(self, "pipelines", tuple(self.pipelines))
        if not self.conditions or not self.pipelines:
            raise ValueError("compare: needs at least one condition and one pipeline")
        for condition in self.conditions:
            if condition.cameras is CameraMode.REAL and condition.centroid_noise_px:
                raise ValueError(f"compare: condition {condition.label!r}: real cameras take no centroid noise")
            if condition.centroid_noise_px < 0 or not 0.0 <= condition.drop_frames < 1.0:
                raise ValueError(
                    f"compare: condition {condition.label!r} has a noise < 0 or a frame loss not in [0, 1)"
                )
        for pipeline in self.pipelines:
            PlannerConfig(estimator=pipeline.estimator, planner=pipeline.planner)  # a bad pairing fails now

    @staticmethod
    def run_cameras(grid: Sequence[Condition]) -> CameraMode:
        """The run settings' cameras: real when some condition has real cameras, so that the real
        cameras' part switches are taken (``cell_run`` gives them to those conditions only)."""
        return CameraMode.REAL if any(c.cameras is CameraMode.REAL for c in grid) else CameraMode.IDEAL

    def cell_run(self, condition: Condition, pipeline: Pipeline) -> RunSettings:
        # The real cameras' part switches apply to the conditions with real cameras only.
        parts = {} if condition.cameras is CameraMode.REAL else dict.fromkeys(CAMERA_PARTS[1:])
        return dataclasses.replace(
            self.run,
            **parts,
            cameras=condition.cameras,
            calibration=condition.calibration,
            detector=condition.detector,
            profile=condition.profile,
            window=condition.window,
            centroid_noise_px=condition.centroid_noise_px,
            drop_frames=condition.drop_frames,
            estimator=pipeline.estimator,
            planner=pipeline.planner,
            servo=pipeline.servo,
            **(
                dict.fromkeys(("knock_camera", "base_shift_mm", "kinematic_error"))
                | disturbance_settings(condition.disturbance)
            ),
            report=None,
            plots=None,
        )


@dataclass(frozen=True)
class Cell:
    condition: Condition
    pipeline: Pipeline
    figures: dict  # JSON-ready: see ``cell_figures``

    def as_dict(self) -> dict:
        c = self.condition
        condition = {
            "profile": c.profile.value,
            "window": c.window.value,
            "centroid_noise_px": c.centroid_noise_px,
            "drop_frames": c.drop_frames,
            "cameras": c.cameras.value,
            "calibration": c.calibration,
            "detector": c.detector.value,
        }
        if c.disturbance != NO_DISTURBANCE:
            condition["disturbance"] = c.disturbance
        return {"condition": condition, "pipeline": self.pipeline.name, **self.figures}


@dataclass(frozen=True)
class CompareResult:
    settings: CompareSettings
    cells: tuple[Cell, ...]

    def cell(self, condition: Condition, pipeline: Pipeline) -> Cell:
        return next(c for c in self.cells if c.condition == condition and c.pipeline == pipeline)


def error_by_time_to_catch(throws: Sequence[dict]) -> list[dict]:
    """Median and count of the report's prediction errors per bin of the time left until the
    ball crossed the catch plane, taken at each prediction's frame (``TIME_TO_CATCH_EDGES_S``)."""
    left, errors = [], []
    for throw in throws:
        if throw.get("t_cross_s") is None:
            continue
        for p in throw["predictions"]:
            left.append(throw["t_cross_s"] - p["frame"] / CAMERA_RATE_HZ)
            errors.append(p["error_m"])
    left_s, error_m = np.asarray(left), np.asarray(errors)
    rows = []
    for lo, hi in itertools.pairwise(TIME_TO_CATCH_EDGES_S):
        inside = error_m[(left_s >= lo) & (left_s < hi)]
        median = float(np.median(inside)) if len(inside) else None
        rows.append({"from_s": lo, "to_s": None if math.isinf(hi) else hi, "count": len(inside), "median_m": median})
    return rows


def cell_figures(report: dict) -> dict:
    """What the comparison keeps of one run's report."""
    summary = report["summary"]
    geometric = summary["catch_rate_geometric"]
    return {
        "throws": summary["throws"],
        "catch_rate": summary["catch_rate"],
        # The thesis's lab judges geometrically: there the two verdicts are one.
        "catch_rate_geometric": summary["catch_rate"] if geometric is None else geometric,
        "miss_reasons": summary["miss_reasons"] or {},
        "miss_m": summary["miss_m"],
        "final_prediction_error_m": summary["final_prediction_error_m"],
        "prediction_error_by_time_to_catch": error_by_time_to_catch(report["throws"]),
        "detection": summary.get("detection"),
        # Real cameras: the rays' cameras against the truth (docs/report.md, rig_error).
        "rig_error_rms_m": summary.get("rig_error_rms_m"),
        "catch_prediction_error_m": summary.get("catch_prediction_error_m"),
    }


def compare(
    settings: CompareSettings,
    on_cell: Callable[[Condition, Pipeline], None] | None = None,
    on_throw: Callable[[ThrowRecord], None] | None = None,
) -> CompareResult:
    """Run every pipeline in every condition (``on_cell`` before each run); write the report
    (JSON) where ``settings.report`` says. A failed run raises what ``evaluate`` raises."""
    cells = []
    for condition in settings.conditions:
        for pipeline in settings.pipelines:
            if on_cell is not None:
                on_cell(condition, pipeline)
            evaluation = evaluate(settings.cell_run(condition, pipeline), on_throw)
            cells.append(Cell(condition, pipeline, cell_figures(evaluation.report)))
    result = CompareResult(settings, tuple(cells))
    if settings.report is not None:
        document = {
            "settings": {k: v for k, v in settings.run.report_settings().items() if k not in VARIED},
            "pipelines": [p.name for p in settings.pipelines],
            "cells": [c.as_dict() for c in cells],
        }
        Path(settings.report).write_text(json.dumps(document, indent=2) + "\n")
    return result
