"""The controller's settings as a ``ControllerInfo``, served to whoever asks (a recorder, a replay check)."""

from __future__ import annotations

import dataclasses
import enum
import json

import numpy as np
import zenoh

import protocol
from protocol import keys
from vision_controller.cameras.calibration_file import CellCalibration
from vision_controller.node.config import ControllerConfig

__all__ = ["controller_info", "serve_controller_info"]

# Settings that say where the controller runs, not what it commands (the calibration: by its file's date).
_NOT_DECIDING = ("world_id", "calibration_timeout_s", "calibration")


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


def controller_info(config: ControllerConfig, calibration: CellCalibration | None = None) -> protocol.ControllerInfo:
    """The settings of ``config`` that decide the commands, by field name, as a ``ControllerInfo``;
    ``calibration`` the one read from ``config.calibration``: ``"nominal"`` (the world's CameraInfo)
    or the file's path and date."""
    settings = {
        f.name: _json_value(getattr(config, f.name)) for f in dataclasses.fields(config) if f.name not in _NOT_DECIDING
    }
    if calibration is None:
        settings["calibration"] = "nominal"
    else:
        settings["calibration"] = {"path": str(config.calibration), "date": calibration.date}
    return protocol.ControllerInfo(config.world_id, json.dumps(settings, sort_keys=True))


def serve_controller_info(
    session: zenoh.Session, config: ControllerConfig, calibration: CellCalibration | None = None
) -> zenoh.Queryable:
    """Answer ``catch/<world>/controller/info`` queries with ``config``'s settings (and the
    ``calibration`` it read); undeclare when done."""
    key = keys.controller_info(config.world_id)
    payload = protocol.encode(controller_info(config, calibration))
    return session.declare_queryable(key, lambda query: query.reply(key, payload))
