"""The real cell's catch from what the world reports: the ball at its first contact, the final
prediction's errors there, and how the per-throw line and the summary show them."""

import dataclasses
import math
import re

import numpy as np
import pytest
from report_helpers import _ball_world, _start

import protocol
from harness import RunData, ThrowRecord
from harness.catch import ball_at, catch_prediction_error_m, catch_time_error_s, contact_world
from harness.console import summary_table, throw_line
from harness.report import build_report

FRAME_S = 1.0 / 30.0


def _record(*, contact_t_s: float | None, t_P_s: float, offset_m: float, caught: bool = True) -> ThrowRecord:
    """A throw whose ground truth stops at the first contact (as the world's does), and whose final
    command puts the catch ``offset_m`` above the true ball at ``t_P_s``."""
    last_s = contact_t_s if contact_t_s is not None else 0.6
    record = ThrowRecord(0, _start(0))
    for k in range(int(last_s / FRAME_S) + 1):
        record.truth.append(protocol.GroundTruth(0, k, k * FRAME_S, _ball_world(k * FRAME_S), np.zeros(3)))
    point = _ball_world(t_P_s) + np.array([0.0, 0.0, offset_m])
    record.commands.append(protocol.JointCommand(0, 5, np.zeros(6), grasp_world=point, t_P_s=t_P_s, samples=12))
    contact = {} if contact_t_s is None else dict(contact_link="palm", contact_t_s=contact_t_s, contact_speed_m_s=5.5)
    record.end = protocol.ThrowEvent(
        *(0, "end", 0.54, 0.0, 0.0, 1.0, 6.0, 0.4, math.radians(91.0)),
        reason="crossed",
        caught=caught,
        frames=17,
        miss_m=0.3,
        crossing_world=_ball_world(0.54),
        tcp_world=_ball_world(0.54) + 0.3,
        t_cross_s=0.54,
        caught_geometric=False,
        miss_reason=None if caught else "passed",
        **contact,
    )
    return record


def test_the_ball_at_the_contact_is_carried_forward_exactly_on_a_ballistic_arc():
    record = _record(contact_t_s=0.4512, t_P_s=0.45, offset_m=0.0)
    np.testing.assert_allclose(contact_world(record), _ball_world(0.4512), atol=1e-12)
    assert ball_at([], 0.3) is None


@pytest.mark.parametrize("offset_m", [0.0, 0.004, 0.05])
def test_the_catch_prediction_error_is_the_distance_to_the_true_ball_at_the_predicted_time(offset_m):
    record = _record(contact_t_s=0.4512, t_P_s=0.4551, offset_m=offset_m)
    assert catch_prediction_error_m(record) == pytest.approx(offset_m, abs=1e-12)
    assert catch_time_error_s(record) == pytest.approx(0.4551 - 0.4512, abs=1e-15)


def test_no_figure_without_a_contact_or_beyond_a_frame_past_the_ground_truth():
    missed = _record(contact_t_s=None, t_P_s=0.5, offset_m=0.01, caught=False)
    assert contact_world(missed) is None and catch_time_error_s(missed) is None
    assert catch_prediction_error_m(missed) == pytest.approx(0.01, abs=1e-12)  # free flight: still judged
    late = _record(contact_t_s=0.30, t_P_s=0.30 + 2.5 * FRAME_S, offset_m=0.0)
    assert catch_prediction_error_m(late) is None


def test_the_real_cell_line_and_summary_say_what_decides_a_catch_and_keep_the_plane_apart():
    caught = _record(contact_t_s=0.4512, t_P_s=0.4551, offset_m=0.002)
    missed = dataclasses.replace(_record(contact_t_s=None, t_P_s=0.5, offset_m=0.01, caught=False), throw_id=1)
    line = throw_line(caught)
    assert "CAUGHT" in line and " t 0.451 s 5.50 m/s on palm" in line and "plane" not in line
    assert "catch prediction error     2.0 mm, time +3.9 ms" in line
    assert "no contact with the robot" in throw_line(missed) and throw_line(missed).endswith("(passed)")
    data = RunData(wall_s=1.0)
    data.throws = {0: caught, 1: missed}
    report = build_report(data)
    assert report["throws"][0]["contact_world"] == pytest.approx(_ball_world(0.4512).tolist(), abs=1e-12)
    assert report["summary"]["catch_time_error_abs_s"]["max"] == pytest.approx(0.0039, abs=1e-12)
    table = summary_table(report["summary"])
    judge = table.index("the thesis's geometric judge")
    assert table.index("catch prediction error") < judge < table.index("miss [mm]")
    assert re.search(r"contact speed \[m/s\] median / p95 / max +5.50 / 5.50 / 5.50", table)
