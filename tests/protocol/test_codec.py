"""Messages and codec: round trips, equality, the wire layout, and the package's shape."""

import concurrent.futures
import dataclasses
import struct
import subprocess
import sys

import msgpack
import numpy as np
import pytest
from protocol_samples import ALL_TYPES, N_SAMPLES, joint_command_wire, pack, random_message, wire_map

from protocol import (
    SCHEMAS,
    CameraInfo,
    GroundTruth,
    Image,
    JointCommand,
    ProtocolError,
    RobotState,
    ThrowEvent,
    decode,
    encode,
)
from protocol.fields import field_specs

# --- round trips and equality ---------------------------------------------------------------


def test_registry_holds_every_message_once():
    assert set(SCHEMAS) == {
        "catchlab.CameraInfo",
        "catchlab.Image",
        "catchlab.JointCommand",
        "catchlab.RobotState",
        "catchlab.ThrowEvent",
        "catchlab.GroundTruth",
        "catchlab.ControllerTrace",
        "catchlab.ControllerInfo",
        "catchlab.TrueCalibration",
        "catchlab.CameraTruth",
        "catchlab.CalibrationTask",
        "catchlab.GripperMarkers",
    }
    assert all(SCHEMAS[cls.SCHEMA] is cls and cls.VERSION == 1 for cls in ALL_TYPES)


@pytest.mark.parametrize("cls", ALL_TYPES, ids=lambda c: c.__name__)
def test_round_trip_random_messages(cls):
    rng = np.random.default_rng(1234)
    for _ in range(N_SAMPLES):
        msg = random_message(rng, cls)
        back = decode(encode(msg))
        assert type(back) is cls
        assert back == msg
        assert decode(encode(msg), expected=cls) == msg
        assert decode(bytearray(encode(msg))) == msg
        assert decode(memoryview(encode(msg))) == msg


@pytest.mark.parametrize("cls", ALL_TYPES, ids=lambda c: c.__name__)
def test_decoded_arrays_are_read_only_float64(cls):
    rng = np.random.default_rng(7)
    for _ in range(10):
        back = decode(encode(random_message(rng, cls)))
        for name, spec in field_specs(cls):
            value = getattr(back, name)
            if spec.kind == "array" and value is not None:
                assert value.dtype == np.float64 and len(value.shape) == len(spec.shape)
                assert all(n == want for n, want in zip(value.shape, spec.shape) if want is not None)
                assert not value.flags.writeable


def test_round_trip_keeps_exact_floats():
    q = np.array([-0.0, 1e-300, 5e-324, np.nextafter(1.0, 2.0), -1e300, np.pi])
    back = decode(encode(JointCommand(0, 0, q, t_P_s=np.nextafter(0.3, 1.0))))
    assert back.q_deg.tobytes() == q.tobytes()
    assert back.t_P_s == np.nextafter(0.3, 1.0)


def test_equality_is_field_by_field():
    a = JointCommand(1, 2, np.arange(6.0), grasp_world=np.ones(3))
    assert a == JointCommand(1, 2, list(range(6)), grasp_world=[1, 1, 1])
    assert a != JointCommand(1, 2, np.arange(6.0))
    assert a != JointCommand(1, 3, np.arange(6.0), grasp_world=np.ones(3))
    q = np.arange(6.0)
    q[5] = np.nextafter(5.0, 6.0)
    assert a != JointCommand(1, 2, q, grasp_world=np.ones(3))
    assert a != RobotState(1, 2, 0.0, np.arange(6.0), np.eye(4))
    assert a != "JointCommand"


def test_messages_are_frozen_unhashable_and_own_their_arrays():
    q = np.arange(6.0)
    msg = JointCommand(1, 2, q)
    with pytest.raises(TypeError):
        hash(msg)
    with pytest.raises(dataclasses.FrozenInstanceError):
        msg.frame = 3
    with pytest.raises(ValueError):
        msg.q_deg[0] = 1.0
    q[0] = 99.0
    assert msg.q_deg[0] == 0.0


def test_construction_normalises_numbers():
    q = np.arange(6, dtype=np.int32)
    msg = RobotState(np.int64(4), np.uint8(5), np.float32(0.5), q, np.eye(4, dtype=np.float32))
    assert type(msg.throw_id) is int and type(msg.frame) is int and type(msg.t_s) is float
    assert msg.q_deg.dtype == np.float64 and msg.T_world_tool.dtype == np.float64
    assert ThrowEvent(1, "start", 0, 1, 2, 3, 4, 5, 6).x0 == 1.0
    assert type(ThrowEvent(1, "start", 0, 1, 2, 3, 4, 5, 6).x0) is float
    end = ThrowEvent(1, "end", 1, 0, 0, 0, 0, 0, 0, reason="ground", caught=np.bool_(False), frames=3)
    assert end.caught is False


def test_image_pixels_view_and_from_pixels():
    rng = np.random.default_rng(3)
    pixels = rng.integers(0, 256, size=(240, 320, 3), dtype=np.uint8)
    image = Image.from_pixels(pixels, world_id="w", camera_id="cam2", throw_id=1, frame=0, t_s=0.0)
    assert (image.encoding, image.height, image.width, len(image.data)) == ("rgb8", 240, 320, 230400)
    assert image.data[:3] == pixels[0, 0].tobytes()  # row 0 first, R G B
    view = image.pixels()
    assert view.shape == (240, 320, 3) and view.dtype == np.uint8 and not view.flags.writeable
    assert np.array_equal(view, pixels)
    rgba = np.dstack([pixels, np.full((240, 320), 255, np.uint8)])
    assert (
        Image.from_pixels(rgba[..., :3], world_id="w", camera_id="cam2", throw_id=1, frame=0, t_s=0.0) == image
    )  # non-contiguous input
    assert "data" not in repr(image)


