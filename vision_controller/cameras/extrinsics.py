"""Camera poses relative to the robot base from a robot-held target, refined jointly by bundle adjustment.

The target (the ball in the gripper, or a marker) sits at ``p_flange_target`` on the flange; the
robot reports ``T_base_flange`` at each stop and each camera sees the target's centroid there. See
docs/calibration.md for the procedure and the parameters this refines.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from vision_controller.cameras.intrinsics import INTRINSIC_NAMES, IntrinsicsResult, undistort_px

__all__ = [
    "CATCH_REGION_WORLD_M",
    "CameraModel",
    "ExtrinsicsResult",
    "FlangePlan",
    "calibrate_extrinsics",
    "initial_pose",
    "plan_flange_poses",
    "project_px",
    "target_points",
]

_log = logging.getLogger(__name__)

# Where balls are caught, world frame (min corner, max corner), metres: both windows' crossings at
# X_P = -3 m with 0.2 m of depth either side.
CATCH_REGION_WORLD_M = ((-3.2, -0.6, 0.4), (-2.8, 0.4, 1.2))

_POSE_NAMES = ("rx", "ry", "rz", "tx", "ty", "tz")  # T_camera_base as a rotation vector and translation
_PER_CAMERA = len(INTRINSIC_NAMES) + len(_POSE_NAMES)


@dataclass(frozen=True, eq=False)
class CameraModel:
    """A camera as the calibration knows it: ``K`` (3, 3), plumb-bob ``dist`` (5,), ``T_base_camera`` (4, 4)."""

    K: np.ndarray
    dist: np.ndarray
    T_base_camera: np.ndarray


def project_px(camera: CameraModel, p_base: np.ndarray) -> np.ndarray:
    """Pixels (N, 2) of base-frame points ``p_base`` (N, 3) through ``camera``; NaN rows behind it."""
    return _project(_camera_params(camera), np.asarray(p_base, dtype=float))


def target_points(T_base_flange: np.ndarray, p_flange_target: np.ndarray) -> np.ndarray:
    """The target's base-frame position (N, 3) at each flange pose of ``T_base_flange`` (N, 4, 4)."""
    T = np.asarray(T_base_flange, dtype=float)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"T_base_flange: expected shape (N, 4, 4), got {T.shape}")
    return T[:, :3, :3] @ np.asarray(p_flange_target, dtype=float) + T[:, :3, 3]


def _camera_params(camera: CameraModel) -> np.ndarray:
    K = np.asarray(camera.K, dtype=float)
    T_camera_base = np.linalg.inv(np.asarray(camera.T_base_camera, dtype=float))
    rvec = cv2.Rodrigues(T_camera_base[:3, :3])[0].ravel()
    intrinsics = [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *np.asarray(camera.dist, dtype=float).ravel()[:5]]
    return np.concatenate([intrinsics, rvec, T_camera_base[:3, 3]])


def _camera_model(params: np.ndarray) -> CameraModel:
    fx, fy, cx, cy = params[:4]
    T_camera_base = np.eye(4)
    T_camera_base[:3, :3] = cv2.Rodrigues(params[9:12])[0]
    T_camera_base[:3, 3] = params[12:15]
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return CameraModel(K, params[4:9].copy(), np.linalg.inv(T_camera_base))


def _rotate(rvec: np.ndarray, p: np.ndarray) -> np.ndarray:
    # Rodrigues' formula in numpy, so finite differences see a smooth function of the rotation vector.
    angle = np.linalg.norm(rvec)
    if angle < 1e-12:
        return p + np.cross(rvec, p)
    k = rvec / angle
    return p * np.cos(angle) + np.cross(k, p) * np.sin(angle) + np.outer(p @ k, k) * (1.0 - np.cos(angle))


