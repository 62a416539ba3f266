"""Reading recordings in one linear pass (so a cut file reads up to its last intact record), and a
run's data from them (docs/recording.md)."""

from __future__ import annotations

import io
import json
import logging
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import MAGIC_SIZE, StreamReader, breakup_chunk
from mcap.writer import MCAP0_MAGIC

import protocol

from ..rundata import RunData
from .format import MESSAGE_ENCODING, METADATA_NAME, SCHEMA_ENCODING, RecordingError

__all__ = ["MessageStream", "RecordedMessage", "RecordingEnd", "load_run", "read_messages"]

log = logging.getLogger("harness.mcap")

_RECORD_HEADER = struct.Struct("<BQ")  # every MCAP record: opcode, then the length of its body


@dataclass(frozen=True)
class RecordedMessage:
    """One recorded sample: where and when it was received, its payload and its decoded message."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    schema_name: str
    payload: bytes = field(repr=False)
    message: protocol.Message = field(repr=False)


@dataclass(frozen=True)
class RecordingEnd:
    """Where reading stopped: the intact part of the file is bytes ``[0, at_byte)``."""

    truncated: bool
    at_byte: int
    file_bytes: int
    reason: str


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name
    except ValueError:
        return f"unknown (opcode {opcode:#x})"


def _channel_class(path: Path, channel: Channel, schemas: dict[int, Schema]) -> type[protocol.Message]:
    where = f"{path}: channel {channel.topic!r}"
    if channel.message_encoding != MESSAGE_ENCODING:
        raise RecordingError(f"{where}: message encoding {channel.message_encoding!r}, expected {MESSAGE_ENCODING!r}")
    schema = schemas.get(channel.schema_id)
    if schema is None:
        raise RecordingError(f"{where}: no schema (id {channel.schema_id})")
    cls = protocol.SCHEMAS.get(schema.name)
    if cls is None:
        known = ", ".join(sorted(protocol.SCHEMAS))
        raise RecordingError(f"{where}: unknown schema {schema.name!r} (known: {known})")
    if schema.encoding != SCHEMA_ENCODING:
        raise RecordingError(f"{where}: schema encoding {schema.encoding!r}, expected {SCHEMA_ENCODING!r}")
    try:
        version = json.loads(schema.data)["version"]
    except (ValueError, TypeError, KeyError):
        raise RecordingError(f"{where}: schema {schema.name!r} data does not state a version") from None
    if version != cls.VERSION:
        raise RecordingError(f"{where}: schema {schema.name!r} version {version!r}, this build reads {cls.VERSION}")
    return cls


class MessageStream:
    """The messages of a recording in file order (receive order), read in one pass.

    Opening checks the file is there, non-empty and MCAP; reading raises RecordingError for a
    channel that is not a protocol channel or a payload that does not decode. Once the messages
    are exhausted, ``end`` says whether the file was complete or where its intact part ends, and
    ``metadata`` holds the file's metadata records by name.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.end: RecordingEnd | None = None
        self.metadata: dict[str, dict[str, str]] = {}
        try:
            self._file = open(self.path, "rb")
        except FileNotFoundError:
            raise RecordingError(f"{self.path}: no such file") from None
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot read: {exc.strerror}") from None
        self._size = self.path.stat().st_size
        magic = self._file.read(MAGIC_SIZE)
        if magic != MCAP0_MAGIC:
            self._file.close()
            if not magic:
                raise RecordingError(f"{self.path}: empty file")
            raise RecordingError(f"{self.path}: not an MCAP file (starts with {magic!r})")
        self._messages = self._read()

    def __iter__(self) -> Iterator[RecordedMessage]:
        return self

    def __next__(self) -> RecordedMessage:
        return next(self._messages)

    def __enter__(self) -> MessageStream:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._messages.close()
        self._file.close()

    def _stop(self, truncated: bool, at_byte: int, reason: str) -> None:
        self.end = RecordingEnd(truncated, at_byte, self._size, reason)
        if truncated:
            log.warning("%s: %s; read up to byte %d of %d", self.path, reason, at_byte, self._size)

    def _read(self) -> Iterator[RecordedMessage]:
        f, size = self._file, self._size
        schemas: dict[int, Schema] = {}
        channels: dict[int, tuple[str, type[protocol.Message]]] = {}
        in_summary = False  # after DataEnd only repeats of schemas and channels, and indexes, follow
        pos = MAGIC_SIZE
        try:
            while True:
                head = f.read(_RECORD_HEADER.size)
                where = " in the summary section, after all the data" if in_summary else ""
                if not head:
                    if in_summary:
                        self._stop(True, pos, "no footer: the file ends in the summary section, after all the data")
                    else:
                        self._stop(True, pos, "no footer: the recorder did not finish the file")
                    return
                if len(head) < _RECORD_HEADER.size:
                    self._stop(True, pos, f"cut inside a record header{where}")
                    return
                opcode, length = _RECORD_HEADER.unpack(head)
                name = _opcode_name(opcode)
                end = pos + len(head) + length
                if end > size:
                    present = size - pos - len(head)
                    self._stop(True, pos, f"cut inside a {name} record{where} ({present} of {length} bytes present)")
                    return
                body = f.read(length)
                try:
                    records = self._parse(opcode, head + body)
                except Exception as exc:  # noqa: BLE001 - the bytes are whatever a killed writer left
                    self._stop(True, pos, f"unreadable {name} record: {exc}")
                    return
                for record in records:
                    if isinstance(record, Footer):
                        complete = f.read(MAGIC_SIZE) == MCAP0_MAGIC
                        self._stop(
                            not complete,
                            end + MAGIC_SIZE if complete else end,
                            "complete" if complete else "footer without the closing magic",
                        )
                        return
                    if isinstance(record, DataEnd):
                        in_summary = True
                    elif isinstance(record, Metadata):
                        self.metadata[record.name] = dict(record.metadata)
                    elif in_summary:
                        continue
                    elif isinstance(record, Schema):
                        schemas[record.id] = record
                    elif isinstance(record, Channel):
                        channels[record.id] = (record.topic, _channel_class(self.path, record, schemas))
                    elif isinstance(record, Message):
                        yield self._message(record, channels)
                pos = end
        finally:
            f.close()

    @staticmethod
    def _parse(opcode: int, raw: bytes) -> list:
        try:
            Opcode(opcode)
        except ValueError:
            return []  # the MCAP spec asks readers to skip record types they do not know
        record = next(StreamReader(io.BytesIO(raw), skip_magic=True, emit_chunks=True).records)
        return breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]

    def _message(self, record: Message, channels: dict[int, tuple[str, type[protocol.Message]]]) -> RecordedMessage:
        if record.channel_id not in channels:
            raise RecordingError(
                f"{self.path}: message at log time {record.log_time} ns on undeclared channel {record.channel_id}"
            )
        topic, cls = channels[record.channel_id]
        try:
            message = protocol.decode(record.data, expected=cls)
        except protocol.ProtocolError as exc:
            where = f"{self.path}: channel {topic!r}, message at log time {record.log_time} ns"
            raise RecordingError(f"{where}: {exc}") from None
        return RecordedMessage(topic, record.log_time, record.publish_time, cls.SCHEMA, bytes(record.data), message)


def read_messages(path: str | Path) -> MessageStream:
    """The recorded messages of ``path`` in file order; see MessageStream for errors and ``end``."""
    return MessageStream(path)


def _settings(path: Path, metadata: dict[str, dict[str, str]]) -> dict:
    text = metadata.get(METADATA_NAME, {}).get("settings", "{}")
    try:
        settings = json.loads(text)
    except ValueError:
        settings = None
    if not isinstance(settings, dict):
        raise RecordingError(f"{path}: metadata {METADATA_NAME!r}: settings are not a JSON object: {text!r}")
    return settings


def load_run(path: str | Path) -> RunData:
    """A run's data from a recording, as the live run would have gathered it.

    Like a live run, it keeps only one frame of images (RunData.add), so a long recording does
    not have to fit in memory. ``wall_s`` is the span of receive times.
    """
    data = RunData()
    log_times = []
    with read_messages(path) as stream:
        for recorded in stream:
            log_times.append(recorded.log_time_ns)
            data.add(recorded.message)
        data.settings = _settings(stream.path, stream.metadata)
    data.wall_s = (max(log_times) - min(log_times)) / 1e9 if log_times else 0.0
    return data
