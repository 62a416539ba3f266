"""MCAP recordings, the file: a recorded lockstep run read back with mcap's own reader and with
ours, inspected and loaded, cut short, and files that are not recordings this build reads."""

from __future__ import annotations

import dataclasses
import json
import re
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from conftest import zenoh_config
from mcap.reader import make_reader
from mcap.writer import Writer
from recording_helpers import SETTINGS, THROWS, WORLD, _replay_into_controller
from recording_helpers import recorded as recorded  # a fixture: pytest finds it in this module's namespace

import protocol
from harness import mcap
from harness.console import format_inspection, format_replay
from harness.mcap.format import METADATA_NAME, SCHEMA_ENCODING, schema_data
from harness.rundata import KEEP_IMAGE_FRAME
from harness.settings import ReplaySettings, ReplaySide
from protocol import keys

pytestmark = pytest.mark.slow


# -- the file, read by mcap's own reader --------------------------------------------------------


def test_recording_reads_back_with_the_mcap_reader(recorded):
    expected_topics = {
        *(keys.camera_image(WORLD, cam) for cam in ("cam2", "cam3")),
        *(keys.camera_info(WORLD, cam) for cam in ("cam2", "cam3")),
        keys.robot_command(WORLD),
        keys.robot_state(WORLD),
        keys.throw_event(WORLD),
        keys.truth(WORLD),
        keys.controller_trace(WORLD),
        keys.controller_info(WORLD),  # the controller's settings, asked when its token appeared
    }
    with open(recorded.path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.chunk_count > 1
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == expected_topics  # one channel per key expression
        for channel in channels.values():
            schema = summary.schemas[channel.schema_id]
            cls = protocol.SCHEMAS[schema.name]
            assert channel.message_encoding == "msgpack"
            assert schema.encoding == SCHEMA_ENCODING
            assert json.loads(schema.data)["version"] == cls.VERSION
        names = [s.name for s in summary.schemas.values()]
        assert len(names) == len(set(names)) == 8  # one schema per message type
        by_topic: dict[str, list] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            by_topic.setdefault(channel.topic, []).append(message)
            decoded = protocol.decode(message.data, expected=protocol.SCHEMAS[schema.name])
            t_s = getattr(decoded, "t_s", None)
            assert message.publish_time == (message.log_time if t_s is None else round(t_s * 1e9))
    counts = {c.topic: summary.statistics.channel_message_counts[c.id] for c in summary.channels.values()}
    assert sum(counts.values()) == recorded.recorder_messages
    received = Counter(k for k, _ in recorded.received)
    for topic, messages in by_topic.items():
        assert counts[topic] == len(messages)
        if topic.endswith("/info"):
            # Calibration and controller settings: the recorder asked the queryables (the calibration's
            # start-up put came before it connected).
            assert len(messages) >= 1
            continue
        # Everything else the independent subscriber saw, payload for payload, in order.
        assert [m.data for m in messages] == [p for k, p in recorded.received if k == topic]
        assert counts[topic] == received[topic]
    log_times = [m.log_time for ms in by_topic.values() for m in ms]
    assert summary.statistics.message_start_time == min(log_times)
    # Frames were dropped: fewer images than ticks, so replay has incomplete pairs to reproduce.
    assert counts[keys.camera_image(WORLD, "cam2")] < counts[keys.truth(WORLD)]


def test_read_messages_agrees_with_the_mcap_reader(recorded):
    with open(recorded.path, "rb") as f:
        reference = [
            (c.topic, m.log_time, m.publish_time, m.data)
            for _, c, m in make_reader(f).iter_messages(log_time_order=False)
        ]
    with mcap.read_messages(recorded.path) as stream:
        ours = list(stream)
        size = recorded.path.stat().st_size
        assert stream.end == mcap.RecordingEnd(False, size, size, "complete")
        assert json.loads(stream.metadata[METADATA_NAME]["settings"]) == SETTINGS
    assert [(r.topic, r.log_time_ns, r.publish_time_ns, r.payload) for r in ours] == reference
    assert all(r.message == protocol.decode(r.payload) and r.schema_name == r.message.SCHEMA for r in ours)


def test_schema_data_describes_every_message_type():
    for name, cls in protocol.SCHEMAS.items():
        description = json.loads(schema_data(cls))
        assert (description["schema"], description["version"]) == (name, cls.VERSION)
        assert list(description["fields"]) == [f.name for f in dataclasses.fields(cls)]


# -- inspect and load -------------------------------------------------------------------------


def test_inspect_reports_channels_spans_and_throws(recorded):
    inspection = mcap.inspect(recorded.path)
    assert not inspection.end.truncated and inspection.file_bytes == recorded.path.stat().st_size
    assert inspection.messages == recorded.recorder_messages == sum(c.messages for c in inspection.channels)
    images = [c for c in inspection.channels if c.schema_name == "catchlab.Image"]
    assert all(c.payload_bytes > 100 * c.messages for c in images)
    assert [(t.throw_id, t.caught, t.miss_m, t.reason, t.frames) for t in inspection.throws] == [
        (e.throw_id, e.caught, e.miss_m, e.reason, e.frames) for e in recorded.ends
    ]
    assert inspection.log_start_ns < inspection.log_end_ns and inspection.sim_start_s == 0.0
    text = format_inspection(inspection)
    assert "complete (summary and footer present)" in text
    assert re.search(rf"{re.escape(keys.robot_command(WORLD))}\s+catchlab.JointCommand\s+\d+", text)
    assert f"throws: {THROWS} started, {THROWS} ended" in text


def test_load_run_gathers_the_run_from_the_file_alone(recorded):
    data = mcap.load_run(recorded.path)
    assert sorted(data.cameras) == ["cam2", "cam3"]
    assert [r.end for r in data.finished] == recorded.ends
    commands = [protocol.decode(p) for k, p in recorded.received if k == keys.robot_command(WORLD)]
    assert sum(len(r.commands) for r in data.finished) == len(commands)
    first = data.finished[0]
    assert set(first.images) <= {KEEP_IMAGE_FRAME} and all(not r.images for r in data.finished[1:])
    assert data.settings == SETTINGS and data.wall_s > 0  # how long is the machine's business
    assert data.rejected["controller_inputs"] == 0


# -- cut files --------------------------------------------------------------------------------


def test_a_cut_recording_is_inspected_loaded_and_replayed_up_to_the_cut(recorded, tmp_path):
    cut = tmp_path / "cut.mcap"
    whole = recorded.path.read_bytes()
    cut.write_bytes(whole[: int(0.6 * len(whole))])
    inspection = mcap.inspect(cut)
    end = inspection.end
    assert end.truncated and 8 < end.at_byte <= end.file_bytes == cut.stat().st_size
    assert end.reason.startswith("cut inside a CHUNK record")
    text = format_inspection(inspection)
    assert f"TRUNCATED: {end.reason}; intact up to byte {end.at_byte} of {end.file_bytes}" in text
    # What survives is exactly the start of the whole recording.
    full = [(r.topic, r.payload) for r in mcap.read_messages(recorded.path)]
    intact = [(r.topic, r.payload) for r in mcap.read_messages(cut)]
    assert 0 < len(intact) < len(full) and intact == full[: len(intact)] and inspection.messages == len(intact)
    data = mcap.load_run(cut)
    assert 0 < len(data.finished) < THROWS
    result = _replay_into_controller(cut, tmp_path / "controller.log", WORLD, check=True)
    assert result.ok, format_replay(result)
    assert result.end == end and result.commands_compared > 0
    assert "recording truncated: cut inside a CHUNK record" in format_replay(result)


# -- bad files ----------------------------------------------------------------------------------


def _mcap_with_one_channel(
    path: Path,
    *,
    schema_name="catchlab.GroundTruth",
    schema_encoding=SCHEMA_ENCODING,
    schema_version=1,
    message_encoding="msgpack",
    payload=None,
) -> Path:
    rng = np.random.default_rng(7)
    if payload is None:
        payload = protocol.encode(
            protocol.GroundTruth(
                throw_id=0, frame=0, t_s=0.0, ball_world=rng.normal(size=3), tcp_world=rng.normal(size=3)
            )
        )
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema(schema_name, schema_encoding, json.dumps({"version": schema_version}).encode())
        channel = writer.register_channel(keys.truth("x"), message_encoding, schema)
        writer.add_message(channel, log_time=5, data=payload, publish_time=0)
        writer.finish()
    return path


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p: p, "no such file"),
        (lambda p: (p.write_bytes(b""), p)[1], "empty file"),
        (lambda p: (p.write_text("hello, this is text\n"), p)[1], "not an MCAP file (starts with b'hello, t')"),
        (
            lambda p: _mcap_with_one_channel(p, schema_name="foo.Bar"),
            "channel 'catch/x/truth': unknown schema 'foo.Bar' (known: catchlab.CalibrationTask, catchlab.CameraInfo, ",
        ),
        (
            lambda p: _mcap_with_one_channel(p, message_encoding="json"),
            "channel 'catch/x/truth': message encoding 'json', expected 'msgpack'",
        ),
        (
            lambda p: _mcap_with_one_channel(p, schema_encoding="jsonschema"),
            "channel 'catch/x/truth': schema encoding 'jsonschema', expected 'catchlab-fields/1'",
        ),
        (
            lambda p: _mcap_with_one_channel(p, schema_version=2),
            "channel 'catch/x/truth': schema 'catchlab.GroundTruth' version 2, this build reads 1",
        ),
        (
            lambda p: _mcap_with_one_channel(p, payload=b"\x93\x01\x02\x03"),
            "channel 'catch/x/truth', message at log time 5 ns: payload is not a map",
        ),
    ],
    ids=[
        "missing",
        "empty",
        "text",
        "unknown-schema",
        "json-encoding",
        "schema-encoding",
        "schema-version",
        "bad-payload",
    ],
)
def test_bad_files_raise_a_clear_recording_error(tmp_path, make, message):
    path = make(tmp_path / "bad.mcap")
    expected = re.escape(f"{path}: {message}")
    for use in (mcap.inspect, mcap.load_run, lambda p: list(mcap.read_messages(p))):
        with pytest.raises(mcap.RecordingError, match=expected):
            use(path)
    with pytest.raises(mcap.RecordingError, match=expected):
        mcap.replay(zenoh_config(), ReplaySettings(path))


def test_a_recording_with_nothing_to_replay_is_refused(tmp_path):
    path = _mcap_with_one_channel(tmp_path / "truth-only.mcap")
    with pytest.raises(mcap.RecordingError, match=re.escape(f"{path}: no controller-side messages to replay")):
        mcap.replay(zenoh_config(), ReplaySettings(path, ReplaySide.CONTROLLER))
