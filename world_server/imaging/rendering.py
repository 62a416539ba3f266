"""A lab camera's frame: the ball's neighbourhood supersampled over a ball-free render of the cell kept
per arm pose (``ball_confined`` says when that is exact). Why it is exact: docs/lab.md ("Camera frames").
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
import pybullet

from world_server.cell.layout import BALL_RADIUS_M, BALL_RGBA
from world_server.imaging.cameras import PinholeCamera

__all__ = ["BALL_SUPERSAMPLING", "FrameRenderer", "ball_confined"]

BALL_SUPERSAMPLING = 4
_HIDDEN_RGBA = (0.0, 1.0, 0.0, 0.0)  # TinyRenderer skips a fully transparent shape
# Ball-free renders kept per camera, by arm pose: the pose the last throw started from (every throw
# starts from the ready pose) and the poses the arm was last seen in.
_BACKGROUNDS_PER_CAMERA = 3
# How far beyond a sphere's exact image TinyRenderer may still fill a pixel: it samples each pixel
# half a pixel from its centre (cameras.opengl_projection), and a margin for its float rounding.
_RASTER_SLACK_PX = 1.5


def ball_confined(camera: PinholeCamera, ball_world: np.ndarray, region) -> bool:
    """Whether every pixel TinyRenderer could fill with the ball lies in ``region`` (which the
    supersampled patch overwrites) or outside the image: then a ball-free render is the same
    frame outside the region."""
    bounds = camera.sphere_bounds(ball_world, BALL_RADIUS_M)
    if bounds is None:
        return False
    u_min, v_min, u_max, v_max = bounds
    s, w, h = _RASTER_SLACK_PX, camera.width, camera.height
    if u_max + s < 0 or v_max + s < 0 or u_min - s > w - 1 or v_min - s > h - 1:
        return True  # wholly outside the image
    if region is None:
        return False
    u0, v0, u1, v1 = region
    return (
        (u0 == 0 or u0 <= u_min - s)
        and (v0 == 0 or v0 <= v_min - s)
        and (u1 == w or u1 - 1 >= u_max + s)
        and (v1 == h or v1 - 1 >= v_max + s)
    )


class FrameRenderer:
    """The lab's camera frames, with the ball-free renders kept per camera and arm pose.

    Parameters
    ----------
    client, ball, arm : int
        The PyBullet client and the ball's and the arm's body ids.
    camera_ids : iterable of str
        The cameras whose frames it renders.
    """

    def __init__(self, client: int, ball: int, arm: int, camera_ids) -> None:
        self._client, self._ball, self._arm = client, ball, arm
        self._all_joints = list(range(pybullet.getNumJoints(arm, physicsClientId=client)))
        # camera id -> {arm pose: ball-free image}, least recently used first; see _background.
        self._backgrounds: dict[str, OrderedDict[bytes, np.ndarray]] = {cam: OrderedDict() for cam in camera_ids}
        self._start_pose: dict[str, bytes | None] = dict.fromkeys(camera_ids)  # kept whatever came since
        self._starting: set[str] = set()  # cameras whose next frame is a throw's first
        self._cache_hits = self._cache_misses = 0

    def throw_started(self) -> None:
        """The next frame of every camera is a throw's first: its arm pose is kept from now on."""
        self._starting = set(self._backgrounds)

    def render(self, camera: PinholeCamera, ball_world: np.ndarray, cached: bool) -> np.ndarray:
        """``camera``'s frame with the ball at ``ball_world``; ``cached=False`` renders the ball-free
        part afresh."""
        region = camera.region_around(ball_world, BALL_RADIUS_M)
        if cached and ball_confined(camera, ball_world, region):
            image = self._background(camera)
        else:
            image = camera.render(pybullet, self._client)
        if region is not None:
            camera.render_supersampled(pybullet, self._client, image, region, BALL_SUPERSAMPLING)
        return image

    def _background(self, camera: PinholeCamera) -> np.ndarray:
        """A copy of the scene without the ball as ``camera`` sees it with the arm (and fingers)
        exactly where they are, rendered once per pose (a miss costs what a plain frame costs)."""
        c = self._client
        states = pybullet.getJointStates(self._arm, self._all_joints, physicsClientId=c)
        pose = np.array([s[0] for s in states]).tobytes()
        cam, kept = camera.camera_id, self._backgrounds[camera.camera_id]
        if cam in self._starting:
            self._starting.discard(cam)
            self._start_pose[cam] = pose
        image = kept.get(pose)
        if image is not None:
            self._cache_hits += 1
            kept.move_to_end(pose)
            return image.copy()
        self._cache_misses += 1
        pybullet.changeVisualShape(self._ball, -1, rgbaColor=_HIDDEN_RGBA, physicsClientId=c)
        try:
            image = camera.render(pybullet, c)
        finally:
            pybullet.changeVisualShape(self._ball, -1, rgbaColor=BALL_RGBA, physicsClientId=c)
        kept[pose] = image
        if len(kept) > _BACKGROUNDS_PER_CAMERA:
            del kept[next(k for k in kept if k != self._start_pose[cam])]
        return image.copy()

    def cache_stats(self) -> dict[str, int]:
        """Frames whose ball-free part was a kept render (hits) or rendered afresh (misses)."""
        return {"hits": self._cache_hits, "misses": self._cache_misses}
