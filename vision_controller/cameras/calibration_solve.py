"""From what the calibration gathered to the cell's calibration: intrinsics from each camera's board
views, the cameras against the robot by bundle adjustment of the stops, time offsets from the timing
moves, all in one ``CellCalibration`` (docs/calibration.md)."""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from vision_controller.arm.kinematics import forward_many
from vision_controller.arm.model import ArmGeometry
from vision_controller.cameras.calibration_file import CameraCalibration, CellCalibration
from vision_controller.cameras.calibration_walk import StopRecord, TimingRecord
from vision_controller.cameras.extrinsics import CameraModel, ExtrinsicsResult, calibrate_extrinsics, target_points
from vision_controller.cameras.intrinsics import (
    MIN_CORNERS,
    CornerView,
    IntrinsicsResult,
    calibrate_intrinsics,
    check_view,
    detect_charuco,
)
from vision_controller.cameras.time_offset import TimeOffsetResult, estimate_time_offset

__all__ = [
    "BoardCalibration",
    "CalibrationFailed",
    "CellResult",
    "board_rms_px",
    "calibrate_board",
    "centroid_sigma_px",
    "solve_calibration",
    "timing_offsets",
]

_log = logging.getLogger(__name__)

_MIN_SIGMA_PX = 0.01  # a floor for the centroid noise the stops' scatter shows (a perfect render has none)


class CalibrationFailed(ValueError):
    """What was gathered does not calibrate the cell; the message says what is missing."""


@dataclass(frozen=True, eq=False)
class BoardCalibration:
    """One camera's board step: its intrinsics, the views used, and the views refused (index, why)."""

    intrinsics: IntrinsicsResult
    views: tuple[CornerView, ...]
    refused: tuple[tuple[int, str], ...]


def calibrate_board(
    images: Sequence[np.ndarray],
    board: cv2.aruco.CharucoBoard,
    size: tuple[int, int],
    K_guess: np.ndarray | None = None,
    min_corners: int = MIN_CORNERS,
) -> BoardCalibration:
    """Corners of ``board`` detected in each image, the views ``check_view`` refuses set aside
    (logged), the intrinsics from the rest with k3 held at 0 (small lenses; free, it trades against
    k2 where the views reach no image corner and bends the corners by up to ~0.9 px).

    Raises
    ------
    CalibrationFailed
        If fewer than three views can be used.
    """
    views, refused = [], []
    for k, image in enumerate(images):
        view = detect_charuco(image, board)
        reason = check_view(view, min_corners)
        if reason is None:
            views.append(view)
        else:
            _log.info("board view %d refused: %s", k, reason)
            refused.append((k, reason))
    if len(views) < 3:
        raise CalibrationFailed(f"{len(views)} of {len(images)} board views usable, at least 3 needed")
    intrinsics = calibrate_intrinsics(views, size, K_guess, min_corners, fix_k3=True)
    return BoardCalibration(intrinsics, tuple(views), tuple(refused))


