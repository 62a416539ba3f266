"""The real cell's ball-free frames made from the last one by re-rendering only the arm's window:
the window holds every pixel the arm fills, and the frame is the full render but at rare edge
pixels (docs/lab.md, "Camera frames")."""

from itertools import product

import numpy as np
import pybullet
import pytest

from world_server.cell.profile import CellConfig, Profile
from world_server.imaging.rendering import arm_box
from world_server.lab import Lab
from world_server.robot import urdf as robot

_LIMITS_RAD = robot.JOINT_LIMITS_RAD[:, 0] + 1e-3, robot.JOINT_LIMITS_RAD[:, 1] - 1e-3
_BALL_IN_VIEW = [-1.0, 0.0, 1.2]  # in both views, away from the arm: the background is used


def _poses(seed: int, n: int, home: np.ndarray):
    """A seeded walk of arm poses: small moves, as between frames, and every tenth a jump."""
    rng, q = np.random.default_rng(seed), home.copy()
    for i in range(n):
        q = np.clip(q + rng.normal(0.0, 0.03 if i % 10 else 0.4, 6), *_LIMITS_RAD)
        yield q


@pytest.fixture(scope="module")
def lab():
    with Lab(CellConfig.for_profile(Profile.REAL)) as lab:
        yield lab


def _corners(lab: Lab) -> np.ndarray:
    """The corners of the arm's moving links' world bounding boxes, as PyBullet gives them."""
    c = lab.client_id
    boxes = [
        pybullet.getAABB(lab.robot, link, physicsClientId=c)
        for link in range(pybullet.getNumJoints(lab.robot, physicsClientId=c))
    ]
    return np.array(
        [[hi if pick else lo for pick, lo, hi in zip(sel, *box)] for box in boxes for sel in product((0, 1), repeat=3)]
    )


def test_the_arm_box_holds_every_pixel_the_arm_fills(lab):
    with Lab(CellConfig.for_profile(Profile.REAL)) as bare:
        c = bare.client_id
        for link in range(pybullet.getNumJoints(bare.robot, physicsClientId=c)):
            pybullet.changeVisualShape(bare.robot, link, rgbaColor=(0.0, 0.0, 0.0, 0.0), physicsClientId=c)
        bare.place_ball([3.0, 0.0, 1.0])  # behind both cameras
        no_arm = {cam: bare.render(cam, cached=False) for cam in bare.cameras}
    lab.place_ball([3.0, 0.0, 1.0])
    for q in _poses(4, 30, lab.cell.home_q_rad):
        lab.set_joints(q)
        for cam, camera in lab.cameras.items():
            v, u = np.nonzero(np.any(lab.render(cam, cached=False) != no_arm[cam], axis=2))
            u0, v0, u1, v1 = arm_box(camera, _corners(lab))
            assert len(u) > 100 and u0 <= u.min() and u.max() < u1 and v0 <= v.min() and v.max() < v1


def test_the_arm_box_needs_every_point_in_front_of_the_camera(lab):
    camera = lab.cameras["cam2"]
    centre = camera.T_world_camera[:3, 3]
    assert arm_box(camera, np.array([centre + camera.T_world_camera[:3, 2], centre])) is None


def test_a_frame_built_on_the_last_ones_window_is_the_full_render_but_at_rare_edge_pixels(lab):
    lab.place_ball(_BALL_IN_VIEW)
    frames = differing = worst = 0
    for q in _poses(3, 150, lab.cell.home_q_rad):
        lab.set_joints(q)
        for cam in lab.cameras:
            fast, full = lab.render(cam).astype(int), lab.render(cam, cached=False).astype(int)
            frames += 1
            off = np.abs(fast - full).max(axis=2)
            differing += int(np.count_nonzero(off))
            worst = max(worst, int(np.count_nonzero(off)))
            for v, u in zip(*np.nonzero(off)):
                # An edge pixel: the full render's neighbourhood is not of one colour.
                around = full[max(v - 1, 0) : v + 2, max(u - 1, 0) : u + 2].reshape(-1, 3)
                assert np.ptp(around, axis=0).any()
    # Measured: 14 pixels in 300 frames of this walk, never more than 2 in a frame.
    assert frames == 300 and differing <= 30 and worst <= 3
