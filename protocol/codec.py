"""MessagePack encoding of the messages, and strict decoding whose cost is bounded by the payload's
length (docs/protocol.md, "Payload encoding" and "Rules a reader enforces")."""

from __future__ import annotations

import math
import threading

import msgpack
import numpy as np

from protocol.calibration_task import CalibrationTask
from protocol.camera_truth import CameraTruth, TrueCalibration
from protocol.fields import MAX_LIST_ITEMS, FieldSpec, Message, ProtocolError, field_specs
from protocol.gripper_markers import GripperMarkers
from protocol.messages import (
    CameraInfo,
    ControllerInfo,
    ControllerTrace,
    GroundTruth,
    Image,
    JointCommand,
    RobotState,
    ThrowEvent,
)
from protocol.reprs import bounded_repr

__all__ = ["MAX_DIMS", "MAX_FIELDS", "MAX_IMAGE_BYTES", "MAX_MESSAGE_BYTES", "SCHEMAS", "decode", "encode", "max_bytes"]

SCHEMAS: dict[str, type[Message]] = {
    cls.SCHEMA: cls
    for cls in (CameraInfo, Image, JointCommand, RobotState, ThrowEvent, GroundTruth, ControllerTrace, ControllerInfo)
    + (TrueCalibration, CameraTruth, CalibrationTask, GripperMarkers)
}

# Size limits per payload, the first thing checked. An Image carries its pixels (a 1920x1080 rgb8
# frame is 6.2 MB); every other message is well under 2 kB, so 64 kB leaves room to grow.
MAX_IMAGE_BYTES = 8 * 2**20
MAX_MESSAGE_BYTES = 64 * 2**10
MAX_FIELDS = 128  # entries of a message map (today's largest message has 22 fields)
MAX_DIMS = 8  # dimensions of an array's shape (every field is 1-D or 2-D)
_MAX_ARRAY_MAP_ENTRIES = 16  # dtype, shape, data and room for additions
_MAX_ELEMENTS = MAX_IMAGE_BYTES // 8

_WIRE_DTYPE = "<f8"

# The MessagePack family of each first byte; containers and ext are never unpacked here.
_FAMILY: tuple[str, ...] = tuple(
    "int"
    if b <= 0x7F or b >= 0xE0 or 0xCC <= b <= 0xD3
    else "dict"
    if 0x80 <= b <= 0x8F or b in (0xDE, 0xDF)
    else "list"
    if 0x90 <= b <= 0x9F or b in (0xDC, 0xDD)
    else "str"
    if 0xA0 <= b <= 0xBF or 0xD9 <= b <= 0xDB
    else "NoneType"
    if b == 0xC0
    else "bool"
    if b in (0xC2, 0xC3)
    else "bytes"
    if 0xC4 <= b <= 0xC6
    else "float"
    if b in (0xCA, 0xCB)
    else "ExtType"
    if 0xC7 <= b <= 0xC9 or 0xD4 <= b <= 0xD8
    else "reserved"  # 0xC1: the skipping pass rejects it before anyone peeks
    for b in range(256)
)
_SCALARS = frozenset({"int", "str", "NoneType", "bool", "bytes", "float"})
_NOT_SCALAR_FOR = {"int": "int", "float": "float", "bool": "bool", "str": "str", "id": "str", "bytes": "bytes"}


def max_bytes(cls: type[Message]) -> int:
    """The largest payload ``decode`` reads for a message of ``cls``."""
    return MAX_IMAGE_BYTES if cls is Image else MAX_MESSAGE_BYTES


def _array_to_wire(array: np.ndarray) -> dict:
    return {
        "dtype": _WIRE_DTYPE,
        "shape": list(array.shape),
        "data": np.ascontiguousarray(array, dtype=_WIRE_DTYPE).tobytes(),
    }


