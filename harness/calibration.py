"""The calibration a run's controller catches with (``catchlab run --calibration``): the cell's own,
measured once by ``catchlab calibrate`` and cached; the world's nominal values; the world's truth
written to a calibration file (for comparisons only); or a file."""

from __future__ import annotations

import argparse
import datetime
import fcntl
import hashlib
import logging
import os
from collections.abc import Callable, Sequence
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
from world_server.imaging.camera_model import CameraMode, CameraModelConfig
from world_server.imaging.true_cameras import cell_truth
from world_server.node.camera_options import PART_OPTIONS, add_camera_arguments, cameras_from_args
from world_server.node.disturbance_options import add_disturbance_arguments, disturbances_from_args

from .calibrate import CalibrateSettings, run_calibration

__all__ = [
    "CACHE_ENV",
    "MEASURED",
    "NOMINAL",
    "TRUTH",
    "TRUTH_FILE",
    "cache_dir",
    "camera_options",
    "check_calibration",
    "check_calibration_file",
    "controller_calibration",
    "kinematic_error",
    "measured_calibration",
    "true_calibration",
    "world_cameras",
]

log = logging.getLogger("harness.calibration")

# The calibrations that are not a file's path. Measured: the cell's own (real cameras; with ideal
# ones the world's camera info is exact, so nominal).
MEASURED, NOMINAL, TRUTH = "measured", "nominal", "truth"
TRUTH_FILE = "true-calibration.yaml"  # where in the run's log folder the truth is written
CACHE_ENV = "CATCHLAB_CACHE"  # the cache folder, else $XDG_CACHE_HOME/catchlab, else ~/.cache/catchlab
# Bumped when the calibration procedure changes what it measures: older cached files are not reused.
_PROCEDURE_VERSION = 1


def check_calibration(calibration: str, *, real_cameras: bool) -> None:
    """ValueError if ``calibration`` is none a run can take: ``truth`` needs real cameras."""
    if not isinstance(calibration, str) or not calibration:
        raise ValueError(f"calibration: expected {MEASURED}, {NOMINAL}, {TRUTH} or a file's path, got {calibration!r}")
    if calibration == TRUTH and not real_cameras:
        raise ValueError("calibration truth: needs cameras real (ideal cameras' CameraInfo is the truth)")


def check_calibration_file(calibration: str) -> None:
    """CalibrationFileError (a ValueError) if ``calibration`` names a file that is missing or
    malformed: checked before any process starts (the controller checks it against the world's cameras)."""
    if calibration not in (MEASURED, NOMINAL, TRUTH):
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


def cache_dir() -> Path:
    """Where measured calibrations are kept: ``$CATCHLAB_CACHE``, else ``$XDG_CACHE_HOME/catchlab``,
    else ``~/.cache/catchlab``; each in its ``calibration`` folder."""
    if root := os.environ.get(CACHE_ENV):
        return Path(root) / "calibration"
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "catchlab" / "calibration"


def camera_options(cameras: CameraModelConfig) -> list[str]:
    """The world options that make the real cameras ``cameras`` (every part spelled out)."""
    options = ["--cameras", cameras.mode.value]
    for option, (name, choices) in PART_OPTIONS.items():
        shown = {value: text for text, value in choices.items()}[getattr(cameras, name)]
        options += [option, shown]
    return [*options, "--cell-seed", str(cameras.cell_seed), "--exposure-ms", repr(1e3 * cameras.exposure_s)]


def kinematic_error(world_args: Sequence[str]) -> bool:
    """Whether a world started with ``world_args`` has the arm's kinematic error: the arm's own, so
    its cell is calibrated with it (a knocked camera or a moved base came after the calibration)."""
    parser = argparse.ArgumentParser(add_help=False)
    add_disturbance_arguments(parser)
    return disturbances_from_args(parser.parse_known_args(list(world_args))[0]).kinematic_error


def _calibration_options(cameras: CameraModelConfig, arm_error: bool) -> list[str]:
    """The world options of the cell's calibration: its cameras and, if it has one, the arm's error."""
    return [*camera_options(cameras), *(["--kinematic-error", "on"] if arm_error else [])]


def _cached_path(cameras: CameraModelConfig, arm_error: bool) -> Path:
    """The cache file of a cell with these cameras: named by its cell seed, keyed by every camera part
    and the arm's error."""
    key = " ".join([f"v{_PROCEDURE_VERSION}", *_calibration_options(cameras, arm_error)])
    digest = hashlib.sha256(key.encode()).hexdigest()[:12]
    return cache_dir() / f"cell{cameras.cell_seed}-{digest}.yaml"


def _calibrate(out: Path, cameras: CameraModelConfig, world_args: Sequence[str]) -> None:
    """``catchlab calibrate`` of the cell with ``cameras`` in a world with ``world_args``, its file
    written to ``out``."""
    run_calibration(CalibrateSettings(out=out, cell_seed=cameras.cell_seed, world_args=tuple(world_args)))


def measured_calibration(
    cameras: CameraModelConfig,
    *,
    arm_error: bool = False,
    refresh: bool = False,
    calibrate: Callable[[Path, CameraModelConfig, Sequence[str]], None] = _calibrate,
) -> Path:
    """The cached calibration of the cell with real ``cameras`` (and with ``arm_error``, the arm's
    kinematic error), measured first if there is none (or ``refresh``). Runs sharing the cache wait
    for one another: a cell is calibrated once."""
    path = _cached_path(cameras, arm_error)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if refresh or not path.exists():
            log.warning("calibrating cell %d once (about 2 minutes); cached in %s", cameras.cell_seed, path)
            partial = path.with_suffix(".partial.yaml")
            calibrate(partial, cameras, _calibration_options(cameras, arm_error))
            read_calibration(partial)  # a file the controller can take, or a clear error now
            partial.replace(path)
    return path


def controller_calibration(
    calibration: str, world_args: Sequence[str], log_dir: Path, *, refresh: bool = False
) -> list[str]:
    """The controller's options for ``calibration``: for measured, the cell's cached calibration
    (calibrated first if there is none, or ``refresh``; with the arm's kinematic error if the world
    has it, never with its knocks or base shift; with ideal cameras none, as for nominal);
    none for nominal; the truth written to ``log_dir``/``TRUTH_FILE`` for truth (the world's cameras
    read from ``world_args``); else the file."""
    if calibration == MEASURED:
        cameras = world_cameras(world_args)
        if cameras.mode is not CameraMode.REAL:
            return []
        path = measured_calibration(cameras, arm_error=kinematic_error(world_args), refresh=refresh)
        return ["--calibration", str(path.resolve())]
    if calibration == NOMINAL:
        return []
    if calibration == TRUTH:
        path = Path(log_dir) / TRUTH_FILE
        write_calibration(path, true_calibration(world_cameras(world_args)))
        return ["--calibration", str(path.resolve())]
    return ["--calibration", str(Path(calibration).resolve())]
