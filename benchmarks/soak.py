"""Realtime soak: the world on its 30 Hz clock with the controller for a given time; prints
the overruns (frames published more than 5 ms after their slot), the late commands (taken after
their deadline frame) and the distribution of the frame-to-command latency, as the world counts
them (world_server.node.timing, docs/report.md ``summary.realtime``).

    .venv/bin/python benchmarks/soak.py [--minutes 10] [--profile thesis|real] [--priority N]
        [--no-probe] [--json FILE] [--samples FILE]

One short run (``--calibration`` throws) measures how long a throw takes on the clock; one run
then fills the rest of the time, so the soak is one world and one controller running for as long
as asked. Both runs count. The machine should be otherwise idle: a realtime world shares its
cores with whatever else runs.

To tell what held a late frame back, a thread samples /proc every 100 ms alongside
(``harness.procfs``: CPU steal, iowait, time no tick accounted, CPU pressure, runnable threads,
the load; the world's and the controller's context switches, page faults and CPU time), a
sleeper under SCHED_FIFO 99 notes when the machine did not run it on time (``harness.hiccups``;
``--no-probe`` leaves it out), and the printout sets the intervals around the late frames and
late commands the world dated beside the others (``harness.stalls``). ``--samples`` keeps every
sample, every hiccup and every overrun with its window's sums.

``--priority N`` runs the world and the controller under SCHED_FIFO priority N (``chrt -f N``;
every thread they start inherits it), as a robot cell's realtime processes run; it needs
CAP_SYS_NICE (root) and fails before the soak where the system refuses it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from harness import processes
from harness.evaluation import evaluate
from harness.procfs import ProcSampler
from harness.settings import RunSettings
from harness.shards import merge_world_stats
from harness.stalls import command_windows, contrast, frame_windows, intervals, window_sums
from protocol.conventions import CAMERA_RATE_HZ, Clock
from world_server.cell.profile import Profile
from world_server.imaging.camera_model import CameraMode

_HISTOGRAM_MS = (0, 2, 4, 6, 8, 10, 15, 20, 33.3, 50, 100, math.inf)
_ROLES = {"world": "world_server", "controller": "vision_controller"}
_SAMPLE_S = 0.1
# Printed beside each other for the late and the on-time intervals: (metric, label, unit).
_SHOWN = (
    ("steal_ms", "CPU steal", "ms/s"),
    ("lost_ms", "time no tick accounted", "ms/s"),
    ("probe_stall_ms", "FIFO-99 sleeper held back", "ms/s"),
    ("iowait_ms", "iowait", "ms/s"),
    ("cpu_pressure_ms", "CPU pressure (some)", "ms/s"),
    ("others_cpu_ms", "CPU of other processes", "ms/s"),
    ("world_cpu_ms", "world CPU", "ms/s"),
    ("world_voluntary_switches", "world voluntary switches", "/s"),
    ("world_involuntary_switches", "world involuntary switches", "/s"),
    ("world_minflt", "world minor faults", "/s"),
    ("world_majflt", "world major faults", "/s"),
    ("controller_cpu_ms", "controller CPU", "ms/s"),
    ("controller_involuntary_switches", "controller involuntary switches", "/s"),
)
_WORST_SHOWN = 8
_PROBE_PRIORITY = 99  # above the world and the controller, whatever --priority says
_PROBE_THRESHOLD_MS = 2.0


def _settings(profile: Profile, throws: int, seed: int) -> RunSettings:
    """A realtime run of the profile with its own pipeline (``RunSettings``' default for it)."""
    return RunSettings(
        throws=throws,
        seed=seed,
        clock=Clock.REALTIME,
        profile=profile,
        cameras=CameraMode.IDEAL,  # as docs/speed.md's figures
    )


def soak(
    minutes: float, profile: Profile, seed: int, calibration: int, priority: int | None = None, probe: bool = True
) -> dict:
    """The soak's figures; with ``priority`` the world and the controller run under SCHED_FIFO
    (``main`` has checked the system allows it), with ``probe`` a ``harness.hiccups`` sleeper runs
    alongside. ``result["overruns"]``, ``result["hiccups"]`` and ``result["samples"]`` hold the
    dated overruns, the sleeper's hiccups and the /proc samples (``main`` writes them apart).
    """
    prefix = () if priority is None else processes.fifo_prefix(priority)
    started, load_before = time.monotonic(), os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="soak-") as tmp, _Probe(Path(tmp), probe) as hiccup_meter:
        with processes.prefixed(prefix), ProcSampler(_ROLES, _SAMPLE_S) as sampler:
            print(f"calibrating: {calibration} throws on the realtime clock ...", file=sys.stderr, flush=True)
            first = evaluate(_settings(profile, calibration, seed))
            per_throw_s = first.data.world_stats["serving_s"] / calibration
            remaining_s = 60.0 * minutes - (time.monotonic() - started)
            runs = [first]
            if remaining_s > 0:
                throws = max(1, round(remaining_s / per_throw_s))
                print(f"soaking: {throws} throws, about {remaining_s / 60:.1f} min ...", file=sys.stderr, flush=True)
                runs.append(evaluate(_settings(profile, throws, seed + 1)))
    hiccups = hiccup_meter.hiccups
    stats = merge_world_stats([r.data.world_stats for r in runs])
    realtime, latency_ms = stats["realtime"], 1e3 * np.asarray(stats["frame_to_command_s"])
    counts, _ = np.histogram(latency_ms, bins=_HISTOGRAM_MS)
    result = {
        "profile": profile.value,
        "priority": priority,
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
        "load_average_before": load_before,
        "cores": os.cpu_count(),
    }
    overruns = {
        kind: [item for r in runs for item in r.data.world_stats["overruns"][kind]] for kind in ("frames", "commands")
    }
    result["diagnosis"] = _diagnosis(sampler, overruns, hiccups)
    result["diagnosis"]["probe"] = hiccup_meter.summary()
    result["overruns"], result["hiccups"], result["samples"] = overruns, hiccups, sampler.as_dicts()
    return result


