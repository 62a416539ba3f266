"""The recording format: channels, schemas, times and metadata of an MCAP file of one world's
traffic (docs/recording.md#file-layout)."""

from __future__ import annotations

import json

import protocol
from protocol import keys
from protocol.fields import field_specs

__all__ = [
    "CHUNK_SIZE",
    "CONTROLLER_SIDE",
    "MESSAGE_ENCODING",
    "METADATA_NAME",
    "SCHEMA_ENCODING",
    "WORLD_SIDE",
    "RecordingError",
    "key_of",
    "publish_time_ns",
    "recorded_options",
    "schema_data",
    "world_of",
]

MESSAGE_ENCODING = "msgpack"
# Our own schema encoding: the MCAP registry has none for "a MessagePack map described in prose".
SCHEMA_ENCODING = "catchlab-fields/1"
# Uncompressed bytes per chunk. One camera frame is 230 kB, so a chunk holds about two frame
# pairs: a killed recorder loses well under 0.1 s of simulated time, yet zstd still sees whole
# images to compress.
CHUNK_SIZE = 1024 * 1024
METADATA_NAME = "catchlab.recording"

# The message types each process publishes (the controller's ControllerInfo is only served on query).
WORLD_SIDE = (protocol.CameraInfo, protocol.Image, protocol.RobotState, protocol.ThrowEvent, protocol.GroundTruth)
CONTROLLER_SIDE = (protocol.JointCommand, protocol.ControllerTrace)


class RecordingError(ValueError):
    """A recording cannot be read or written as one; the text names the file and what is wrong."""


def schema_data(cls: type[protocol.Message]) -> bytes:
    """The data of the MCAP schema of a message type: its name, version and fields as JSON."""
    fields = {}
    for name, spec in field_specs(cls):
        entry: dict = {"kind": spec.kind}
        if spec.shape:
            entry["shape"] = list(spec.shape)
        if spec.optional:
            entry["optional"] = True
        fields[name] = entry
    description = {
        "schema": cls.SCHEMA,
        "version": cls.VERSION,
        "payload": "one MessagePack map, see docs/protocol.md, section 'Payload encoding'",
        "fields": fields,
    }
    return json.dumps(description).encode()


def publish_time_ns(message: protocol.Message, log_time_ns: int) -> int:
    """A message's MCAP publish time: its simulated ``t_s`` in ns, else its receive time."""
    t_s = getattr(message, "t_s", None)
    # MCAP times are unsigned; messages without a simulated time take their receive time.
    return log_time_ns if t_s is None else max(0, round(t_s * 1e9))


_KEY_OF_WORLD = {
    protocol.JointCommand: keys.robot_command,
    protocol.RobotState: keys.robot_state,
    protocol.ThrowEvent: keys.throw_event,
    protocol.GroundTruth: keys.truth,
    protocol.ControllerTrace: keys.controller_trace,
    protocol.ControllerInfo: keys.controller_info,
}


def key_of(world: str, cls: type[protocol.Message], camera_id: str | None = None) -> str:
    """The key a message of type ``cls`` (of camera ``camera_id``, for camera messages) travels on."""
    if cls is protocol.Image:
        return keys.camera_image(world, camera_id)
    if cls is protocol.CameraInfo:
        return keys.camera_info(world, camera_id)
    return _KEY_OF_WORLD[cls](world)


def world_of(path, topic: str) -> str:
    """The world id of a recorded channel's topic; RecordingError naming ``path`` if it has none."""
    parts = topic.split("/")
    if len(parts) < 3 or parts[0] != keys.PREFIX:
        raise RecordingError(f"{path}: channel {topic!r} is not a key of the form {keys.PREFIX}/<world>/...")
    try:
        return keys.check_chunk(parts[1], "world id")
    except ValueError as exc:
        raise RecordingError(f"{path}: channel {topic!r}: {exc}") from None


def recorded_options(metadata: dict[str, dict[str, str]]) -> dict[str, list[str]]:
    """The command-line options each process of the recorded run was started with, by role, as the
    recorder noted them (``{}`` when it did not: a recording of processes it did not start)."""
    text = metadata.get(METADATA_NAME, {}).get("options")
    try:
        options = json.loads(text) if text else {}
    except ValueError:
        return {}
    if not isinstance(options, dict):
        return {}
    return {str(role): [str(a) for a in args] for role, args in options.items() if isinstance(args, list)}
