"""Lens distortion, Brown-Conrady (OpenCV's plumb bob): points distorted exactly, images remapped from
a wider ideal render. The model and its sizes: docs/cameras.md.

Distortion coefficients are OpenCV's ``dist_coeffs = (k1, k2, p1, p2, k3)``; a pixel of the ideal
(pinhole) image of intrinsics K moves to ``distort_pixels(uv, K, dist_coeffs)`` in the real one.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["LensRemap", "distort_image", "distort_normalized", "distort_pixels", "lens_remap", "undistort_pixels"]

_UNDISTORT_ITERATIONS = 200
_UNDISTORT_TOLERANCE_PX = 1e-6


def _coefficients(dist_coeffs) -> np.ndarray:
    d = np.asarray(dist_coeffs, dtype=float).reshape(-1)
    if d.shape != (5,):
        raise ValueError(f"expected dist_coeffs (k1, k2, p1, p2, k3), got shape {d.shape}")
    return d


def _intrinsics(K) -> np.ndarray:
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3):
        raise ValueError(f"expected a 3x3 K, got shape {K.shape}")
    return K


def distort_normalized(xy: np.ndarray, dist_coeffs) -> np.ndarray:
    """Brown-Conrady distortion of normalised image points (x/z, y/z), shape (..., 2)."""
    k1, k2, p1, p2, k3 = _coefficients(dist_coeffs)
    xy = np.asarray(xy, dtype=float)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.stack([xd, yd], axis=-1)


def _to_normalized(uv: np.ndarray, K: np.ndarray) -> np.ndarray:
    uv = np.asarray(uv, dtype=float)
    if uv.shape[-1] != 2:
        raise ValueError(f"expected pixel points of shape (..., 2), got {uv.shape}")
    h = np.concatenate([uv, np.ones(uv.shape[:-1] + (1,))], axis=-1) @ np.linalg.inv(K).T
    return h[..., :2] / h[..., 2:3]


def _to_pixels(xy: np.ndarray, K: np.ndarray) -> np.ndarray:
    return xy @ K[:2, :2].T + K[:2, 2]


def distort_pixels(uv: np.ndarray, K: np.ndarray, dist_coeffs) -> np.ndarray:
    """Where pixels ``uv`` (..., 2) of the ideal image of intrinsics ``K`` land in the distorted one
    (what ``cv2.projectPoints`` gives for the same rays): the ground truth of a point's image."""
    K = _intrinsics(K)
    return _to_pixels(distort_normalized(_to_normalized(uv, K), dist_coeffs), K)


def undistort_pixels(uv_distorted: np.ndarray, K: np.ndarray, dist_coeffs, K_ideal: np.ndarray | None = None):
    """The ideal pixels (in intrinsics ``K_ideal``, default ``K``) whose distorted images are
    ``uv_distorted`` (..., 2), by fixed-point iteration to 1e-6 px.

    Raises
    ------
    ValueError
        If the iteration does not converge (the distortion folds over within these points).
    """
    K = _intrinsics(K)
    K_ideal = K if K_ideal is None else _intrinsics(K_ideal)
    d = _coefficients(dist_coeffs)
    target = _to_normalized(uv_distorted, K)
    xy = target.copy()
    residual_px = np.inf
    with np.errstate(over="ignore", invalid="ignore"):  # a diverging iteration is reported below
        for _ in range(_UNDISTORT_ITERATIONS):
            xy = xy + (target - distort_normalized(xy, d))
            residual_px = np.abs(_to_pixels(distort_normalized(xy, d), K) - _to_pixels(target, K)).max(initial=0.0)
            if residual_px < _UNDISTORT_TOLERANCE_PX:
                return _to_pixels(xy, K_ideal)
            if not np.isfinite(residual_px):
                break
    raise ValueError(f"undistortion did not converge (residual {residual_px:.3g} px): {d} folds over")


@dataclass(frozen=True, eq=False)
class LensRemap:
    """How to turn an ideal render into one camera's distorted frame.

    Render the camera as a pinhole of intrinsics ``render_K`` and size ``render_size`` (the same
    focal lengths as ``K``, a wider field: every distorted pixel's ray falls inside it), then
    ``distort_image``.

    Attributes
    ----------
    K : ndarray, shape (3, 3)
        The real camera's intrinsics.
    dist_coeffs : ndarray, shape (5,)
        (k1, k2, p1, p2, k3).
    size : tuple of int
        The real frame's (width, height).
    render_K : ndarray, shape (3, 3)
        The ideal render's intrinsics.
    render_size : tuple of int
        The ideal render's (width, height).
    map1, map2 : ndarray
        ``cv2.remap``'s fixed-point maps (CV_16SC2 and CV_16UC1): 1/32 px steps.
    """

    K: np.ndarray
    dist_coeffs: np.ndarray
    size: tuple[int, int]
    render_K: np.ndarray
    render_size: tuple[int, int]
    map1: np.ndarray
    map2: np.ndarray


def lens_remap(K: np.ndarray, dist_coeffs, size: tuple[int, int], margin_px: int = 2) -> LensRemap:
    """Plan one camera's distortion, once per camera: the wider render it needs and the remap maps.

    Parameters
    ----------
    K : array-like, shape (3, 3)
        The real camera's intrinsics.
    dist_coeffs : array-like, shape (5,)
        (k1, k2, p1, p2, k3).
    size : (int, int)
        The real frame's (width, height).
    margin_px : int
        Ideal pixels kept around the rays the frame needs (bilinear interpolation reads one more).
    """
    K, d = _intrinsics(K), _coefficients(dist_coeffs)
    width, height = size
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    ideal = undistort_pixels(np.stack([u, v], axis=-1), K, d)
    lo = np.floor(ideal.reshape(-1, 2).min(axis=0)) - margin_px
    hi = np.ceil(ideal.reshape(-1, 2).max(axis=0)) + margin_px
    render_K = K.copy()
    render_K[:2, 2] -= lo
    render_size = (int(hi[0] - lo[0]) + 1, int(hi[1] - lo[1]) + 1)
    map_xy = (ideal - lo).astype(np.float32)
    map1, map2 = cv2.convertMaps(map_xy[..., 0], map_xy[..., 1], cv2.CV_16SC2)
    return LensRemap(K, d, (width, height), render_K, render_size, map1, map2)


def distort_image(render: np.ndarray, remap: LensRemap) -> np.ndarray:
    """The distorted frame (height, width[, channels]) of an ideal ``render`` made with
    ``remap.render_K`` at ``remap.render_size``; uint8 or float32, bilinear.

    Raises
    ------
    ValueError
        If the render is not of ``remap.render_size``.
    """
    w, h = remap.render_size
    if render.shape[:2] != (h, w):
        raise ValueError(f"expected a render of {w}x{h} (width x height), got shape {render.shape}")
    return cv2.remap(render, remap.map1, remap.map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