def encode(msg: Message) -> bytes:
    """The MessagePack payload of a message."""
    cls = type(msg)
    if SCHEMAS.get(getattr(cls, "SCHEMA", None)) is not cls:
        raise TypeError(f"not a protocol message: {cls.__name__}")
    wire: dict = {"schema": cls.SCHEMA, "version": cls.VERSION}
    for name, spec in field_specs(cls):
        value = getattr(msg, name)
        wire[name] = _array_to_wire(value) if spec.kind == "array" and value is not None else value
    return _packer().pack(wire)


_PACKERS = threading.local()


def _packer() -> msgpack.Packer:
    """This thread's packer: ``msgpack.packb``'s bytes, its buffer kept from message to message
    (``packb`` makes a packer, and grows a buffer for every image, each time)."""
    packer = getattr(_PACKERS, "packer", None)
    if packer is None:
        packer = _PACKERS.packer = msgpack.Packer(use_bin_type=True, autoreset=True)
    return packer


class _Reader:
    """Reads one MessagePack payload piece by piece, peeking at each value's first byte.

    The unpacker may build no container at all (its array, map and ext limits are 0): every
    container is either walked header by header here or skipped in C. Its errors become
    ProtocolError.
    """

    def __init__(self, data: bytes | memoryview):
        self._data = data
        n = max(len(data), 1)
        self._unpacker = msgpack.Unpacker(
            raw=False,
            max_buffer_size=n,
            max_str_len=n,
            max_bin_len=n,
            max_array_len=0,
            max_map_len=0,
            max_ext_len=0,
        )
        self._unpacker.feed(data)

    @property
    def offset(self) -> int:
        return self._unpacker.tell()

    def at_end(self) -> bool:
        return self._unpacker.tell() == len(self._data)

    def family(self) -> str:
        if self.at_end():
            raise _not_msgpack("incomplete input")
        return _FAMILY[self._data[self._unpacker.tell()]]

    def scalar(self, where: str) -> object:
        try:
            return self._unpacker.unpack()
        except UnicodeDecodeError:
            raise ProtocolError(f"{where}: not valid UTF-8") from None
        except (ValueError, msgpack.UnpackException) as e:
            raise _malformed(e) from None

    def skip(self) -> None:
        try:
            self._unpacker.skip()
        except (ValueError, msgpack.UnpackException) as e:
            raise _malformed(e) from None

    def map_header(self) -> int:
        try:
            return self._unpacker.read_map_header()
        except (ValueError, msgpack.UnpackException) as e:
            raise _malformed(e) from None

    def array_header(self) -> int:
        try:
            return self._unpacker.read_array_header()
        except (ValueError, msgpack.UnpackException) as e:
            raise _malformed(e) from None


def _not_msgpack(what: str) -> ProtocolError:
    return ProtocolError(f"payload is not MessagePack: {what}")


def _malformed(e: Exception) -> ProtocolError:
    if isinstance(e, msgpack.OutOfData):
        return _not_msgpack("incomplete input")
    if isinstance(e, msgpack.StackError):
        return _not_msgpack("nested too deeply")
    if isinstance(e, msgpack.FormatError):
        return _not_msgpack("FormatError (reserved byte 0xc1)")
    return _not_msgpack(str(e) or type(e).__name__)


def _key(reader: _Reader, where: str, seen: set[str]) -> str:
    family = reader.family()
    if family != "str":
        raise ProtocolError(f"{where}: map keys must be str, got {family}")
    key = reader.scalar(f"{where} key")
    if key in seen:
        raise ProtocolError(f"{where}: duplicate key {bounded_repr(key)}")
    seen.add(key)
    return key


