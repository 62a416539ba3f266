"""The evaluation report of a run as plain JSON: per-throw results and run statistics
(docs/report.md)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from protocol.conventions import STAGES, DecisionStatus

from .catch import catch_prediction_error_m, catch_time_error_s, contact_world
from .perception import detection_summary
from .report_schema import SCHEMA_VERSION, validate_report
from .rundata import RunData, ThrowRecord
from .servo_judge import nominal_calibration, rig_error

__all__ = [
    "SAMPLE_OF_FIG17",
    "SCHEMA_VERSION",
    "build_report",
    "validate_report",
    "write_report",
]

# Thesis fig. 17 quotes the error of the prediction made with 12 samples (max 0.012 m).
SAMPLE_OF_FIG17 = 12


def _num(value) -> float | None:
    """A finite float, or None: the report carries no NaN and no numpy scalars."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _vec(array) -> list[float] | None:
    return None if array is None else [float(v) for v in array]


def _stats(values: list[float], percentiles: dict[str, float]) -> dict[str, float | None]:
    """``median`` and the named percentiles (numpy's linear interpolation) and ``max``; all None
    over an empty set."""
    names = ["median", *percentiles, "max"]
    if not values:
        return dict.fromkeys(names)
    array = np.asarray(values, dtype=float)
    out = {"median": float(np.median(array))}
    out.update({name: float(np.percentile(array, q)) for name, q in percentiles.items()})
    out["max"] = float(array.max())
    return out


def _predictions(record: ThrowRecord) -> list[dict]:
    """The throw's fresh predictions, one per frame whose trace says ``predicted``.

    Traces that kept the last command carry that older prediction's grasp point again; counting
    them would credit one prediction to several sample counts.
    """
    crossing = None if record.end is None else record.end.crossing_world
    t_cross_s = None if record.end is None else record.end.t_cross_s
    rows = []
    for trace in record.traces:
        if not DecisionStatus(trace.status).is_prediction or trace.grasp_world is None:
            continue
        error_m = None if crossing is None else float(np.linalg.norm(trace.grasp_world - crossing))
        t_P_error_s = None if trace.t_P_s is None or t_cross_s is None else trace.t_P_s - t_cross_s
        rows.append(
            {
                "frame": trace.frame,
                "samples": trace.samples,
                "t_P_s": _num(trace.t_P_s),
                "Y_P": float(trace.grasp_world[1]),
                "Z_P": float(trace.grasp_world[2]),
                "error_m": _num(error_m),
                "t_P_error_s": _num(t_P_error_s),
            }
        )
    return rows


def _throw(record: ThrowRecord, judge) -> dict:
    start, end = record.start, record.end
    statuses: dict[str, int] = {}  # by DecisionStatus value, in the order they first occurred
    for trace in record.traces:
        status = DecisionStatus(trace.status).value
        statuses[status] = statuses.get(status, 0) + 1
    last = record.final_prediction
    return {
        "throw_id": record.throw_id,
        "params": {
            "x0": start.x0,
            "y0": start.y0,
            "z0": start.z0,
            "v0": start.v0,
            "theta_deg": math.degrees(start.theta),
            "phi_deg": math.degrees(start.phi),
        },
        "finished": end is not None,
        "caught": None if end is None else bool(end.caught),
        "reason": None if end is None else end.reason,
        "miss_m": None if end is None else _num(end.miss_m),
        "crossing_world": None if end is None else _vec(end.crossing_world),
        "t_cross_s": None if end is None else _num(end.t_cross_s),
        "tcp_world": None if end is None else _vec(end.tcp_world),
        "frames": None if end is None else end.frames,
        "samples_detected": {
            "cam2": sum(t.uv_cam2 is not None for t in record.traces),
            "cam3": sum(t.uv_cam3 is not None for t in record.traces),
            "both": sum(t.p_world is not None for t in record.traces),
        },
        "trace_status": statuses,
        "predictions": _predictions(record),
        "final_prediction_samples": None if last is None else last.samples,
        "final_prediction_error_m": _num(record.final_prediction_error_m),
        "caught_geometric": None if end is None else end.caught_geometric,
        "miss_reason": None if end is None else end.miss_reason,
        "contact_link": None if end is None else end.contact_link,
        "contact_t_s": None if end is None else _num(end.contact_t_s),
        "contact_speed_m_s": None if end is None else _num(end.contact_speed_m_s),
        **_real_catch(record),
        **_disturbed_truth(record),
        **_servo(record, judge),
    }


def _disturbed_truth(record: ThrowRecord) -> dict:
    """With a disturbance on, the throw's truth to judge a correction by: each camera's true pose and
    the base's true offset since calibration; nothing otherwise, so the report stays as it was."""
    truths = record.true_cameras
    if not truths:
        return {}
    return {
        "true_T_world_camera": {cam: truths[cam].T_world_camera.tolist() for cam in sorted(truths)},
        "true_base_offset_m": _vec(next(iter(truths.values())).base_offset_m),
    }


