"""The layout of the run report as msgspec Structs, and its check naming the first broken field
(docs/report.md)."""

from __future__ import annotations

import math
import re
from typing import Annotated, Any, Literal

import msgspec

from protocol.conventions import STAGES

__all__ = ["SCHEMA_VERSION", "Report", "validate_report"]

SCHEMA_VERSION = 1

Count = Annotated[int, msgspec.Meta(ge=0)]
Distance = Annotated[float, msgspec.Meta(ge=0.0)]
XYZ = tuple[float, float, float]


class _Object(msgspec.Struct, forbid_unknown_fields=True):
    """A JSON object with exactly these fields."""


class Params(_Object):
    x0: float
    y0: float
    z0: float
    v0: float
    theta_deg: float
    phi_deg: float


class SamplesDetected(_Object):
    cam2: Count
    cam3: Count
    both: Count


class Prediction(_Object):
    frame: int
    samples: Count
    t_P_s: float | None
    Y_P: float
    Z_P: float
    error_m: Distance | None
    t_P_error_s: float | None


class ServoCorrection(_Object):
    """One camera's correction: ``xi`` rotation vector (rad) then translation (m) in its calibrated
    frame, and their sizes; with the nominal calibration the lens (``k1``, ``focal_rel``, ``k2``)
    and the ``time_offset_s`` learnt."""

    xi: list[float]
    rotation_deg: float
    translation_m: float
    k1: float | None = None
    focal_rel: float | None = None
    k2: float | None = None
    time_offset_s: float | None = None


class CameraPoseError(_Object):
    position_error_m: Distance
    rotation_error_deg: Distance


class RigError(_Object):
    cameras: dict[str, CameraPoseError]
    catch_region_rms_error_m: Distance
    catch_region_max_error_m: Distance


class Throw(_Object):
    throw_id: int
    params: Params
    finished: bool
    caught: bool | None
    reason: str | None
    miss_m: Distance | None
    crossing_world: XYZ | None
    t_cross_s: float | None
    tcp_world: XYZ | None
    frames: Count | None
    samples_detected: SamplesDetected
    trace_status: dict[str, Count]  # DecisionStatus value -> frames
    predictions: list[Prediction]
    final_prediction_samples: Count | None
    final_prediction_error_m: Distance | None
    # The real cell (world --profile real): ``caught`` is the physical verdict, these the thesis's
    # geometric one, why a miss missed and the ball's first contact with the robot.
    caught_geometric: bool | None = None
    miss_reason: str | None = None
    contact_link: str | None = None
    contact_t_s: float | None = None
    contact_speed_m_s: Distance | None = None
    # The real cell's catch: the ball at its first contact, the final prediction's errors there.
    contact_world: XYZ | None = None
    catch_prediction_error_m: Distance | None = None
    catch_time_error_s: float | None = None
    # A disturbance on: the throw's true camera poses (by camera, 4x4 rows) and base offset.
    true_T_world_camera: dict[str, list[list[float]]] | None = None
    true_base_offset_m: XYZ | None = None
    # A closed servo loop: by camera, the correction of its calibrated pose the throw's rays used.
    servo_correction: dict[str, ServoCorrection] | None = None
    # Real cameras: the rays' cameras (calibration, servo correction) against the throw's true ones.
    rig_error: RigError | None = None


class Stats95(_Object):
    median: Distance | None
    p95: Distance | None
    max: Distance | None


class StatsAt12(_Object):
    median: Distance | None
    max: Distance | None
    count: Count


class ErrorBySamples(_Object):
    samples: Count
    count: Count
    median_m: Distance
    max_m: Distance


class Stats99(_Object):
    median: Distance | None
    p99: Distance | None


class Stats99Max(_Object):
    median: Distance | None
    p99: Distance | None
    max: Distance | None


class Realtime(_Object):
    frames: Count
    frames_late: Count
    max_frame_lag_ms: float
    commands: Count
    commands_late: Count
    frame_to_command_ms: Stats99Max


# One field per pipeline stage, in the order of protocol.conventions.STAGES.
StageMedians = msgspec.defstruct(
    "StageMedians", [(stage, Distance | None) for stage in STAGES], bases=(_Object,), module=__name__
)


class CentroidError(_Object):
    median: Distance | None
    p99: Distance | None


class Detection(_Object):
    frames: Count
    visible: Count
    found: Count
    false: Count
    recall: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] | None
    false_per_frame: Distance
    centroid_error_px: CentroidError
    match_radius_px: Distance


