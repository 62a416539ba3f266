"""Pinhole cameras with the thesis's K matrices, rendered through PyBullet's CPU renderer (the OpenGL
matrices built from K and ``T_world_camera``: docs/world.md, "Frames and the cameras")."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from protocol.conventions import projection

__all__ = ["PinholeCamera", "opengl_projection", "opengl_view"]

_CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


def opengl_projection(K: np.ndarray, width: int, height: int, near: float, far: float) -> np.ndarray:
    """The OpenGL projection (4x4, row-major) that rasterises like K.

    TinyRenderer samples each pixel at its lower-left corner in window coordinates and then flips
    the rows, so its row-0-at-top image is sampled at (u, v) = (j, i) only when the principal point
    is moved by (-0.5, +0.5) px against the textbook pixel-centre mapping; the rendering test
    checks this to a fraction of a pixel.
    """
    fx, fy, cx, cy, skew = K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1]
    return np.array(
        [
            [2 * fx / width, -2 * skew / width, 1 - 2 * cx / width, 0.0],
            [0.0, 2 * fy / height, (2 * cy + 2) / height - 1, 0.0],
            [0.0, 0.0, -(far + near) / (far - near), -2 * far * near / (far - near)],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )


def opengl_view(T_world_camera: np.ndarray) -> np.ndarray:
    """The OpenGL view matrix (world -> GL eye, 4x4 row-major) of an OpenCV-convention camera pose."""
    return np.linalg.inv(T_world_camera @ _CV_TO_GL)


@dataclass(frozen=True, eq=False)
class PinholeCamera:
    """One calibrated camera: intrinsics K (pixels), pose ``T_world_camera``, image size. Its
    matrices are kept as read-only float copies, so a camera compares and hashes by value."""

    camera_id: str
    K: np.ndarray
    T_world_camera: np.ndarray
    width: int
    height: int
    near_m: float = 0.05
    far_m: float = 30.0

    def __post_init__(self) -> None:
        for name, shape in (("K", (3, 3)), ("T_world_camera", (4, 4))):
            matrix = np.array(getattr(self, name), dtype=float)
            if matrix.shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {matrix.shape}")
            matrix.setflags(write=False)
            object.__setattr__(self, name, matrix)

    def _key(self) -> tuple:
        K, T = self.K.tobytes(), self.T_world_camera.tobytes()
        return (self.camera_id, K, T, self.width, self.height, self.near_m, self.far_m)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PinholeCamera):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    @cached_property
    def P(self) -> np.ndarray:
        """3x4 projection K [R|t] from world points to homogeneous pixels (computed once per camera:
        every rendered frame projects the ball a few times)."""
        return projection(self.K, self.T_world_camera)

    def project(self, p_world: np.ndarray) -> np.ndarray:
        """Pixel coordinates (..., 2) of world points (..., 3)."""
        p = np.asarray(p_world, dtype=float)
        h = p @ self.P[:, :3].T + self.P[:, 3]
        return h[..., :2] / h[..., 2:3]

    def depth(self, p_world: np.ndarray) -> np.ndarray:
        """Distance along the optical axis of world points (negative behind the camera): K's last
        row is (0, 0, 1), so P's last row is that of [R|t]."""
        p = np.asarray(p_world, dtype=float)
        return p @ self.P[2, :3] + self.P[2, 3]

    def shifted_point(self, p_world: np.ndarray, shift_px: np.ndarray) -> np.ndarray:
        """The world point at the same depth as ``p_world`` whose image is moved by ``shift_px``."""
        z = float(self.depth(p_world))
        dy = shift_px[1] * z / self.K[1, 1]
        dx = (shift_px[0] * z - self.K[0, 1] * dy) / self.K[0, 0]
        return p_world + self.T_world_camera[:3, :3] @ np.array([dx, dy, 0.0])

    def render(self, bullet, client: int) -> np.ndarray:
        """Render an (h, w, 3) uint8 RGB image with PyBullet's TinyRenderer (deterministic, CPU)."""
        return _render(bullet, client, self.K, self.T_world_camera, self.width, self.height, self.near_m, self.far_m)

    def render_supersampled(
        self, bullet, client: int, image: np.ndarray, region: tuple[int, int, int, int], factor: int
    ) -> None:
        """Re-render the pixels ``region`` = (u0, v0, u1, v1) (half-open) of ``image`` at ``factor``
        x ``factor`` samples per pixel and box-filter them, as a sensor integrates light over each
        pixel's area: edge pixels get partial coverage instead of TinyRenderer's all-or-nothing.
        At ``factor`` 1 it is a plain render of the region's pixels alone.
        """
        u0, v0, u1, v1 = region
        w, h = u1 - u0, v1 - v0
        if w <= 0 or h <= 0:
            return
        K = self.K.copy()
        K[0, :] *= factor
        K[1, :] *= factor
        # Sub-pixel centres of the region's top-left pixel (u0, v0) sit at
        # u0 - 0.5 + (i + 0.5) / factor; shift the principal point so that sample i is column i.
        K[0, 2] = factor * (self.K[0, 2] - u0 + 0.5) - 0.5
        K[1, 2] = factor * (self.K[1, 2] - v0 + 0.5) - 0.5
        fine = _render(bullet, client, K, self.T_world_camera, w * factor, h * factor, self.near_m, self.far_m)
        if factor == 1:
            image[v0:v1, u0:u1] = fine
            return
        box = fine.reshape(h, factor, w, factor, 3).mean(axis=(1, 3))
        image[v0:v1, u0:u1] = np.rint(box).astype(np.uint8)

    def sphere_bounds(self, p_world: np.ndarray, radius_m: float) -> tuple[float, float, float, float] | None:
        """The exact extent (u_min, v_min, u_max, v_max), px, of a sphere's image (the tangent
        planes through the camera centre); None when the sphere is not wholly in front of the
        camera or K has a skew (then the extent is not needed exactly anywhere)."""
        if self.K[0, 1] != 0.0:
            return None
        R, t = self.T_world_camera[:3, :3], self.T_world_camera[:3, 3]
        x, y, z = R.T @ (np.asarray(p_world, dtype=float) - t)
        r = radius_m
        if z <= r:
            return None
        # Extremes of x/z (and y/z) over the ball: x - s z = 0 tangent to it, |x - s z| = r sqrt(1 + s^2).
        d = z * z - r * r
        sx, sy = r * np.sqrt(x * x + d), r * np.sqrt(y * y + d)
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        return (
            fx * (x * z - sx) / d + cx,
            fy * (y * z - sy) / d + cy,
            fx * (x * z + sx) / d + cx,
            fy * (y * z + sy) / d + cy,
        )

    def region_around(
        self, p_world: np.ndarray, radius_m: float, margin_px: int = 2
    ) -> tuple[int, int, int, int] | None:
        """The pixel box (u0, v0, u1, v1) covering a sphere's image plus a margin, clipped to the
        image; None when the sphere is behind the camera or out of view."""
        z = float(self.depth(p_world))
        if z <= radius_m:
            return None
        u, v = self.project(p_world)
        r_px = max(self.K[0, 0], self.K[1, 1]) * radius_m / (z - radius_m) + margin_px
        u0, v0 = max(int(np.floor(u - r_px)), 0), max(int(np.floor(v - r_px)), 0)
        u1, v1 = min(int(np.ceil(u + r_px)) + 1, self.width), min(int(np.ceil(v + r_px)) + 1, self.height)
        if u1 <= u0 or v1 <= v0:
            return None
        return u0, v0, u1, v1


def _render(bullet, client: int, K, T_world_camera, width: int, height: int, near: float, far: float) -> np.ndarray:
    view = opengl_view(T_world_camera)
    proj = opengl_projection(K, width, height, near, far)
    _, _, rgba, _, _ = bullet.getCameraImage(
        width,
        height,
        viewMatrix=view.T.reshape(-1).tolist(),
        projectionMatrix=proj.T.reshape(-1).tolist(),
        renderer=bullet.ER_TINY_RENDERER,
        shadow=0,
        flags=bullet.ER_NO_SEGMENTATION_MASK,  # not used; the colour pixels are the same without it
        physicsClientId=client,
    )
    rgba = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)
    return np.ascontiguousarray(rgba[:, :, :3])