def _servo(record: ThrowRecord, judge) -> dict:
    """The correction of each camera a closed servo loop used in the throw (the last trace's that
    carries one), and ``judge(record, corrections)``'s error of the rays' cameras against the truth
    (``rig_error``; with no correction, the calibration's own); nothing that is not known, so a
    report without them stays as it was."""
    for trace in reversed(record.traces):
        if trace.correction_cam2 is not None or trace.correction_cam3 is not None:
            corrections = {cam: getattr(trace, f"correction_{cam}") for cam in ("cam2", "cam3")}
            corrections = {cam: xi for cam, xi in corrections.items() if xi is not None}
            entries = {
                cam: {
                    "xi": _vec(xi),
                    "rotation_deg": math.degrees(float(np.linalg.norm(xi[:3]))),
                    "translation_m": float(np.linalg.norm(xi[3:])),
                }
                for cam, xi in corrections.items()
            }
            for cam in list(corrections):
                if (k1_focal := getattr(trace, f"lens_{cam}")) is not None:
                    k2 = getattr(trace, f"lens_k2_{cam}") or 0.0  # traces from before k2 carry none
                    lens = np.array([*k1_focal, k2])
                    entries[cam].update(k1=float(lens[0]), focal_rel=float(lens[1]), k2=float(lens[2]))
                    corrections[cam] = np.concatenate([corrections[cam], lens])  # judged with its lens
                if (offset_s := getattr(trace, f"time_offset_{cam}_s")) is not None:
                    entries[cam]["time_offset_s"] = float(offset_s)
            return {"servo_correction": entries, **judge(record, corrections)}
    return judge(record, None)


def _rig_judge(data: RunData):
    """``judge(record, xi)``: ``{"rig_error": ...}``, the throw's rays' cameras (the controller's
    calibration, corrected by ``xi``) against the throw's true cameras (its own with a disturbance
    on, else the cell's as built); ``{}`` where the truth or the calibration is not known (ideal
    cameras; a calibration file a recording does not carry). Equal inputs are judged once."""
    if data.calibration is not None:
        calibration = data.calibration
    elif data.settings.get("calibration") == "nominal" and data.cameras:
        try:
            calibration = nominal_calibration(data.cameras)
        except ValueError:
            return lambda record, xi: {}
    else:
        return lambda record, xi: {}
    judged: dict = {}

    def judge(record: ThrowRecord, xi: dict | None) -> dict:
        truths = record.true_cameras or data.true_cameras
        if not truths:
            return {}
        key = (
            tuple((cam, t.T_world_camera.tobytes(), t.T_world_base.tobytes()) for cam, t in sorted(truths.items())),
            None if xi is None else tuple((cam, np.asarray(v).tobytes()) for cam, v in sorted(xi.items())),
        )
        if key not in judged:
            try:
                judged[key] = {"rig_error": rig_error(calibration, truths, xi)}
            except ValueError:  # ideal cameras' truth (no time offset), a camera missing
                judged[key] = {}
        return judged[key]

    return judge


def _real_catch(record: ThrowRecord) -> dict:
    """Where the real cell's catch happened and how far the final prediction was off there; all
    None where the world judges only at the thesis's plane."""
    if record.end is None or record.end.caught_geometric is None:
        return dict.fromkeys(("contact_world", "catch_prediction_error_m", "catch_time_error_s"))
    return {
        "contact_world": _vec(contact_world(record)),
        "catch_prediction_error_m": _num(catch_prediction_error_m(record)),
        "catch_time_error_s": _num(catch_time_error_s(record)),
    }


def _errors_by_samples(throws: list[dict]) -> list[dict]:
    """Prediction error over the run per number of samples used (thesis fig. 17, run-wide)."""
    by_samples: dict[int, list[float]] = {}
    for throw in throws:
        for p in throw["predictions"]:
            if p["error_m"] is not None:
                by_samples.setdefault(p["samples"], []).append(p["error_m"])
    return [
        {"samples": n, "count": len(errors), "median_m": float(np.median(errors)), "max_m": float(max(errors))}
        for n, errors in sorted(by_samples.items())
    ]


