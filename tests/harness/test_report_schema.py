"""The run report's layout check: validate_report names the broken field, write_report refuses an
invalid report, and docs/report.md names every field and every decision status."""

from __future__ import annotations

import copy

import pytest
from conftest import REPO
from report_helpers import _hand_made_run

from harness import RunData, report_schema
from harness.report import build_report, validate_report, write_report
from protocol.conventions import DecisionStatus

# --- the layout check --------------------------------------------------------------------------


def _set(path: tuple, value):
    def change(report):
        target = report
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value

    return change


def _delete(path: tuple):
    def change(report):
        target = report
        for key in path[:-1]:
            target = target[key]
        del target[path[-1]]

    return change


@pytest.mark.parametrize(
    "change, message",
    [
        (
            _set(("throws", 0, "predictions", 0, "error_m"), "1 mm"),
            r"^throws\[0\]\.predictions\[0\]\.error_m: expected number or null, got str$",
        ),
        (
            _set(("throws", 2, "predictions", 0, "error_m"), -0.1),
            r"^throws\[2\]\.predictions\[0\]\.error_m: expected >= 0\.0, got -0\.1$",
        ),
        (_delete(("summary", "catch_rate")), r"^summary\.catch_rate: missing$"),
        (_set(("summary", "catch_rate"), 1.5), r"^summary\.catch_rate: expected <= 1\.0, got 1\.5$"),
        (_set(("summary", "miss_m", "median"), float("nan")), r"^summary\.miss_m\.median: non-finite number nan$"),
        (_set(("schema_version",), 2), r"^schema_version: expected 1, got 2$"),
        (_set(("throws", 1, "crossing_world"), [1.0, 2.0]), r"^throws\[1\]\.crossing_world: expected 3 items, got 2$"),
        (_set(("throws", 0, "caught"), 1), r"^throws\[0\]\.caught: expected boolean or null, got int$"),
        (_set(("throws", 0, "frames"), True), r"^throws\[0\]\.frames: expected integer or null, got bool$"),
        (_set(("throws", 0, "extra"), 1), r"^throws\[0\]\.extra: unexpected field$"),
        (
            _set(("throws", 0, "params", "theta_deg"), None),
            r"^throws\[0\]\.params\.theta_deg: expected number, got null$",
        ),
        (
            _set(("summary", "rejected", "joint_commands"), -1),
            r"^summary\.rejected\.joint_commands: expected >= 0, got -1$",
        ),
        (
            _set(("throws", 0, "trace_status", "predicted"), 2.5),
            r"^throws\[0\]\.trace_status\.predicted: expected integer",
        ),
        (_set(("summary", "stage_median_ms", "render"), 1.0), r"^summary\.stage_median_ms\.render: unexpected field$"),
        (_set(("settings", "log_dir"), {1, 2}), r"^settings\.log_dir: expected a JSON value, got set$"),
        (_set(("throws",), {}), r"^throws: expected array, got object$"),
    ],
)
def test_validate_report_names_the_broken_field(change, message):
    report = build_report(_hand_made_run())
    broken = copy.deepcopy(report)
    change(broken)
    with pytest.raises(ValueError, match=message):
        validate_report(broken)
    validate_report(report)  # the original is untouched and fine


def test_validate_report_refuses_a_non_object():
    with pytest.raises(ValueError, match=r"^report: expected object, got list$"):
        validate_report([])


def test_write_report_refuses_an_invalid_report(tmp_path):
    report = build_report(RunData())
    report["summary"]["wall_s"] = None
    with pytest.raises(ValueError, match=r"^summary\.wall_s: expected number, got null$"):
        write_report(report, tmp_path / "report.json")
    assert not (tmp_path / "report.json").exists()


def test_docs_report_md_names_every_field_and_status():
    """docs/report.md documents the layout field by field: every Struct field and every decision
    status a trace can carry appear on it."""
    page = (REPO / "docs" / "report.md").read_text()
    structs = [v for v in vars(report_schema).values() if isinstance(v, type) and issubclass(v, report_schema._Object)]
    assert report_schema.Report in structs and report_schema.Prediction in structs
    missing = {f"{s.__name__}.{name}" for s in structs for name in s.__struct_fields__ if f"`{name}`" not in page}
    missing |= {status.value for status in DecisionStatus if f'`"{status.value}"`' not in page}
    assert not missing, missing
