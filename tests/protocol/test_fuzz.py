"""Property-based tests of the decoder: whatever the bytes, ``ProtocolError`` or a valid message.

Every property checks the same contract: ``decode`` either returns a message that round-trips
(``decode(encode(m)) == m``) or raises ``ProtocolError``; nothing else escapes, not even a NumPy
warning. Hypothesis runs derandomised, so a run is reproducible; ``benchmarks/fuzz.py`` runs the
same generators at volume and times them.
"""

import warnings

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from protocol_samples import ALL_TYPES, random_message

from protocol import Image, JointCommand, ProtocolError, decode, encode
from protocol.codec import MAX_DIMS, MAX_IMAGE_BYTES, MAX_MESSAGE_BYTES, max_bytes
from protocol.fields import field_specs

FUZZ = settings(
    derandomize=True,
    deadline=None,
    max_examples=300,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def decodes_cleanly(payload: bytes, expected=None):
    """The contract: a valid, round-tripping message, or ProtocolError; None for the latter."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning (overflow, invalid value) is a bug too
        try:
            msg = decode(payload, expected=expected)
        except ProtocolError:
            return None
    assert decode(encode(msg)) == msg
    return msg


# --- generators -------------------------------------------------------------------------------

scalars = (
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats()
    | st.floats(width=32)
    | st.text(max_size=12)
    | st.binary(max_size=12)
    | st.builds(msgpack.ExtType, st.integers(0, 127), st.binary(max_size=12))
    | st.builds(msgpack.Timestamp, st.integers(-(2**40), 2**40), st.integers(0, 999_999_999))
)
keys = st.text(max_size=8) | st.binary(max_size=8) | st.sampled_from(["dtype", "shape", "data", "schema", "frame"])
values = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(keys, inner, max_size=6),
    max_leaves=24,
)
shapes = st.lists(st.integers(-(2**63), 2**64 - 1) | st.sampled_from([0, 1, 2, 3, 4, 6]), max_size=MAX_DIMS + 4)
array_maps = st.fixed_dictionaries(
    {},
    optional={
        "dtype": st.sampled_from(["<f8", ">f8", "<f4", "<i8", "f8"]) | values,
        "shape": shapes | values,
        "data": st.binary(max_size=160) | values,
        "extra": values,
    },
)
messages = st.builds(
    lambda cls, seed: random_message(np.random.default_rng(seed), cls),
    st.sampled_from(ALL_TYPES),
    st.integers(0, 2**32 - 1),
)


def wire_of(msg) -> dict:
    return msgpack.unpackb(encode(msg), raw=False)


def pack(wire) -> bytes:
    return msgpack.packb(wire, use_bin_type=True)


# --- properties -------------------------------------------------------------------------------


@FUZZ
@given(st.binary(max_size=512))
def test_random_bytes(payload):
    decodes_cleanly(payload)


@FUZZ
@given(values)
def test_random_msgpack_objects(value):
    decodes_cleanly(pack(value))


@FUZZ
@given(messages, st.data())
def test_mutations_of_valid_messages(msg, data):
    payload = bytearray(encode(msg))
    for _ in range(data.draw(st.integers(1, 4))):
        op = data.draw(st.sampled_from(["flip", "set", "insert", "delete", "truncate", "splice"]))
        at = data.draw(st.integers(0, len(payload)))
        if op == "flip" and at < len(payload):
            payload[at] ^= 1 << data.draw(st.integers(0, 7))
        elif op == "set" and at < len(payload):
            payload[at] = data.draw(st.integers(0, 255))
        elif op == "insert":
            payload[at:at] = data.draw(st.binary(min_size=1, max_size=8))
        elif op == "delete":
            del payload[at : at + data.draw(st.integers(1, 8))]
        elif op == "truncate":
            del payload[at:]
        elif op == "splice":
            payload[at:at] = encode(data.draw(messages))[: data.draw(st.integers(0, 64))]
    decodes_cleanly(bytes(payload))


@FUZZ
@given(messages, st.data())
def test_type_confusion_in_every_field(msg, data):
    """Any field (schema and version too) replaced by any MessagePack value, or removed."""
    wire = wire_of(msg)
    names = ["schema", "version", *(name for name, _ in field_specs(type(msg)))]
    for name in data.draw(st.lists(st.sampled_from(names), min_size=1, max_size=3, unique=True)):
        if data.draw(st.booleans()):
            wire[name] = data.draw(values | array_maps)
        else:
            wire.pop(name, None)
    decodes_cleanly(pack(wire), expected=data.draw(st.none() | st.just(type(msg))))


@FUZZ
@given(messages, st.data())
def test_hostile_array_maps(msg, data):
    arrays = [name for name, spec in field_specs(type(msg)) if spec.kind == "array"]
    if not arrays:
        return
    wire = wire_of(msg)
    wire[data.draw(st.sampled_from(arrays))] = data.draw(array_maps)
    decodes_cleanly(pack(wire))


@FUZZ
@given(messages, st.data())
def test_map_keys_must_be_str(msg, data):
    """A binary, int or float key anywhere the reader looks (message or array map) is rejected."""
    wire = wire_of(msg)
    key = data.draw(st.binary(max_size=8) | st.integers(-5, 5) | st.floats(allow_nan=False))
    arrays = [name for name, spec in field_specs(type(msg)) if spec.kind == "array" and wire[name] is not None]
    if arrays and data.draw(st.booleans()):
        wire[data.draw(st.sampled_from(arrays))][key] = 1
    else:
        wire[key] = 1
    with pytest.raises(ProtocolError, match=r"map keys must be str"):
        decode(msgpack.packb(wire, use_bin_type=True, strict_types=False))


@settings(FUZZ, max_examples=60)
@given(messages, st.integers(1, 3000), st.sampled_from([b"\x91", b"\x81\xa1k", b"\x81\xc4\x01k"]), st.data())
def test_deep_structures_anywhere(msg, depth, opener, data):
    """Nesting to any depth, as a known or unknown field's value: rejected or skipped, cheaply."""
    wire = wire_of(msg)
    name = data.draw(st.sampled_from(["schema", "version", "unknown", *wire]))
    wire[name] = None
    payload = pack(wire)
    nil_value = msgpack.packb(name) + b"\xc0"
    deep = msgpack.packb(name) + opener * depth + b"\xc0"
    at = payload.rindex(nil_value)
    result = decodes_cleanly(payload[:at] + deep + payload[at + len(nil_value) :])
    if name == "unknown":  # skipped, the message is the one sent; or refused as too deep
        assert result is None or result == msg
    else:
        assert result is None


@settings(FUZZ, max_examples=40)
@given(st.integers(MAX_DIMS + 1, 200_000), st.integers(0, 2**64 - 1))
def test_huge_shapes(dims, n):
    """A shape of many dimensions is refused from its header, whatever the numbers in it."""
    wire = wire_of(JointCommand(0, 0, np.zeros(6)))
    wire["q_deg"] = {"dtype": "<f8", "shape": [n] * dims, "data": b""}
    payload = pack(wire)
    if len(payload) > MAX_MESSAGE_BYTES:
        match = r"exceeds the limit"
    else:
        match = rf"JointCommand.q_deg: shape has {dims} dimensions \(at most {MAX_DIMS}\)"
    with pytest.raises(ProtocolError, match=match):
        decode(payload)


@settings(FUZZ, max_examples=60)
@given(st.lists(st.integers(0, 2**64 - 1), min_size=1, max_size=MAX_DIMS), st.integers(0, 64))
def test_element_counts_beyond_int64_are_rejected(shape, data_len):
    """Products beyond 2**63 (the case that once escaped as a NumPy error) are a length mismatch."""
    wire = wire_of(JointCommand(0, 0, np.zeros(6)))
    wire["q_deg"] = {"dtype": "<f8", "shape": shape, "data": b"\0" * data_len}
    msg = decodes_cleanly(pack(wire))
    assert (msg is not None) == (shape == [6] and data_len == 48), msg  # only the true six doubles decode


def test_empty_arrays_with_huge_other_dimensions_are_rejected():
    wire = wire_of(JointCommand(0, 0, np.zeros(6)))
    wire["q_deg"] = {"dtype": "<f8", "shape": [0, 2**30, 2**30], "data": b""}
    with pytest.raises(ProtocolError, match=r"^JointCommand.q_deg: shape \(0, 1073741824, 1073741824\) declares more"):
        decode(pack(wire))
    wire["q_deg"] = {"dtype": "<f8", "shape": [0, 6], "data": b""}
    with pytest.raises(ProtocolError, match=r"^JointCommand.q_deg: expected shape \(6,\), got \(0, 6\)$"):
        decode(pack(wire))


@pytest.mark.parametrize("cls", ALL_TYPES, ids=lambda c: c.__name__)
def test_oversized_payloads_are_refused_by_size_first(cls):
    wire = wire_of(random_message(np.random.default_rng(0), cls))
    wire["padding"] = b"\0" * max_bytes(cls)
    with pytest.raises(ProtocolError, match=rf"^payload of \d+ bytes exceeds the limit of {max_bytes(cls)} bytes$"):
        decode(pack(wire), expected=cls)
    with pytest.raises(ProtocolError, match=r"exceeds the limit"):
        decode(pack(wire))
    # Unread: not even MessagePack, yet refused for its size alone.
    with pytest.raises(ProtocolError, match=r"exceeds the limit"):
        decode(b"\xc1" * (MAX_IMAGE_BYTES + 1))


def test_ints_beyond_int64_are_rejected_wherever_an_int_goes():
    for n in (2**63, 2**64 - 1):
        wire = wire_of(
            Image.from_pixels(
                np.zeros((1, 1, 3), np.uint8), world_id="w", camera_id="cam2", throw_id=0, frame=0, t_s=0.0
            )
        )
        for name in ("throw_id", "frame", "height"):
            with pytest.raises(ProtocolError, match=rf"^Image.{name}: {n} is outside the int64 range$"):
                decode(pack({**wire, name: n}))
        with pytest.raises(ProtocolError, match=r"^Image: version \d+ not supported"):
            decode(pack({**wire, "version": n}))


@pytest.mark.parametrize(
    "value, got",
    [([1], "list"), ({"a": 1}, "dict"), (msgpack.ExtType(1, b"x"), "ExtType"), (msgpack.Timestamp(0), "ExtType")],
)
def test_containers_where_scalars_belong_are_named_not_built(value, got):
    wire = wire_of(JointCommand(0, 0, np.zeros(6)))
    with pytest.raises(ProtocolError, match=rf"^JointCommand.frame: expected int, got {got}$"):
        decode(pack({**wire, "frame": value}))
    if got != "dict":  # a map there is read as an array map, and lacks its entries
        with pytest.raises(ProtocolError, match=rf"^JointCommand.q_deg: expected an array map .*, got {got}$"):
            decode(pack({**wire, "q_deg": value}))
    with pytest.raises(ProtocolError, match=r"^unknown schema <"):
        decode(pack({**wire, "schema": value}))
    with pytest.raises(ProtocolError, match=rf"^JointCommand: version must be an int, got {got}$"):
        decode(pack({**wire, "version": value}))


def test_unknown_fields_are_skipped_unread_whatever_they_hold():
    wire = wire_of(JointCommand(0, 0, np.zeros(6)))
    junk = {"deep": [[[[[]]]]], "ext": msgpack.ExtType(5, b"abc"), b"bin-key": {1: 2}, "big": 2**64 - 1}
    assert decode(pack({**wire, "future": junk})) == JointCommand(0, 0, np.zeros(6))


def test_long_text_in_errors_is_cut():
    wire = wire_of(JointCommand(0, 0, np.zeros(6)))
    with pytest.raises(ProtocolError) as info:
        decode(pack({**wire, "schema": "x" * 60_000}))
    assert len(str(info.value)) < 200 and "60000 chars" in str(info.value)
