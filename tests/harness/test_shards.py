"""Parallel runs: a run's throws shared by several world/controller pairs (``--jobs``) or by Ray
tasks (``--ray``) give the report one pair gives, throw for throw; the pieces (the slices, the
merge, the world's slice of its list) checked on their own."""

from __future__ import annotations

import dataclasses
import json

import pytest

from harness.evaluation import evaluate
from harness.rundata import RunData, ThrowRecord
from harness.settings import RunSettings
from harness.shards import Shard, merge, merge_world_stats, plan_shards
from vision_controller.config import Estimator, Learning, Planner
from world_server.__main__ import cli as world_cli
from world_server.cell.profile import Profile
from world_server.imaging.camera_model import CameraMode

# Timing is the one thing a parallel run changes.
TIMING = {"controller_frame_pair_ms", "stage_median_ms", "wall_s", "throws_per_minute"}
SETTINGS = RunSettings(throws=4, seed=7, profile=Profile.THESIS)


def _results(report: dict) -> dict:
    return {
        "settings": report["settings"],
        "throws": report["throws"],
        "summary": {k: v for k, v in report["summary"].items() if k not in TIMING},
    }


def _differences(a: dict, b: dict) -> list[str]:
    """Where two reports' results differ: settings and summary fields, (throw id, field) pairs."""
    ra, rb = _results(a), _results(b)
    found = [f"settings.{k}" for k in ra["settings"] if ra["settings"][k] != rb["settings"].get(k)]
    found += [f"summary.{k}" for k in ra["summary"] if ra["summary"][k] != rb["summary"].get(k)]
    if len(ra["throws"]) != len(rb["throws"]):
        return [*found, f"throws: {len(ra['throws'])} != {len(rb['throws'])}"]
    for x, y in zip(ra["throws"], rb["throws"]):
        found += [f"throw {x['throw_id']}.{k}: {x[k]} != {y.get(k)}" for k in x if x[k] != y.get(k)]
    return found


@pytest.fixture(scope="module")
def single():
    """The run on one pair: the reference."""
    evaluation = evaluate(SETTINGS)
    assert evaluation.data.world_stats["answers_missed"] == 0  # a lockstep run that waited for every answer
    return evaluation


@pytest.mark.slow
def test_two_jobs_give_the_single_pairs_report_throw_for_throw(single, tmp_path):
    seen = []
    parallel = evaluate(dataclasses.replace(SETTINGS, jobs=2, report=tmp_path / "r.json"), seen.append)
    assert sorted(r.throw_id for r in seen) == [0, 1, 2, 3]  # progress from both shards, as they end
    assert parallel.data.world_stats["answers_missed"] == 0
    assert single.summary["throws"] == 4 and single.summary["caught"] >= 1
    assert _differences(parallel.report, single.report) == []
    assert _differences(json.loads((tmp_path / "r.json").read_text()), single.report) == []
    # Two worlds served two throws each, under the ids of the whole list.
    assert parallel.data.world_stats["throws"] == 4 and sorted(parallel.data.throws) == [0, 1, 2, 3]


@pytest.mark.slow
def test_ray_tasks_give_the_single_pairs_report(single, monkeypatch):
    ray = pytest.importorskip("ray")
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    try:
        seen = []
        on_ray = evaluate(dataclasses.replace(SETTINGS, ray="local", jobs=2), seen.append)
    finally:
        ray.shutdown()
    assert sorted(r.throw_id for r in seen) == [0, 1, 2, 3]
    assert all(not r.images for r in seen)  # streamed for the progress bar without their frames
    assert _differences(on_ray.report, single.report) == []


@pytest.mark.slow
def test_a_throws_file_is_shared_as_it_is(tmp_path):
    """A shard's world reads the same file and serves its slice (the file's throws are not copied)."""
    throws = [
        {"x0": 0.0, "y0": 0.0, "z0": 1.0, "v0": 6.0, "theta_deg": 20.0 + i, "phi_deg": 90.0 + 0.5 * i} for i in range(3)
    ]
    path = tmp_path / "throws.json"
    path.write_text(json.dumps(throws))
    settings = RunSettings(throws_file=path, profile=Profile.THESIS)
    one, two = evaluate(settings), evaluate(dataclasses.replace(settings, jobs=2))
    assert len(one.report["throws"]) == 3
    assert _differences(two.report, one.report) == []


@pytest.mark.parametrize(("throws", "jobs"), [(1, 1), (4, 2), (10, 3), (7, 7), (3, 8), (1000, 6)])
def test_shards_are_contiguous_cover_every_throw_once_and_differ_by_at_most_one(throws, jobs):
    shards = plan_shards(throws, jobs)
    assert len(shards) == min(throws, jobs)
    assert [s.index for s in shards] == list(range(len(shards)))
    assert shards[0].start == 0 and shards[-1].stop == throws
    assert all(a.stop == b.start for a, b in zip(shards, shards[1:]))
    sizes = [s.throws for s in shards]
    assert max(sizes) - min(sizes) <= 1 and min(sizes) >= 1


@pytest.mark.parametrize(("throws", "jobs"), [(0, 2), (3, 0)])
def test_no_shards_of_nothing(throws, jobs):
    with pytest.raises(ValueError, match="at least one throw and one job"):
        plan_shards(throws, jobs)


