"""The shards of a run as Ray tasks (``--ray``), for studies that outgrow one machine (docs/harness.md#ray)."""

from __future__ import annotations

import dataclasses
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from .loopback import RunFailed
from .rundata import RunData, ThrowRecord
from .settings import RunSettings
from .shards import Shard, merge, plan_shards, run_shard

__all__ = ["connect", "run_on_ray"]

_POLL_S = 0.1


def connect(address: str) -> None:
    """Initialise Ray for ``address`` ("auto", "local" or a cluster address) unless it is already:
    no dashboard, no usage statistics sent anywhere, a local instance on loopback only."""
    import ray

    if ray.is_initialized():
        return
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if address == "local":
        ray.init(include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    else:
        ray.init(address=address, log_to_driver=False)


def _shard_task(settings: RunSettings, shard: Shard, throws_json: bytes | None, updates) -> RunData:
    """One shard on this node: the throws file, if any, is written here first (the driver's path
    need not exist on this node); each finished throw goes to ``updates`` without its images."""
    with tempfile.TemporaryDirectory(prefix="catchlab-shard-") as tmp:
        if throws_json is not None:
            path = Path(tmp) / "throws.json"
            path.write_bytes(throws_json)
            settings = dataclasses.replace(settings, throws_file=path)
        return run_shard(settings, shard, on_throw=lambda record: updates.put(dataclasses.replace(record, images={})))


def run_on_ray(settings: RunSettings, on_throw: Callable[[ThrowRecord], None] | None = None) -> RunData:
    """Run the throws of ``settings`` as Ray tasks, ``settings.jobs`` shards (None: as many as the
    cluster's CPUs hold at ``ray_cpus_per_shard`` each), and merge them.

    Raises ``RunFailed`` when a shard fails (the others are cancelled), ImportError without Ray.
    """
    import ray
    from ray.util.queue import Empty, Queue

    connect(settings.ray)
    started = time.monotonic()
    jobs = settings.jobs
    if jobs is None:
        jobs = max(1, int(ray.cluster_resources().get("CPU", 1) // settings.ray_cpus_per_shard))
    shards = plan_shards(settings.expected_throws, jobs)
    throws_json = None if settings.throws_file is None else Path(settings.throws_file).read_bytes()
    updates = Queue(actor_options={"num_cpus": 0})
    task = ray.remote(num_cpus=settings.ray_cpus_per_shard, max_retries=0)(_shard_task)
    refs = {task.remote(settings, shard, throws_json, updates): shard for shard in shards}
    parts: dict[int, RunData] = {}

    def drain(wait_s: float | None) -> None:
        """Hand the throws that came to ``on_throw``, waiting up to ``wait_s`` for a first one."""
        items = []
        try:
            if wait_s is not None:
                items.append(updates.get(timeout=wait_s))
            items += updates.get_nowait_batch(updates.qsize())
        except Empty:
            pass
        for record in items:
            if on_throw is not None:
                on_throw(record)

    try:
        pending = list(refs)
        while pending:
            drain(_POLL_S)
            done, pending = ray.wait(pending, num_returns=len(pending), timeout=0)
            for ref in done:
                try:
                    parts[refs[ref].index] = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:
                    raise RunFailed(str(exc.cause) if exc.cause is not None else str(exc)) from exc
        drain(None)
    finally:
        for ref in refs:
            if refs[ref].index not in parts:
                # Not forced: the task is interrupted and stops its world and controller itself.
                ray.cancel(ref)
        ray.kill(updates.actor)
    return merge(settings, [parts[i] for i in sorted(parts)], time.monotonic() - started)