def _array_from_wire(reader: _Reader, where: str) -> np.ndarray:
    family = reader.family()
    if family != "dict":
        raise ProtocolError(f"{where}: expected an array map (dtype, shape, data), got {family}")
    entries = reader.map_header()
    if entries > _MAX_ARRAY_MAP_ENTRIES:
        raise ProtocolError(f"{where}: array map has {entries} entries (at most {_MAX_ARRAY_MAP_ENTRIES})")
    seen: set[str] = set()
    dtype = shape = data = None
    for _ in range(entries):
        key = _key(reader, where, seen)
        family = reader.family()
        if key == "dtype":
            dtype = reader.scalar(f"{where}.dtype") if family in _SCALARS else _Named(family)
            if family not in _SCALARS:
                reader.skip()
        elif key == "shape":
            shape = _shape_from_wire(reader, where)
        elif key == "data":
            if family != "bytes":
                raise ProtocolError(f"{where}: array data must be bin, got {family}")
            data = reader.scalar(f"{where}.data")
        else:
            reader.skip()
    for key, value in (("dtype", dtype), ("shape", shape), ("data", data)):
        if value is None:
            raise ProtocolError(f"{where}: array map lacks {key!r}")
    if dtype != _WIRE_DTYPE:
        got = dtype if isinstance(dtype, str) and len(dtype) <= 8 else bounded_repr(dtype)
        raise ProtocolError(f"{where}: expected dtype {_WIRE_DTYPE}, got {got}")
    # At most MAX_DIMS factors below 2**64: bounded products. The non-zero dimensions are bounded
    # too, because NumPy refuses an empty array whose other dimensions multiply beyond its index type.
    if math.prod(n for n in shape if n) > _MAX_ELEMENTS:
        raise ProtocolError(f"{where}: shape {tuple(shape)} declares more elements than any payload holds")
    expected = 8 * math.prod(shape)
    if len(data) != expected:
        raise ProtocolError(f"{where}: expected {expected} data bytes for shape {tuple(shape)}, got {len(data)}")
    return np.frombuffer(data, dtype=_WIRE_DTYPE).reshape(shape)


def _shape_from_wire(reader: _Reader, where: str) -> list[int]:
    family = reader.family()
    if family != "list":
        got = bounded_repr(reader.scalar(where)) if family in _SCALARS else f"a {family}"
        raise ProtocolError(f"{where}: shape must be a list of non-negative ints, got {got}")
    dims = reader.array_header()
    if dims > MAX_DIMS:
        raise ProtocolError(f"{where}: shape has {dims} dimensions (at most {MAX_DIMS})")
    shape = []
    for i in range(dims):
        family = reader.family()
        n = reader.scalar(where) if family == "int" else None
        if n is None or n < 0:
            got = bounded_repr(n) if family == "int" else family
            raise ProtocolError(f"{where}: shape must be a list of non-negative ints, got {got} at index {i}")
        shape.append(n)
    return shape


def _ids_from_wire(reader: _Reader, where: str) -> list[str]:
    family = reader.family()
    if family != "list":
        raise ProtocolError(f"{where}: expected a list of ids, got {family}")
    items = reader.array_header()
    if items > MAX_LIST_ITEMS:
        raise ProtocolError(f"{where}: {items} items (at most {MAX_LIST_ITEMS})")
    ids = []
    for i in range(items):
        family = reader.family()
        if family != "str":
            raise ProtocolError(f"{where}[{i}]: expected str, got {family}")
        ids.append(reader.scalar(f"{where}[{i}]"))
    return ids


def _field_from_wire(reader: _Reader, where: str, spec: FieldSpec) -> object:
    family = reader.family()
    if family == "NoneType":
        return reader.scalar(where)
    if spec.kind == "array":
        return _array_from_wire(reader, where)
    if spec.kind == "ids":
        return _ids_from_wire(reader, where)
    if family not in _SCALARS:
        raise ProtocolError(f"{where}: expected {_NOT_SCALAR_FOR[spec.kind]}, got {family}")
    # The value's type and range are the constructor's to check, as for a message built in code.
    return reader.scalar(where)


def _bin_value(view: memoryview, start: int, end: int) -> bytes:
    """The bin value spanning ``view[start:end]`` (the walk found it whole): its bytes after the
    header, copied once (an unpacker would copy the span in, then out again)."""
    header = {0xC4: 2, 0xC5: 3, 0xC6: 5}[view[start]]
    return bytes(view[start + header : end])


class _Named:
    """A container where a scalar belongs, shown by its type only."""

    def __init__(self, family: str):
        self.family = family

    def __repr__(self) -> str:
        return f"<{self.family}>"


