"""A lab camera's frame: the ball's neighbourhood supersampled over a ball-free render of the cell kept
per arm pose (``ball_confined`` says when that is exact), or made from the last one by re-rendering
only where the arm was or is. Why and how exact: docs/lab.md ("Camera frames").
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
import pybullet

from world_server.cell.layout import BALL_RADIUS_M, BALL_RGBA
from world_server.imaging.cameras import PinholeCamera

__all__ = ["BALL_SUPERSAMPLING", "FrameRenderer", "arm_box", "ball_confined"]

BALL_SUPERSAMPLING = 4
_HIDDEN_RGBA = (0.0, 1.0, 0.0, 0.0)  # TinyRenderer skips a fully transparent shape
# Ball-free renders kept per camera, by arm pose: the pose the last throw started from (every throw
# starts from the ready pose) and the poses the arm was last seen in.
_BACKGROUNDS_PER_CAMERA = 3
# How far beyond a sphere's exact image TinyRenderer may still fill a pixel: it samples each pixel
# half a pixel from its centre (cameras.opengl_projection), and a margin for its float rounding.
_RASTER_SLACK_PX = 1.5
# Pixels beyond the projected corners of a link's bounding box that may still show the link: the
# sampling offset and float rounding as above, with room to spare.
_ARM_SLACK_PX = 2
# A window bigger than this share of the image is rendered whole: its cost is about the full one's.
_MAX_WINDOW_SHARE = 0.5
_CORNER_SELECT = np.array([[(i >> a) & 1 for a in range(3)] for i in range(8)], dtype=bool)  # a box's 8 corners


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


def arm_box(camera: PinholeCamera, corners_world: np.ndarray) -> tuple[int, int, int, int] | None:
    """The pixel box (u0, v0, u1, v1), half-open and not clipped to the image, holding every pixel
    TinyRenderer could fill with what lies inside the world points' convex hull (the arm's link
    boxes); None when a point is not in front of the near plane (then no box is trusted).

    Parameters
    ----------
    camera : PinholeCamera
    corners_world : np.ndarray, shape (n, 3)
        World points (m) whose convex hull holds the geometry.
    """
    if np.any(camera.depth(corners_world) <= camera.near_m):
        return None
    uv = camera.project(corners_world)
    (u_min, v_min), (u_max, v_max) = uv.min(axis=0), uv.max(axis=0)
    s = _ARM_SLACK_PX
    return (
        int(np.floor(u_min)) - s,
        int(np.floor(v_min)) - s,
        int(np.ceil(u_max)) + 1 + s,
        int(np.ceil(v_max)) + 1 + s,
    )


def _window_of(camera: PinholeCamera, box_a, box_b) -> tuple[int, int, int, int] | None:
    """The union of two arm boxes clipped to the image, to re-render over a kept frame; None when a
    box is unknown or the window is too big to be worth it (render the whole frame)."""
    if box_a is None or box_b is None:
        return None
    u0, v0 = max(min(box_a[0], box_b[0]), 0), max(min(box_a[1], box_b[1]), 0)
    u1, v1 = min(max(box_a[2], box_b[2]), camera.width), min(max(box_a[3], box_b[3]), camera.height)
    if max(u1 - u0, 0) * max(v1 - v0, 0) > _MAX_WINDOW_SHARE * camera.width * camera.height:
        return None
    return u0, v0, u1, v1


def _visual_only_pads_m(client: int, arm: int, links: list[int]) -> np.ndarray | None:
    """Per link, how far its visual shapes may reach beyond its bounding box: a link with no collision
    shape (a gripper marker) has a point for a box, so its visuals' largest extent; None when no link
    is such."""
    pads = np.zeros(len(links))
    for visual in pybullet.getVisualShapeData(arm, physicsClientId=client):
        link, dims, offset = visual[1], visual[3], visual[5]
        if link in links and not pybullet.getCollisionShapeData(arm, link, physicsClientId=client):
            i = links.index(link)
            pads[i] = max(pads[i], max(dims) + float(np.linalg.norm(offset)))
    return pads if pads.any() else None


class FrameRenderer:
    """The lab's camera frames, with the ball-free renders kept per camera and arm pose.

    Parameters
    ----------
    client, ball, arm : int
        The PyBullet client and the ball's and the arm's body ids.
    camera_ids : iterable of str
        The cameras whose frames it renders.
    arm_windows : bool
        A pose's ball-free render is made from the most recently used kept one by re-rendering only
        the pixels the arm can cover in either pose (``arm_box``): the full render but at rare edge
        pixels (docs/lab.md), so off where frames must stay what they were.
    """

    def __init__(self, client: int, ball: int, arm: int, camera_ids, arm_windows: bool = False) -> None:
        self._client, self._ball, self._arm = client, ball, arm
        self._all_joints = list(range(pybullet.getNumJoints(arm, physicsClientId=client)))
        self._arm_windows = arm_windows
        self._pads_m = _visual_only_pads_m(client, arm, self._all_joints)
        # camera id -> {arm pose: (ball-free image, the arm's pixel box in it)}, least recently used
        # first; see _background.
        self._backgrounds: dict[str, OrderedDict[bytes, tuple[np.ndarray, tuple | None]]] = {
            cam: OrderedDict() for cam in camera_ids
        }
        self._start_pose: dict[str, bytes | None] = dict.fromkeys(camera_ids)  # kept whatever came since
        self._starting: set[str] = set()  # cameras whose next frame is a throw's first
        self._cache_hits = self._cache_misses = 0

    def warm_up(self, camera: PinholeCamera) -> None:
        """Keep ``camera``'s ball-free render with the arm where it stands, as a frame there would
        (not counted as one), and render a ball's patch into a copy of it: the renderer's first
        calls allocate and page in its buffers, and the first throw's first frame would otherwise
        render its start pose in full while every later throw finds it kept."""
        image = self._background(camera, count=False)
        u, v = camera.width // 2, camera.height // 2
        camera.render_supersampled(pybullet, self._client, image, (u - 8, v - 8, u + 8, v + 8), BALL_SUPERSAMPLING)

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

    def background(self, camera: PinholeCamera) -> np.ndarray:
        """A copy of the ball-free render of ``camera`` with the arm where it is, kept per arm pose."""
        return self._background(camera)

    def _background(self, camera: PinholeCamera, count: bool = True) -> np.ndarray:
        """A copy of the scene without the ball as ``camera`` sees it with the arm (and fingers)
        exactly where they are, rendered once per pose: whole, or with ``arm_windows`` only in the arm's
        window over the most recently used kept render; ``count``ed in ``cache_stats``."""
        c = self._client
        states = pybullet.getJointStates(self._arm, self._all_joints, physicsClientId=c)
        pose = np.array([s[0] for s in states]).tobytes()
        cam, kept = camera.camera_id, self._backgrounds[camera.camera_id]
        if cam in self._starting:
            self._starting.discard(cam)
            self._start_pose[cam] = pose
        entry = kept.get(pose)
        if entry is not None:
            self._cache_hits += count
            kept.move_to_end(pose)
            return entry[0].copy()
        self._cache_misses += count
        box = arm_box(camera, self._link_corners()) if self._arm_windows else None
        window = None
        if box is not None and kept:
            last_image, last_box = next(reversed(kept.values()))
            window = _window_of(camera, last_box, box)
        pybullet.changeVisualShape(self._ball, -1, rgbaColor=_HIDDEN_RGBA, physicsClientId=c)
        try:
            if window is None:
                image = camera.render(pybullet, c)
            else:
                image = last_image.copy()
                camera.render_supersampled(pybullet, c, image, window, 1)
        finally:
            pybullet.changeVisualShape(self._ball, -1, rgbaColor=BALL_RGBA, physicsClientId=c)
        kept[pose] = (image, box)
        if len(kept) > _BACKGROUNDS_PER_CAMERA:
            del kept[next(k for k in kept if k != self._start_pose[cam])]
        return image.copy()

    def _link_corners(self) -> np.ndarray:
        """The corners (8 n, 3) of the world bounding boxes of the arm's moving links, as they stand."""
        c = self._client
        boxes = np.array([pybullet.getAABB(self._arm, link, physicsClientId=c) for link in self._all_joints])
        if self._pads_m is not None:
            boxes = boxes + self._pads_m[:, None, None] * np.array([-1.0, 1.0])[None, :, None]
        lo, hi = boxes[:, 0, None, :], boxes[:, 1, None, :]
        return np.where(_CORNER_SELECT, hi, lo).reshape(-1, 3)

    def forget(self, camera_id: str) -> None:
        """Drop ``camera_id``'s kept renders (the camera moved)."""
        self._backgrounds[camera_id].clear()
        self._start_pose[camera_id] = None

    def cache_stats(self) -> dict[str, int]:
        """Frames whose ball-free part was a kept render (hits) or rendered afresh (misses)."""
        return {"hits": self._cache_hits, "misses": self._cache_misses}
