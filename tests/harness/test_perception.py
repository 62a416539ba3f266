"""Detection judged from the camera truth: recall over frames with the ball in view, false detections,
centroid error; nothing for a run without camera truth (ideal cameras)."""

import numpy as np
import pytest

import protocol
from harness.perception import MATCH_RADIUS_PX, detection_summary
from harness.rundata import ThrowRecord
from protocol.conventions import STAGES, DecisionStatus

START = protocol.ThrowEvent(throw_id=0, event="start", t_s=0.0, x0=0, y0=0, z0=1, v0=7, theta=0.3, phi=0.0)


def _truth(frame, cam, uv, in_view=True):
    uv = None if uv is None else np.asarray(uv, dtype=float)
    return protocol.CameraTruth(
        world_id="lab", camera_id=cam, throw_id=0, frame=frame, t_exposure_s=frame / 30, in_view=in_view, uv=uv
    )


def _trace(frame, uv2, uv3):
    as_uv = lambda uv: None if uv is None else np.asarray(uv, dtype=float)  # noqa: E731
    return protocol.ControllerTrace(
        throw_id=0,
        frame=frame,
        t_s=frame / 30,
        samples=0,
        status=DecisionStatus.COLLECTING_SAMPLES.value,
        stage_ms=np.zeros(len(STAGES)),
        uv_cam2=as_uv(uv2),
        uv_cam3=as_uv(uv3),
    )


def test_no_camera_truth_no_summary():
    record = ThrowRecord(0, START, traces=[_trace(0, (1, 1), None)])
    assert detection_summary([record]) is None


def test_recall_false_detections_and_centroid_error():
    rng = np.random.default_rng(3)
    truths, traces, errors = [], [], []
    for frame in range(40):
        uv2, uv3 = rng.uniform(20, 200, 2), rng.uniform(20, 200, 2)
        truths += [_truth(frame, "cam2", uv2), _truth(frame, "cam3", uv3, in_view=frame % 4 != 0)]
        offset = rng.normal(0, 0.5, 2)
        found2 = uv2 + offset if frame % 5 else None  # 8 of 40 missed
        found3 = uv3 + [3 * MATCH_RADIUS_PX, 0] if frame % 4 == 0 else None  # a distractor while not in view
        if found2 is not None:
            errors.append(np.linalg.norm(offset))
        traces.append(_trace(frame, found2, found3))
    summary = detection_summary([ThrowRecord(0, START, traces=traces, camera_truth=truths)])
    assert summary["frames"] == 80 and summary["visible"] == 70 and summary["found"] == 32
    assert summary["recall"] == pytest.approx(32 / 70)
    assert summary["false"] == 10 and summary["false_per_frame"] == pytest.approx(10 / 80)
    assert summary["centroid_error_px"]["median"] == pytest.approx(np.median(errors))
    assert summary["centroid_error_px"]["p99"] == pytest.approx(np.percentile(errors, 99))


def test_a_detection_far_from_a_ball_in_view_is_false_and_not_found():
    truths = [_truth(0, "cam2", (100, 100)), _truth(0, "cam3", (50, 50))]
    traces = [_trace(0, (100 + MATCH_RADIUS_PX + 1, 100), (50, 50 + MATCH_RADIUS_PX - 1))]
    summary = detection_summary([ThrowRecord(0, START, traces=traces, camera_truth=truths)])
    assert (summary["found"], summary["false"], summary["recall"]) == (1, 1, 0.5)


def test_a_partly_visible_ball_found_is_not_false():
    truths = [_truth(0, "cam2", (-2.0, 100), in_view=False), _truth(0, "cam3", (50, 50))]
    traces = [_trace(0, (1.0, 100), (50, 50))]
    summary = detection_summary([ThrowRecord(0, START, traces=traces, camera_truth=truths)])
    assert (summary["visible"], summary["found"], summary["false"]) == (1, 1, 0)
