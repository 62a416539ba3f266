"""Shared by the run-report tests (test_report_*.py): a hand-made run whose four throws cover the
report's edge cases (a lost sample, no prediction, an end on the ground, no end)."""

from __future__ import annotations

import math

import numpy as np

import protocol
from harness import RunData, ThrowRecord

__all__ = ["_hand_made_run"]

G_M_S2 = 9.82


def _ball_world(t_s: float, x0=0.0, y0=0.0, z0=1.0, v0=6.0, theta=0.4, phi=math.radians(91.0)) -> np.ndarray:
    """Thesis eqs. 1-3 (the ball flies toward -x)."""
    return np.array(
        [
            -v0 * math.cos(theta) * math.sin(phi) * t_s + x0,
            -v0 * math.cos(theta) * math.cos(phi) * t_s + y0,
            v0 * math.sin(theta) * t_s - 0.5 * G_M_S2 * t_s**2 + z0,
        ]
    )


def _start(throw_id: int) -> protocol.ThrowEvent:
    return protocol.ThrowEvent(throw_id, "start", 0.0, 0.0, 0.0, 1.0, 6.0, 0.4, math.radians(91.0))


def _end(throw_id: int, *, crossing_world, tcp_world, reason="crossed", frames=17) -> protocol.ThrowEvent:
    miss_m = None if crossing_world is None else float(np.linalg.norm(np.subtract(tcp_world, crossing_world)))
    return protocol.ThrowEvent(
        throw_id,
        "end",
        0.54,
        0.0,
        0.0,
        1.0,
        6.0,
        0.4,
        math.radians(91.0),
        reason=reason,
        caught=miss_m is not None and miss_m <= 0.02,
        miss_m=miss_m,
        crossing_world=crossing_world,
        tcp_world=tcp_world,
        t_cross_s=None if crossing_world is None else 0.54,
        frames=frames,
    )


def _trace(
    throw_id: int,
    frame: int,
    samples: int,
    status: str,
    *,
    uv=True,
    grasp_world=None,
    stage_ms=(3.0, 0.3, 0.0, 0.0, 0.0, 3.5),
) -> protocol.ControllerTrace:
    t_s = frame / 30.0
    return protocol.ControllerTrace(
        throw_id=throw_id,
        frame=frame,
        t_s=t_s,
        samples=samples,
        status=status,
        stage_ms=np.array(stage_ms),
        uv_cam2=np.array([160.0, 120.0]) if uv in (True, "cam2") else None,
        uv_cam3=np.array([150.0, 110.0]) if uv in (True, "cam3") else None,
        p_world=_ball_world(t_s) if uv is True else None,
        grasp_world=grasp_world,
        t_P_s=None if grasp_world is None else 0.54,
    )


def _command(throw_id: int, frame: int, samples: int, grasp_world=None) -> protocol.JointCommand:
    return protocol.JointCommand(
        throw_id,
        frame,
        np.zeros(6),
        grasp_world=grasp_world,
        t_P_s=None if grasp_world is None else 0.54,
        samples=samples,
    )


def _hand_made_run(seed: int = 0) -> RunData:
    """Throw 0 predicts (with one lost sample and a kept command), throw 1 never predicts,
    throw 2 ends on the ground, throw 3 never ends."""
    rng = np.random.default_rng(seed)
    crossing = np.array([-3.0, 0.10, 0.70])
    data = RunData(
        wall_s=2.0,
        settings={"throws": 4, "seed": seed, "centroid_noise_px": np.float64(0.5)},
        rejected={"joint_commands": 1},
    )

    predicting = ThrowRecord(0, _start(0))
    samples, grasp = 0, None
    for frame in range(17):
        lost = frame == 9
        samples += not lost
        if lost:
            status = "sample lost"  # the trace repeats the last prediction's grasp point
        elif samples >= 6:  # thesis 6.2: the first prediction uses samples 1..6
            grasp = crossing + rng.normal(0.0, 0.002, 3) * np.array([0.0, 1.0, 1.0])
            status = "predicted"
        else:
            status = "collecting samples"
        stage_ms = (3.0, 0.3, 0.1, 0.02, 0.5, 4.0) if status == "predicted" else (3.0, 0.3, 0.0, 0.0, 0.0, 3.5)
        predicting.traces.append(
            _trace(0, frame, samples, status, uv="cam3" if lost else True, grasp_world=grasp, stage_ms=stage_ms)
        )
        predicting.commands.append(_command(0, frame, samples, grasp))
    predicting.end = _end(0, crossing_world=crossing, tcp_world=predicting.commands[-1].grasp_world)

    silent = ThrowRecord(1, _start(1))
    silent.traces = [_trace(1, f, 0, "sample lost", uv="cam2") for f in range(17)]
    silent.commands = [_command(1, f, 0) for f in range(17)]
    silent.end = _end(1, crossing_world=crossing, tcp_world=np.array([-3.0, -0.1, 0.8]))

    grounded = ThrowRecord(2, _start(2))
    grounded.traces = [_trace(2, f, f + 1, "collecting samples") for f in range(5)]
    grounded.traces.append(_trace(2, 5, 6, "predicted", grasp_world=crossing))
    grounded.commands = [_command(2, 5, 6, crossing)]
    grounded.end = _end(2, crossing_world=None, tcp_world=None, reason="ground", frames=6)

    data.throws = {0: predicting, 1: silent, 2: grounded, 3: ThrowRecord(3, _start(3))}
    return data
