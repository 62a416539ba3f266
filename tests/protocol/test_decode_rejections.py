"""Decoding rejects every malformed payload, field and image with a ProtocolError saying where."""

import numpy as np
import pytest
from protocol_samples import ALL_TYPES, f8, joint_command_wire, pack, random_message, wire_map

from protocol import (
    Image,
    ProtocolError,
    decode,
    encode,
)
from protocol.fields import field_specs

# --- decode rejections ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "payload, match",
    [
        (b"", r"payload is not MessagePack: .*incomplete"),
        (b"\xc1", r"payload is not MessagePack: FormatError"),
        (pack({"schema": "x"}) + b"\x00", r"payload is not MessagePack: .*extra data"),
        (b"\x81\xa6schema\xa2\xff\xfe", r"^schema: not valid UTF-8$"),
        (b"\x81\xa2\xff\xfe\xc0", r"^payload key: not valid UTF-8$"),
        (b"\x81\xc4\x06schema\xc0", r"^payload: map keys must be str, got bytes$"),
        (b"\x81\x01\xc0", r"^payload: map keys must be str, got int$"),
        (b"\x82\xa1a\xc0\xa1a\xc0", r"^payload: duplicate key 'a'$"),
        (pack([1, 2]), r"payload is not a map"),
        (pack(b"bytes"), r"payload is not a map"),
        (pack({"version": 1}), r"payload has no 'schema'"),
        (pack({"schema": "foo", "version": 1}), r"unknown schema 'foo'"),
        (pack({"schema": 5, "version": 1}), r"unknown schema 5"),
        (pack({"schema": "catchlab.image", "version": 1}), r"unknown schema 'catchlab.image'"),
    ],
)
def test_rejects_bad_payloads(payload, match):
    with pytest.raises(ProtocolError, match=match):
        decode(payload)


def test_rejects_non_bytes_payload():
    with pytest.raises(ProtocolError, match="payload must be bytes, got str"):
        decode("catchlab.Image")


@pytest.mark.parametrize("cls", ALL_TYPES, ids=lambda c: c.__name__)
def test_every_truncation_is_rejected(cls):
    payload = encode(random_message(np.random.default_rng(5), cls))
    for n in range(len(payload)):
        with pytest.raises(ProtocolError, match="payload is not MessagePack"):
            decode(payload[:n])


def test_garbage_bytes_raise_only_protocol_error():
    rng = np.random.default_rng(11)
    valid = [encode(random_message(rng, cls)) for cls in ALL_TYPES]
    for _ in range(2000):
        garbage = rng.integers(0, 256, size=int(rng.integers(0, 64)), dtype=np.uint8).tobytes()
        with pytest.raises(ProtocolError):
            decode(garbage)
    for _ in range(2000):  # flipped bytes in valid payloads: either still valid or rejected cleanly
        payload = bytearray(valid[int(rng.integers(len(valid)))])
        payload[int(rng.integers(len(payload)))] = int(rng.integers(256))
        try:
            decode(payload)
        except ProtocolError:
            pass


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"version": 2}, r"^JointCommand: version 2 not supported \(supports 1\)$"),
        ({"version": 0}, r"JointCommand: version 0 not supported"),
        ({"version": "1"}, r"JointCommand: version must be an int, got str"),
        ({"version": True}, r"JointCommand: version must be an int, got bool"),
        ({"throw_id": True}, r"JointCommand.throw_id: expected int, got bool"),
        ({"throw_id": 1.0}, r"JointCommand.throw_id: expected int, got float"),
        ({"frame": "7"}, r"JointCommand.frame: expected int, got str"),
        ({"frame": None}, r"JointCommand.frame: required, got None"),
        ({"frame": 2**63}, r"JointCommand.frame: 9223372036854775808 is outside the int64 range"),
        ({"t_P_s": "0.5"}, r"JointCommand.t_P_s: expected float, got str"),
        ({"t_P_s": False}, r"JointCommand.t_P_s: expected float, got bool"),
        ({"t_P_s": float("nan")}, r"JointCommand.t_P_s: non-finite value"),
        ({"t_P_s": float("inf")}, r"JointCommand.t_P_s: non-finite value"),
        ({"t_P_s": -float("inf")}, r"JointCommand.t_P_s: non-finite value"),
        (
            {"q_deg": [0, 1, 2, 3, 4, 5]},
            r"JointCommand.q_deg: expected an array map \(dtype, shape, data\), got list",
        ),
        ({"q_deg": None}, r"JointCommand.q_deg: required, got None"),
        ({"q_deg": f8((5,))}, r"^JointCommand.q_deg: expected shape \(6,\), got \(5,\)$"),
        ({"q_deg": f8((6, 1))}, r"JointCommand.q_deg: expected shape \(6,\), got \(6, 1\)"),
        ({"q_deg": f8((6,), dtype="<f4")}, r"^JointCommand.q_deg: expected dtype <f8, got <f4$"),
        ({"q_deg": f8((6,), dtype=">f8")}, r"JointCommand.q_deg: expected dtype <f8, got >f8"),
        ({"q_deg": f8((6,), dtype="<i8")}, r"JointCommand.q_deg: expected dtype <f8, got <i8"),
        ({"q_deg": {**f8((6,)), "dtype": 3}}, r"JointCommand.q_deg: expected dtype <f8, got 3"),
        (
            {"q_deg": {**f8((6,)), "shape": [6.0]}},
            r"JointCommand.q_deg: shape must be a list of non-negative ints",
        ),
        (
            {"q_deg": {**f8((6,)), "shape": [-6]}},
            r"JointCommand.q_deg: shape must be a list of non-negative ints",
        ),
        (
            {"q_deg": {**f8((6,)), "shape": 6}},
            r"JointCommand.q_deg: shape must be a list of non-negative ints",
        ),
        ({"q_deg": {**f8((6,)), "shape": [True] * 6}}, r"JointCommand.q_deg: shape must be a list"),
        ({"q_deg": {**f8((6,)), "data": "x" * 48}}, r"JointCommand.q_deg: array data must be bin, got str"),
        (
            {"q_deg": {**f8((6,)), "data": b"\0" * 47}},
            r"JointCommand.q_deg: expected 48 data bytes for shape \(6,\), got 47",
        ),
        ({"q_deg": {"dtype": "<f8", "shape": [6]}}, r"JointCommand.q_deg: array map lacks 'data'"),
        ({"q_deg": {"shape": [6], "data": b""}}, r"JointCommand.q_deg: array map lacks 'dtype'"),
        ({"q_deg": {"dtype": "<f8", "data": b""}}, r"JointCommand.q_deg: array map lacks 'shape'"),
        ({"q_deg": f8((6,), [0, 0, np.nan, 0, 0, 0])}, r"^JointCommand.q_deg: non-finite value$"),
        ({"q_deg": f8((6,), [0, 0, 0, 0, 0, np.inf])}, r"JointCommand.q_deg: non-finite value"),
        ({"grasp_world": f8((3,), [0, -np.inf, 0])}, r"JointCommand.grasp_world: non-finite value"),
        ({"grasp_world": f8((4,))}, r"JointCommand.grasp_world: expected shape \(3,\), got \(4,\)"),
    ],
)
def test_rejects_bad_fields(changes, match):
    with pytest.raises(ProtocolError, match=match):
        decode(pack(joint_command_wire(**changes)))


