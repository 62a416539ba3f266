"""A camera's time offset against the robot's clock, from the target's image motion during robot moves.

A frame stamped ``t_stamp`` was exposed at ``t_stamp - offset_s`` in the robot's clock; the
offset is the shift that lines the target's centroids up with its reported trajectory projected
through the calibrated camera. See docs/calibration.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vision_controller.cameras.extrinsics import CameraModel, project_px

__all__ = ["MIN_FRAMES", "TimeOffsetResult", "estimate_time_offset"]

MIN_FRAMES = 10
_MIN_SPEED_PX_S = 5.0  # below this the target barely moved across the image: nothing to time against


@dataclass(frozen=True)
class TimeOffsetResult:
    """``offset_s``: exposure time = stamp - offset, robot clock; ``std_s`` its standard deviation;
    ``rms_px`` the residual at the offset; ``frames`` how many frames were used."""

    offset_s: float
    std_s: float
    rms_px: float
    frames: int


def estimate_time_offset(
    t_stamp_s: np.ndarray,
    uv: np.ndarray,
    t_robot_s: np.ndarray,
    p_base: np.ndarray,
    camera: CameraModel,
    search_s: tuple[float, float] = (-0.1, 0.2),
    step_s: float = 1e-3,
    fit_pixel_bias: bool = True,
) -> TimeOffsetResult | None:
    """The offset between a camera's stamps and the robot's clock.

    The robot's reported target positions are interpolated by a cubic spline, shifted by each
    candidate offset, projected through ``camera`` and compared with the centroids; a grid search
    over ``search_s`` in ``step_s`` steps finds the basin, a bounded scalar search the minimum, and
    the curvature of the residual its standard deviation. With ``fit_pixel_bias`` a constant pixel
    shift (a small calibration error) is removed at every candidate, so it cannot pose as a delay.

    Parameters
    ----------
    t_stamp_s : array-like, shape (K,)
        The frames' stamps (s).
    uv : array-like, shape (K, 2)
        The target's centroid per frame; NaN rows where it was not seen.
    t_robot_s : array-like, shape (J,)
        Strictly increasing times of the robot's reports (s, robot clock).
    p_base : array-like, shape (J, 3)
        The target's base-frame position at each report (from the reported flange pose).
    camera : CameraModel
        The calibrated camera.

    Returns
    -------
    TimeOffsetResult, or None
        None when fewer than ``MIN_FRAMES`` frames fall within the robot's reports for every
        candidate offset or the target did not move across the image.

    Raises
    ------
    ValueError
        If shapes disagree, the robot's times are not strictly increasing, or the search is empty.
    """
    t_stamp_s = np.asarray(t_stamp_s, dtype=float)
    uv = np.asarray(uv, dtype=float)
    t_robot_s = np.asarray(t_robot_s, dtype=float)
    p_base = np.asarray(p_base, dtype=float)
    if t_stamp_s.ndim != 1 or uv.shape != (t_stamp_s.shape[0], 2):
        raise ValueError(f"t_stamp_s (K,) and uv (K, 2) expected, got {t_stamp_s.shape} and {uv.shape}")
    if t_robot_s.ndim != 1 or p_base.shape != (t_robot_s.shape[0], 3) or t_robot_s.shape[0] < 4:
        raise ValueError(
            f"t_robot_s (J,) and p_base (J, 3) with J >= 4 expected, got {t_robot_s.shape}, {p_base.shape}"
        )
    if np.any(np.diff(t_robot_s) <= 0.0):
        raise ValueError("t_robot_s: expected strictly increasing times")
    lo, hi = search_s
    if not (lo < hi and step_s > 0.0):
        raise ValueError(f"search_s must be (low, high) with low < high and step_s > 0, got {search_s}, {step_s}")
    # Imported here: scipy.interpolate and .optimize cost every controller ~0.5 s of start-up.
    from scipy.interpolate import CubicSpline
    from scipy.optimize import minimize_scalar

    trajectory = CubicSpline(t_robot_s, p_base)
    # Frames inside the robot's reports for every candidate offset, so each candidate sees the same frames.
    keep = np.all(np.isfinite(uv), axis=1) & (t_stamp_s - hi >= t_robot_s[0]) & (t_stamp_s - lo <= t_robot_s[-1])
    t_keep, uv_keep = t_stamp_s[keep], uv[keep]
    if t_keep.shape[0] < MIN_FRAMES:
        return None

    def residual(offset_s: float) -> np.ndarray:
        r = uv_keep - project_px(camera, trajectory(t_keep - offset_s))
        return r - r.mean(axis=0) if fit_pixel_bias else r

    def cost(offset_s: float) -> float:
        return float(np.mean(np.sum(residual(offset_s) ** 2, axis=1)))

    grid = np.arange(lo, hi + 0.5 * step_s, step_s)
    best = grid[int(np.argmin([cost(o) for o in grid]))]
    fit = minimize_scalar(cost, bounds=(best - step_s, best + step_s), method="bounded", options={"xatol": 1e-7})
    offset_s = float(fit.x)
    r = residual(offset_s)
    # d residual / d offset is the image velocity (with the bias removed as in the fit).
    h = 1e-4
    velocity = (residual(offset_s + h) - residual(offset_s - h)) / (2.0 * h)
    speed_px_s = np.linalg.norm(velocity, axis=1)
    if np.max(speed_px_s) < _MIN_SPEED_PX_S:
        return None
    dof = max(r.size - 1 - (2 if fit_pixel_bias else 0), 1)
    sigma2 = float(np.sum(r**2)) / dof
    std_s = float(np.sqrt(sigma2 / np.sum(velocity**2)))
    return TimeOffsetResult(offset_s, std_s, float(np.sqrt(np.mean(np.sum(r**2, axis=1)))), int(t_keep.shape[0]))
