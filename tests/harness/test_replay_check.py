"""The replay check's comparisons without Zenoh: controller settings name by name, commands frame by frame."""

import json

import numpy as np

import protocol
from harness.mcap.check import compare_commands, flatten, settings_differences


def _info(**settings) -> protocol.ControllerInfo:
    return protocol.ControllerInfo("lab", json.dumps(settings))


def test_settings_differences_name_each_setting_that_differs_or_is_missing():
    recorded = _info(estimator="drag", latency_s=0.06, intercept={"x_near_m": -2.5}, learning="across-throws")
    live = _info(estimator="thesis", latency_s=0.06, intercept={"x_near_m": -3.0}, profile="real")
    assert settings_differences(recorded, live) == [
        "estimator: recorded drag, live thesis",
        "intercept.x_near_m: recorded -2.5, live -3.0",
        "learning: recorded across-throws, live (none)",
        "profile: recorded (none), live real",
    ]
    assert settings_differences(recorded, recorded) == []


def test_flatten_spells_nested_settings_as_dotted_names():
    assert flatten({"a": 1, "b": {"c": [1, 2], "d": {"e": None}}}) == {"a": 1, "b.c": [1, 2], "b.d.e": None}


def _command(throw_id: int, frame: int, q2: float = 0.0) -> bytes:
    return protocol.encode(protocol.JointCommand(throw_id, frame, np.array([0.0, 0.0, q2, 0, 0, 0])))


def test_compare_commands_finds_differences_gaps_and_extras():
    recorded = {(0, f): _command(0, f) for f in range(4)}
    live = {(0, 0): _command(0, 0), (0, 1): _command(0, 1, 1e-9), (0, 3): _command(0, 3), (0, 9): _command(0, 9)}
    check = compare_commands(recorded, live, set(recorded), truncated=False)
    assert (check.compared, check.missing, check.unrecorded) == (3, [(0, 2)], [(0, 9)])
    assert check.problems[0].startswith("throw 0 frame 1: q_deg: recorded [")
    assert check.problems[1] == "throw 0 frame 9: live command, none recorded"
    assert compare_commands(recorded, live, set(recorded), truncated=True).problems == check.problems[:1]