def _summary(data: RunData, throws: list[dict]) -> dict:
    finished = [t for t in throws if t["finished"]]
    caught = sum(bool(t["caught"]) for t in finished)
    at_12 = []
    for throw in finished:
        errors = [p["error_m"] for p in throw["predictions"] if p["samples"] == SAMPLE_OF_FIG17]
        if errors and errors[0] is not None:
            at_12.append(errors[0])
    traces = [trace for record in data.throws.values() for trace in record.traces]
    frame_pair_ms = [float(t.stage_ms[STAGES.index("frame_pair")]) for t in traces]
    # A stage not run in a frame reports 0 ms (identification before the sixth sample, say);
    # medians are over the frames that ran it.
    stage_median_ms = {}
    for i, stage in enumerate(STAGES):
        ran_ms = [float(t.stage_ms[i]) for t in traces if t.stage_ms[i] > 0]
        stage_median_ms[stage] = float(np.median(ran_ms)) if ran_ms else None
    frame_stats = _stats(frame_pair_ms, {"p99": 99})
    wall_s = float(data.wall_s)
    return {
        "throws": len(finished),
        "unfinished": len(throws) - len(finished),
        "caught": caught,
        "catch_rate": caught / len(finished) if finished else None,
        "miss_m": _stats([t["miss_m"] for t in finished if t["miss_m"] is not None], {"p95": 95}),
        "final_prediction_error_m": _stats(
            [t["final_prediction_error_m"] for t in finished if t["final_prediction_error_m"] is not None],
            {"p95": 95},
        ),
        "prediction_error_at_sample_12_m": _stats(at_12, {}) | {"count": len(at_12)},
        "prediction_error_by_samples": _errors_by_samples(finished),
        "controller_frame_pair_ms": {"median": frame_stats["median"], "p99": frame_stats["p99"]},
        "stage_median_ms": stage_median_ms,
        "wall_s": wall_s,
        "throws_per_minute": 60.0 * len(finished) / wall_s if wall_s > 0 else None,
        "rejected": {str(k): int(v) for k, v in data.rejected.items()},
        "realtime": _realtime(data.world_stats),
        **_verdicts(finished),
        **_detection(data),
        **_rig_errors(finished),
    }


def _rig_errors(finished: list[dict]) -> dict:
    """Where the throws have a ``rig_error``: its catch-region RMS over them; nothing otherwise."""
    errors = [t["rig_error"]["catch_region_rms_error_m"] for t in finished if "rig_error" in t]
    return {"rig_error_rms_m": _stats(errors, {"p95": 95})} if errors else {}


def _detection(data: RunData) -> dict:
    """Real cameras: ``detection``, the controller's per-frame detections judged from the camera truth
    (``perception.detection_summary``); nothing with ideal cameras, whose reports stay as they were."""
    summary = detection_summary(data.throws.values())
    return {} if summary is None else {"detection": summary}


def _verdicts(finished: list[dict]) -> dict:
    """Where the world reported them (real cell): the geometric catch rate, the miss reasons, and the
    contact speed and final prediction's errors at the catch over the throws that have them."""
    judged = [t["caught_geometric"] for t in finished if t["caught_geometric"] is not None]
    reasons: dict[str, int] = {}
    for throw in finished:
        if not throw["caught"] and throw["miss_reason"] is not None:
            reasons[throw["miss_reason"]] = reasons.get(throw["miss_reason"], 0) + 1

    def stats(name: str, of=lambda x: x) -> dict | None:
        return _stats([of(t[name]) for t in finished if t[name] is not None], {"p95": 95}) if judged else None

    return {
        "caught_geometric": sum(judged) if judged else None,
        "catch_rate_geometric": sum(judged) / len(judged) if judged else None,
        "miss_reasons": dict(sorted(reasons.items())) if judged else None,
        "contact_speed_m_s": stats("contact_speed_m_s"),
        "catch_prediction_error_m": stats("catch_prediction_error_m"),
        "catch_time_error_abs_s": stats("catch_time_error_s", abs),
    }


def _realtime(world_stats: dict | None) -> dict | None:
    """How well a realtime world kept its clock (world_server.node.timing): None in lockstep, or when
    the world reported no timing (a run read back from a recording)."""
    if world_stats is None or world_stats.get("realtime") is None:
        return None
    ledger = world_stats["realtime"]
    latency_ms = _stats([1e3 * float(s) for s in world_stats["frame_to_command_s"]], {"p99": 99})
    return {
        "frames": int(ledger["frames"]),
        "frames_late": int(ledger["frames_late"]),
        "max_frame_lag_ms": 1e3 * float(ledger["max_frame_lag_s"]),
        "commands": int(ledger["commands"]),
        "commands_late": int(ledger["commands_late"]),
        "frame_to_command_ms": latency_ms,
    }


def _plain(value, where: str):
    """A deep copy of free-form settings as plain JSON values (numpy scalars and arrays unwrapped)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return _num(value)
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, dict):
        return {str(k): _plain(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
    raise ValueError(f"{where}: cannot put a {type(value).__name__} in the report")


def build_report(data: RunData) -> dict:
    """The report of a run: ``schema_version``, ``settings``, ``throws`` (by throw id) and ``summary``."""
    judge = _rig_judge(data)
    throws = [_throw(record, judge) for _, record in sorted(data.throws.items())]
    report = {
        "schema_version": SCHEMA_VERSION,
        "settings": _plain(data.settings, "settings"),
        "throws": throws,
        "summary": _summary(data, throws),
    }
    validate_report(report)
    return report


def write_report(report: dict, path: Path) -> Path:
    """Validate ``report`` and write it as indented JSON to ``path`` (parents created)."""
    validate_report(report)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # allow_nan=False: a NaN that slipped past validation must fail here, not in a reader.
    path.write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    return path