@pytest.mark.parametrize("cls", ALL_TYPES, ids=lambda c: c.__name__)
def test_rejects_every_missing_required_field(cls):
    wire = wire_map(random_message(np.random.default_rng(2), cls))
    for name, spec in field_specs(cls):
        if spec.optional:
            continue
        partial = {k: v for k, v in wire.items() if k != name}
        with pytest.raises(ProtocolError, match=rf"^{cls.__name__}.{name}: missing required field$"):
            decode(pack(partial))
    with pytest.raises(ProtocolError, match=rf"^{cls.__name__}: payload has no 'version'$"):
        decode(pack({k: v for k, v in wire.items() if k != "version"}))


def test_rejects_other_schema_than_expected():
    with pytest.raises(ProtocolError, match=r"expected Image, got 'catchlab.JointCommand'"):
        decode(pack(joint_command_wire()), expected=Image)


def image_wire(**changes) -> dict:
    wire = wire_map(
        Image.from_pixels(
            np.zeros((240, 320, 3), np.uint8), world_id="w", camera_id="cam2", throw_id=0, frame=0, t_s=0.0
        )
    )
    wire.update(changes)
    return wire


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"data": b"\0" * 1024}, r"^Image.data: expected 230400 bytes \(240x320x3\), got 1024$"),
        ({"height": 239}, r"Image.data: expected 229440 bytes \(239x320x3\), got 230400"),
        ({"data": "pixels"}, r"Image.data: expected bytes, got str"),
        ({"encoding": "bgr8"}, r"Image.encoding: unsupported 'bgr8' \(supports 'rgb8'\)"),
        ({"encoding": b"rgb8"}, r"Image.encoding: expected str, got bytes"),
        ({"height": 0}, r"Image.height: expected >= 1, got 0"),
        ({"width": -320}, r"Image.width: expected >= 1, got -320"),
        ({"camera_id": ""}, r"Image.camera_id: empty"),
        ({"camera_id": "cam/2"}, r"Image.camera_id: 'cam/2' is not one Zenoh key chunk \(contains '/'\)"),
        ({"world_id": "w*"}, r"Image.world_id: 'w\*' is not one Zenoh key chunk \(contains '\*'\)"),
        ({"world_id": 7}, r"Image.world_id: expected str, got int"),
        ({"t_s": None}, r"Image.t_s: required, got None"),
    ],
)
def test_rejects_bad_images(changes, match):
    with pytest.raises(ProtocolError, match=match):
        decode(pack(image_wire(**changes)))
