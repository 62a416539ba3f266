"""How a message's fields are declared, checked and compared (``FieldSpec``, ``Message``), and
``ProtocolError`` with its ``Rejection`` kind: the machinery under ``protocol.messages``."""

import enum
import math
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, ClassVar

import numpy as np

from protocol.keys import check_chunk

__all__ = [
    "MAX_LIST_ITEMS",
    "FieldSpec",
    "Message",
    "ProtocolError",
    "Rejection",
    "check_intrinsics",
    "check_rigid",
    "field_specs",
    "spec",
    "type_name",
]

_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1  # what every MessagePack reader can hold
MAX_LIST_ITEMS = 64  # items of an ``ids`` field, and rows of an array's free dimension


class Rejection(enum.StrEnum):
    """Why a receiver dropped a message: the kinds both processes count and report.

    ``MALFORMED`` is any payload that is not a valid message (``protocol.codec.decode``); the others
    are valid messages that do not fit what the receiver knows (``protocol.checks``, the processes).
    """

    MALFORMED = "malformed"
    KEY_MISMATCH = "key_mismatch"  # world_id / camera_id differ from the key's
    IMAGE_SIZE = "image_size"  # not the size of that camera's calibration
    UNKNOWN_CAMERA = "unknown_camera"
    FRAME_TIME = "frame_time"  # t_s does not fit the frame index
    FRAME_AHEAD = "frame_ahead"  # a frame index the throw cannot have reached yet
    THROW_ID = "throw_id"  # neither the current throw nor the next
    STALE = "stale"  # a throw or frame already passed
    CALIBRATION = "calibration"  # a calibration reply that disagrees with the others
    OUT_OF_RANGE = "out_of_range"  # a joint command outside the robot's limits
    UNEXPECTED = "unexpected"  # valid, but not what the receiver is waiting for


class ProtocolError(ValueError):
    """A message, or a payload meant to be one, breaks the protocol; the text says where.

    ``kind`` says which rule it broke, for counting: ``Rejection.MALFORMED`` unless a semantic or
    plausibility check raised it.
    """

    def __init__(self, message: str, kind: Rejection = Rejection.MALFORMED):
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class FieldSpec:
    """How one message field is checked and carried on the wire.

    ``kind`` is one of ``int``, ``float``, ``bool``, ``str``, ``id`` (a str usable as one Zenoh
    key chunk), ``ids`` (a list of at most ``MAX_LIST_ITEMS`` ids, held as a tuple), ``bytes`` or
    ``array`` (float64 of ``shape``; a ``None`` dimension takes any length up to
    ``MAX_LIST_ITEMS``). ``minimum`` bounds ints and floats; an ``optional`` field defaults to None.
    """

    kind: str
    shape: tuple[int, ...] = ()
    minimum: float | None = None
    optional: bool = False


def spec(kind: str, *, shape=(), minimum=None, optional=False, repr=True) -> Any:
    spec = FieldSpec(kind, tuple(shape), minimum, optional)
    return field(default=None if optional else MISSING, metadata={"spec": spec}, repr=repr)


def field_specs(cls: type) -> tuple[tuple[str, FieldSpec], ...]:
    """``(name, spec)`` of each field of a message class, in declaration order."""
    return tuple((f.name, f.metadata["spec"]) for f in fields(cls))


def type_name(value: object) -> str:
    return type(value).__name__


def _as_int(where: str, spec: FieldSpec, value: object) -> int:
    # bool is an int subclass in Python, but True is no frame index.
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ProtocolError(f"{where}: expected int, got {type_name(value)}")
    value = int(value)
    if not _INT64_MIN <= value <= _INT64_MAX:
        raise ProtocolError(f"{where}: {value} is outside the int64 range")
    if spec.minimum is not None and value < spec.minimum:
        raise ProtocolError(f"{where}: expected >= {spec.minimum}, got {value}")
    return value


