"""The lab's clutter as PyBullet bodies (``world_server.cell.clutter`` says what and where): textured
floor and walls, the bench with its green object and the swinging cable, all visual only."""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import pybullet

from world_server.cell.clutter import BENCH, CABLE, GREEN_OBJECT, SURFACES, Box, SwingingCable, texture

__all__ = ["ClutterBodies", "add_clutter", "pose_cable"]

# The textured floor sits this far above the ground's plane (z = 0), so the two faces never fight
# for the same depth in the renderer; the ball lands on the ground below it.
_FLOOR_LIFT_M = 0.001


@dataclass(frozen=True)
class ClutterBodies:
    """The clutter's body ids: the surfaces (floor first), the bench, the green object, the cable."""

    surfaces: tuple[int, ...]
    bench: int
    green_object: int
    cable: int


def _visual_body(c: int, visual: int, position) -> int:
    # No collision shape: nothing the ball flies near, so nothing physics need know of.
    return pybullet.createMultiBody(0.0, -1, visual, basePosition=list(position), physicsClientId=c)


def _box(c: int, box: Box, lift_m: float = 0.0) -> int:
    visual = pybullet.createVisualShape(
        pybullet.GEOM_BOX, halfExtents=list(box.half_extents_m), rgbaColor=list(box.rgba), physicsClientId=c
    )
    x, y, z = box.center_m
    return _visual_body(c, visual, (x, y, z + lift_m))


def add_clutter(c: int, cell_seed: int, cable: SwingingCable = CABLE) -> ClutterBodies:
    """Add the clutter of the cell built with ``cell_seed`` (its textures) to client ``c``."""
    surfaces = []
    with tempfile.TemporaryDirectory() as tmp:
        for index, surface in enumerate(SURFACES):
            body = _box(c, surface.box, _FLOOR_LIFT_M if index == 0 else 0.0)
            path = Path(tmp) / f"surface{index}.png"
            cv2.imwrite(str(path), cv2.cvtColor(texture(surface.kind, cell_seed), cv2.COLOR_RGB2BGR))
            tex = pybullet.loadTexture(str(path), physicsClientId=c)
            pybullet.changeVisualShape(body, -1, textureUniqueId=tex, physicsClientId=c)
            surfaces.append(body)
    bench = _box(c, BENCH)
    mug = _visual_body(
        c,
        pybullet.createVisualShape(
            pybullet.GEOM_CYLINDER,
            radius=GREEN_OBJECT.radius_m,
            length=GREEN_OBJECT.height_m,
            rgbaColor=list(GREEN_OBJECT.rgba),
            physicsClientId=c,
        ),
        GREEN_OBJECT.center_m,
    )
    cable_body = _visual_body(
        c,
        pybullet.createVisualShape(
            pybullet.GEOM_CYLINDER,
            radius=cable.radius_m,
            length=cable.length_m,
            rgbaColor=list(cable.rgba),
            physicsClientId=c,
        ),
        cable.pose_at(0.0)[0],
    )
    return ClutterBodies(tuple(surfaces), bench, mug, cable_body)


def pose_cable(c: int, body: int, cable: SwingingCable, t_s: float) -> None:
    """Put the cable body where ``cable`` swings at time ``t_s``."""
    center, q_xyzw = cable.pose_at(t_s)
    pybullet.resetBasePositionAndOrientation(body, center.tolist(), q_xyzw.tolist(), physicsClientId=c)