@pytest.mark.parametrize(("height", "width"), [(8, 10), (20, 20), (240, 320)])  # bin 8, 16, 32
def test_images_are_packb_bytes_and_read_back_whole_from_every_bin_size(height, width):
    """The kept packer writes what msgpack.packb writes; the pixels are read straight from the
    payload, whichever header their length takes, in every thread."""
    rng = np.random.default_rng(height)
    pixels = rng.integers(0, 256, size=(height, width, 3), dtype=np.uint8)
    image = Image.from_pixels(pixels, world_id="w", camera_id="cam2", throw_id=2, frame=5, t_s=0.1)
    wire = {"schema": Image.SCHEMA, "version": Image.VERSION} | {
        name: getattr(image, name) for name, _ in field_specs(Image)
    }
    payload = encode(image)
    assert payload == msgpack.packb(wire, use_bin_type=True)
    decoded = decode(payload, expected=Image)
    assert decoded == image and type(decoded.data) is bytes
    assert decode(bytearray(payload)) == image and decode(memoryview(payload)) == image
    with concurrent.futures.ThreadPoolExecutor(4) as pool:
        assert all(p == payload for p in pool.map(lambda _: encode(image), range(16)))


def test_wire_layout_is_as_documented():
    K = np.array([[1.0, 2.0, 3.0], [0.0, 5.0, 6.0], [0.0, 0.0, 1.0]])
    msg = CameraInfo("w", "cam2", 320, 240, K, np.eye(4))
    wire = wire_map(msg)
    assert list(wire) == [
        "schema",
        "version",
        "world_id",
        "camera_id",
        "width",
        "height",
        "K",
        "T_world_camera",
        "nominal",
        "task",
    ]
    assert wire["schema"] == "catchlab.CameraInfo" and wire["version"] == 1
    assert wire["K"] == {"dtype": "<f8", "shape": [3, 3], "data": K.astype("<f8").tobytes()}
    raw = msgpack.unpackb(encode(JointCommand(0, 0, np.zeros(6))), raw=True)
    assert raw[b"grasp_world"] is None and raw[b"t_P_s"] is None
    image = wire_map(
        Image.from_pixels(np.zeros((2, 2, 3), np.uint8), world_id="w", camera_id="c", throw_id=0, frame=0, t_s=0.0)
    )
    assert type(image["data"]) is bytes  # bin, not str


def test_a_writer_following_the_docs_is_understood():
    q_deg = [10.0, -20.0, 30.0, -40.0, 50.0, -60.0]
    payload = msgpack.packb(
        {
            "schema": "catchlab.JointCommand",
            "version": 1,
            "throw_id": 2,
            "frame": 9,
            "q_deg": {"dtype": "<f8", "shape": [6], "data": struct.pack("<6d", *q_deg)},
            "grasp_world": None,
            "t_P_s": None,
        },
        use_bin_type=True,
    )
    assert decode(payload, expected=JointCommand) == JointCommand(2, 9, q_deg)


def test_unknown_fields_are_ignored():
    wire = joint_command_wire(added_later="x", nested={"a": [1, 2]})
    wire["q_deg"]["byte_order_note"] = "ignored too"
    assert decode(pack(wire)) == decode(pack(joint_command_wire()))


def test_missing_optional_fields_take_defaults():
    wire = joint_command_wire()
    del wire["grasp_world"], wire["t_P_s"]
    assert decode(pack(wire)) == JointCommand(3, 7, np.arange(6.0))


def test_expected_accepts_a_type_or_tuple():
    payload = encode(GroundTruth(0, 0, 0.0, np.zeros(3), np.zeros(3)))
    assert isinstance(decode(payload, expected=(Image, GroundTruth)), GroundTruth)
    with pytest.raises(ProtocolError, match=r"expected Image, got 'catchlab.GroundTruth'"):
        decode(payload, expected=Image)
    with pytest.raises(ProtocolError, match=r"expected Image or JointCommand, got 'catchlab.GroundTruth'"):
        decode(payload, expected=(Image, JointCommand))


def test_encode_rejects_non_messages():
    with pytest.raises(TypeError, match="not a protocol message"):
        encode({"schema": "catchlab.Image"})


# --- the package's shape ---------------------------------------------------------------------


def test_every_module_declares_all():
    import protocol.codec
    import protocol.keys
    import protocol.messages
    import protocol.transport

    for module in (protocol, protocol.codec, protocol.keys, protocol.messages, protocol.transport):
        assert all(hasattr(module, name) for name in module.__all__), module.__name__
    assert protocol.keys is sys.modules["protocol.keys"]


@pytest.mark.slow
def test_imports_neither_pybullet_nor_opencv_nor_zenoh_unasked():
    code = (
        "import sys, protocol; assert 'zenoh' not in sys.modules; "
        "import protocol.transport; "
        "bad = {'pybullet', 'cv2'} & set(sys.modules); assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
