"""Realtime soak (issue 13): the world on its 30 Hz clock with the controller for a given time; prints
the overruns (frames published more than 5 ms after their slot), the late commands (taken after
their deadline frame) and the distribution of the frame-to-command latency, as the world counts
them (world_server.timing, docs/report.md ``summary.realtime``).

    .venv/bin/python benchmarks/soak.py [--minutes 10] [--profile thesis|real] [--json FILE]

One short run (``--calibration`` throws) measures how long a throw takes on the clock; one run
then fills the rest of the time, so the soak is one world and one controller running for as long
as asked. Both runs count. The machine should be otherwise idle: a realtime world shares its
cores with whatever else runs.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from harness.evaluation import evaluate
from harness.settings import RunSettings
from harness.shards import merge_world_stats
from protocol.conventions import Clock
from vision_controller.config import Estimator, Planner
from world_server.profile import Profile

_CONTROLLERS = {
    Profile.THESIS: (Estimator.THESIS, Planner.PLANE),
    Profile.REAL: (Estimator.DRAG, Planner.INTERCEPT),
}
_HISTOGRAM_MS = (0, 2, 4, 6, 8, 10, 15, 20, 33.3, 50, 100, math.inf)


def _settings(profile: Profile, throws: int, seed: int) -> RunSettings:
    estimator, planner = _CONTROLLERS[profile]
    return RunSettings(
        throws=throws, seed=seed, clock=Clock.REALTIME, profile=profile, estimator=estimator, planner=planner
    )


def soak(minutes: float, profile: Profile, seed: int, calibration: int) -> dict:
    started = time.monotonic()
    print(f"calibrating: {calibration} throws on the realtime clock ...", file=sys.stderr, flush=True)
    first = evaluate(_settings(profile, calibration, seed))
    per_throw_s = first.data.world_stats["serving_s"] / calibration
    remaining_s = 60.0 * minutes - (time.monotonic() - started)
    runs = [first]
    if remaining_s > 0:
        throws = max(1, round(remaining_s / per_throw_s))
        print(f"soaking: {throws} throws, about {remaining_s / 60:.1f} min ...", file=sys.stderr, flush=True)
        runs.append(evaluate(_settings(profile, throws, seed + 1)))
    stats = merge_world_stats([r.data.world_stats for r in runs])
    realtime, latency_ms = stats["realtime"], 1e3 * np.asarray(stats["frame_to_command_s"])
    counts, _ = np.histogram(latency_ms, bins=_HISTOGRAM_MS)
    return {
        "profile": profile.value,
        "minutes_asked": minutes,
        "minutes_on_the_clock": sum(r.data.world_stats["serving_s"] for r in runs) / 60.0,
        "throws": sum(r.summary["throws"] for r in runs),
        "caught": sum(r.summary["caught"] for r in runs),
        "frames": realtime["frames"],
        "frames_late": realtime["frames_late"],
        "max_frame_lag_ms": 1e3 * realtime["max_frame_lag_s"],
        "commands": realtime["commands"],
        "commands_late": realtime["commands_late"],
        "frame_to_command_ms": {
            name: float(np.percentile(latency_ms, q)) if latency_ms.size else None
            for name, q in (("median", 50), ("p90", 90), ("p99", 99), ("p99.9", 99.9), ("max", 100))
        },
        "frame_to_command_histogram_ms": [
            {"from": lo, "to": None if math.isinf(hi) else hi, "count": int(n)}
            for lo, hi, n in zip(_HISTOGRAM_MS, _HISTOGRAM_MS[1:], counts)
        ],
        "load_average": os.getloadavg(),
        "cores": os.cpu_count(),
    }


def report(result: dict) -> str:
    latency = result["frame_to_command_ms"]
    lines = [
        f"realtime soak, profile {result['profile']}: {result['minutes_on_the_clock']:.1f} min on the clock, "
        f"{result['throws']} throws ({result['caught']} caught)",
        f"  overruns (frames > 5 ms behind their slot): {result['frames_late']} of {result['frames']} "
        f"(worst lag {result['max_frame_lag_ms']:.1f} ms)",
        f"  late commands: {result['commands_late']} of {result['commands']}",
        "  frame to command [ms]: " + ", ".join(f"{k} {v:.2f}" for k, v in latency.items() if v is not None),
        "  histogram [ms]: "
        + ", ".join(
            f"{h['from']:g}-{'' if h['to'] is None else format(h['to'], 'g')}: {h['count']}"
            for h in result["frame_to_command_histogram_ms"]
        ),
        f"  machine: {result['cores']} cores, load average {result['load_average'][0]:.1f} at the end",
    ]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--profile", type=Profile, choices=list(Profile), default=Profile.THESIS)
    parser.add_argument("--seed", type=int, default=21)
    parser.add_argument("--calibration", type=int, default=20, metavar="THROWS")
    parser.add_argument("--json", type=Path, default=Path("soak.json"), metavar="FILE")
    args = parser.parse_args()
    if not args.minutes > 0 or args.calibration < 1:
        parser.error("--minutes must be positive and --calibration at least 1")
    result = soak(args.minutes, args.profile, args.seed, args.calibration)
    args.json.write_text(json.dumps(result, indent=2) + "\n")
    print(report(result))
    print(f"figures: {args.json}")
    return 0 if result["frames_late"] == 0 and result["commands_late"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