class _Probe:
    """The ``harness.hiccups`` sleeper as a process of its own (its own interpreter lock), under
    SCHED_FIFO ``_PROBE_PRIORITY`` where the system allows, from entering the block to leaving it;
    ``hiccups`` then (None when not ``wanted`` or it left none)."""

    def __init__(self, tmp: Path, wanted: bool) -> None:
        self._out, self._log, self.wanted = tmp / "hiccups.json", tmp / "hiccups.log", wanted
        self.priority: int | None = _PROBE_PRIORITY
        self.hiccups: list[dict] | None = None
        self._proc = None

    def __enter__(self) -> _Probe:
        if not self.wanted:
            return self
        prefix = processes.fifo_prefix(_PROBE_PRIORITY)
        try:
            processes.check_prefix(prefix)
        except RuntimeError as exc:
            print(f"hiccup probe at the normal priority: {exc}", file=sys.stderr)
            prefix, self.priority = (), None
        args = ("--out", str(self._out), "--threshold-ms", str(_PROBE_THRESHOLD_MS))
        self._proc = processes.start_module("harness.hiccups", *args, log_path=self._log, prefix=prefix)
        return self

    def __exit__(self, *exc) -> None:
        if self._proc is None:
            return
        processes.stop(self._proc)
        try:
            self.hiccups = json.loads(self._out.read_text())
        except (OSError, ValueError) as error:
            print(f"hiccup probe left nothing: {error}\n{processes.tail(self._log)}", file=sys.stderr)

    def summary(self) -> dict | None:
        if self.hiccups is None:
            return None
        late_ms = [1e3 * h["late_s"] for h in self.hiccups]
        return {
            "priority": self.priority,
            "threshold_ms": _PROBE_THRESHOLD_MS,
            "hiccups": len(late_ms),
            "over_5_ms": sum(x > 5.0 for x in late_ms),
            "worst_ms": max(late_ms, default=0.0),
        }


