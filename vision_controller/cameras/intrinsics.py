"""A camera's intrinsics and plumb-bob distortion from ChArUco board views (docs/calibration.md).

Pixels are (column, row) with row 0 at the top; the distortion is OpenCV's plumb bob
(k1, k2, p1, p2, k3); board frames are OpenCV's (origin at the board's top-left corner, z into it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = [
    "INTRINSIC_NAMES",
    "MIN_CORNERS",
    "CornerView",
    "IntrinsicsResult",
    "calibrate_intrinsics",
    "check_view",
    "detect_charuco",
    "undistort_px",
]

_FIXED_INFORMATION = 1e12  # 1 / the variance of a coefficient held fixed (its std 1e-6)
MIN_CORNERS = 6  # a homography per view needs 4 points; two more keep a bad view from passing
INTRINSIC_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")


@dataclass(frozen=True, eq=False)
class CornerView:
    """The ChArUco corners found in one image.

    Attributes
    ----------
    ids : ndarray of int, shape (N,)
        Corner ids of the board.
    uv : ndarray, shape (N, 2)
        Their pixels (column, row).
    p_board : ndarray, shape (N, 3)
        Their positions on the board (metres, board frame).
    """

    ids: np.ndarray
    uv: np.ndarray
    p_board: np.ndarray

    @property
    def count(self) -> int:
        return int(self.ids.shape[0])


@dataclass(frozen=True, eq=False)
class IntrinsicsResult:
    """One camera's calibration from board views.

    Attributes
    ----------
    K : ndarray, shape (3, 3)
    dist : ndarray, shape (5,)
        Plumb bob (k1, k2, p1, p2, k3).
    rms_px : float
        RMS reprojection error over all corners.
    covariance : ndarray, shape (9, 9)
        Of ``INTRINSIC_NAMES`` (fx, fy, cx, cy, k1, k2, p1, p2, k3), the board poses marginalised
        out; the fit's residuals set its scale.
    T_camera_board : tuple of ndarray, shape (4, 4)
        The board's pose in each view.
    per_view_rms_px : ndarray, shape (V,)
    """

    K: np.ndarray
    dist: np.ndarray
    rms_px: float
    covariance: np.ndarray
    T_camera_board: tuple[np.ndarray, ...]
    per_view_rms_px: np.ndarray

    @property
    def views(self) -> int:
        return len(self.T_camera_board)

    @property
    def std(self) -> np.ndarray:
        """Standard deviations of ``INTRINSIC_NAMES``, shape (9,)."""
        return np.sqrt(np.diag(self.covariance))


def _gray(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
        raise ValueError(f"image: expected uint8 of shape (H, W) or (H, W, 3), got {image.dtype} {image.shape}")
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image


def detect_charuco(image: np.ndarray, board: cv2.aruco.CharucoBoard) -> CornerView:
    """The ChArUco corners of ``board`` in ``image`` (grey or RGB, uint8), refined to sub-pixel.

    Returns a view with whatever was found, possibly no corner; ``check_view`` says whether it can
    be used.
    """
    gray = _gray(image)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray)
    if ids is None or len(ids) == 0:
        return CornerView(np.zeros(0, dtype=int), np.zeros((0, 2)), np.zeros((0, 3)))
    ids = ids.ravel().astype(int)
    p_board = board.getChessboardCorners().astype(float)[ids]
    return CornerView(ids, corners.reshape(-1, 2).astype(float), p_board)


def check_view(view: CornerView, min_corners: int = MIN_CORNERS) -> str | None:
    """Why ``view`` cannot be used for calibration, or None when it can.

    A view needs ``min_corners`` corners, not all on one line of the board (a line gives no
    homography).
    """
    if view.count < min_corners:
        return f"{view.count} ChArUco corners found, at least {min_corners} needed"
    centred = view.p_board[:, :2] - view.p_board[:, :2].mean(axis=0)
    if np.linalg.svd(centred, compute_uv=False)[1] < 1e-6:
        return f"its {view.count} ChArUco corners lie on one line of the board"
    return None


def _pose(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=float))[0]
    T[:3, 3] = np.asarray(tvec, dtype=float).ravel()
    return T


def calibrate_intrinsics(
    views: Sequence[CornerView],
    size: tuple[int, int],
    K_guess: np.ndarray | None = None,
    min_corners: int = MIN_CORNERS,
    fix_k3: bool = False,
) -> IntrinsicsResult:
    """K and plumb-bob distortion from board views, through ``cv2.calibrateCameraExtended``.

    Parameters
    ----------
    views : sequence of CornerView
        At least three usable views (``check_view``) at varied poses.
    size : (width, height) in pixels
    K_guess : array-like, shape (3, 3), optional
        A starting camera matrix (e.g. the datasheet's); else OpenCV's own start.
    min_corners : int
    fix_k3 : bool
        Hold k3 at 0 (``cv2.CALIB_FIX_K3``, ROS camera_calibration's default for lenses that are not
        wide-angle); the covariance then pins it too, so a refinement held to it leaves it at 0.

    Raises
    ------
    ValueError
        If fewer than three views are given or a view is refused by ``check_view``
        (``view 4 refused: 3 ChArUco corners found, at least 6 needed``).
    """
    if len(views) < 3:
        raise ValueError(f"need at least 3 board views, got {len(views)}")
    for k, view in enumerate(views):
        reason = check_view(view, min_corners)
        if reason is not None:
            raise ValueError(f"view {k} refused: {reason}")
    object_points = [v.p_board.astype(np.float32) for v in views]
    image_points = [v.uv.reshape(-1, 1, 2).astype(np.float32) for v in views]
    flags = 0
    K0 = np.eye(3)
    if K_guess is not None:
        K0 = np.array(K_guess, dtype=float)
        if K0.shape != (3, 3):
            raise ValueError(f"K_guess: expected a 3x3 camera matrix, got shape {K0.shape}")
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
    if fix_k3:
        flags |= cv2.CALIB_FIX_K3
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    rms, K, dist, rvecs, tvecs, _, _, per_view = cv2.calibrateCameraExtended(
        object_points, image_points, tuple(size), K0, np.zeros(5), flags=flags, criteria=criteria
    )
    dist = np.asarray(dist, dtype=float).ravel()[:5]
    return IntrinsicsResult(
        K=np.asarray(K, dtype=float),
        dist=dist,
        rms_px=float(rms),
        covariance=_intrinsic_covariance(views, K, dist, rvecs, tvecs, fix_k3),
        T_camera_board=tuple(_pose(r, t) for r, t in zip(rvecs, tvecs)),
        per_view_rms_px=np.asarray(per_view, dtype=float).ravel(),
    )


def _intrinsic_covariance(views, K, dist, rvecs, tvecs, fix_k3: bool = False) -> np.ndarray:
    """The intrinsics' full covariance, board poses marginalised out (Schur complement).

    OpenCV gives only standard deviations; a later refinement held to the board calibration needs
    the correlations too (focal length against distortion, principal point against decentering),
    or it drifts along the directions the board pinned as a combination but not one by one.
    """
    information = np.zeros((9, 9))
    squared, count = 0.0, 0
    for view, rvec, tvec in zip(views, rvecs, tvecs):
        uv, J = cv2.projectPoints(view.p_board, rvec, tvec, K, dist)
        J_pose, J_intr = J[:, :6], J[:, 6:15]  # columns: rvec, tvec, fx, fy, cx, cy, k1, k2, p1, p2, k3
        A = J_intr.T @ J_intr
        B = J_intr.T @ J_pose
        information += A - B @ np.linalg.solve(J_pose.T @ J_pose, B.T)
        squared += float(np.sum((uv.reshape(-1, 2) - view.uv) ** 2))
        count += view.uv.size
    free = 8 if fix_k3 else 9
    sigma2 = squared / max(count - free - 6 * len(views), 1)
    if fix_k3:
        information[8, :] = information[:, 8] = 0.0
        information[8, 8] = sigma2 * _FIXED_INFORMATION  # k3 known to be 0: variance 1 / _FIXED_INFORMATION
    return np.linalg.inv(information) * sigma2


def undistort_px(uv: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Pixels ``uv`` (N, 2) of a camera ``K``, ``dist`` as the ideal pinhole ``K`` would see them.

    Iterated to convergence (OpenCV's default stops after 5 steps, ~0.1 px short at the image
    corners of a k1 = -0.3 lens).
    """
    uv = np.asarray(uv, dtype=float)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"uv: expected pixels of shape (N, 2), got {uv.shape}")
    K = np.asarray(K, dtype=float)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    out = cv2.undistortPoints(uv.reshape(-1, 1, 2), K, np.asarray(dist, dtype=float), P=K, criteria=criteria)
    return out.reshape(-1, 2)
