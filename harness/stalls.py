"""What coincided with a realtime world's late frames and commands: the /proc samples laid beside
the overruns the world dated (docs/harness.md#stalls)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from .procfs import Sample

__all__ = ["METRICS", "command_windows", "contrast", "frame_windows", "intervals", "window_sums"]

_MACHINE = ("steal_ms", "iowait_ms", "busy_ms", "lost_ms", "cpu_pressure_ms", "probe_stall_ms")
_PER_PROCESS = ("voluntary_switches", "involuntary_switches", "majflt", "minflt", "cpu_ms")


def _metrics(roles: Sequence[str]) -> tuple[str, ...]:
    return (*_MACHINE, "others_cpu_ms", *(f"{role}_{name}" for role in roles for name in _PER_PROCESS))


METRICS = _metrics(("world", "controller"))  # and "procs_running", a count at the interval's end, not summed


def intervals(
    samples: Sequence[Sample],
    *,
    ticks_per_s: int,
    roles: Sequence[str] = ("world", "controller"),
    hiccups: Sequence[Mapping] | None = None,
) -> list[dict]:
    """Consecutive samples' differences: ``t0_s``, ``t1_s``, ``procs_running`` and each of
    ``METRICS`` (a role's metrics only where the same process ran at both ends; the probe's only
    with ``hiccups``, ``{"t_s", "late_s"}`` each, counted whole in every interval its stall
    overlaps). ``others_cpu_ms`` is the machine's busy time less the roles' CPU time: everything
    else. Tick counts have a tick's resolution, so ``lost_ms`` and ``others_cpu_ms`` can be a
    little negative."""
    tick_ms = 1e3 / ticks_per_s
    stalls = [(h["t_s"] - h["late_s"], h["t_s"]) for h in hiccups or ()]
    out = []
    for before, after in zip(samples, samples[1:]):
        cpu0, cpu1 = before.machine.cpu, after.machine.cpu
        d = {name: cpu1[name] - cpu0[name] for name in cpu1}
        row = {
            "t0_s": before.t_s,
            "t1_s": after.t_s,
            "procs_running": after.machine.procs_running,
            "steal_ms": tick_ms * d["steal"],
            "iowait_ms": tick_ms * d["iowait"],
            "busy_ms": tick_ms * (d["user"] + d["nice"] + d["system"] + d["irq"] + d["softirq"]),
            "lost_ms": 1e3 * (after.t_s - before.t_s) * after.machine.cpus - tick_ms * sum(d.values()),
            "cpu_pressure_ms": None,
            "probe_stall_ms": None,
        }
        if hiccups is not None:
            overlapping = (end - begin for begin, end in stalls if begin < after.t_s and end > before.t_s)
            row["probe_stall_ms"] = 1e3 * sum(overlapping)
        if before.machine.cpu_some_us is not None and after.machine.cpu_some_us is not None:
            row["cpu_pressure_ms"] = 1e-3 * (after.machine.cpu_some_us - before.machine.cpu_some_us)
        others = row["busy_ms"]
        for role in roles:
            p0, p1 = before.processes.get(role), after.processes.get(role)
            same = p0 is not None and p1 is not None and p0.pid == p1.pid
            row[f"{role}_voluntary_switches"] = p1.voluntary_switches - p0.voluntary_switches if same else None
            row[f"{role}_involuntary_switches"] = p1.involuntary_switches - p0.involuntary_switches if same else None
            row[f"{role}_majflt"] = p1.majflt - p0.majflt if same else None
            row[f"{role}_minflt"] = p1.minflt - p0.minflt if same else None
            row[f"{role}_cpu_ms"] = tick_ms * (p1.cpu_ticks - p0.cpu_ticks) if same else None
            others -= row[f"{role}_cpu_ms"] or 0.0
        row["others_cpu_ms"] = others
        out.append(row)
    return out


def frame_windows(late_frames: Sequence[Mapping], frame_period_s: float) -> list[tuple[float, float]]:
    """Where each late frame (``{"started_s", "lag_s"}``) was held back: from its previous frame's
    slot, when the world began the work before it, to its start."""
    return [(f["started_s"] - f["lag_s"] - frame_period_s, f["started_s"]) for f in late_frames]


def command_windows(late_commands: Sequence[Mapping], frame_period_s: float) -> list[tuple[float, float]]:
    """Where each late command (``{"taken_s", "ticks_late"}``) was held back: from the tick before
    its deadline (its frame had been published by then) to its taking."""
    return [(c["taken_s"] - (c["ticks_late"] + 1) * frame_period_s, c["taken_s"]) for c in late_commands]


def _overlaps(row: dict, window: tuple[float, float]) -> bool:
    return row["t0_s"] < window[1] and row["t1_s"] > window[0]


def window_sums(rows: Sequence[dict], windows: Sequence[tuple[float, float]]) -> list[dict | None]:
    """Per window, each metric summed over the intervals it overlaps (``procs_running`` their
    largest), None for a window no interval overlaps (outside the sampling)."""
    out = []
    for window in windows:
        hit = [row for row in rows if _overlaps(row, window)]
        if not hit:
            out.append(None)
            continue
        sums = {"intervals": len(hit), "procs_running": max(row["procs_running"] for row in hit)}
        for name in METRICS:
            values = [row[name] for row in hit if row.get(name) is not None]
            sums[name] = sum(values) if values else None
        out.append(sums)
    return out


def contrast(rows: Sequence[dict], windows: Sequence[tuple[float, float]]) -> dict:
    """Each metric in the intervals a window overlaps (``late``) and in the others (``on_time``):
    its rate (sum over the intervals' total seconds: ms per s for the times, counts per s for the
    rest) and the share of intervals where it grew at all; ``procs_running`` its mean."""
    late = [any(_overlaps(row, w) for w in windows) for row in rows]
    out = {"intervals": {"late": sum(late), "on_time": len(rows) - sum(late)}}
    for name in (*METRICS, "procs_running"):
        out[name] = {}
        for label, want in (("late", True), ("on_time", False)):
            chosen = [row for row, is_late in zip(rows, late) if is_late is want and row.get(name) is not None]
            seconds = sum(row["t1_s"] - row["t0_s"] for row in chosen)
            if not chosen:
                out[name][label] = None
            elif name == "procs_running":
                out[name][label] = {"mean": sum(row[name] for row in chosen) / len(chosen)}
            else:
                out[name][label] = {
                    "per_s": sum(row[name] for row in chosen) / seconds if seconds > 0 else None,
                    "share_nonzero": sum(row[name] > 0 for row in chosen) / len(chosen),
                }
    return out
