"""A ChArUco calibration board as a camera sees it: rendered images, true corner pixels, seeded poses.

Frames: the board frame is OpenCV's (origin at the board's top-left corner, x along its columns,
y down its rows, z into the board), so ``T_camera_board`` = identity faces the camera squarely.
See docs/calibration.md for the procedure these views feed.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = [
    "BOARD_DICTIONARY",
    "BOARD_MARKER_M",
    "BOARD_SQUARES",
    "BOARD_SQUARE_M",
    "PixelRays",
    "board_corners_px",
    "board_poses",
    "make_board",
    "pixel_rays",
    "render_board",
]

# A 12x9 board of 40 mm squares (480 x 360 mm): held 0.4-1.2 m from a camera, each view gives many
# corners (a square is >= 15 px), which pins the principal point to ~1 px; 26 mm markers leave the
# corner refinement a quiet zone (larger ones bias corners on small squares; docs/calibration.md).
BOARD_SQUARES = (12, 9)
BOARD_SQUARE_M = 0.04
BOARD_MARKER_M = 0.026
BOARD_DICTIONARY = cv2.aruco.DICT_4X4_100

_TEXELS_PER_SQUARE = 120  # board edges fall on texel edges, so nearest sampling keeps them exact
_MARGIN_SQUARES = 0.5  # white paper around the printed pattern
_DARK, _LIGHT, _BACKGROUND = 0.08, 0.85, 0.35  # relative irradiance of ink, paper and the lab behind


def make_board(
    squares: tuple[int, int] = BOARD_SQUARES,
    square_m: float = BOARD_SQUARE_M,
    marker_m: float = BOARD_MARKER_M,
    dictionary: int = BOARD_DICTIONARY,
) -> cv2.aruco.CharucoBoard:
    """The ChArUco board (squares across, squares down; metres; an ``cv2.aruco.DICT_*`` id)."""
    if not 0.0 < marker_m < square_m:
        raise ValueError(f"marker_m must be in (0, square_m={square_m}), got {marker_m}")
    return cv2.aruco.CharucoBoard(tuple(squares), square_m, marker_m, cv2.aruco.getPredefinedDictionary(dictionary))


def _check_pose(T_camera_board: np.ndarray) -> np.ndarray:
    T = np.asarray(T_camera_board, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"T_camera_board: expected a finite 4x4 transform, got shape {T.shape}")
    return T


def _distortion(dist: np.ndarray | None) -> np.ndarray:
    if dist is None:
        return np.zeros(5)
    dist = np.asarray(dist, dtype=float).ravel()
    if dist.shape != (5,):
        raise ValueError(f"dist: expected plumb-bob coefficients (k1, k2, p1, p2, k3), got shape {dist.shape}")
    return dist


def board_corners_px(
    board: cv2.aruco.CharucoBoard,
    K: np.ndarray,
    dist: np.ndarray | None,
    size: tuple[int, int],
    T_camera_board: np.ndarray,
) -> np.ndarray:
    """Where each ChArUco corner of ``board`` lands in a ``size`` = (width, height) image.

    Through ``cv2.projectPoints``: corners behind the camera or outside the lens's field are NaN
    (they may still fall outside the image; callers check the bounds they need).

    Returns
    -------
    uv : ndarray, shape (N, 2)
        Pixel (column, row) of corner id k in row k, row 0 of the image at the top.
    """
    T = _check_pose(T_camera_board)
    p_board = board.getChessboardCorners().astype(float)
    rvec, _ = cv2.Rodrigues(T[:3, :3])
    uv, _ = cv2.projectPoints(p_board, rvec, T[:3, 3], np.asarray(K, dtype=float), _distortion(dist))
    uv = uv.reshape(-1, 2)
    p_camera = p_board @ T[:3, :3].T + T[:3, 3]
    uv[p_camera[:, 2] <= 0.0] = np.nan
    # Far outside the field the plumb-bob polynomial folds back into the image; a lens shows
    # nothing there, so corners beyond the field of the image's own corners are not seen.
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.hypot(p_camera[:, 0], p_camera[:, 1]) / p_camera[:, 2]
    uv[~(r <= 1.05 * _field_radius(K, dist, size))] = np.nan
    return uv


def _undistort(uv: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Normalised coordinates of pixels ``uv`` (N, 2), iterated to 1e-12 (OpenCV stops at 5 steps)."""
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    return cv2.undistortPoints(uv.reshape(-1, 1, 2), K, dist, criteria=criteria).reshape(-1, 2)


