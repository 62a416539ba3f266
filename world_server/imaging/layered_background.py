"""A cluttered lab's still background in two layers: the room without the arm, rendered once per
camera, and the arm alone, rendered per arm pose and laid over the room by depth. A textured room
costs a full render; the arm alone costs only its own pixels."""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
import pybullet

from world_server.imaging.cameras import PinholeCamera, opengl_projection, opengl_view

__all__ = ["LayeredBackground"]

_HIDDEN = (0.0, 0.0, 0.0, 0.0)  # TinyRenderer skips a fully transparent shape
_AWAY_M = (0.0, 0.0, -1000.0)  # where the arm waits while the room is rendered
_POSES_PER_CAMERA = 3  # arm layers kept per camera: the ready pose and the last ones


def _render_rgbd(c: int, camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
    view = opengl_view(camera.T_world_camera)
    proj = opengl_projection(camera.K, camera.width, camera.height, camera.near_m, camera.far_m)
    _, _, rgba, depth, _ = pybullet.getCameraImage(
        camera.width,
        camera.height,
        viewMatrix=view.T.reshape(-1).tolist(),
        projectionMatrix=proj.T.reshape(-1).tolist(),
        renderer=pybullet.ER_TINY_RENDERER,
        shadow=0,
        flags=pybullet.ER_NO_SEGMENTATION_MASK,
        physicsClientId=c,
    )
    rgba = np.asarray(rgba, dtype=np.uint8).reshape(camera.height, camera.width, 4)
    return np.ascontiguousarray(rgba[:, :, :3]), np.asarray(depth, dtype=np.float32).reshape(camera.height, -1)


class LayeredBackground:
    """The ball-free (and cable-free) frames of a scene whose only moving still part is the arm.

    Parameters
    ----------
    client, arm : int
        The PyBullet client and the arm's body id.
    hidden : iterable of int
        Single-link bodies left out of every background (the ball, the cable): drawn by patches.
    """

    def __init__(self, client: int, arm: int, hidden) -> None:
        self._c, self._arm = client, arm
        self._hidden = tuple(hidden)
        self._joints = list(range(pybullet.getNumJoints(arm, physicsClientId=client)))
        self._room: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._layers: dict[str, OrderedDict[bytes, np.ndarray]] = {}
        self.hits = self.misses = 0

    def _colours(self, bodies) -> dict[int, tuple]:
        return {b: pybullet.getVisualShapeData(b, physicsClientId=self._c)[0][7] for b in bodies}

    def _others(self) -> list[int]:
        c = self._c
        bodies = (
            pybullet.getBodyUniqueId(i, physicsClientId=c) for i in range(pybullet.getNumBodies(physicsClientId=c))
        )
        return [b for b in bodies if b != self._arm and b not in self._hidden]

    def _with_hidden(self, bodies, render):
        colours = self._colours(bodies)
        for body in bodies:
            pybullet.changeVisualShape(body, -1, rgbaColor=_HIDDEN, physicsClientId=self._c)
        try:
            return render()
        finally:
            for body, rgba in colours.items():
                pybullet.changeVisualShape(body, -1, rgbaColor=rgba, physicsClientId=self._c)

    def _room_of(self, camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
        room = self._room.get(camera.camera_id)
        if room is None:
            c, arm = self._c, self._arm
            pose = pybullet.getBasePositionAndOrientation(arm, physicsClientId=c)
            pybullet.resetBasePositionAndOrientation(arm, _AWAY_M, pose[1], physicsClientId=c)
            try:
                room = self._with_hidden(self._hidden, lambda: _render_rgbd(c, camera))
            finally:
                pybullet.resetBasePositionAndOrientation(arm, pose[0], pose[1], physicsClientId=c)
            self._room[camera.camera_id] = room
        return room

    def background(self, camera: PinholeCamera) -> np.ndarray:
        """A copy of ``camera``'s frame without the hidden bodies, the arm where it is now."""
        c = self._c
        states = pybullet.getJointStates(self._arm, self._joints, physicsClientId=c)
        pose = np.array([s[0] for s in states]).tobytes()
        kept = self._layers.setdefault(camera.camera_id, OrderedDict())
        image = kept.get(pose)
        if image is not None:
            self.hits += 1
            kept.move_to_end(pose)
            return image.copy()
        self.misses += 1
        room_rgb, room_depth = self._room_of(camera)
        arm_rgb, arm_depth = self._with_hidden(self._hidden + tuple(self._others()), lambda: _render_rgbd(c, camera))
        front = arm_depth < room_depth
        image = room_rgb.copy()
        image[front] = arm_rgb[front]
        kept[pose] = image
        if len(kept) > _POSES_PER_CAMERA:
            kept.popitem(last=False)
        return image.copy()

    def forget(self, camera_id: str) -> None:
        """Drop ``camera_id``'s room and arm layers (the camera moved)."""
        self._room.pop(camera_id, None)
        self._layers.pop(camera_id, None)

    def throw_started(self) -> None:
        """Nothing to forget: the room stays, the arm's layers are kept by pose."""

    def cache_stats(self) -> dict[str, int]:
        """Frames whose arm layer was kept (hits) or rendered afresh (misses)."""
        return {"hits": self.hits, "misses": self.misses}
