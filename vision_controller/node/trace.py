"""What the controller reports about its frame pairs: the ControllerTrace message and stage timings."""

from __future__ import annotations

import logging
from collections import defaultdict

import numpy as np

import protocol
from protocol.conventions import STAGES

__all__ = ["StageTimes", "log_timing", "trace_message"]


class StageTimes:
    """Per-stage durations, summarised as median and p99 in milliseconds."""

    def __init__(self) -> None:
        self._s: dict[str, list[float]] = defaultdict(list)

    def add(self, timings: dict[str, float]) -> None:
        for stage, seconds in timings.items():
            self._s[stage].append(seconds)

    def summary_ms(self) -> dict[str, tuple[float, float]]:
        return {
            stage: (1e3 * float(np.median(self._s[stage])), 1e3 * float(np.percentile(self._s[stage], 99)))
            for stage in STAGES
            if self._s[stage]
        }


def trace_message(
    throw_id: int, frame: int, t_s: float, decision, *, timings: dict[str, float], rejected: int
) -> protocol.ControllerTrace:
    e, crossing = decision.estimate, decision.crossing
    lens = {cam: decision.servo_lens.get(cam) for cam in ("cam2", "cam3")}  # (k1, focal_rel, k2)
    return protocol.ControllerTrace(
        throw_id=throw_id,
        frame=frame,
        t_s=t_s,
        samples=decision.samples,
        status=decision.status.value,
        detail=decision.detail or None,
        stage_ms=np.array([1e3 * timings.get(stage, 0.0) for stage in STAGES]),
        uv_cam2=decision.uv.get("cam2"),
        uv_cam3=decision.uv.get("cam3"),
        window_cam2=decision.window.get("cam2"),
        window_cam3=decision.window.get("cam3"),
        p_world=decision.p_world,
        estimate=None if e is None else np.array([e.x0, e.y0, e.z0, e.v0, e.theta, e.phi]),
        grasp_world=None if crossing is None else crossing.point,
        t_P_s=None if crossing is None else crossing.t_P,
        messages_rejected=rejected,
        drag_k_per_m=decision.drag_k_per_m,
        catch_sigma_m=decision.catch_sigma_m,
        latency_s=decision.latency_s,
        t_close_s=decision.t_close_s,
        correction_cam2=decision.servo_correction.get("cam2"),
        correction_cam3=decision.servo_correction.get("cam3"),
        lens_cam2=None if lens["cam2"] is None else lens["cam2"][:2],
        lens_cam3=None if lens["cam3"] is None else lens["cam3"][:2],
        time_offset_cam2_s=decision.servo_time_offset_s.get("cam2"),
        time_offset_cam3_s=decision.servo_time_offset_s.get("cam3"),
        lens_k2_cam2=None if lens["cam2"] is None else float(lens["cam2"][2]),
        lens_k2_cam3=None if lens["cam3"] is None else float(lens["cam3"][2]),
    )


def log_timing(log: logging.Logger, times: StageTimes, frame_latency_s: list[float]) -> None:
    """Log each stage's median and p99 time and the world-to-controller frame latency of a run."""
    for stage, (median, p99) in times.summary_ms().items():
        log.info("timing %-14s median %.3f ms  p99 %.3f ms", stage, median, p99)
    if frame_latency_s:
        latency_ms = 1e3 * np.array(frame_latency_s)
        log.info(
            "frame latency world->controller median %.3f ms  p99 %.3f ms  (%d images)",
            np.median(latency_ms),
            np.percentile(latency_ms, 99),
            len(latency_ms),
        )