class Summary(_Object):
    throws: Count
    unfinished: Count
    caught: Count
    catch_rate: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] | None
    miss_m: Stats95
    final_prediction_error_m: Stats95
    prediction_error_at_sample_12_m: StatsAt12
    prediction_error_by_samples: list[ErrorBySamples]
    controller_frame_pair_ms: Stats99
    stage_median_ms: StageMedians
    wall_s: Distance
    throws_per_minute: Distance | None
    rejected: dict[str, Count]
    realtime: Realtime | None = None  # realtime runs whose world reported its timing
    caught_geometric: Count | None = None  # throws whose end reported the geometric verdict
    catch_rate_geometric: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] | None = None
    miss_reasons: dict[str, Count] | None = None  # miss_reason -> throws, over the misses that gave one
    contact_speed_m_s: Stats95 | None = None  # real cell, over the throws with a contact
    catch_prediction_error_m: Stats95 | None = None  # real cell, over the throws with that figure
    catch_time_error_abs_s: Stats95 | None = None  # real cell: |catch_time_error_s|
    detection: Detection | None = None  # real cameras: the controller's detections against the camera truth
    rig_error_rms_m: Stats95 | None = None  # real cameras: the throws' rig_error.catch_region_rms_error_m


class Report(_Object):
    schema_version: Literal[SCHEMA_VERSION]
    settings: dict[str, Any]  # free-form, plain JSON (checked before the layout)
    throws: list[Throw]
    summary: Summary


def _check_json(value, where: str) -> None:
    """Plain JSON only: finite numbers, strings, booleans, null, arrays, objects with string keys."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{where}: non-finite number {value}")
    if isinstance(value, dict):
        for name, item in value.items():
            if not isinstance(name, str):
                raise ValueError(f"{where}: expected string keys, got {type(name).__name__}")
            _check_json(item, _join(where, name))
    elif isinstance(value, list):
        for i, item in enumerate(value):
            _check_json(item, f"{where}[{i}]")
    elif not (value is None or isinstance(value, (bool, int, float, str))):
        raise ValueError(f"{where}: expected a JSON value, got {type(value).__name__}")


def _join(where: str, name: str) -> str:
    return f"{where}.{name}" if where else name


# msgspec's names of JSON types, as docs/report.md spells them.
_TYPE_NAMES = {"float": "number", "int": "integer", "str": "string", "bool": "boolean"}
_PATH_PART = re.compile(r"\.([A-Za-z_]\w*)|\[(\d+|\.\.\.)\]")


def _expected(types: str) -> str:
    return " or ".join(_TYPE_NAMES.get(t, t) for t in types.split(" | "))


def _locate(report: dict, path: str) -> tuple[str, Any]:
    """The reader's name (``throws[3].error_m``) and the value of msgspec's ``$.throws[3].error_m``.

    msgspec writes a map's key as ``[...]``: the first entry whose value is not a ``Count`` (the
    maps' values, but the free-form settings') is the one it stopped at.
    """
    where, value = "", report
    for name, index in _PATH_PART.findall(path):
        if name:
            where, value = _join(where, name), value[name]
        elif index == "...":
            key = next(k for k, v in value.items() if not _is_count(v))
            where, value = _join(where, key), value[key]
        else:
            where, value = f"{where}[{index}]", value[int(index)]
    return where, value


def _is_count(value) -> bool:
    try:
        msgspec.convert(value, Count, strict=True)
    except msgspec.ValidationError:
        return False
    return True


def _message(report: dict, error: msgspec.ValidationError) -> str:
    text, _, path = str(error).partition(" - at `")
    where, value = _locate(report, path.rstrip("`"))
    where = where or "report"
    if m := re.fullmatch(r"Object missing required field `(\w+)`", text):
        return f"{_join(where, m[1])}: missing"
    if m := re.fullmatch(r"Object contains unknown field `(\w+)`", text):
        return f"{_join(where, m[1])}: unexpected field"
    if m := re.fullmatch(r"Expected `([^`]+)`, got `(\w+)`", text):
        return f"{where}: expected {_expected(m[1])}, got {m[2]}"
    if m := re.fullmatch(r"Expected `[^`]+` ([<>]=? \S+)", text):
        return f"{where}: expected {m[1]}, got {value}"
    if m := re.fullmatch(r"Expected `array` of length (\d+), got (\d+)", text):
        return f"{where}: expected {m[1]} items, got {m[2]}"
    if text.startswith("Invalid enum value") and where == "schema_version":
        return f"{where}: expected {SCHEMA_VERSION}, got {value!r}"
    return f"{where}: {text}"


def validate_report(report: dict) -> None:
    """Raise ``ValueError`` naming the first field (``throws[3].predictions[0].error_m``) that does
    not follow the report layout; unknown fields are errors too."""
    if not isinstance(report, dict):
        raise ValueError(f"report: expected object, got {type(report).__name__}")
    _check_json(report, "")
    try:
        msgspec.convert(report, Report, strict=True)
    except msgspec.ValidationError as exc:
        raise ValueError(_message(report, exc)) from None
