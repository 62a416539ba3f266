"""Checks of a valid message against what its receiver knows: the key it came on, the camera's
calibration, the throw in progress; each raises ``ProtocolError`` whose ``kind`` names the rule."""

from __future__ import annotations

import math
from collections.abc import Iterable

from protocol import keys
from protocol.conventions import CAMERA_RATE_HZ
from protocol.fields import ProtocolError, Rejection
from protocol.messages import CameraInfo, Image
from protocol.reprs import bounded_repr

__all__ = [
    "FRAME_SLACK",
    "agreed_calibration",
    "check_frame_elapsed",
    "check_frame_time",
    "check_image_size",
    "check_key_ids",
    "check_throw_id",
]

# How many frames a throw may be ahead of the time its receiver has seen pass: frames lost in a row
# (both cameras dropped, a congested link) and the receiver's own scheduling.
FRAME_SLACK = 30


def check_key_ids(key: object, message: Image | CameraInfo) -> None:
    """The ``world_id`` and ``camera_id`` of ``message`` equal those in the camera key it came on.

    ``key`` is a str or a ``zenoh.KeyExpr`` (``catch/<world>/camera/<cam>/image`` or ``.../info``).
    """
    name = type(message).__name__
    try:
        world, cam = keys.parse_camera(key)
    except ValueError as e:
        raise ProtocolError(f"{name}: {e}", Rejection.KEY_MISMATCH) from None
    for field, in_key in (("world_id", world), ("camera_id", cam)):
        value = getattr(message, field)
        if value != in_key:
            raise ProtocolError(
                f"{name}.{field}: {bounded_repr(value)} disagrees with the key's {bounded_repr(in_key)}",
                Rejection.KEY_MISMATCH,
            )


def check_image_size(image: Image, info: CameraInfo) -> None:
    """``image`` comes from the camera ``info`` calibrates, at the size it calibrates."""
    if (image.world_id, image.camera_id) != (info.world_id, info.camera_id):
        raise ProtocolError(
            f"Image: from {bounded_repr(image.world_id)}/{bounded_repr(image.camera_id)}, "
            f"calibration is of {info.world_id!r}/{info.camera_id!r}",
            Rejection.KEY_MISMATCH,
        )
    if (image.width, image.height) != (info.width, info.height):
        raise ProtocolError(
            f"Image: {image.width}x{image.height} px, but {info.camera_id} is calibrated at {info.width}x{info.height}",
            Rejection.IMAGE_SIZE,
        )


def check_frame_time(
    frame: int, t_s: float, *, rate_hz: float = CAMERA_RATE_HZ, tolerance_s: float | None = None
) -> None:
    """Frame index ``frame`` was captured at ``t_s``: non-negative, and ``t_s`` within
    ``tolerance_s`` (default half a frame period) of ``frame / rate_hz``."""
    tolerance_s = 0.5 / rate_hz if tolerance_s is None else tolerance_s
    if frame < 0:
        raise ProtocolError(f"frame {frame} is negative", Rejection.FRAME_TIME)
    if not abs(t_s - frame / rate_hz) <= tolerance_s:
        raise ProtocolError(
            f"frame {frame} at t_s = {t_s:.6g} s does not fit {rate_hz:g} Hz (expected {frame / rate_hz:.6g} s)",
            Rejection.FRAME_TIME,
        )


def check_frame_elapsed(
    frame: int, elapsed_s: float, *, rate_hz: float = CAMERA_RATE_HZ, slack_frames: int = FRAME_SLACK
) -> None:
    """Frame ``frame`` fits a throw the receiver has seen run for ``elapsed_s``:
    ``frame <= elapsed_s * rate_hz + slack_frames``.

    The receiver picks ``elapsed_s`` as the time it can vouch for: the wall-clock time since the
    throw started under a realtime clock, the time of the last frame it answered under lockstep.
    """
    limit = math.floor(max(elapsed_s, 0.0) * rate_hz) + slack_frames
    if frame > limit:
        raise ProtocolError(
            f"frame {frame} is ahead of the throw ({elapsed_s:.3f} s elapsed allow frames up to {limit})",
            Rejection.FRAME_AHEAD,
        )


def check_throw_id(throw_id: int, current: int | None) -> bool:
    """Whether ``throw_id`` starts the next throw (True) or continues the ``current`` one (False).

    The world numbers throws 0, 1, 2, ...: only the current id and the one after it are plausible;
    any id is when there is no current throw yet. ProtocolError (``STALE`` for an earlier throw,
    ``THROW_ID`` otherwise) for the rest.
    """
    if throw_id < 0:
        raise ProtocolError(f"throw {throw_id} is negative", Rejection.THROW_ID)
    if current is None or throw_id == current + 1:
        return True
    if throw_id == current:
        return False
    if throw_id < current:
        raise ProtocolError(f"throw {throw_id} is over (the current throw is {current})", Rejection.STALE)
    raise ProtocolError(f"throw {throw_id} is neither the current throw {current} nor the next", Rejection.THROW_ID)


def agreed_calibration(replies: Iterable[CameraInfo]) -> tuple[dict[str, CameraInfo], list[str]]:
    """The calibration per camera on which every reply agrees, and one line per camera on which
    they do not (those cameras are left out: no reply can be told from another's)."""
    seen: dict[str, CameraInfo] = {}
    conflicting: set[str] = set()
    for info in replies:
        first = seen.setdefault(info.camera_id, info)
        if info != first:
            conflicting.add(info.camera_id)
    agreed = {cam: info for cam, info in seen.items() if cam not in conflicting}
    return agreed, [f"replies for {cam!r} disagree: ignoring them all" for cam in sorted(conflicting)]
