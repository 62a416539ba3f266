"""The truth about a run's real cameras, without rendering any: what ``RealCameras`` builds from the
same ``CameraModelConfig`` (their K, pose, lens and delay, and the robot base), ground truth only."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from world_server.cell.as_built import build_cell
from world_server.cell.layout import CAMERA_IDS, CAMERA_K, T_WORLD_BASE, T_WORLD_CAMERA
from world_server.imaging.camera_model import CameraModelConfig, ShutterMode
from world_server.imaging.shutter import ShutterConfig, draw_clocks

__all__ = ["CellTruth", "TrueCamera", "cell_truth"]


@dataclass(frozen=True, eq=False)
class TrueCamera:
    """One camera as built: ``K`` (3, 3) px, ``T_world_camera`` (4, 4), lens ``dist_coeffs`` (5,)
    (OpenCV's plumb bob, zeros with the lens off) and ``time_offset_s``, its delay from an
    exposure's middle to the host's stamp (None with synced shutters, stamped at the exposure)."""

    K: np.ndarray
    T_world_camera: np.ndarray
    dist_coeffs: np.ndarray
    time_offset_s: float | None


@dataclass(frozen=True, eq=False)
class CellTruth:
    """Every camera as built, by id, and the robot base's true pose ``T_world_base`` (4, 4)."""

    cameras: dict[str, TrueCamera]
    T_world_base: np.ndarray


def cell_truth(config: CameraModelConfig) -> CellTruth:
    """The true cameras of a run with real cameras ``config`` (the cell as built or as drawn, the
    lens on or off, free or synced shutters). A camera's delay is its cell's, the same in every run.

    Raises
    ------
    ValueError
        If ``config`` has ideal cameras (the world tells their truth in their ``CameraInfo``).
    """
    if not config.real:
        raise ValueError("the truth of real cameras: ideal cameras' CameraInfo is the truth")
    cell = build_cell(config.cell_seed)
    free = config.shutters is ShutterMode.FREE
    # Drift and delay are drawn per cell seed; the run seed only moves the phase, not needed here.
    clocks = draw_clocks(ShutterConfig(), run_seed=0, cell_seed=config.cell_seed) if free else None
    cameras = {}
    for cam in CAMERA_IDS:
        cameras[cam] = TrueCamera(
            K=cell.K[cam] if config.cell_as_built else CAMERA_K[cam],
            T_world_camera=cell.T_world_camera[cam] if config.cell_as_built else T_WORLD_CAMERA[cam],
            dist_coeffs=cell.dist_coeffs[cam] if config.distortion else np.zeros(5),
            time_offset_s=None if clocks is None else clocks[cam].delay_s,
        )
    return CellTruth(cameras, cell.T_world_base if config.cell_as_built else T_WORLD_BASE)
