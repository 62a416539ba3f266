"""Each real camera's views of the ChArUco calibration board, held close in seeded poses and rendered on
demand through the camera's true lens and sensor (docs/world.md, "The calibration task")."""

from __future__ import annotations

import threading

import numpy as np

from world_server.cell.layout import CAMERA_IDS, CAMERA_SIZE
from world_server.imaging.board import PixelRays, board_poses, make_board, pixel_rays, render_board
from world_server.imaging.sensor import SensorConfig, sensor_image

__all__ = ["BoardViews"]

_POSE_STREAM = 23  # the views' poses, per camera of a cell (seeded by the cell seed)
_NOISE_STREAM = 24  # each view's sensor noise, seeded by the run seed
# The farthest view shows a square this wide: narrower, the sensor's mosaic and noise cost the
# markers (cam2, f ~ 460 px, lost most views beyond 1 m); the nearest is a third of that distance.
_FAR_SQUARE_PX = 21.0


class BoardViews:
    """``views`` images of the board per camera; ``image(cam, view)`` renders one (thread-safe).

    Parameters
    ----------
    K, dist_coeffs : dict of str to ndarray
        Each camera's true intrinsics (3, 3) and plumb-bob lens (5,).
    views : int
        Views per camera.
    cell_seed : int
        Seeds the poses: a cell's board run is the same whatever the run seed.
    seed : int
        The run's seed, of the sensor noise.
    sensor : bool
        Through the EMVA 1288 sensor (else the render rounded to 8 bits).
    exposure_s : float
        The exposure the sensor integrates over.
    """

    def __init__(
        self,
        *,
        K: dict[str, np.ndarray],
        dist_coeffs: dict[str, np.ndarray],
        views: int,
        cell_seed: int,
        seed: int,
        sensor: bool,
        exposure_s: float,
    ) -> None:
        if views < 1:
            raise ValueError(f"views must be >= 1, got {views}")
        self.K, self.dist_coeffs, self.views = K, dist_coeffs, views
        self.cell_seed, self.seed, self.sensor, self.exposure_s = cell_seed, seed, sensor, exposure_s
        self.board = make_board()
        self._sensor = SensorConfig()
        self._poses: dict[str, list[np.ndarray]] = {}
        self._rays: dict[str, PixelRays] = {}
        self._lock = threading.Lock()  # queries come in on Zenoh's threads

    def check(self, camera_id: str, view: int) -> str | None:
        """Why ``(camera_id, view)`` is not a view (a sentence for an error reply), or None."""
        if camera_id not in self.K:
            return f"no camera {camera_id!r}: the board views are of {', '.join(self.K)}"
        if not 0 <= view < self.views:
            return f"{camera_id} has {self.views} board views (0..{self.views - 1})"
        return None

    def poses(self, camera_id: str) -> list[np.ndarray]:
        """The views' true ``T_camera_board`` (ground truth: never sent)."""
        with self._lock:
            return self._poses_of(camera_id)

    def _poses_of(self, camera_id: str) -> list[np.ndarray]:
        if camera_id not in self._poses:
            index = CAMERA_IDS.index(camera_id)
            seed = int(np.random.SeedSequence([_POSE_STREAM, self.cell_seed, index]).generate_state(1)[0])
            K, dist = self.K[camera_id], self.dist_coeffs[camera_id]
            far_m = float(K[0, 0]) * self.board.getSquareLength() / _FAR_SQUARE_PX
            self._poses[camera_id] = board_poses(
                self.board, K, dist, CAMERA_SIZE, self.views, seed, distance_m=(far_m / 3.0, far_m)
            )
        return self._poses[camera_id]

    def image(self, camera_id: str, view: int) -> np.ndarray:
        """View ``view`` of camera ``camera_id``: (240, 320, 3) uint8, the board in front of a plain grey.

        Raises
        ------
        ValueError
            If there is no such view (``check``).
        """
        if (why := self.check(camera_id, view)) is not None:
            raise ValueError(why)
        with self._lock:
            pose = self._poses_of(camera_id)[view]
            if camera_id not in self._rays:
                self._rays[camera_id] = pixel_rays(self.K[camera_id], self.dist_coeffs[camera_id], CAMERA_SIZE)
            rays = self._rays[camera_id]
        irradiance = np.repeat(255.0 * render_board(self.board, pose, rays)[:, :, None], 3, axis=2)
        if not self.sensor:
            return np.clip(np.rint(irradiance), 0, 255).astype(np.uint8)
        rng = np.random.default_rng([_NOISE_STREAM, self.seed, CAMERA_IDS.index(camera_id), view])
        return sensor_image(irradiance, self._sensor, self.exposure_s, 1.0, rng)