def _as_float(where: str, spec: FieldSpec, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ProtocolError(f"{where}: expected float, got {type_name(value)}")
    try:
        value = float(value)
    except OverflowError:
        raise ProtocolError(f"{where}: non-finite value") from None
    if not math.isfinite(value):
        raise ProtocolError(f"{where}: non-finite value")
    if spec.minimum is not None and value < spec.minimum:
        raise ProtocolError(f"{where}: expected >= {spec.minimum}, got {value}")
    return value


def _as_bool(where: str, spec: FieldSpec, value: object) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ProtocolError(f"{where}: expected bool, got {type_name(value)}")
    return bool(value)


def _as_str(where: str, spec: FieldSpec, value: object) -> str:
    if not isinstance(value, str):
        raise ProtocolError(f"{where}: expected str, got {type_name(value)}")
    try:
        value.encode("utf-8")  # lone surrogates would only fail later, inside encode()
    except UnicodeEncodeError:
        raise ProtocolError(f"{where}: not valid UTF-8") from None
    return value


def _as_id(where: str, spec: FieldSpec, value: object) -> str:
    try:
        return check_chunk(value, where)
    except ValueError as e:
        raise ProtocolError(str(e)) from None


def _as_ids(where: str, spec: FieldSpec, value: object) -> tuple[str, ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
        raise ProtocolError(f"{where}: expected a list of ids, got {type_name(value)}")
    if len(value) > MAX_LIST_ITEMS:
        raise ProtocolError(f"{where}: {len(value)} items (at most {MAX_LIST_ITEMS})")
    return tuple(_as_id(f"{where}[{i}]", spec, item) for i, item in enumerate(value))


def _as_bytes(where: str, spec: FieldSpec, value: object) -> bytes:
    if not isinstance(value, (bytes, bytearray, memoryview)):
        raise ProtocolError(f"{where}: expected bytes, got {type_name(value)}")
    return bytes(value)


def _as_array(where: str, spec: FieldSpec, value: object) -> np.ndarray:
    try:
        array = np.asarray(value)
    except (TypeError, ValueError):  # ragged nested sequences
        raise ProtocolError(f"{where}: expected a numeric array, got {type_name(value)}") from None
    if array.dtype.kind not in "iuf":
        raise ProtocolError(f"{where}: expected a real numeric array, got dtype {array.dtype}")
    fits = len(array.shape) == len(spec.shape) and all(
        n == want or (want is None and n <= MAX_LIST_ITEMS) for n, want in zip(array.shape, spec.shape)
    )
    if not fits:
        wanted = str(spec.shape).replace("None", "N")
        raise ProtocolError(f"{where}: expected shape {wanted}, got {array.shape}")
    array = array.astype(np.float64)  # always a copy: the caller's array stays the caller's
    if not np.isfinite(array).all():
        raise ProtocolError(f"{where}: non-finite value")
    array.setflags(write=False)
    return array


_NORMALISE = {
    "int": _as_int,
    "float": _as_float,
    "bool": _as_bool,
    "str": _as_str,
    "id": _as_id,
    "ids": _as_ids,
    "bytes": _as_bytes,
    "array": _as_array,
}


# Calibration: a rotation passes within this of orthonormal (a float32 pose is good to ~1e-7); the
# entries that are exactly 0 or 1 by definition (K's lower triangle and K[2, 2], a pose's last row)
# within _EXACT_TOL.
_ROTATION_TOL = 1e-6
_EXACT_TOL = 1e-9


def check_intrinsics(where: str, K: np.ndarray) -> None:
    """ProtocolError unless ``K`` (3x3, finite) is ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` with
    fx, fy > 0."""
    if np.abs(K[[1, 2, 2], [0, 0, 1]]).max() > _EXACT_TOL:
        raise ProtocolError(f"{where}: not upper triangular (K[1,0], K[2,0], K[2,1] must be 0)")
    if abs(K[2, 2] - 1.0) > _EXACT_TOL:
        raise ProtocolError(f"{where}: K[2,2] must be 1, got {float(K[2, 2])}")
    if not (K[0, 0] > 0.0 and K[1, 1] > 0.0):
        raise ProtocolError(f"{where}: focal lengths must be positive, got fx={float(K[0, 0])}, fy={float(K[1, 1])}")


def check_rigid(where: str, T: np.ndarray) -> None:
    """ProtocolError unless ``T`` (4x4, finite) is a rigid transform: rotation orthonormal with
    determinant +1 (within 1e-6), last row ``[0, 0, 0, 1]``."""
    if np.abs(T[3] - (0.0, 0.0, 0.0, 1.0)).max() > _EXACT_TOL:
        raise ProtocolError(f"{where}: last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    R = T[:3, :3]
    # A rotation's entries lie in [-1, 1]; checked first, so that R^T R cannot overflow.
    error = np.abs(R.T @ R - np.eye(3)).max() if np.abs(R).max() <= 2.0 else np.inf
    if error > _ROTATION_TOL:
        raise ProtocolError(f"{where}: rotation is not orthonormal (|R^T R - I| = {error:.3g})")
    if np.linalg.det(R) < 0.0:
        raise ProtocolError(f"{where}: rotation is a reflection (det < 0)")


def _same(a: object, b: object) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.dtype == b.dtype
            and a.shape == b.shape
            and np.array_equal(a, b)
        )
    return type(a) is type(b) and a == b


class Message:
    """Base of every message: validation from the field specs and field-wise equality.

    Subclasses are ``@dataclass(frozen=True, eq=False)`` and set ``SCHEMA`` and ``VERSION``.
    """

    SCHEMA: ClassVar[str]
    VERSION: ClassVar[int]

    # Equality looks inside arrays, which have no stable hash: messages are not dict keys.
    __hash__ = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        cls = type(self)
        for name, spec in field_specs(cls):
            where = f"{cls.__name__}.{name}"
            value = getattr(self, name)
            if value is None:
                if not spec.optional:
                    raise ProtocolError(f"{where}: required, got None")
                continue
            object.__setattr__(self, name, _NORMALISE[spec.kind](where, spec, value))

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(_same(getattr(self, n), getattr(other, n)) for n, _ in field_specs(type(self)))
