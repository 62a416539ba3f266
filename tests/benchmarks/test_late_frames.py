"""benchmarks/late_frames.py on made-up tick logs: the bursts of late ticks with the ticks that led
into them, the late commands with the controller's time on their frame pair, the per-frame
summary, and the printout. No wall-clock asserts."""

from __future__ import annotations

import pytest
from conftest import load_benchmark

from world_server.node.tick_log import TICK_FIELDS


def _module():
    return load_benchmark("late_frames")


def _tick(throw_id: int, tick: int, lag_ms: float, frame: int | None = None, work_ms: float = 20.0) -> dict:
    row = dict.fromkeys(TICK_FIELDS, 0)
    row.update(
        throw_id=throw_id,
        tick=tick,
        frame=tick if frame is None else frame,
        lag_s=lag_ms / 1e3,
        work_s=work_ms / 1e3,
        cpu_s=work_ms / 1e3,
        process_cpu_s=work_ms / 1e3,
        physics_s=0.001,
        render_s=0.012,
        publish_s=0.001,
    )
    return row


def _log():
    """Throw 7 (the process's first): its first tick overran, two frames late; throw 8: on time
    but for one late tick of the grip test (no frame), then a late frame that ends the log."""
    return [
        _tick(7, 0, 0.1, work_ms=90.0),
        _tick(7, 1, 56.8),
        _tick(7, 2, 30.0),
        _tick(7, 3, 0.2),
        _tick(7, 4, 0.3),
        _tick(8, 0, 0.1),
        _tick(8, 1, 0.1),
        _tick(8, 2, 7.0, frame=-1),
        _tick(8, 3, 0.1, frame=-1),
        _tick(8, 4, 6.0),
    ]


def test_bursts_are_runs_of_late_ticks_within_a_throw_with_the_ticks_before():
    late_frames = _module()
    found = late_frames.bursts(_log())
    assert [(b["throw_id"], b["throw_index"], b["first_tick"], b["ticks"], b["frames_late"]) for b in found] == [
        (7, 0, 1, 2, 2),
        (8, 1, 2, 1, 0),
        (8, 1, 4, 1, 1),
    ]
    assert found[0]["max_lag_s"] == pytest.approx(0.0568)
    # Led by the tick that overran (the first burst has one on-time tick before it in its throw).
    assert [r["tick"] for r in found[0]["rows"]] == [0, 1, 2]
    assert [r["tick"] for r in found[1]["rows"]] == [0, 1, 2]
    assert [r["tick"] for r in found[2]["rows"]] == [2, 3, 4]


def test_a_burst_does_not_run_on_into_the_next_throw():
    late_frames = _module()
    log = [_tick(1, 0, 0.0), _tick(1, 1, 9.0), _tick(2, 0, 8.0), _tick(2, 1, 0.0)]
    found = late_frames.bursts(log)
    assert [(b["throw_id"], b["first_tick"], b["ticks"]) for b in found] == [(1, 1, 1), (2, 0, 1)]
    assert [r["tick"] for r in found[1]["rows"]] == [0]  # no lead from the throw before


def test_late_commands_carry_the_controller_time_on_their_frame_pair():
    late_frames = _module()
    commands = [
        {"throw_id": 4, "frame": 1, "tick": 2, "step": 90, "deadline_step": 90, "latency_s": 0.010},
        {"throw_id": 4, "frame": 1, "tick": 2, "step": 91, "deadline_step": 90, "latency_s": 0.013},
        {"throw_id": 5, "frame": 9, "tick": 11, "step": 352, "deadline_step": 346, "latency_s": None},
    ]
    late = late_frames.late_commands(commands, {(4, 1): 6.6})
    assert [(c["throw_id"], c["throw_index"], c["step"], c["frame_pair_ms"]) for c in late] == [
        (4, 0, 91, 6.6),
        (5, 1, 352, None),
    ]


def test_the_summary_counts_frames_only_and_parts_the_first_throw():
    late_frames = _module()
    summary = late_frames.summary(_log())
    assert summary["first throw"]["frames"] == 5 and summary["other throws"]["frames"] == 3
    assert summary["first throw"]["work_ms"][0] == pytest.approx(20.0)
    assert summary["first throw"]["work_ms"][1] > 80.0  # its p99 is the overrun


def test_the_printout_names_each_late_frame_and_command():
    late_frames = _module()
    log = _log()
    result = {
        "profile": "real",
        "priority": 50,
        "seed": 31,
        "throws": 2,
        "frames": 8,
        "frames_late": 3,
        "commands": 8,
        "load_before": (1.0, 1.0, 1.0),
        "load_after": (1.2, 1.0, 1.0),
        "cores": 2,
        "summary": late_frames.summary(log),
        "bursts": late_frames.bursts(log),
        "late_commands": late_frames.late_commands(
            [{"throw_id": 7, "frame": 1, "tick": 3, "step": 96, "deadline_step": 90, "latency_s": 0.0135}],
            {(7, 1): 6.6},
        ),
    }
    text = late_frames.report(result)
    assert "SCHED_FIFO 50" in text and "frames late: 3 of 8; commands late: 1 of 8" in text
    assert "throw 7 (#0 of the process) from tick 1: 2 ticks late (2 frames), worst 56.8 ms" in text
    assert "work  90.0" in text
    assert "late command: throw 7 (#0) frame 1, taken in tick 3 before step 96 (deadline step 90);" in text
    assert "frame to command 13.5 ms, controller frame pair 6.6 ms" in text
