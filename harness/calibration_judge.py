"""A measured cell calibration judged against the world's truth (its ``TrueCalibration`` messages):
per camera and over the catch region, beside the targets of the calibration issue, and the report's
layout as msgspec Structs (docs/calibration.md, docs/report.md)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec
import numpy as np

import protocol
from protocol.conventions import CAMERA_IDS
from vision_controller.cameras.calibration_error import CameraError, CatchRegionError, camera_error, catch_region_error
from vision_controller.cameras.calibration_file import CameraCalibration, CellCalibration
from vision_controller.cameras.extrinsics import CameraModel

__all__ = [
    "CALIBRATION_REPORT_VERSION",
    "TARGETS",
    "CalibrationJudgement",
    "CalibrationReport",
    "calibration_report",
    "judge_calibration",
    "judgement_table",
    "true_cameras",
    "validate_calibration_report",
    "write_calibration_report",
]

CALIBRATION_REPORT_VERSION = 1

# The calibration issue's targets: each figure must be at most this (wall_s: the whole of catchlab calibrate).
TARGETS = {
    "reprojection_rms_px": 0.3,
    "focal_error_rel": 0.005,
    "principal_point_error_px": 2.0,
    "distortion_error_px": 0.5,
    "time_offset_error_s": 0.5e-3,
    "catch_region_rms_error_m": 0.002,
    "catch_region_max_error_m": 0.005,
    "wall_s": 120.0,
}
_CAMERA_TARGETS = tuple(name for name in TARGETS if name in CameraError.__dataclass_fields__)


def true_cameras(truths: Mapping[str, protocol.TrueCalibration]) -> tuple[tuple[CameraCalibration, ...], np.ndarray]:
    """The cameras as built, in the robot base frame, in ``CAMERA_IDS`` order, and the true base pose.

    Raises
    ------
    ValueError
        If a camera's truth is missing, the truths disagree on the base, or one has no time offset.
    """
    missing = [cam for cam in CAMERA_IDS if cam not in truths]
    if missing:
        raise ValueError(f"no true calibration of {', '.join(missing)}")
    T_world_base = np.asarray(truths[CAMERA_IDS[0]].T_world_base, dtype=float)
    cameras = []
    for cam in CAMERA_IDS:
        true = truths[cam]
        if not np.allclose(true.T_world_base, T_world_base, atol=1e-12):
            raise ValueError(f"the true calibrations disagree on the robot base ({cam})")
        if true.time_offset_s is None:
            raise ValueError(f"{cam}'s true calibration has no time offset (synced shutters?)")
        T_base_camera = np.linalg.inv(T_world_base) @ np.asarray(true.T_world_camera, dtype=float)
        model = CameraModel(np.asarray(true.K), np.asarray(true.dist_coeffs), T_base_camera)
        cameras.append(CameraCalibration.from_model(cam, model, (true.width, true.height), true.time_offset_s, 0.0, 0))
    return tuple(cameras), T_world_base


@dataclass(frozen=True)
class CalibrationJudgement:
    """Per camera its errors, for the pair the catch region's."""

    cameras: dict[str, CameraError]
    catch_region: CatchRegionError

    def figures(self) -> dict[str, float]:
        """Each target's figure: the worse camera's for a per-camera one."""
        worst = {name: max(getattr(e, name) for e in self.cameras.values()) for name in _CAMERA_TARGETS}
        region = self.catch_region
        return {
            **worst,
            "catch_region_rms_error_m": region.catch_region_rms_error_m,
            "catch_region_max_error_m": region.catch_region_max_error_m,
        }


def judge_calibration(
    measured: CellCalibration, truths: Mapping[str, protocol.TrueCalibration]
) -> CalibrationJudgement:
    """``measured`` against the world's truth.

    Raises
    ------
    ValueError
        If a camera is missing on either side (``true_cameras``, ``CellCalibration.camera``).
    """
    true, T_world_base = true_cameras(truths)
    try:
        ours = tuple(measured.camera(t.camera_name) for t in true)
    except KeyError as exc:
        raise ValueError(str(exc.args[0])) from None
    errors = {m.camera_name: camera_error(m, t) for m, t in zip(ours, true)}
    return CalibrationJudgement(errors, catch_region_error(ours, true, T_world_base))


Magnitude = Annotated[float, msgspec.Meta(ge=0.0)]


class _Object(msgspec.Struct, forbid_unknown_fields=True):
    """A JSON object with exactly these fields."""


class CameraErrors(_Object):
    reprojection_rms_px: Magnitude
    focal_error_rel: Magnitude
    principal_point_error_px: Magnitude
    distortion_error_px: Magnitude
    position_error_m: Magnitude
    rotation_error_deg: Magnitude
    time_offset_error_s: Magnitude