def board_rms_px(views: Sequence[CornerView], K: np.ndarray, dist: np.ndarray) -> float:
    """The board corners' RMS reprojection error through intrinsics ``K``, ``dist``, each view's
    board pose fitted again to them (PnP): how well the final lens model explains the board."""
    squared, count = 0.0, 0
    for view in views:
        ok, rvec, tvec = cv2.solvePnP(view.p_board, view.uv, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
        uv, _ = cv2.projectPoints(view.p_board, rvec, tvec, K, dist)
        squared += float(np.sum((uv.reshape(-1, 2) - view.uv) ** 2))
        count += view.count
    return float(np.sqrt(squared / max(count, 1)))


def centroid_sigma_px(stops: Sequence[StopRecord], cam: str) -> float | None:
    """One frame's centroid noise in camera ``cam`` (per axis, px), pooled from the scatter of
    the frames about their mean at each stop; None without a stop of two frames."""
    squared, dof = 0.0, 0
    for stop in stops:
        frames = stop.uv_frames.get(cam)
        if frames is None or len(frames) < max(stop.min_seen, 2):
            continue
        squared += float(np.sum((frames - frames.mean(axis=0)) ** 2))
        dof += 2 * (len(frames) - 1)
    return float(np.sqrt(squared / dof)) if dof else None


def timing_offsets(
    timing: TimingRecord, cameras: Mapping[str, CameraModel], geometry: ArmGeometry, p_tool_target
) -> dict[str, TimeOffsetResult | None]:
    """Each camera's time offset from the timing moves (``estimate_time_offset``), the target's
    positions from the reported joints by the arm's kinematics with the target at ``p_tool_target``;
    None for a camera whose offset cannot be found.

    Early, with the board's intrinsics and the drawing's poses, the offsets are good to a
    millisecond or so (the fit removes a constant pixel shift): enough to know when a stop's
    frames were exposed. With the final calibration they are the result.
    """
    if len(timing.t_robot_s) < 4:
        return dict.fromkeys(cameras)
    p_base = target_points(forward_many(geometry, timing.q_robot), p_tool_target)
    return {
        cam: estimate_time_offset(timing.t_stamp_s[cam], timing.uv[cam], timing.t_robot_s, p_base, camera)
        for cam, camera in cameras.items()
    }


@dataclass(frozen=True, eq=False)
class CellResult:
    """The calibration and how it came about.

    Attributes
    ----------
    calibration : CellCalibration
        What the file holds.
    extrinsics : ExtrinsicsResult
        The bundle adjustment (its ``std`` per parameter, ``rms_px`` per camera on the stops).
    time_offsets : dict of str to TimeOffsetResult
    boards : dict of str to BoardCalibration
    stops_seen : dict of str to int
        Stops each camera saw the target at.
    sigma_px : float
        The noise of a stop's mean centroid the bundle adjustment weighted the stops with.
    """

    calibration: CellCalibration
    extrinsics: ExtrinsicsResult
    time_offsets: dict[str, TimeOffsetResult]
    boards: dict[str, BoardCalibration]
    stops_seen: dict[str, int]
    sigma_px: float


def solve_calibration(
    *,
    boards: Mapping[str, BoardCalibration],
    stops: Sequence[StopRecord],
    timing: TimingRecord,
    geometry: ArmGeometry,
    p_tool_target,
    size: tuple[int, int],
    date: str,
) -> CellResult:
    """The cell's calibration from the board steps, the stops and the timing moves.

    The stops' mean centroids are weighted by their noise (``centroid_sigma_px`` over the frames
    averaged, per camera, the larger); when the bundle adjustment's residual shows more than twice
    that noise (a model error the scatter cannot show) it is run again weighted by its residual.
    Each camera's time offset is then fitted against the reported joints' target positions with
    the refined target mount and the calibrated camera (``timing_offsets``).

    Parameters
    ----------
    boards : mapping of camera id to BoardCalibration
    stops : sequence of StopRecord
    timing : TimingRecord
    geometry : ArmGeometry
        The arm's kinematics, for the target's positions during the timing moves.
    p_tool_target : array-like, shape (3,)
        The target on the tool by its drawing (m): the bundle adjustment's start and prior.
    size : (width, height) in pixels
    date : str
        ISO 8601, for the file.

    Raises
    ------
    CalibrationFailed
        If a camera saw too few stops or its time offset cannot be found.
    """
    cams = tuple(boards)
    if not stops:
        raise CalibrationFailed("no stop was recorded")
    T_base_tool = np.array([s.T_base_tool for s in stops])
    uv = {cam: np.array([s.uv(cam) for s in stops]) for cam in cams}
    stops_seen = {cam: int(np.count_nonzero(np.all(np.isfinite(uv[cam]), axis=1))) for cam in cams}
    frames = np.mean([len(f) for s in stops for f in s.uv_frames.values() if len(f) >= s.min_seen] or [1])
    sigmas = [sigma for cam in cams if (sigma := centroid_sigma_px(stops, cam)) is not None]
    sigma_px = max(max(sigmas, default=0.3) / np.sqrt(frames), _MIN_SIGMA_PX)
    intrinsics = {cam: boards[cam].intrinsics for cam in cams}
    try:
        result = calibrate_extrinsics(T_base_tool, uv, intrinsics, p_tool_target, sigma_px=sigma_px)
        worst_px = max(result.rms_px.values()) / np.sqrt(2.0)  # per axis, as sigma_px
        if worst_px > 2.0 * sigma_px:
            _log.info("stops' residual %.3f px per axis, their scatter %.3f px: weighted again", worst_px, sigma_px)
            sigma_px = float(worst_px)
            result = calibrate_extrinsics(T_base_tool, uv, intrinsics, p_tool_target, sigma_px=sigma_px)
    except ValueError as exc:
        raise CalibrationFailed(f"the cameras against the robot: {exc}") from exc
    offsets = timing_offsets(timing, result.cameras, geometry, result.p_flange_target)
    for cam, offset in offsets.items():
        if offset is None:
            raise CalibrationFailed(
                f"no time offset for {cam}: too few frames of the timing moves, or the target barely moved in them"
            )
    cameras = []
    for cam in cams:
        model: CameraModel = result.cameras[cam]
        rms = board_rms_px(boards[cam].views, model.K, model.dist)
        views = len(boards[cam].views)
        cameras.append(CameraCalibration.from_model(cam, model, size, offsets[cam].offset_s, rms, views))
    return CellResult(CellCalibration(tuple(cameras), date), result, offsets, dict(boards), stops_seen, float(sigma_px))
