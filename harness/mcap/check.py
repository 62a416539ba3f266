"""Checking a live controller against a recording: its settings first, then its commands."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import zenoh

import protocol
from protocol import keys
from protocol.fields import field_specs

__all__ = ["LISTED", "CommandCheck", "compare_commands", "compare_settings", "flatten", "settings_differences"]

log = logging.getLogger("harness.mcap")

LISTED = 10  # mismatches kept in a ReplayResult; the rest are only counted
_SETTINGS_TIMEOUT_S = 2.0  # the live controller answers its settings query at once


def flatten(settings: dict, prefix: str = "") -> dict[str, object]:
    """``settings`` with nested objects spelled out as dotted names (``intercept.x_near_m``)."""
    flat: dict[str, object] = {}
    for name, value in settings.items():
        if isinstance(value, dict):
            flat.update(flatten(value, f"{prefix}{name}."))
        else:
            flat[f"{prefix}{name}"] = value
    return flat


def settings_differences(recorded: protocol.ControllerInfo, live: protocol.ControllerInfo) -> list[str]:
    """One line per setting whose value differs, or that only one of the two has, sorted by name."""
    a, b = flatten(recorded.settings), flatten(live.settings)
    lines = []
    for name in sorted(a.keys() | b.keys()):
        x, y = a.get(name, ...), b.get(name, ...)
        if x != y:
            lines.append(f"{name}: recorded {'(none)' if x is ... else x}, live {'(none)' if y is ... else y}")
    return lines


def _live_info(session: zenoh.Session, world: str) -> protocol.ControllerInfo | None:
    for reply in session.get(keys.controller_info(world), timeout=_SETTINGS_TIMEOUT_S):
        if reply.ok is None:
            continue
        try:
            return protocol.decode(reply.ok.payload.to_bytes(), expected=protocol.ControllerInfo)
        except protocol.ProtocolError as exc:
            log.warning("live controller's settings rejected: %s", exc)
    return None


def compare_settings(
    recorded: protocol.ControllerInfo | None, session: zenoh.Session, world: str
) -> tuple[list[str], str | None]:
    """The live controller's settings against ``recorded``: (the differences, why none could be compared)."""
    if recorded is None:
        return [], "the recording holds no controller settings"
    live = _live_info(session, world)
    if live is None:
        return [], f"the live controller did not tell its settings ({keys.controller_info(world)})"
    return settings_differences(recorded, live), None


def _array(value) -> str:
    return "None" if value is None else np.array2string(np.asarray(value), precision=6, separator=", ")


def _difference(key: tuple[int, int], recorded: bytes, live: bytes) -> str:
    a = protocol.decode(recorded, expected=protocol.JointCommand)
    b = protocol.decode(live, expected=protocol.JointCommand)
    parts = []
    for name, spec in field_specs(protocol.JointCommand):
        x, y = getattr(a, name), getattr(b, name)
        same = (x is None and y is None) or (
            x is not None and y is not None and (np.array_equal(x, y) if spec.kind == "array" else x == y)
        )
        if same:
            continue
        detail = f"{name}: recorded {_array(x)}, live {_array(y)}"
        if spec.kind == "array" and x is not None and y is not None:
            detail += f" (max difference {np.max(np.abs(x - y)):.3g})"
        parts.append(detail)
    return f"throw {key[0]} frame {key[1]}: " + ("; ".join(parts) or "payload bytes differ")


@dataclass
class CommandCheck:
    """Recorded commands against live ones: how many compared, which never came, which came unrecorded,
    and every difference described."""

    compared: int
    missing: list[tuple[int, int]]
    unrecorded: list[tuple[int, int]]
    problems: list[str]


def compare_commands(
    recorded: dict[tuple[int, int], bytes],
    live: dict[tuple[int, int], bytes],
    published: set[tuple[int, int]],
    *,
    truncated: bool,
) -> CommandCheck:
    """Compare the command payloads by (throw id, frame) for the frames ``published``.

    A complete recording (not ``truncated``) holds every command its controller sent, so a live
    command with none recorded is a difference too.
    """
    check = CommandCheck(0, [], sorted(live.keys() - recorded.keys()), [])
    for key in sorted(recorded.keys() & published):
        answer = live.get(key)
        if answer is None:
            check.missing.append(key)
            continue
        check.compared += 1
        if answer != recorded[key]:
            check.problems.append(_difference(key, recorded[key], answer))
    if not truncated:
        check.problems += [f"throw {t} frame {f}: live command, none recorded" for t, f in check.unrecorded]
    return check
