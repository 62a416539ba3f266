"""GripperMarkers: round trip, its key, and every rejection with its message."""

import msgpack
import numpy as np
import pytest
from protocol_samples import pack, wire_map

from protocol import GripperMarkers, ProtocolError, decode, encode, keys
from protocol.fields import MAX_LIST_ITEMS


def _markers(**changes) -> GripperMarkers:
    fields = dict(
        world_id="lab",
        names=["red", "blue", "magenta"],
        colors_rgb=[[255, 0, 0], [0, 0, 255], [255, 0, 255]],
        positions_tool_m=[[-0.09, 0.0, -0.06], [0.0, 0.11, -0.06], [0.0, -0.11, -0.06]],
        radius_m=0.025,
    )
    fields.update(changes)
    return GripperMarkers(**fields)


def test_round_trip_keeps_names_colours_and_positions():
    msg = _markers()
    back = decode(encode(msg), expected=GripperMarkers)
    assert back == msg
    assert back.names == ("red", "blue", "magenta")
    assert back.colors_rgb.shape == (3, 3) and back.positions_tool_m[1, 1] == 0.11
    assert wire_map(msg)["names"] == ["red", "blue", "magenta"]


def test_key_is_under_the_robot():
    assert keys.gripper_markers("lab") == "catch/lab/robot/markers"
    assert keys.gripper_markers("lab") in keys.everything_but_images("lab")
    with pytest.raises(ValueError, match="world id"):
        keys.gripper_markers("a/b")


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        (dict(names=[]), "at least one marker"),
        (dict(names=["a", "a", "b"]), "distinct names"),
        (dict(names=["a", "b c", "d"]), r"names\[1\].*not one Zenoh key chunk"),
        (dict(names="abc"), "expected a list of ids, got str"),
        (dict(names=[f"m{i}" for i in range(MAX_LIST_ITEMS + 1)]), "items \\(at most 64\\)"),
        (dict(colors_rgb=[[255, 0, 0], [0, 0, 255]]), "colors_rgb: expected 3 rows"),
        (dict(colors_rgb=[[255, 0, 0.5], [0, 0, 255], [1, 2, 3]]), "whole numbers 0..255"),
        (dict(colors_rgb=[[256, 0, 0], [0, 0, 255], [1, 2, 3]]), "whole numbers 0..255"),
        (dict(positions_tool_m=np.zeros((3, 2))), r"expected shape \(N, 3\), got \(3, 2\)"),
        (dict(positions_tool_m=np.zeros(3)), r"expected shape \(N, 3\)"),
        (dict(positions_tool_m=np.full((3, 3), np.nan)), "non-finite"),
        (dict(radius_m=0.0), "radius_m: expected > 0"),
    ],
)
def test_invalid_markers_are_refused(changes, match):
    with pytest.raises(ProtocolError, match=match):
        _markers(**changes)


@pytest.mark.parametrize(
    ("names", "match"),
    [
        ("red", "expected a list of ids, got str"),
        ([1, 2, 3], r"names\[0\]: expected str, got int"),
        ([["red"], "blue", "magenta"], r"names\[0\]: expected str, got list"),
        (list(range(MAX_LIST_ITEMS + 1)), "items \\(at most 64\\)"),
    ],
)
def test_decoding_refuses_bad_name_lists(names, match):
    wire = wire_map(_markers())
    wire["names"] = names
    with pytest.raises(ProtocolError, match=match):
        decode(pack(wire))


def test_decoding_refuses_a_names_map():
    wire = wire_map(_markers())
    wire["names"] = {"a": 1}
    with pytest.raises(ProtocolError, match="expected a list of ids, got dict"):
        decode(msgpack.packb(wire, use_bin_type=True))
