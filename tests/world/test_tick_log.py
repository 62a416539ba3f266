"""The realtime world's tick log: each tick's lag, its stages' share of the stage times, its work
by the clock given, the process's counters over it, and the commands taken; refusals when ticks
do not pair up."""

import mmap

import numpy as np
import pytest

from world_server.node.run_stats import RunStats
from world_server.node.tick_log import COMMAND_FIELDS, TICK_FIELDS, TickLog
from world_server.node.timing import StageTimes


def test_a_tick_holds_what_its_stages_took_and_its_work_by_the_clock():
    readings = iter([10.0, 10.030, 11.0, 11.002])
    stages = StageTimes(clock=lambda: 0.0)
    stages.add("render", 5.0)  # before any tick: in none
    log = TickLog(stages, clock=lambda: next(readings))
    log.begin(throw_id=3, tick=0, frame=0, lag_s=0.001)
    stages.add("render", 0.012)
    stages.add("publish", 0.002)
    stages.add("physics", 0.010)
    stages.add("wait", 0.5)  # a tick's wait is not its work
    log.end()
    log.begin(throw_id=3, tick=1, frame=-1, lag_s=0.040)
    stages.add("physics", 0.0015)
    log.end()
    first, second = log.as_dict()["ticks"]
    assert list(first) == list(TICK_FIELDS)
    assert (first["throw_id"], first["tick"], first["frame"], first["lag_s"]) == (3, 0, 0, 0.001)
    assert first["render_s"] == pytest.approx(0.012) and first["publish_s"] == pytest.approx(0.002)
    assert first["physics_s"] == pytest.approx(0.010) and first["work_s"] == pytest.approx(0.030)
    assert (second["frame"], second["render_s"], second["publish_s"]) == (-1, 0.0, 0.0)
    assert second["physics_s"] == pytest.approx(0.0015) and second["work_s"] == pytest.approx(0.002)


def test_the_counters_are_the_process_own_over_the_tick():
    log = TickLog(StageTimes())
    log.begin(throw_id=0, tick=0, frame=0, lag_s=0.0)
    with mmap.mmap(-1, 8 << 20) as fresh:  # pages no one has touched: each write faults one in
        fresh[:: mmap.PAGESIZE] = b"x" * len(range(0, 8 << 20, mmap.PAGESIZE))
        np.arange(100_000).sum()  # and some CPU time
        log.end()
    row = log.as_dict()["ticks"][0]
    assert row["minflt"] > 0 and row["majflt"] >= 0 and row["nivcsw"] >= 0
    assert 0.0 < row["cpu_s"] <= row["process_cpu_s"] + 1e-3
    assert row["work_s"] > 0.0


def test_commands_taken_are_kept_with_their_deadline_and_latency():
    log = TickLog(StageTimes())
    log.command_taken(2, 5, 7, 224, 218, 0.041)
    log.command_taken(2, 6, 7, 230, 250, None)
    assert log.as_dict()["commands"] == [
        dict(zip(COMMAND_FIELDS, (2, 5, 7, 224, 218, 0.041))),
        {"throw_id": 2, "frame": 6, "tick": 7, "step": 230, "deadline_step": 250, "latency_s": None},
    ]


def test_ticks_must_pair_up():
    log = TickLog(StageTimes())
    with pytest.raises(ValueError, match="no tick has begun"):
        log.end()
    log.begin(throw_id=1, tick=4, frame=4, lag_s=0.0)
    with pytest.raises(ValueError, match="tick 4 of throw 1 has not ended"):
        log.begin(throw_id=1, tick=5, frame=5, lag_s=0.0)


def test_the_run_stats_carry_the_log_in_realtime_only():
    stats = RunStats()
    stats.ticks.begin(throw_id=0, tick=0, frame=0, lag_s=0.0)
    stats.stages.add("render", 0.01)
    stats.ticks.end()
    cache = {"hits": 0, "misses": 0}
    assert stats.as_dict(1, 1.0, realtime=False, render_cache=cache)["tick_log"] is None
    realtime = stats.as_dict(1, 1.0, realtime=True, render_cache=cache)["tick_log"]
    assert [row["render_s"] for row in realtime["ticks"]] == [pytest.approx(0.01)] and realtime["commands"] == []