def _header_value(reader: _Reader, name: str) -> object:
    # schema and version are looked at before the type is known: scalars only, containers named.
    family = reader.family()
    if family in _SCALARS:
        return reader.scalar(name)
    reader.skip()
    return _Named(family)


def _message_spans(reader: _Reader, size: int) -> tuple[object, dict[str, tuple[int, int]]]:
    """The schema value and where each top-level value lies (start, end).

    Walks the message map once, skipping every value but the schema's; a payload too large for
    the type its schema names is refused as soon as that is read (writers put it first).
    """
    entries = reader.map_header()
    if entries > MAX_FIELDS:
        raise ProtocolError(f"payload map has {entries} entries (at most {MAX_FIELDS})")
    spans: dict[str, tuple[int, int]] = {}
    seen: set[str] = set()
    schema = None
    for _ in range(entries):
        key = _key(reader, "payload", seen)
        start = reader.offset
        if key == "schema":
            schema = _header_value(reader, "schema")
            cls = SCHEMAS.get(schema) if isinstance(schema, str) else None
            if cls is not None and size > max_bytes(cls):
                raise ProtocolError(
                    f"{cls.__name__}: payload of {size} bytes exceeds the limit of {max_bytes(cls)} bytes"
                )
        else:
            reader.skip()
        spans[key] = (start, reader.offset)
    return schema, spans


def decode(
    payload: bytes | bytearray | memoryview,
    expected: type[Message] | tuple[type[Message], ...] | None = None,
) -> Message:
    """The message in ``payload``; ProtocolError if it is not a valid one (of ``expected``, if given).

    ProtocolError is the only exception, whatever the bytes, and the work done before a rejection
    is bounded by the payload's length (see the module docstring).
    """
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise ProtocolError(f"payload must be bytes, got {type(payload).__name__}")
    wanted = None if expected is None else expected if isinstance(expected, tuple) else (expected,)
    limit = max(max_bytes(cls) for cls in (wanted or SCHEMAS.values()))
    size = payload.nbytes if isinstance(payload, memoryview) else len(payload)
    if size > limit:
        raise ProtocolError(f"payload of {size} bytes exceeds the limit of {limit} bytes")
    data = payload if isinstance(payload, bytes) else bytes(payload)
    reader = _Reader(data)
    is_map = reader.family() == "dict"
    if is_map:
        schema, spans = _message_spans(reader, size)
    else:
        reader.skip()
    if not reader.at_end():
        raise _not_msgpack(f"extra data after the first object at byte {reader.offset}")
    if not is_map:
        raise ProtocolError("payload is not a map")
    if "schema" not in spans:
        raise ProtocolError("payload has no 'schema'")
    cls = SCHEMAS.get(schema) if isinstance(schema, str) else None
    if cls is None:
        raise ProtocolError(f"unknown schema {bounded_repr(schema)}")
    if wanted is not None and cls not in wanted:
        names = " or ".join(t.__name__ for t in wanted)
        raise ProtocolError(f"expected {names}, got {schema!r}")
    view = memoryview(data)

    def at(name: str) -> _Reader:
        start, end = spans[name]
        return _Reader(view[start:end])

    name = cls.__name__
    if "version" not in spans:
        raise ProtocolError(f"{name}: payload has no 'version'")
    version = _header_value(at("version"), "version")
    if type(version) is not int:
        got = version.family if isinstance(version, _Named) else type(version).__name__
        raise ProtocolError(f"{name}: version must be an int, got {got}")
    if version != cls.VERSION:
        raise ProtocolError(f"{name}: version {version} not supported (supports {cls.VERSION})")
    kwargs = {}
    for field_name, spec in field_specs(cls):
        where = f"{name}.{field_name}"
        if field_name in spans and spec.kind == "bytes" and _FAMILY[data[spans[field_name][0]]] == "bytes":
            kwargs[field_name] = _bin_value(view, *spans[field_name])
        elif field_name in spans:
            kwargs[field_name] = _field_from_wire(at(field_name), where, spec)
        elif not spec.optional:
            raise ProtocolError(f"{where}: missing required field")
    return cls(**kwargs)