def _diagnosis(sampler: ProcSampler, overruns: dict, hiccups: list[dict] | None) -> dict:
    """The samples beside the dated overruns: the contrast of late and on-time intervals, each
    overrun's window sums, the load while sampling and the scheduling each role ran under."""
    rows = intervals(sampler.samples, ticks_per_s=sampler.clock_ticks_per_s, roles=tuple(_ROLES), hiccups=hiccups)
    period_s = 1.0 / CAMERA_RATE_HZ
    windows = {"frames": frame_windows(overruns["frames"], period_s)}
    windows["commands"] = command_windows(overruns["commands"], period_s)
    for kind, kind_windows in windows.items():
        for item, sums in zip(overruns[kind], window_sums(rows, kind_windows)):
            item["window"] = sums
    loads = [s.machine.load1 for s in sampler.samples]
    return {
        "samples": len(sampler.samples),
        "sample_interval_s": _SAMPLE_S,
        "load1_while_sampling": {"mean": float(np.mean(loads)), "max": max(loads)} if loads else None,
        # (policy, rt_priority) seen per role: (1, N) is SCHED_FIFO at N, (0, 0) the normal policy.
        "scheduling": {
            role: sorted({(p.policy, p.rt_priority) for s in sampler.samples if (p := s.processes.get(role))})
            for role in _ROLES
        },
        "late_frames": contrast(rows, windows["frames"]),
        "late_commands": contrast(rows, windows["commands"]),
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
        f"  machine: {result['cores']} cores, load average {result['load_average_before'][0]:.1f} at the start, "
        f"{result['load_average'][0]:.1f} at the end",
    ]
    diagnosis = result["diagnosis"]
    load = diagnosis["load1_while_sampling"]
    if load is not None:
        lines.append(f"  while sampling: load average mean {load['mean']:.2f}, max {load['max']:.2f}")
    probe = diagnosis["probe"]
    if probe is not None:
        lines.append(
            f"  sleeper (SCHED_FIFO {probe['priority']}): {probe['hiccups']} wake-ups > {probe['threshold_ms']:g} ms "
            f"late, {probe['over_5_ms']} > 5 ms, worst {probe['worst_ms']:.1f} ms"
        )
    scheduling = ", ".join(
        f"{role} " + " / ".join("SCHED_FIFO " + str(n) if policy == 1 else f"policy {policy}" for policy, n in seen)
        for role, seen in diagnosis["scheduling"].items()
    )
    lines.append(f"  scheduling seen: {scheduling}")
    for kind in ("late_frames", "late_commands"):
        table = diagnosis[kind]
        n = table["intervals"]
        lines.append(
            f"  {kind.replace('_', ' ')}: {n['late']} of {n['late'] + n['on_time']} 100-ms intervals around them; "
            "late | on time, per s (share of intervals where it grew):"
        )
        if not n["late"]:
            continue
        for name, label, unit in _SHOWN:
            late, on_time = table[name]["late"], table[name]["on_time"]
            if late is None or on_time is None:
                continue
            lines.append(
                f"    {label}: {late['per_s']:.1f} | {on_time['per_s']:.1f} {unit} "
                f"({100 * late['share_nonzero']:.0f}% | {100 * on_time['share_nonzero']:.0f}%)"
            )
        running = table["procs_running"]
        lines.append(f"    runnable threads: {running['late']['mean']:.1f} | {running['on_time']['mean']:.1f}")
    worst = sorted(result["overruns"]["frames"], key=lambda f: -f["lag_s"])[:_WORST_SHOWN]
    if worst:
        lines.append("  worst late frames, their window's sums:")
    for frame in worst:
        w = frame["window"]
        if w is None:
            lines.append(f"    lag {1e3 * frame['lag_s']:.0f} ms: not sampled")
            continue
        lines.append(
            f"    lag {1e3 * frame['lag_s']:.0f} ms over {w['intervals']} intervals: steal {w['steal_ms']:.0f} ms, "
            f"unaccounted {w['lost_ms']:.0f} ms, sleeper held back {_ms(w['probe_stall_ms'])} ms, "
            f"world CPU {_ms(w['world_cpu_ms'])} ms, others' CPU {w['others_cpu_ms']:.0f} ms, world switches "
            f"{w['world_voluntary_switches']} voluntary {w['world_involuntary_switches']} involuntary, "
            f"faults {w['world_minflt']} minor {w['world_majflt']} major, runnable up to {w['procs_running']}"
        )
    return "\n".join(lines)


def _ms(value: float | None) -> str:
    return "?" if value is None else f"{value:.0f}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--profile", type=Profile, choices=list(Profile), default=Profile.THESIS)
    parser.add_argument("--seed", type=int, default=21)
    parser.add_argument("--calibration", type=int, default=20, metavar="THROWS")
    parser.add_argument(
        "--priority", type=int, metavar="N", help="run the world and the controller under SCHED_FIFO priority N"
    )
    parser.add_argument("--no-probe", action="store_true", help="leave out the SCHED_FIFO 99 hiccup sleeper")
    parser.add_argument("--json", type=Path, default=Path("soak.json"), metavar="FILE")
    parser.add_argument(
        "--samples",
        type=Path,
        default=Path("soak-samples.json"),
        metavar="FILE",
        help="the /proc samples, hiccups and overruns",
    )
    args = parser.parse_args()
    if not args.minutes > 0 or args.calibration < 1:
        parser.error("--minutes must be positive and --calibration at least 1")
    processes.check_priority_option(parser, args.priority)
    result = soak(args.minutes, args.profile, args.seed, args.calibration, args.priority, not args.no_probe)
    details = {name: result.pop(name) for name in ("overruns", "hiccups", "samples")}
    args.json.write_text(json.dumps(result, indent=2) + "\n")
    args.samples.write_text(json.dumps(details) + "\n")
    print(report(result | details))
    print(f"figures: {args.json}, samples, hiccups and overruns: {args.samples}")
    return 0 if result["frames_late"] == 0 and result["commands_late"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