class CatchRegion(_Object):
    catch_region_rms_error_m: Magnitude
    catch_region_max_error_m: Magnitude
    points: Annotated[int, msgspec.Meta(ge=0)]


class CalibrationReport(_Object):
    schema: Literal["catchlab.calibration_report"]
    schema_version: Literal[CALIBRATION_REPORT_VERSION]
    settings: dict[str, Any]  # free-form, plain JSON: how the calibration ran
    calibration_file: str
    cameras: dict[str, CameraErrors]
    catch_region: CatchRegion
    wall_s: Magnitude
    cpu_s: Magnitude  # both processes' CPU time (user and system)
    load_1min: Magnitude  # the machine's load at the end: others' work lengthens wall_s
    world_ms_per_tick: dict[str, Magnitude]  # the world's time per frame tick by stage
    targets: dict[str, float]
    met: dict[str, bool]  # per target: the figure (the worse camera's) within it


def calibration_report(
    judgement: CalibrationJudgement,
    *,
    settings: dict,
    calibration_file: str,
    wall_s: float,
    cpu_s: float = 0.0,
    load_1min: float = 0.0,
    world_ms_per_tick: dict[str, float] | None = None,
) -> dict:
    """The report (plain JSON) of one judged calibration."""
    figures = {**judgement.figures(), "wall_s": wall_s}
    report = {
        "schema": "catchlab.calibration_report",
        "schema_version": CALIBRATION_REPORT_VERSION,
        "settings": settings,
        "calibration_file": calibration_file,
        "cameras": {cam: asdict(error) for cam, error in judgement.cameras.items()},
        "catch_region": asdict(judgement.catch_region),
        "wall_s": wall_s,
        "cpu_s": cpu_s,
        "load_1min": load_1min,
        "world_ms_per_tick": dict(world_ms_per_tick or {}),
        "targets": dict(TARGETS),
        "met": {name: bool(figures[name] <= limit) for name, limit in TARGETS.items()},
    }
    validate_calibration_report(report)
    return report


def validate_calibration_report(report: dict) -> None:
    """ValueError naming the first field that does not follow the layout, as msgspec names it
    (``$.cameras[...].focal_error_rel``: a map's key is ``[...]``)."""
    try:
        msgspec.convert(report, CalibrationReport, strict=True)
    except msgspec.ValidationError as exc:
        raise ValueError(f"calibration report: {exc}") from None
    for where, value in (("wall_s", report["wall_s"]), *report["targets"].items()):
        if not math.isfinite(value):
            raise ValueError(f"calibration report: {where}: non-finite number {value}")


def write_calibration_report(report: dict, path: str | Path) -> None:
    Path(path).write_text(json.dumps(report, indent=2) + "\n")


def _shown(name: str, value: float) -> str:
    if name.endswith("_rel"):
        return f"{100 * value:.3f} %"
    if name.endswith("_s"):
        return f"{1e3 * value:.3f} ms" if name != "wall_s" else f"{value:.1f} s"
    if name.endswith("_m"):
        return f"{1e3 * value:.2f} mm"
    if name.endswith("_deg"):
        return f"{value:.3f} deg"
    return f"{value:.3f} px"


def judgement_table(judgement: CalibrationJudgement, wall_s: float) -> str:
    """The errors per camera and for the pair beside the targets, for a person."""
    cams = list(judgement.cameras)
    rows = [f"{'':<26}" + "".join(f"{cam:>14}" for cam in cams) + f"{'target':>14}"]
    for name in CameraError.__dataclass_fields__:
        values = "".join(f"{_shown(name, getattr(judgement.cameras[cam], name)):>14}" for cam in cams)
        target = _shown(name, TARGETS[name]) if name in TARGETS else "reported"
        worst = max(getattr(judgement.cameras[cam], name) for cam in cams)
        mark = "" if name not in TARGETS else ("  ok" if worst <= TARGETS[name] else "  MISSED")
        rows.append(f"{name:<26}{values}{'<= ' + target:>14}{mark}")
    region = judgement.catch_region
    pair = {name: getattr(region, name) for name in ("catch_region_rms_error_m", "catch_region_max_error_m")}
    for name, value in {**pair, "wall_s": wall_s}.items():
        mark = "  ok" if value <= TARGETS[name] else "  MISSED"
        target = "<= " + _shown(name, TARGETS[name])
        rows.append(f"{name:<26}{_shown(name, value):>{14 * len(cams)}}{target:>14}{mark}")
    rows.append(f"(catch region: {region.points} grid points in view of both cameras, robot base frame)")
    return "\n".join(rows)