def _project(params: np.ndarray, p_base: np.ndarray) -> np.ndarray:
    fx, fy, cx, cy, k1, k2, p1, p2, k3 = params[:9]
    p = _rotate(params[9:12], p_base) + params[12:15]
    z = np.where(p[:, 2] > 0.0, p[:, 2], np.nan)
    x, y = p[:, 0] / z, p[:, 1] / z
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.column_stack([fx * xd + cx, fy * yd + cy])


def initial_pose(p_base: np.ndarray, uv: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """``T_base_camera`` from base-frame points (N, 3) and their pixels (N, 2) by PnP (SQPnP, then LM).

    Raises
    ------
    ValueError
        If fewer than 6 points are given or their shapes differ.
    """
    p_base = np.asarray(p_base, dtype=float)
    uv = np.asarray(uv, dtype=float)
    if p_base.ndim != 2 or p_base.shape[1] != 3 or uv.shape != (p_base.shape[0], 2):
        raise ValueError(f"p_base (N, 3) and uv (N, 2) expected, got {p_base.shape} and {uv.shape}")
    if p_base.shape[0] < 6:
        raise ValueError(f"PnP needs at least 6 points, got {p_base.shape[0]}")
    K = np.asarray(K, dtype=float)
    uv_ideal = undistort_px(uv, K, dist)
    ok, rvec, tvec = cv2.solvePnP(p_base, uv_ideal, K, None, flags=cv2.SOLVEPNP_SQPNP)
    ok, rvec, tvec = cv2.solvePnP(p_base, uv_ideal, K, None, rvec, tvec, True, flags=cv2.SOLVEPNP_ITERATIVE)
    T_camera_base = np.eye(4)
    T_camera_base[:3, :3] = cv2.Rodrigues(rvec)[0]
    T_camera_base[:3, 3] = tvec.ravel()
    return np.linalg.inv(T_camera_base)


@dataclass(frozen=True, eq=False)
class ExtrinsicsResult:
    """The jointly refined cell.

    Attributes
    ----------
    cameras : dict of str to CameraModel
        Intrinsics, distortion and ``T_base_camera`` per camera id.
    p_flange_target : ndarray, shape (3,)
        The target's position on the flange (metres, flange frame).
    rms_px : dict of str to float
        RMS reprojection error of the target per camera.
    parameter_names : tuple of str
        ``"cam2.fx"``, ..., ``"cam2.tz"`` (``T_camera_base`` as rotation vector and translation),
        the other cameras likewise, then ``"target.x"``, ``"target.y"``, ``"target.z"``.
    covariance : ndarray, shape (P, P)
        Of the parameters in that order, from the Jacobian at the solution, scaled by the residuals.
    """

    cameras: dict[str, CameraModel]
    p_flange_target: np.ndarray
    rms_px: dict[str, float]
    parameter_names: tuple[str, ...]
    covariance: np.ndarray

    @property
    def std(self) -> dict[str, float]:
        """One standard deviation per parameter name."""
        return dict(zip(self.parameter_names, np.sqrt(np.diag(self.covariance)).tolist()))


def calibrate_extrinsics(
    T_base_flange: np.ndarray,
    uv: Mapping[str, np.ndarray],
    intrinsics: Mapping[str, IntrinsicsResult],
    p_flange_target: np.ndarray,
    sigma_px: float = 0.3,
    sigma_target_m: float = 1e-3,
    loss: str = "soft_l1",
) -> ExtrinsicsResult:
    """Every camera's pose, then one joint refinement of the cell by bundle adjustment.

    Each camera's pose starts from PnP of the target's nominal base positions against its
    undistorted pixels; ``scipy.optimize.least_squares`` with a robust ``loss`` then refines all
    cameras' intrinsics, distortion and poses and the target's position on the flange together,
    held to the board calibration by its covariance and to the drawing's target position
    by ``sigma_target_m``. Residuals are whitened (pixel residuals by ``sigma_px``), so the robust
    loss turns linear beyond ~3 sigma.

    Parameters
    ----------
    T_base_flange : array-like, shape (N, 4, 4)
        The flange poses the robot reported at the stops.
    uv : mapping of camera id to array-like, shape (N, 2)
        The target's centroid in each camera at each stop; NaN rows where it was not seen.
    intrinsics : mapping of camera id to IntrinsicsResult
        The board calibration of each camera of ``uv``.
    p_flange_target : array-like, shape (3,)
        The target's position on the flange from its drawing (metres).

    Raises
    ------
    ValueError
        If shapes disagree, a camera of ``uv`` has no intrinsics, or a camera saw fewer than 6 stops.
    """
    T_base_flange = np.asarray(T_base_flange, dtype=float)
    p0 = np.asarray(p_flange_target, dtype=float)
    if p0.shape != (3,):
        raise ValueError(f"p_flange_target: expected shape (3,), got {p0.shape}")
    p_base0 = target_points(T_base_flange, p0)
    cams = tuple(uv)
    obs = {}
    for cam in cams:
        if cam not in intrinsics:
            raise ValueError(f"camera {cam!r} has observations but no intrinsics")
        uv_cam = np.asarray(uv[cam], dtype=float)
        if uv_cam.shape != (len(T_base_flange), 2):
            raise ValueError(f"uv[{cam!r}]: expected shape ({len(T_base_flange)}, 2), got {uv_cam.shape}")
        seen = np.all(np.isfinite(uv_cam), axis=1)
        if np.count_nonzero(seen) < 6:
            raise ValueError(f"camera {cam!r} saw the target at {np.count_nonzero(seen)} stops, at least 6 needed")
        obs[cam] = (seen, uv_cam[seen])

    x0, prior_whiten = [], []
    for cam in cams:
        intr = intrinsics[cam]
        T0 = initial_pose(p_base0[obs[cam][0]], obs[cam][1], intr.K, intr.dist)
        x0.append(_camera_params(CameraModel(intr.K, intr.dist, T0)))
        # r = L^T (x - x0) with L L^T = inverse covariance, so r . r is the Mahalanobis distance.
        prior_whiten.append(np.linalg.cholesky(np.linalg.inv(intr.covariance)).T)
    x0 = np.concatenate([*x0, p0])
    intrinsic_prior = [x0[c * _PER_CAMERA : c * _PER_CAMERA + 9] for c in range(len(cams))]

    def residuals(x: np.ndarray) -> np.ndarray:
        p_base = target_points(T_base_flange, x[-3:])
        out = []
        for c, cam in enumerate(cams):
            seen, uv_seen = obs[cam]
            params = x[c * _PER_CAMERA : (c + 1) * _PER_CAMERA]
            predicted = _project(params, p_base[seen])
            out.append(np.nan_to_num((predicted - uv_seen).ravel() / sigma_px, nan=1e6))
            out.append(prior_whiten[c] @ (params[:9] - intrinsic_prior[c]))
        out.append((x[-3:] - p0) / sigma_target_m)
        return np.concatenate(out)

    from scipy.optimize import least_squares  # here: it costs every controller ~0.5 s of start-up

    fit = least_squares(residuals, x0, loss=loss, f_scale=3.0, x_scale="jac", method="trf", xtol=1e-12, ftol=1e-12)
    _log.debug("bundle adjustment: %d evaluations, %s", fit.nfev, fit.message)
    J = fit.jac
    dof = max(J.shape[0] - J.shape[1], 1)
    covariance = np.linalg.pinv(J.T @ J) * (2.0 * fit.cost / dof)
    p_base = target_points(T_base_flange, fit.x[-3:])
    cameras, rms = {}, {}
    for c, cam in enumerate(cams):
        params = fit.x[c * _PER_CAMERA : (c + 1) * _PER_CAMERA]
        cameras[cam] = _camera_model(params)
        seen, uv_seen = obs[cam]
        rms[cam] = float(np.sqrt(np.mean(np.sum((_project(params, p_base[seen]) - uv_seen) ** 2, axis=1))))
    names = tuple(f"{cam}.{n}" for cam in cams for n in (*INTRINSIC_NAMES, *_POSE_NAMES))
    return ExtrinsicsResult(cameras, fit.x[-3:].copy(), rms, (*names, "target.x", "target.y", "target.z"), covariance)


@dataclass(frozen=True, eq=False)
class FlangePlan:
    """Flange poses to visit, and how many drawn poses were skipped (not seen or not reachable)."""

    T_base_flange: tuple[np.ndarray, ...]
    skipped: int


def plan_flange_poses(
    n: int,
    seed: int,
    cameras: Mapping[str, CameraModel],
    size: tuple[int, int],
    T_world_base: np.ndarray,
    R_base_flange: np.ndarray | Callable[[np.ndarray], np.ndarray],
    p_flange_target: np.ndarray,
    reachable: Callable[[np.ndarray], bool],
    region_world_m: Sequence[Sequence[float]] = CATCH_REGION_WORLD_M,
    max_turn_deg: float = 30.0,
    margin_px: float = 10.0,
    turn_axis_weights: Sequence[float] = (1.0, 1.0, 1.0),
) -> FlangePlan:
    """``n`` seeded flange poses whose target spreads over the catch region in view of every camera.

    Target points are drawn over a jittered grid of ``region_world_m``; the flange is turned up to
    ``max_turn_deg`` about a random axis from ``R_base_flange`` (the turns make the target's place on
    the flange observable). ``R_base_flange`` may be a function of the target's base position
    (e.g. facing the cameras); ``turn_axis_weights`` scale the random axis's flange-frame
    components (0: no turn about that axis). A pose is kept when the target projects ``margin_px`` inside every
    nominal camera's image and ``reachable(T_base_flange)`` holds; skipped ones are logged (debug)
    and counted. Drawing stops after ``20 n`` skips, so the plan may hold fewer than ``n`` poses.
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    rng = np.random.default_rng(seed)
    lo, hi = (np.asarray(b, dtype=float) for b in region_world_m)
    T_base_world = np.linalg.inv(np.asarray(T_world_base, dtype=float))
    p_target = np.asarray(p_flange_target, dtype=float)
    width, height = size
    cells = max(int(np.ceil(n ** (1.0 / 3.0))), 1)
    poses: list[np.ndarray] = []
    skipped = 0
    while len(poses) < n and skipped <= 20 * n:
        k = len(poses) + skipped
        cell = np.array([k % cells, (k // cells) % cells, (k // cells**2) % cells])
        p_world = lo + (cell + rng.uniform(size=3)) / cells * (hi - lo)
        p_base = T_base_world[:3, :3] @ p_world + T_base_world[:3, 3]
        axis = rng.normal(size=3) * np.asarray(turn_axis_weights, dtype=float)
        turn = np.deg2rad(max_turn_deg) * rng.uniform() * axis / max(np.linalg.norm(axis), 1e-12)
        R = R_base_flange(p_base) if callable(R_base_flange) else R_base_flange
        T = np.eye(4)
        T[:3, :3] = np.asarray(R, dtype=float) @ cv2.Rodrigues(turn)[0]
        T[:3, 3] = p_base - T[:3, :3] @ p_target
        seen = True
        for cam, camera in cameras.items():
            u, v = project_px(camera, p_base[None])[0]
            if not (margin_px <= u <= width - 1 - margin_px and margin_px <= v <= height - 1 - margin_px):
                _log.debug("calibration pose skipped: target at %s (base) not in view of %s", np.round(p_base, 3), cam)
                seen = False
                break
        if seen and not reachable(T):
            _log.debug("calibration pose skipped: flange at %s (base) not reachable", np.round(T[:3, 3], 3))
            seen = False
        if seen:
            poses.append(T)
        else:
            skipped += 1
    _log.info(
        "calibration plan: %d flange poses, %d drawn poses skipped (not seen or not reachable)", len(poses), skipped
    )
    return FlangePlan(tuple(poses), skipped)
