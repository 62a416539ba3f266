"""What the world tells its peers and its log about a finished throw and a finished run."""

from __future__ import annotations

import logging
import math

import numpy as np

import protocol
from world_server.node.timing import LATE_FRAME_S
from world_server.task.episode import Episode, ThrowResult

__all__ = ["end_event", "end_line", "joints_text", "log_timing"]

log = logging.getLogger("world_server")


def end_event(throw_id: int, outcome: ThrowResult, **params) -> protocol.ThrowEvent:
    """The ``ThrowEvent`` ending a throw: verdicts, the crossing and, in the real cell, the first contact."""
    c, grasp = outcome.crossing, outcome.grasp
    real = {}
    if grasp is not None:
        first = grasp.first_contact
        real = dict(
            caught_geometric=outcome.caught_geometric,
            miss_reason=grasp.miss_reason.value if grasp.miss_reason else None,
            contact_link=first.link if first else None,
            contact_t_s=first.t_s if first else None,
            contact_speed_m_s=first.speed_m_s if first else None,
        )
    return protocol.ThrowEvent(
        throw_id=throw_id,
        event="end",
        t_s=c.t_s if c else 0.0,
        reason=outcome.reason,
        caught=outcome.caught,
        miss_m=c.miss_m if c else None,
        crossing_world=c.ball_world if c else None,
        tcp_world=c.tcp_world if c else None,
        t_cross_s=c.t_s if c else None,
        frames=outcome.frames,
        **real,
        **params,
    )


def end_line(throw_id: int, outcome: ThrowResult, episode: Episode) -> str:
    """The log line of a finished throw (the tests read the joints the robot ended at from it)."""
    c, grasp = outcome.crossing, outcome.grasp
    physical = ""
    if grasp is not None:
        first = grasp.first_contact
        touched = f", first touched {first.link} at {first.t_s:.3f} s, {first.speed_m_s:.2f} m/s" if first else ""
        physical = f"; physically {'CAUGHT' if grasp.caught else grasp.miss_reason.value}{touched}"
    if episode.schedule.late:
        physical += f"; {episode.schedule.late} late commands"
    if episode.degraded_plans:
        physical += f"; {episode.degraded_plans} motions not time-synchronised"
    joints = joints_text(episode.q_rad)
    if c is None:
        return (
            f"throw {throw_id} ended ({outcome.reason}) after {outcome.frames} frames: not caught{physical}; "
            f"robot at {joints} deg"
        )
    verdict = "CAUGHT" if outcome.caught_geometric else "missed"
    x, y, z = c.ball_world
    return (
        f"throw {throw_id} {verdict}: miss {1e3 * c.miss_m:.1f} mm at t={c.t_s:.3f} s, crossing "
        f"({x:.3f}, {y:.3f}, {z:.3f}), {outcome.frames} frames{physical}; robot at {joints} deg"
    )


def joints_text(q_rad: np.ndarray) -> str:
    return "[" + ", ".join(f"{q:.6f}" for q in np.rad2deg(q_rad)) + "]"


def log_timing(stats: dict) -> None:
    """Log a run's timing (``WorldServer.run_stats``): per-stage time per tick, the render cache and,
    in realtime, how well the clock was kept."""
    stages = stats["stages"]
    per_frame = {k: 1e3 * v / max(stages["ticks"], 1) for k, v in stages["seconds"].items()}
    log.info(
        "timing over %d frame ticks, %d with frames (%.1f s): %s ms per tick; render cache %d hits, %d misses",
        stages["ticks"],
        stages["frames"],
        stats["wall_s"],
        ", ".join(f"{k} {v:.2f}" for k, v in per_frame.items()),
        stats["render_cache"]["hits"],
        stats["render_cache"]["misses"],
    )
    realtime = stats["realtime"]
    if realtime is not None:
        latencies = stats["frame_to_command_s"]
        log.info(
            "realtime: %d of %d frames late (> %.0f ms behind their slot, worst %.1f ms), %d of %d commands "
            "late; frame to command median %.1f ms, max %.1f ms",
            realtime["frames_late"],
            realtime["frames"],
            1e3 * LATE_FRAME_S,
            1e3 * realtime["max_frame_lag_s"],
            realtime["commands_late"],
            realtime["commands"],
            1e3 * float(np.median(latencies)) if latencies else math.nan,
            1e3 * max(latencies, default=math.nan),
        )
