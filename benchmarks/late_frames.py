"""Which frames and commands of a realtime run were late, and what held them back: one realtime
run, then every burst of late frames with the ticks that led into it (their work, the world's CPU
time, page faults, involuntary switches) and every late command with the controller's time on its
frame pair, from the world's tick log (``world_server.node.tick_log``) and the controller's traces.

    .venv/bin/python benchmarks/late_frames.py [--throws 30] [--seed 31] [--profile real] [--priority N]
        [--json FILE]

``--priority N`` runs the world and the controller under SCHED_FIFO N (``chrt -f N``, as
``benchmarks/soak.py`` does): on a machine other work keeps busy, what is left late is the
processes' own doing.

Method and findings: docs/speed.md, "Which frames are late, and why".
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from harness import processes
from harness.evaluation import evaluate
from harness.rundata import RunData
from harness.settings import RunSettings
from protocol.conventions import CAMERA_RATE_HZ, STAGES, Clock
from world_server.cell.profile import Profile
from world_server.imaging.camera_model import CameraMode
from world_server.node.timing import LATE_FRAME_S

_LEAD_TICKS = 2  # the on-time ticks shown before a burst: the overrun that started it is theirs


def bursts(ticks: Sequence[Mapping], late_s: float = LATE_FRAME_S) -> list[dict]:
    """Runs of consecutive late ticks (``lag_s`` > ``late_s``) within one throw, each with
    ``throw_id``, ``throw_index`` (0: the process's first throw), ``first_tick``, ``ticks`` (late),
    ``frames_late`` (late ticks that published a frame), ``max_lag_s`` and ``rows``: the late ticks
    with up to ``_LEAD_TICKS`` ticks before them."""
    order = {t: i for i, t in enumerate(dict.fromkeys(row["throw_id"] for row in ticks))}
    out: list[dict] = []
    start = None
    for i, row in enumerate([*ticks, None]):
        late = row is not None and row["lag_s"] > late_s
        if late and start is not None and row["throw_id"] != ticks[start]["throw_id"]:
            out.append(_burst(ticks, start, i, order))
            start = None
        if late and start is None:
            start = i
        elif not late and start is not None:
            out.append(_burst(ticks, start, i, order))
            start = None
    return out


def _burst(ticks: Sequence[Mapping], start: int, stop: int, order: Mapping[int, int]) -> dict:
    first = ticks[start]
    lead = start
    while lead > max(0, start - _LEAD_TICKS) and ticks[lead - 1]["throw_id"] == first["throw_id"]:
        lead -= 1
    late = ticks[start:stop]
    return {
        "throw_id": first["throw_id"],
        "throw_index": order[first["throw_id"]],
        "first_tick": first["tick"],
        "ticks": len(late),
        "frames_late": sum(row["frame"] >= 0 for row in late),
        "max_lag_s": max(row["lag_s"] for row in late),
        "rows": [dict(row) for row in ticks[lead:stop]],
    }


def late_commands(commands: Sequence[Mapping], frame_pair_ms: Mapping[tuple[int, int], float]) -> list[dict]:
    """The commands taken after their deadline step, each with the controller's ``frame_pair_ms``
    on its frame pair (None if no trace of it came) and ``throw_index`` as in ``bursts``."""
    order = {t: i for i, t in enumerate(dict.fromkeys(c["throw_id"] for c in commands))}
    return [
        {**c, "throw_index": order[c["throw_id"]], "frame_pair_ms": frame_pair_ms.get((c["throw_id"], c["frame"]))}
        for c in commands
        if c["step"] > c["deadline_step"]
    ]


def controller_ms(data: RunData) -> dict[tuple[int, int], float]:
    """The controller's time on each frame pair (ms) by (throw id, frame), from its traces."""
    i = STAGES.index("frame_pair")
    return {(t.throw_id, t.frame): float(t.stage_ms[i]) for r in data.throws.values() for t in r.traces}


def summary(ticks: Sequence[Mapping]) -> dict:
    """Per published frame: medians and p99 of the tick's work, CPU time and stages (ms) and the
    page faults, for the process's first throw apart from the others."""
    out = {}
    first = ticks[0]["throw_id"] if ticks else None
    for name, rows in (
        ("first throw", [r for r in ticks if r["throw_id"] == first]),
        ("other throws", [r for r in ticks if r["throw_id"] != first]),
    ):
        rows = [r for r in rows if r["frame"] >= 0]
        if not rows:
            continue
        figures = {}
        for field in ("work_s", "cpu_s", "physics_s", "render_s", "publish_s"):
            ms = 1e3 * np.array([r[field] for r in rows])
            figures[field.removesuffix("_s") + "_ms"] = (float(np.median(ms)), float(np.percentile(ms, 99)))
        faults = np.array([r["minflt"] for r in rows])
        figures["minflt"] = (float(np.median(faults)), float(faults.max()))
        figures["frames"] = len(rows)
        out[name] = figures
    return out


def _row_text(row: Mapping) -> str:
    stages = " ".join(f"{s[:4]} {1e3 * row[f'{s}_s']:5.1f}" for s in ("physics", "render", "publish"))
    frame = f"{row['frame']:3d}" if row["frame"] >= 0 else "  -"
    return (
        f"    tick {row['tick']:3d} frame {frame}  lag {1e3 * row['lag_s']:6.1f}  work {1e3 * row['work_s']:5.1f}"
        f" (cpu {1e3 * row['cpu_s']:5.1f}, all threads {1e3 * row['process_cpu_s']:5.1f})  {stages}"
        f"  faults {row['minflt']:5d}  invol {row['nivcsw']:2d}"
    )


def report(result: Mapping) -> str:
    lines = [
        f"realtime, profile {result['profile']}, seed {result['seed']}, {result['throws']} throws,"
        f" {'SCHED_FIFO ' + str(result['priority']) if result['priority'] else 'normal priority'},"
        f" load {result['load_before'][0]:.2f} -> {result['load_after'][0]:.2f} on {result['cores']} cores",
        f"  frames late: {result['frames_late']} of {result['frames']}; commands late: "
        f"{len(result['late_commands'])} of {result['commands']}",
    ]
    for name, f in result["summary"].items():
        lines.append(
            f"  {name} ({f['frames']} frames), median / p99 ms: work {f['work_ms'][0]:.1f} / {f['work_ms'][1]:.1f},"
            f" cpu {f['cpu_ms'][0]:.1f} / {f['cpu_ms'][1]:.1f}, physics {f['physics_ms'][0]:.1f} /"
            f" {f['physics_ms'][1]:.1f}, render {f['render_ms'][0]:.1f} / {f['render_ms'][1]:.1f}, publish"
            f" {f['publish_ms'][0]:.1f} / {f['publish_ms'][1]:.1f}; minor faults median {f['minflt'][0]:.0f},"
            f" max {f['minflt'][1]:.0f}"
        )
    for b in result["bursts"]:
        lines.append(
            f"  throw {b['throw_id']} (#{b['throw_index']} of the process) from tick {b['first_tick']}:"
            f" {b['ticks']} ticks late ({b['frames_late']} frames), worst {1e3 * b['max_lag_s']:.1f} ms"
        )
        lines.extend(_row_text(row) for row in b["rows"])
    for c in result["late_commands"]:
        latency = "-" if c["latency_s"] is None else f"{1e3 * c['latency_s']:.1f} ms"
        pair = "-" if c["frame_pair_ms"] is None else f"{c['frame_pair_ms']:.1f} ms"
        lines.append(
            f"  late command: throw {c['throw_id']} (#{c['throw_index']}) frame {c['frame']}, taken in tick"
            f" {c['tick']} before step {c['step']} (deadline step {c['deadline_step']}); frame to command"
            f" {latency}, controller frame pair {pair}"
        )
    return "\n".join(lines)


def run(profile: Profile, throws: int, seed: int, priority: int | None = None) -> dict:
    load_before = os.getloadavg()
    settings = RunSettings(
        throws=throws,
        seed=seed,
        clock=Clock.REALTIME,
        profile=profile,
        cameras=CameraMode.IDEAL,  # as docs/speed.md's figures
    )
    with processes.prefixed(() if priority is None else processes.fifo_prefix(priority)):
        evaluation = evaluate(settings)
    stats = evaluation.data.world_stats
    log = stats["tick_log"]
    return {
        "profile": profile.value,
        "priority": priority,
        "seed": seed,
        "throws": throws,
        "caught": evaluation.summary["caught"],
        "frames": stats["realtime"]["frames"],
        "frames_late": stats["realtime"]["frames_late"],
        "commands": stats["realtime"]["commands"],
        "frame_period_ms": 1e3 / CAMERA_RATE_HZ,
        "summary": summary(log["ticks"]),
        "bursts": bursts(log["ticks"]),
        "late_commands": late_commands(log["commands"], controller_ms(evaluation.data)),
        "load_before": load_before,
        "load_after": os.getloadavg(),
        "cores": os.cpu_count(),
        "tick_log": log,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--throws", type=int, default=30)
    parser.add_argument("--seed", type=int, default=31)
    parser.add_argument("--profile", type=Profile, choices=list(Profile), default=Profile.REAL)
    parser.add_argument("--priority", type=int, metavar="N", help="run both processes under SCHED_FIFO priority N")
    parser.add_argument("--json", type=Path, metavar="FILE", help="the figures with the whole tick log")
    args = parser.parse_args()
    if args.throws < 1:
        parser.error("--throws must be at least 1")
    processes.check_priority_option(parser, args.priority)
    result = run(args.profile, args.throws, args.seed, args.priority)
    if args.json is not None:
        args.json.write_text(json.dumps(result) + "\n")
    print(report(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