def _field_radius(K: np.ndarray, dist: np.ndarray | None, size: tuple[int, int]) -> float:
    width, height = size
    corners = np.array([[0.0, 0.0], [width - 1, 0.0], [0.0, height - 1], [width - 1, height - 1]])
    xy = _undistort(corners, np.asarray(K, dtype=float), _distortion(dist))
    return float(np.max(np.hypot(xy[..., 0], xy[..., 1])))


@dataclass(frozen=True, eq=False)
class PixelRays:
    """The ray through each sub-pixel sample of a camera, as normalised coordinates (x/z, y/z).

    ``xy`` has shape (height * supersampling, width * supersampling, 2). It depends only on the
    camera, so a renderer computes it once per camera (``pixel_rays``).
    """

    xy: np.ndarray
    supersampling: int


def pixel_rays(K: np.ndarray, dist: np.ndarray | None, size: tuple[int, int], supersampling: int = 4) -> PixelRays:
    """The rays of camera ``K``, ``dist`` through ``supersampling`` x ``supersampling`` samples per pixel.

    Parameters
    ----------
    K : array-like, shape (3, 3)
    dist : array-like, shape (5,), or None
        Plumb-bob coefficients (k1, k2, p1, p2, k3); the sample pixels are undistorted through them.
    size : (width, height) in pixels
    supersampling : int
        Samples per pixel along each axis.
    """
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3):
        raise ValueError(f"K: expected a 3x3 camera matrix, got shape {K.shape}")
    if supersampling < 1:
        raise ValueError(f"supersampling must be >= 1, got {supersampling}")
    width, height = size
    s = supersampling
    # Sub-sample (a, b) of a pixel sits at ((a + (b + 0.5) / s) / s, (b + (a + 0.5) / s) / s) from its
    # corner: a sheared grid ("n-rooks"), so no two samples share a column or a row and an edge's
    # position is resolved to 1 / s^2 of a pixel, not the 1 / s of a regular grid.
    col = np.arange(width * s)
    row = np.arange(height * s)[:, None]
    a, b = col % s, row % s
    u = col // s - 0.5 + (a + (b + 0.5) / s) / s
    v = row // s - 0.5 + (b + (a + 0.5) / s) / s
    uv = np.stack(np.broadcast_arrays(u, v), axis=-1).reshape(-1, 2).astype(float)
    xy = _undistort(uv, K, _distortion(dist))
    return PixelRays(xy.reshape(height * s, width * s, 2), s)


def _texture(board: cv2.aruco.CharucoBoard) -> tuple[np.ndarray, float, int]:
    nx, ny = board.getChessboardSize()
    pattern = board.generateImage((nx * _TEXELS_PER_SQUARE, ny * _TEXELS_PER_SQUARE), marginSize=0, borderBits=1)
    margin = int(round(_MARGIN_SQUARES * _TEXELS_PER_SQUARE))
    texture = np.pad(pattern, margin, constant_values=255).astype(float) / 255.0
    texture = _DARK + (_LIGHT - _DARK) * texture
    return texture, _TEXELS_PER_SQUARE / board.getSquareLength(), margin


