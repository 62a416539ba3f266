"""The cell's calibration file: ROS camera_info-style blocks per camera plus their poses and time offsets.

One YAML file, parsed with PyYAML's safe loader (no object is constructed from the file) into
msgspec Structs that reject unknown fields and wrong types, then checked for meaning (a camera
matrix, a rigid transform). The format is described with an example in docs/calibration.md.
"""

from __future__ import annotations

import datetime
from dataclasses import dataclass
from pathlib import Path

import msgspec
import msgspec.yaml
import numpy as np
import yaml

from vision_controller.cameras.extrinsics import CameraModel

__all__ = [
    "CALIBRATION_FORMAT_VERSION",
    "CalibrationFileError",
    "CameraCalibration",
    "CellCalibration",
    "decode_calibration",
    "encode_calibration",
    "read_calibration",
    "write_calibration",
]

CALIBRATION_FORMAT_VERSION = 1


class CalibrationFileError(ValueError):
    """A calibration file that is missing, not YAML, or not a calibration; the message says where."""


@dataclass(frozen=True)
class CameraCalibration:
    """One camera's calibration (rows of matrices as tuples, so the whole is hashable).

    ``camera_matrix`` is K (3 rows of 3, pixels), ``distortion_coefficients`` plumb bob
    (k1, k2, p1, p2, k3), ``T_base_camera`` maps camera points into the robot base frame (4 rows
    of 4, metres); a frame stamped ``t`` was exposed at ``t - time_offset_s``.
    """

    camera_name: str
    image_width: int
    image_height: int
    camera_matrix: tuple[tuple[float, ...], ...]
    distortion_coefficients: tuple[float, ...]
    T_base_camera: tuple[tuple[float, ...], ...]
    time_offset_s: float
    reprojection_rms_px: float
    views: int

    def model(self) -> CameraModel:
        """The camera as arrays for the math."""
        return CameraModel(
            np.array(self.camera_matrix), np.array(self.distortion_coefficients), np.array(self.T_base_camera)
        )

    @classmethod
    def from_model(
        cls,
        camera_name: str,
        model: CameraModel,
        size: tuple[int, int],
        time_offset_s: float,
        reprojection_rms_px: float,
        views: int,
    ) -> CameraCalibration:
        """From a calibrated ``model`` of a ``size`` = (width, height) camera."""

        def rows(m: np.ndarray) -> tuple[tuple[float, ...], ...]:
            return tuple(tuple(float(x) for x in row) for row in np.asarray(m, dtype=float))

        return cls(
            camera_name=camera_name,
            image_width=int(size[0]),
            image_height=int(size[1]),
            camera_matrix=rows(model.K),
            distortion_coefficients=tuple(float(x) for x in np.asarray(model.dist, dtype=float).ravel()),
            T_base_camera=rows(model.T_base_camera),
            time_offset_s=float(time_offset_s),
            reprojection_rms_px=float(reprojection_rms_px),
            views=int(views),
        )


@dataclass(frozen=True)
class CellCalibration:
    """The calibration of every camera of the cell, and when it was made (ISO 8601 ``date``)."""

    cameras: tuple[CameraCalibration, ...]
    date: str

    def camera(self, camera_name: str) -> CameraCalibration:
        for camera in self.cameras:
            if camera.camera_name == camera_name:
                return camera
        raise KeyError(f"no camera {camera_name!r} in the calibration (has {[c.camera_name for c in self.cameras]})")


class _Matrix(msgspec.Struct, forbid_unknown_fields=True):
    rows: int
    cols: int
    data: list[float]


class _Camera(msgspec.Struct, forbid_unknown_fields=True):
    image_width: int
    image_height: int
    camera_name: str
    camera_matrix: _Matrix
    distortion_model: str
    distortion_coefficients: _Matrix
    T_base_camera: _Matrix
    time_offset_s: float
    reprojection_rms_px: float
    views: int
    # ROS camera_info's own fields, written so ROS tools read the block; checked for shape only.
    rectification_matrix: _Matrix | None = None
    projection_matrix: _Matrix | None = None


class _File(msgspec.Struct, forbid_unknown_fields=True):
    version: int
    date: str
    cameras: list[_Camera]


def _matrix(where: str, block: _Matrix, rows: int, cols: int) -> np.ndarray:
    if (block.rows, block.cols) != (rows, cols):
        raise CalibrationFileError(f"{where}: expected {rows}x{cols}, got rows {block.rows}, cols {block.cols}")
    if len(block.data) != rows * cols:
        raise CalibrationFileError(f"{where}.data: expected {rows * cols} numbers, got {len(block.data)}")
    m = np.array(block.data, dtype=float).reshape(rows, cols)
    if not np.all(np.isfinite(m)):
        raise CalibrationFileError(f"{where}.data: expected finite numbers")
    return m


