"""The controller's settings as a ``ControllerInfo``, served to whoever asks (a recorder, a replay check)."""

from __future__ import annotations

import dataclasses
import enum
import json

import numpy as np
import zenoh

import protocol
from protocol import keys
from vision_controller.node.config import ControllerConfig

__all__ = ["controller_info", "serve_controller_info"]

# Settings that say where the controller runs, not what it commands.
_NOT_DECIDING = ("world_id", "calibration_timeout_s")


def _json_value(value):
    if isinstance(value, enum.Enum):
        return value.value
    if dataclasses.is_dataclass(value):
        return {f.name: _json_value(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (tuple, list, np.ndarray)):
        return [_json_value(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def controller_info(config: ControllerConfig) -> protocol.ControllerInfo:
    """The settings of ``config`` that decide the commands, by field name, as a ``ControllerInfo``."""
    settings = {
        f.name: _json_value(getattr(config, f.name)) for f in dataclasses.fields(config) if f.name not in _NOT_DECIDING
    }
    return protocol.ControllerInfo(config.world_id, json.dumps(settings, sort_keys=True))


def serve_controller_info(session: zenoh.Session, config: ControllerConfig) -> zenoh.Queryable:
    """Answer ``catch/<world>/controller/info`` queries with ``config``'s settings; undeclare when done."""
    key = keys.controller_info(config.world_id)
    payload = protocol.encode(controller_info(config))
    return session.declare_queryable(key, lambda query: query.reply(key, payload))