def render_board(board: cv2.aruco.CharucoBoard, T_camera_board: np.ndarray, rays: PixelRays) -> np.ndarray:
    """The image of ``board`` at pose ``T_camera_board`` in front of a plain background.

    Each sub-pixel ray of ``rays`` is cut with the board's plane and takes the printed value there
    (a white margin of half a square surrounds the pattern); a pixel is the mean of its sub-samples,
    so edges are anti-aliased.

    Returns
    -------
    image : ndarray of float, shape (height, width)
        Relative irradiance in [0, 1] (ink ~0.08, paper ~0.85, background 0.35), for a sensor model.
    """
    T = _check_pose(T_camera_board)
    texture, texels_per_m, margin = _texture(board)
    # Board plane z_b = 0: a board point (X, Y) is seen along H [X, Y, 1], H = [r1 r2 t]. Inverting,
    # H^-1 [x, y, 1] = w [X, Y, 1] with w = 1 / depth, so w > 0 means the board is in front.
    H_inv = np.linalg.inv(np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]]))
    XYw = rays.xy @ H_inv[:, :2].T + H_inv[:, 2]
    w = XYw[..., 2]
    front = w > 0.0
    w_safe = np.where(front, w, 1.0)
    col = np.floor(XYw[..., 0] / w_safe * texels_per_m) + margin
    row = np.floor(XYw[..., 1] / w_safe * texels_per_m) + margin
    hit = front & (col >= 0) & (col < texture.shape[1]) & (row >= 0) & (row < texture.shape[0])
    samples = np.full(w.shape, _BACKGROUND)
    samples[hit] = texture[row[hit].astype(int), col[hit].astype(int)]
    s = rays.supersampling
    return samples.reshape(w.shape[0] // s, s, w.shape[1] // s, s).mean(axis=(1, 3))


def _rotation(axis_angle: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(axis_angle, dtype=float))[0]


def board_poses(
    board: cv2.aruco.CharucoBoard,
    K: np.ndarray,
    dist: np.ndarray | None,
    size: tuple[int, int],
    n: int,
    seed: int,
    distance_m: tuple[float, float] = (0.4, 1.2),
    max_tilt_deg: float = 50.0,
    min_corners: int = 12,
    margin_px: float = 4.0,
) -> list[np.ndarray]:
    """``n`` seeded poses ``T_camera_board`` of a board held ``distance_m`` in front of a camera.

    View k aims the board's centre at a random point of cell k (cycled) of a 3x3 grid over the
    image, so the views together cover the image, corners included; the board is tilted up to
    ``max_tilt_deg`` about a random axis in its plane and turned up to 30 degrees in it. A draw is
    kept when at least ``min_corners`` corners land ``margin_px`` inside the image.

    Returns
    -------
    poses : list of ndarray, shape (4, 4)

    Raises
    ------
    ValueError
        If the arguments are out of range or no pose shows ``min_corners`` corners after many draws.
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    if not 0.0 < distance_m[0] <= distance_m[1]:
        raise ValueError(f"distance_m must be (near, far) with 0 < near <= far, got {distance_m}")
    rng = np.random.default_rng(seed)
    width, height = size
    K = np.asarray(K, dtype=float)
    nx, ny = board.getChessboardSize()
    centre_board = 0.5 * board.getSquareLength() * np.array([nx, ny, 0.0])
    poses: list[np.ndarray] = []
    draws = 0
    while len(poses) < n:
        draws += 1
        if draws > 200 * (n + 1):
            raise ValueError(
                f"no board pose shows {min_corners} corners in a {width}x{height} image after {draws} draws"
            )
        cell = len(poses) % 9
        aim_px = np.array([(cell % 3 + rng.uniform()) * width / 3, (cell // 3 + rng.uniform()) * height / 3])
        ray = np.linalg.solve(K, np.append(aim_px, 1.0))
        distance = rng.uniform(*distance_m)
        tilt_axis = np.append(rng.normal(size=2), 0.0)
        tilt = np.deg2rad(max_tilt_deg) * np.sqrt(rng.uniform()) * tilt_axis / np.linalg.norm(tilt_axis)
        R = _rotation(tilt) @ _rotation([0.0, 0.0, np.deg2rad(rng.uniform(-30.0, 30.0))])
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = distance * ray / np.linalg.norm(ray) - R @ centre_board
        uv = board_corners_px(board, K, dist, size, T)
        inside = (uv[:, 0] >= margin_px) & (uv[:, 0] <= width - 1 - margin_px)
        inside &= (uv[:, 1] >= margin_px) & (uv[:, 1] <= height - 1 - margin_px)
        if np.count_nonzero(inside) >= min_corners:
            poses.append(T)
    return poses