def _camera(where: str, block: _Camera) -> CameraCalibration:
    if block.image_width <= 0 or block.image_height <= 0:
        raise CalibrationFileError(
            f"{where}: image size must be positive, got {block.image_width}x{block.image_height}"
        )
    if block.distortion_model != "plumb_bob":
        raise CalibrationFileError(f"{where}.distortion_model: expected 'plumb_bob', got {block.distortion_model!r}")
    K = _matrix(f"{where}.camera_matrix", block.camera_matrix, 3, 3)
    if K[0, 0] <= 0 or K[1, 1] <= 0 or np.any(K[[1, 2, 2], [0, 0, 1]] != 0) or K[2, 2] != 1:
        raise CalibrationFileError(f"{where}.camera_matrix: not a camera matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]]")
    dist = _matrix(f"{where}.distortion_coefficients", block.distortion_coefficients, 1, 5).ravel()
    T = _matrix(f"{where}.T_base_camera", block.T_base_camera, 4, 4)
    R = T[:3, :3]
    if np.any(T[3] != [0, 0, 0, 1]) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise CalibrationFileError(f"{where}.T_base_camera: not a rigid transform (rotation and translation)")
    if block.rectification_matrix is not None:
        _matrix(f"{where}.rectification_matrix", block.rectification_matrix, 3, 3)
    if block.projection_matrix is not None:
        _matrix(f"{where}.projection_matrix", block.projection_matrix, 3, 4)
    for name in ("time_offset_s", "reprojection_rms_px"):
        if not np.isfinite(getattr(block, name)):
            raise CalibrationFileError(f"{where}.{name}: expected a finite number")
    if block.reprojection_rms_px < 0 or block.views < 0:
        raise CalibrationFileError(f"{where}: reprojection_rms_px and views must be >= 0")
    model = CameraModel(K, dist, T)
    size = (block.image_width, block.image_height)
    return CameraCalibration.from_model(
        block.camera_name, model, size, block.time_offset_s, block.reprojection_rms_px, block.views
    )


def decode_calibration(text: str | bytes, source: str = "<calibration>") -> CellCalibration:
    """The calibration in YAML ``text``; ``source`` names it in errors.

    Raises
    ------
    CalibrationFileError
        If the text is not YAML, misses or adds a field, has a wrong type or a meaningless value
        (``cell.yaml: Expected `float`, got `str` - at `$.cameras[0].camera_matrix.data[2]```).
    """
    try:
        raw = msgspec.yaml.decode(text, type=_File)
    except msgspec.ValidationError as e:
        raise CalibrationFileError(f"{source}: {e}") from None
    except (msgspec.DecodeError, yaml.YAMLError) as e:
        raise CalibrationFileError(f"{source}: not valid YAML: {e}") from None
    if raw.version != CALIBRATION_FORMAT_VERSION:
        raise CalibrationFileError(
            f"{source}: format version {raw.version}, this reader reads {CALIBRATION_FORMAT_VERSION}"
        )
    try:
        datetime.datetime.fromisoformat(raw.date)
    except ValueError:
        raise CalibrationFileError(f"{source}: date: expected ISO 8601, got {raw.date!r}") from None
    cameras = tuple(_camera(f"{source}: cameras[{k}]", block) for k, block in enumerate(raw.cameras))
    names = [c.camera_name for c in cameras]
    if not names or len(set(names)) != len(names):
        raise CalibrationFileError(f"{source}: cameras: expected distinct camera names, got {names}")
    return CellCalibration(cameras, raw.date)


def _block(rows: int, cols: int, data) -> dict:
    return {"rows": rows, "cols": cols, "data": [float(x) for x in np.asarray(data, dtype=float).ravel()]}


def encode_calibration(calibration: CellCalibration) -> str:
    """The calibration as YAML text (floats written exactly, so decoding gives it back)."""
    cameras = []
    for c in calibration.cameras:
        K = np.array(c.camera_matrix)
        cameras.append(
            {
                "image_width": c.image_width,
                "image_height": c.image_height,
                "camera_name": c.camera_name,
                "camera_matrix": _block(3, 3, K),
                "distortion_model": "plumb_bob",
                "distortion_coefficients": _block(1, 5, c.distortion_coefficients),
                "rectification_matrix": _block(3, 3, np.eye(3)),
                "projection_matrix": _block(3, 4, np.column_stack([K, np.zeros(3)])),
                "T_base_camera": _block(4, 4, c.T_base_camera),
                "time_offset_s": float(c.time_offset_s),
                "reprojection_rms_px": float(c.reprojection_rms_px),
                "views": int(c.views),
            }
        )
    document = {"version": CALIBRATION_FORMAT_VERSION, "date": calibration.date, "cameras": cameras}
    header = "# Cell calibration: per camera a ROS camera_info block plus T_base_camera and time offset.\n"
    return header + yaml.safe_dump(document, sort_keys=False, default_flow_style=None, width=120)


def write_calibration(path: str | Path, calibration: CellCalibration) -> None:
    """Write ``calibration`` to ``path`` (YAML)."""
    Path(path).write_text(encode_calibration(calibration), encoding="utf-8")


def read_calibration(path: str | Path) -> CellCalibration:
    """The calibration in the file at ``path``.

    Raises
    ------
    CalibrationFileError
        If the file is missing or unreadable, or ``decode_calibration`` refuses its content.
    """
    path = Path(path)
    try:
        text = path.read_bytes()
    except FileNotFoundError:
        raise CalibrationFileError(f"{path}: no such calibration file") from None
    except OSError as e:
        raise CalibrationFileError(f"{path}: cannot read: {e.strerror}") from None
    return decode_calibration(text, source=str(path))
