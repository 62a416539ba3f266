"""The calibration a run's controller catches with (``catchlab run --calibration``): the world's
nominal values, the world's truth written to a calibration file (for comparisons only), or a file."""

from __future__ import annotations

import argparse
import datetime
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vision_controller.cameras.calibration_file import (
    CameraCalibration,
    CellCalibration,
    read_calibration,
    write_calibration,
)
from vision_controller.cameras.extrinsics import CameraModel
from world_server.cell.layout import CAMERA_SIZE
from world_server.imaging.camera_model import CameraModelConfig
from world_server.imaging.true_cameras import cell_truth
from world_server.node.camera_options import add_camera_arguments, cameras_from_args

__all__ = [
    "NOMINAL",
    "TRUTH",
    "TRUTH_FILE",
    "check_calibration",
    "check_calibration_file",
    "controller_calibration",
    "true_calibration",
    "world_cameras",
]

NOMINAL, TRUTH = "nominal", "truth"  # the two calibrations that are not a file's path
TRUTH_FILE = "true-calibration.yaml"  # where in the run's log folder the truth is written


def check_calibration(calibration: str, *, real_cameras: bool) -> None:
    """ValueError if ``calibration`` is none a run can take: ``truth`` needs real cameras."""
    if not isinstance(calibration, str) or not calibration:
        raise ValueError(f"calibration: expected {NOMINAL}, {TRUTH} or a file's path, got {calibration!r}")
    if calibration == TRUTH and not real_cameras:
        raise ValueError("calibration truth: needs cameras real (ideal cameras' CameraInfo is the truth)")


def check_calibration_file(calibration: str) -> None:
    """CalibrationFileError (a ValueError) if ``calibration`` names a file that is missing or
    malformed: checked before any process starts (the controller checks it against the world's cameras)."""
    if calibration not in (NOMINAL, TRUTH):
        read_calibration(calibration)


def world_cameras(world_args: Sequence[str]) -> CameraModelConfig:
    """The camera model a world started with ``world_args`` runs, as its own options make it."""
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    add_camera_arguments(parser)
    return cameras_from_args(parser.parse_known_args(list(world_args))[0])


def true_calibration(cameras: CameraModelConfig) -> CellCalibration:
    """The world's true cameras as a calibration file has them: relative to the true robot base
    (``T_base_camera = inv(T_world_base) @ T_world_camera``), each camera's true delay as its time
    offset (0 with synced shutters, stamped at the exposure)."""
    truth = cell_truth(cameras)
    T_base_world = np.linalg.inv(truth.T_world_base)
    calibrated = []
    for cam, c in truth.cameras.items():
        model = CameraModel(c.K, c.dist_coeffs, T_base_world @ c.T_world_camera)
        offset_s = 0.0 if c.time_offset_s is None else c.time_offset_s
        calibrated.append(CameraCalibration.from_model(cam, model, CAMERA_SIZE, offset_s, 0.0, 0))
    return CellCalibration(tuple(calibrated), datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"))


def controller_calibration(calibration: str, world_args: Sequence[str], log_dir: Path) -> list[str]:
    """The controller's options for ``calibration``: none for nominal; the truth written to
    ``log_dir``/``TRUTH_FILE`` for truth (the world's cameras read from ``world_args``); else the file."""
    if calibration == NOMINAL:
        return []
    if calibration == TRUTH:
        path = Path(log_dir) / TRUTH_FILE
        write_calibration(path, true_calibration(world_cameras(world_args)))
        return ["--calibration", str(path.resolve())]
    return ["--calibration", str(Path(calibration).resolve())]
