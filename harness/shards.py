"""Parallel runs: the throws in slices, each run by a world/controller pair of its own, merged into
the run ``--jobs 1`` makes (docs/harness.md#shards)."""

from __future__ import annotations

import dataclasses
import queue
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from .loopback import RunFailed, run_loopback
from .rundata import RunData, ThrowRecord
from .settings import RunSettings

__all__ = ["Shard", "merge", "merge_world_stats", "plan_shards", "run_shard", "run_threads", "shard_settings"]


@dataclass(frozen=True)
class Shard:
    """Throws ``start`` .. ``stop - 1`` of a run's list, the ``index``-th of its shards."""

    index: int
    start: int
    stop: int

    def __post_init__(self) -> None:
        if not 0 <= self.start < self.stop or self.index < 0:
            raise ValueError(f"a shard needs 0 <= start < stop and index >= 0, got {self}")

    @property
    def throws(self) -> int:
        return self.stop - self.start


def plan_shards(throws: int, jobs: int) -> list[Shard]:
    """``min(jobs, throws)`` contiguous slices of ``throws`` throws, sizes differing by at most one."""
    if throws < 1 or jobs < 1:
        raise ValueError(f"need at least one throw and one job, got {throws} throws, {jobs} jobs")
    count = min(jobs, throws)
    edges = [round(i * throws / count) for i in range(count + 1)]
    return [Shard(i, edges[i], edges[i + 1]) for i in range(count)]


def shard_settings(settings: RunSettings, shard: Shard) -> RunSettings:
    """The settings of one shard's own run: its slice, a world id and a log folder of its own,
    one job, no outputs (the merged run writes them)."""
    log_dir = None if settings.log_dir is None else Path(settings.log_dir) / f"shard{shard.index}"
    return dataclasses.replace(
        settings,
        throw_slice=(shard.start, shard.stop),
        world_id=f"{settings.world_id}-{shard.index}",
        log_dir=log_dir,
        jobs=1,
        ray=None,
        report=None,
        plots=None,
        record=None,
        view=None,
    )


def run_shard(
    settings: RunSettings,
    shard: Shard,
    *,
    on_throw: Callable[[ThrowRecord], None] | None = None,
    cancel: threading.Event | None = None,
) -> RunData:
    """Run ``shard`` of the run ``settings`` describe on loopback here; its records.

    Raises what ``run_loopback`` raises, with the shard named.
    """
    try:
        return run_loopback(shard_settings(settings, shard), on_throw, cancel)
    except RunFailed as exc:
        raise RunFailed(f"shard {shard.index} (throws {shard.start}..{shard.stop - 1}): {exc}") from exc


def merge(settings: RunSettings, parts: Sequence[RunData], wall_s: float) -> RunData:
    """One run's data from its shards' (``wall_s`` is the whole run's): calibration, throws,
    summed rejection counts and world timing, the settings of the run as a whole."""
    if not parts:
        raise ValueError("nothing to merge: no shard ran")
    merged = RunData(settings=settings.report_settings(), wall_s=wall_s)
    for part in parts:
        for camera_id, info in part.cameras.items():
            merged.cameras.setdefault(camera_id, dataclasses.replace(info, world_id=settings.world_id))
        for camera_id, info in part.true_cameras.items():
            merged.true_cameras.setdefault(camera_id, dataclasses.replace(info, world_id=settings.world_id))
        overlap = merged.throws.keys() & part.throws.keys()
        if overlap:
            raise ValueError(f"shards overlap: throws {sorted(overlap)} ran twice")
        merged.throws.update(part.throws)
        for name, count in part.rejected.items():
            merged.rejected[name] = merged.rejected.get(name, 0) + count
    merged.calibration = next((part.calibration for part in parts if part.calibration is not None), None)
    firsts = [part.first_throw for part in parts if part.first_throw is not None]
    merged.first_throw = min(firsts) if firsts else None
    merged.throws = dict(sorted(merged.throws.items()))
    stats = [part.world_stats for part in parts]
    merged.world_stats = merge_world_stats(stats) if all(s is not None for s in stats) else None
    return merged


def merge_world_stats(parts: Sequence[dict]) -> dict:
    """The world timing of several worlds as one: counts and seconds summed, latencies pooled,
    the worst frame lag kept; ``wall_s`` the longest world's."""
    stages = {name: sum(p["stages"]["seconds"][name] for p in parts) for name in parts[0]["stages"]["seconds"]}
    realtime = None
    if all(p["realtime"] is not None for p in parts):
        realtime = {
            name: (max if name == "max_frame_lag_s" else sum)(p["realtime"][name] for p in parts)
            for name in parts[0]["realtime"]
        }
    return {
        "throws": sum(p["throws"] for p in parts),
        "wall_s": max(p["wall_s"] for p in parts),
        "command_timeouts": sum(p["command_timeouts"] for p in parts),
        "answers_missed": sum(p["answers_missed"] for p in parts),
        "serving_s": max(p["serving_s"] for p in parts),
        "stages": {
            "ticks": sum(p["stages"]["ticks"] for p in parts),
            "frames": sum(p["stages"]["frames"] for p in parts),
            "seconds": stages,
        },
        "frame_to_command_s": [x for p in parts for x in p["frame_to_command_s"]],
        "realtime": realtime,
        "render_cache": {k: sum(p["render_cache"][k] for p in parts) for k in ("hits", "misses")},
    }


def run_threads(settings: RunSettings, on_throw: Callable[[ThrowRecord], None] | None = None) -> RunData:
    """Run the throws of ``settings`` as ``settings.jobs`` shards at once, each pair driven from a
    thread of this process; ``on_throw`` is called here, in this thread, as throws end anywhere.

    A failing shard stops the others; its ``RunFailed`` is raised.
    """
    started = time.monotonic()
    shards = plan_shards(settings.expected_throws, settings.jobs or 1)
    events: queue.SimpleQueue = queue.SimpleQueue()
    cancel = threading.Event()

    def work(shard: Shard) -> None:
        try:
            events.put(
                (
                    "done",
                    shard.index,
                    run_shard(settings, shard, on_throw=lambda r: events.put(("throw", r)), cancel=cancel),
                )
            )
        except BaseException as exc:  # handed to the main thread, which raises it
            events.put(("failed", shard.index, exc))

    threads = [threading.Thread(target=work, args=(s,), name=f"shard{s.index}", daemon=True) for s in shards]
    for thread in threads:
        thread.start()
    parts: dict[int, RunData] = {}
    failure: BaseException | None = None
    try:
        while len(parts) < len(shards) and failure is None:
            kind, *payload = events.get()
            if kind == "throw":
                if on_throw is not None:
                    on_throw(payload[0])
            elif kind == "done":
                parts[payload[0]] = payload[1]
            else:
                failure = payload[1]
    finally:
        if len(parts) < len(shards):  # a shard failed, or this thread was interrupted: stop the rest
            cancel.set()
        for thread in threads:
            thread.join()
    if failure is not None:
        raise failure
    return merge(settings, [parts[i] for i in sorted(parts)], time.monotonic() - started)