def test_a_shard_is_a_non_empty_slice():
    with pytest.raises(ValueError, match="start < stop"):
        Shard(0, 3, 3)


def _stats(throws, frames, late, lag_s, latencies):
    return {
        "throws": throws,
        "wall_s": 1.0 + throws,
        "command_timeouts": 0,
        "answers_missed": 0,
        "serving_s": 0.5 + throws,
        "stages": {
            "ticks": frames + 3,
            "frames": frames,
            "seconds": {"physics": 0.5, "render": 1.0, "publish": 0.25, "wait": 0.125},
        },
        "frame_to_command_s": latencies,
        "realtime": {
            "frames": frames,
            "frames_late": late,
            "max_frame_lag_s": lag_s,
            "commands": frames,
            "commands_late": 0,
        },
        "render_cache": {"hits": 1, "misses": frames - 1},
    }


def test_world_timing_merges_by_summing_counts_pooling_latencies_and_keeping_the_worst_lag():
    merged = merge_world_stats([_stats(2, 30, 1, 0.004, [0.002, 0.003]), _stats(3, 40, 2, 0.009, [0.005])])
    assert merged["throws"] == 5 and merged["wall_s"] == 4.0 and merged["serving_s"] == 3.5
    assert merged["stages"] == {
        "ticks": 76,
        "frames": 70,
        "seconds": {"physics": 1.0, "render": 2.0, "publish": 0.5, "wait": 0.25},
    }
    assert merged["frame_to_command_s"] == [0.002, 0.003, 0.005]
    assert merged["realtime"] == {
        "frames": 70,
        "frames_late": 3,
        "max_frame_lag_s": 0.009,
        "commands": 70,
        "commands_late": 0,
    }
    assert merged["render_cache"] == {"hits": 2, "misses": 68}


def _part(ids, rejected):
    import protocol

    data = RunData(rejected=rejected)
    for i in ids:
        start = protocol.ThrowEvent(throw_id=i, event="start", t_s=0.0, x0=0, y0=0, z0=1, v0=6, theta=0.3, phi=1.5)
        data.throws[i] = ThrowRecord(i, start)
    data.first_throw = ids[0]
    return data


def test_merge_takes_the_whole_runs_settings_sums_counters_and_refuses_overlapping_shards():
    merged = merge(SETTINGS, [_part([2, 3], {"joint_commands": 1}), _part([0, 1], {"joint_commands": 2})], 9.0)
    assert list(merged.throws) == [0, 1, 2, 3] and merged.first_throw == 0
    assert merged.rejected == {"joint_commands": 3}
    assert merged.settings == SETTINGS.report_settings() and merged.wall_s == 9.0
    assert merged.world_stats is None  # a shard without the world's timing: none for the whole
    with pytest.raises(ValueError, match=r"shards overlap: throws \[1\] ran twice"):
        merge(SETTINGS, [_part([0, 1], {}), _part([1, 2], {})], 1.0)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"jobs": 0}, "jobs: expected a whole number >= 1"),
        ({"ray_cpus_per_shard": 0.0}, "ray_cpus_per_shard must be positive"),
        ({"ray": " "}, "ray: expected"),
        ({"throw_slice": (3, 3)}, "throw_slice: expected 0 <= start < stop"),
        ({"jobs": 2, "record": "x.mcap"}, "record needs the run's traffic in one place"),
    ],
)
def test_parallel_settings_are_checked(change, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(SETTINGS, **change)


def test_a_slice_past_the_list_is_refused_before_anything_starts():
    with pytest.raises(ValueError, match="runs past the 4 throws"):
        _ = dataclasses.replace(SETTINGS, throw_slice=(2, 5)).expected_throws


@pytest.mark.parametrize(
    ("text", "message"),
    [("2", "START:STOP"), ("a:3", "two integers"), ("3:2", "0 <= START < STOP <= 4"), ("0:5", "STOP <= 4")],
)
def test_the_world_refuses_a_bad_slice_with_a_message(text, message, capsys):
    assert world_cli(["--throws", "4", "--throw-slice", text]) == 2
    assert message in capsys.readouterr().err


def test_the_command_line_refuses_a_recording_of_several_pairs(capsys, tmp_path):
    from harness.__main__ import cli

    assert cli(["run", "--throws", "2", "--jobs", "2", "--record", str(tmp_path / "r.mcap")]) == 1
    assert "record needs the run's traffic in one place" in capsys.readouterr().err
    assert not (tmp_path / "r.mcap").exists()


@pytest.mark.slow
def test_the_learning_catcher_run_per_throw_gives_the_single_pairs_report_on_two_jobs():
    settings = RunSettings(
        throws=4,
        seed=3,
        profile=Profile.REAL,
        # Ideal ones: real cameras' scene detector keeps its background from throw to throw (docs/speed.md).
        cameras=CameraMode.IDEAL,
        estimator=Estimator.DRAG,
        planner=Planner.INTERCEPT,
        learning=Learning.PER_THROW,
    )
    one, two = evaluate(settings), evaluate(dataclasses.replace(settings, jobs=2))
    assert one.report["settings"]["learning"] == "per-throw"
    assert one.summary["caught"] >= 1
    assert _differences(two.report, one.report) == []
