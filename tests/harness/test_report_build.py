"""The run report, built: from a real loopback run (checked against statistics computed here
independently, JSON round trip) and from hand-made runs with every edge case."""

from __future__ import annotations

import json
import math
import statistics

import numpy as np
import pytest
from report_helpers import _hand_made_run

from harness import RunData, RunSettings, run_loopback
from harness.report import SAMPLE_OF_FIG17, build_report, validate_report, write_report
from protocol.conventions import STAGES
from world_server.cell.profile import Profile


@pytest.fixture(scope="module")
def run3(tmp_path_factory) -> RunData:
    return run_loopback(RunSettings(throws=3, seed=1, profile=Profile.THESIS, log_dir=tmp_path_factory.mktemp("run3")))


@pytest.fixture(scope="module")
def report3(run3) -> dict:
    return build_report(run3)


def _leaves(value, where=""):
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _leaves(v, f"{where}.{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _leaves(v, f"{where}[{i}]")
    else:
        yield where, value


# --- the real run ------------------------------------------------------------------------------


@pytest.mark.slow
def test_report_of_a_real_run_validates_and_is_plain_json(report3):
    validate_report(report3)
    for where, value in _leaves(report3):
        assert type(value) in (int, float, str, bool, type(None)), f"{where}: {type(value).__name__}"
        assert not (isinstance(value, float) and not math.isfinite(value)), where
    text = json.dumps(report3, allow_nan=False)
    assert json.loads(text) == report3
    validate_report(json.loads(text))


@pytest.mark.slow
def test_every_field_is_present(report3):
    assert report3["schema_version"] == 1
    assert report3["settings"]["seed"] == 1
    throw = report3["throws"][0]
    assert set(throw) >= {
        "throw_id",
        "params",
        "caught",
        "reason",
        "miss_m",
        "crossing_world",
        "t_cross_s",
        "tcp_world",
        "frames",
        "samples_detected",
        "predictions",
        "final_prediction_error_m",
    }
    assert set(throw["params"]) == {"x0", "y0", "z0", "v0", "theta_deg", "phi_deg"}
    assert set(throw["samples_detected"]) == {"cam2", "cam3", "both"}
    assert set(throw["predictions"][0]) >= {"frame", "samples", "t_P_s", "Y_P", "Z_P", "error_m"}
    summary = report3["summary"]
    assert set(summary) >= {
        "throws",
        "caught",
        "catch_rate",
        "miss_m",
        "final_prediction_error_m",
        "prediction_error_at_sample_12_m",
        "controller_frame_pair_ms",
        "stage_median_ms",
        "wall_s",
        "throws_per_minute",
        "rejected",
    }
    assert set(summary["miss_m"]) == {"median", "p95", "max"}
    assert set(summary["prediction_error_at_sample_12_m"]) >= {"median", "max"}
    assert set(summary["controller_frame_pair_ms"]) == {"median", "p99"}
    assert set(summary["stage_median_ms"]) == set(STAGES)


@pytest.mark.slow
def test_real_run_numbers_agree_with_the_run_data(run3, report3):
    finished = run3.finished
    summary = report3["summary"]
    assert summary["throws"] == len(finished) == 3
    assert summary["caught"] == sum(bool(r.end.caught) for r in finished)
    assert summary["catch_rate"] == pytest.approx(summary["caught"] / 3)
    misses = [r.end.miss_m for r in finished]
    assert summary["miss_m"]["median"] == pytest.approx(statistics.median(misses), rel=1e-12)
    assert summary["miss_m"]["max"] == pytest.approx(max(misses), rel=1e-12)
    frame_pair = [t.stage_ms[5] for r in finished for t in r.traces]
    assert summary["controller_frame_pair_ms"]["median"] == pytest.approx(statistics.median(frame_pair))
    assert summary["rejected"] == run3.rejected
    assert summary["throws_per_minute"] == pytest.approx(60.0 * 3 / run3.wall_s)

    at_12 = []
    for record, throw in zip(finished, report3["throws"]):
        start, end = record.start, record.end
        assert throw["throw_id"] == record.throw_id
        assert throw["params"]["theta_deg"] == pytest.approx(math.degrees(start.theta))
        assert throw["crossing_world"] == pytest.approx(list(end.crossing_world))
        assert throw["frames"] == end.frames
        assert throw["samples_detected"]["cam2"] == sum(t.uv_cam2 is not None for t in record.traces)
        assert throw["samples_detected"]["both"] == sum(t.p_world is not None for t in record.traces)
        fresh = [t for t in record.traces if t.status == "predicted"]
        assert [p["frame"] for p in throw["predictions"]] == [t.frame for t in fresh]
        for p, t in zip(throw["predictions"], fresh):
            assert p["Y_P"] == t.grasp_world[1] and p["Z_P"] == t.grasp_world[2]
            assert p["error_m"] == pytest.approx(math.dist(t.grasp_world, end.crossing_world), abs=1e-15)
            if t.samples == SAMPLE_OF_FIG17:
                at_12.append(p["error_m"])
        last = [c for c in record.commands if c.grasp_world is not None][-1]
        assert throw["final_prediction_error_m"] == pytest.approx(math.dist(last.grasp_world, end.crossing_world))
    assert summary["prediction_error_at_sample_12_m"]["max"] == pytest.approx(max(at_12))
    # Thesis fig. 17: the prediction from 12 samples was off by at most 0.012 m; noise-free, ours must be better.
    assert summary["prediction_error_at_sample_12_m"]["max"] < 0.012


@pytest.mark.slow
def test_write_report_round_trips(report3, tmp_path):
    path = write_report(report3, tmp_path / "out" / "report.json")
    assert json.loads(path.read_text()) == report3


# --- hand-made runs: edge cases ----------------------------------------------------------------


def test_edge_cases_of_a_hand_made_run():
    report = build_report(_hand_made_run())
    throws = {t["throw_id"]: t for t in report["throws"]}
    predicting, silent, grounded, unfinished = throws[0], throws[1], throws[2], throws[3]

    # A lost sample keeps the command, and its trace repeats the old grasp point: not a prediction.
    assert predicting["trace_status"]["sample lost"] == 1
    assert all(p["samples"] >= 6 for p in predicting["predictions"])
    assert len({p["samples"] for p in predicting["predictions"]}) == len(predicting["predictions"])
    assert predicting["samples_detected"] == {"cam2": 16, "cam3": 17, "both": 16}

    assert silent["predictions"] == [] and silent["final_prediction_error_m"] is None
    assert silent["final_prediction_samples"] is None
    assert silent["samples_detected"] == {"cam2": 17, "cam3": 0, "both": 0}

    assert grounded["reason"] == "ground" and grounded["crossing_world"] is None and grounded["miss_m"] is None
    assert grounded["predictions"][0]["error_m"] is None and grounded["predictions"][0]["t_P_error_s"] is None
    assert grounded["final_prediction_error_m"] is None

    assert unfinished["finished"] is False and unfinished["caught"] is None and unfinished["predictions"] == []

    summary = report["summary"]
    assert summary["throws"] == 3 and summary["unfinished"] == 1
    assert summary["miss_m"]["max"] == pytest.approx(max(throws[i]["miss_m"] for i in (0, 1)))
    assert summary["prediction_error_at_sample_12_m"]["count"] == 1  # only throw 0 got there
    # Stages not run report 0 ms; their medians are over the frames that ran them.
    assert summary["stage_median_ms"]["ik"] == pytest.approx(0.5)
    assert summary["rejected"] == {"joint_commands": 1}
    assert report["settings"]["centroid_noise_px"] == 0.5 and type(report["settings"]["centroid_noise_px"]) is float
    json.dumps(report, allow_nan=False)


def test_statistics_of_an_empty_run_are_null():
    report = build_report(RunData())
    summary = report["summary"]
    assert report["throws"] == [] and summary["throws"] == 0
    assert summary["catch_rate"] is None and summary["throws_per_minute"] is None
    assert summary["miss_m"] == {"median": None, "p95": None, "max": None}
    assert summary["prediction_error_at_sample_12_m"] == {"median": None, "max": None, "count": 0}
    assert summary["controller_frame_pair_ms"] == {"median": None, "p99": None}
    assert set(summary["stage_median_ms"].values()) == {None}
    assert summary["prediction_error_by_samples"] == []


def test_non_finite_settings_become_null_and_odd_ones_are_refused():
    data = RunData(settings={"noise": float("nan"), "levels": np.array([0.0, 0.5])})
    assert build_report(data)["settings"] == {"noise": None, "levels": [0.0, 0.5]}
    with pytest.raises(ValueError, match=r"settings\.when: cannot put a object in the report"):
        build_report(RunData(settings={"when": object()}))


def test_messages_that_overtake_their_throws_start_are_filed_when_it_comes():
    """The harness hears the world on several subscriptions: a throw's first trace, command or even
    its end may come before its start event, and must land in the same record."""
    from report_helpers import _command, _end, _start, _trace

    crossing = np.array([-3.0, 0.1, 0.7])
    in_order = [
        _start(5),
        _trace(5, 0, 1, "collecting samples"),
        _command(5, 0, 1),
        _end(5, crossing_world=crossing, tcp_world=crossing),
        _start(6),
        _trace(6, 0, 1, "collecting samples"),
        _end(6, crossing_world=crossing, tcp_world=crossing),
    ]
    overtaken = [in_order[1], in_order[2], in_order[0], in_order[5], in_order[3], in_order[6], in_order[4]]
    stale = _trace(2, 0, 1, "collecting samples")  # a throw long over: passed over
    runs = []
    for messages in (in_order, [*overtaken, stale]):
        data, ended = RunData(), []
        for message in messages:
            record = data.add(message)
            if record is not None:
                ended.append(record.throw_id)
        runs.append((data, sorted(ended)))
    (a, ended_a), (b, ended_b) = runs
    assert ended_a == ended_b == [5, 6] and sorted(a.throws) == sorted(b.throws) == [5, 6]
    for throw_id in (5, 6):
        x, y = a.throws[throw_id], b.throws[throw_id]
        assert (len(x.traces), len(x.commands), x.end) == (len(y.traces), len(y.commands), y.end)
    assert not b._early


def test_a_throw_served_again_keeps_one_message_per_frame_whatever_overtook_its_second_start():
    """A lockstep world serves a throw again from its release when its controller was lost or silent:
    the record holds each frame's messages once, the last to come, in frame order, as if the throw
    had run once; the second attempt's first messages may overtake its start event."""
    from report_helpers import _command, _end, _start, _trace

    crossing = np.array([-3.0, 0.1, 0.7])
    once = [_start(5), *(m for k in range(4) for m in (_trace(5, k, k + 1, "collecting samples"), _command(5, k, k)))]
    once.append(_end(5, crossing_world=crossing, tcp_world=crossing))
    again = [
        _start(5),
        _trace(5, 0, 1, "collecting samples"),
        _command(5, 0, 0),
        _trace(5, 1, 2, "collecting samples"),  # the first attempt's last: the controller stalled
        _trace(5, 0, 1, "collecting samples"),  # the second attempt's first, before its start event
        _start(5),
        *(m for k in range(1, 4) for m in (_trace(5, k, k + 1, "collecting samples"), _command(5, k, k))),
        _command(5, 0, 0),
        _end(5, crossing_world=crossing, tcp_world=crossing),
    ]
    records = []
    for messages in (once, again):
        data = RunData()
        ended = [r for m in messages if (r := data.add(m)) is not None]
        assert [r.throw_id for r in ended] == [5]
        records.append(data.throws[5])
    single, served_twice = records
    assert (single.restarts, served_twice.restarts) == (0, 1)
    for name in ("traces", "commands"):
        assert (
            [m.frame for m in getattr(served_twice, name)] == [m.frame for m in getattr(single, name)] == [0, 1, 2, 3]
        )
    assert (
        build_report(RunData(throws={5: served_twice}))["throws"] == build_report(RunData(throws={5: single}))["throws"]
    )


def test_a_disturbed_throws_truth_is_in_its_report_and_an_undisturbed_one_has_none():
    """Per throw, the cameras' true poses and the base's true offset, from the world's throw-tagged
    TrueCalibration (put before the throw's start, so it may come first); without them no field."""
    from report_helpers import _end, _start

    import protocol

    crossing, offset = np.array([-3.0, 0.1, 0.7]), np.array([0.003, -0.004, 0.0])

    def truth(throw_id, cam, dx):
        T = np.eye(4)
        T[:3, 3] = [dx, 0.0, 1.0]
        return protocol.TrueCalibration(
            world_id="lab", camera_id=cam, cell_seed=1, width=320, height=240, K=np.diag([500.0, 500.0, 1.0]),
            T_world_camera=T, dist_coeffs=np.zeros(5), T_world_base=np.eye(4), throw_id=throw_id, base_offset_m=offset,
        )  # fmt: skip

    data = RunData()
    for message in (
        truth(4, "cam2", 0.5),
        _start(4),
        truth(4, "cam3", -0.5),
        _end(4, crossing_world=crossing, tcp_world=crossing),
    ):
        data.add(message)
    data.add(_start(5))
    data.add(_end(5, crossing_world=crossing, tcp_world=crossing))
    report = build_report(data)
    validate_report(json.loads(json.dumps(report, allow_nan=False)))
    disturbed, plain = report["throws"]
    assert disturbed["true_base_offset_m"] == offset.tolist()
    assert (
        disturbed["true_T_world_camera"]["cam2"][0][3] == 0.5 and disturbed["true_T_world_camera"]["cam3"][0][3] == -0.5
    )
    assert "true_T_world_camera" not in plain and "true_base_offset_m" not in plain
    assert data.true_cameras == {}  # the throw's truth, not the run's
