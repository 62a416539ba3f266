"""The gripper markers' truth against the pictures: ``CameraTruth.markers_uv`` on the centroids of
the markers' colour blobs in rendered real-camera frames, at home and in catch poses with a caught
ball, and with the arm moving at each camera's exposure; and the thesis's lab, which has no
markers, renders and reports as before."""

from __future__ import annotations

import hashlib

import numpy as np
import pybullet

from vision_controller.arm.grasp import approach_poses_world
from vision_controller.arm.ik_selection import solve
from vision_controller.arm.model import ArmModel
from world_server.cell.profile import CellConfig, Profile
from world_server.cell.throws import generate_throws
from world_server.imaging.ball_path import BallPath
from world_server.imaging.camera_model import CameraMode, CameraModelConfig
from world_server.imaging.distortion import distort_pixels
from world_server.lab import Lab
from world_server.real_cameras import RealCameras
from world_server.robot.command_schedule import Command
from world_server.robot.markers import MARKERS
from world_server.task.episode import Episode

CELL = CellConfig.for_profile(Profile.REAL)
# Catch points of real-cell catches (seed 1's contacts), the ball coming in at 5.5 m/s, 20 deg down.
CATCHES = ([-2.9, 0.12, 0.74], [-2.86, -0.12, 0.69], [-3.0, -0.32, 0.8])
_CHROMA = np.array([m.rgb for m in MARKERS], dtype=float) / np.sum([m.rgb for m in MARKERS], axis=1)[:, None]


class _Still:
    def __init__(self, p_world):
        self.p_world = np.asarray(p_world, dtype=float)

    def at(self, t_s):
        return self.p_world


def _catch_q(p_world) -> np.ndarray:
    arm = ArmModel()
    T = approach_poses_world([p_world], [[-5.5, 0.0, -2.0]], tilt_fraction=[1.0], roll_rad=[0.0], yaw_offset_rad=[0.0])
    return solve(arm, arm.T_base_world @ T[0], CELL.home_q_rad).q


def _centroid(pixels: np.ndarray, k: int, uv: np.ndarray, half: int = 6) -> tuple[np.ndarray, int] | None:
    """The centroid of marker ``k``'s colour blob near ``uv``: saturated pixels whose chromaticity
    is nearest that marker's; None when fewer than 8 such pixels."""
    u0, v0 = np.round(uv).astype(int)
    vs, us = np.mgrid[max(v0 - half, 0) : v0 + half + 1, max(u0 - half, 0) : u0 + half + 1]
    vs, us = vs[vs < pixels.shape[0]], us[vs < pixels.shape[0]]
    keep = us < pixels.shape[1]
    vs, us = vs[keep], us[keep]
    p = pixels[vs, us].astype(float)
    d = np.linalg.norm((p / (p.sum(-1, keepdims=True) + 1e-9))[:, None] - _CHROMA[None], axis=-1)
    mine = (d.argmin(-1) == k) & (d[:, k] < 0.12) & (np.ptp(p, axis=-1) > 60)
    if mine.sum() < 8:
        return None
    return np.array([us[mine].mean(), vs[mine].mean()]), int(mine.sum())


def test_each_markers_true_image_is_on_its_colour_blob_at_home_and_in_catch_poses():
    errors = []
    with Lab(CELL) as lab:
        rig = RealCameras(lab, CameraModelConfig(mode=CameraMode.REAL, sensor=False), seed=5)  # geometry, no noise
        for i, p in enumerate([None, *CATCHES]):
            q = CELL.home_q_rad if p is None else _catch_q(p)
            lab.set_joints(q)
            ball = np.array([0.0, 0.0, -1.0]) if p is None else lab.T_world_tool()[:3, 3]  # caught: on the TCP
            lab.place_ball(ball)
            rig.follow(_Still(ball), throw_id=i)
            for cam in ("cam2", "cam3"):
                shot = rig.render(cam, 0, 0.0)
                assert shot.markers_uv.shape == (len(MARKERS), 2)
                for k, uv in enumerate(shot.markers_uv):
                    found = _centroid(shot.pixels, k, uv)
                    assert found is not None, (i, cam, MARKERS[k].name)  # all four in view, a caught ball or not
                    errors.append(np.linalg.norm(found[0] - uv))
    errors = np.array(errors)
    assert np.median(errors) <= 0.3 and errors.max() <= 0.75, errors  # a blob's edge shades toward its neighbour's hue


def test_the_thesis_lab_has_no_markers_and_renders_and_poses_as_before():
    # Digest of the thesis lab's renders, TCP poses and ball positions at two poses, computed with main.
    digest = hashlib.sha256()
    with Lab(CellConfig()) as lab:
        assert lab.markers_world() is None and lab.marker_positions_tool_m is None
        q_home = lab.cell.home_q_rad
        for k, q in enumerate([q_home, q_home + np.array([0.2, -0.1, 0.15, 0.3, -0.2, 0.4])]):
            lab.set_joints(q)
            lab.place_ball(np.array([-3.0, 0.1, 0.8]) if k else np.array([-1.5, -0.2, 1.2]))
            for cam in ("cam2", "cam3"):
                digest.update(lab.render(cam).tobytes())
            digest.update(lab.T_world_tool().tobytes())
            digest.update(lab.ball_world().tobytes())
    assert digest.hexdigest() == "cae16564094ada181f8480be7411ea48f40d27803c60fbc06ffdaa005847e40d"


def test_a_moving_arm_is_drawn_at_each_cameras_exposure_and_a_still_one_as_before():
    throw = generate_throws(1, seed=4)[0]
    with Lab(CELL) as lab:
        episode = Episode(lab, CELL, 0, throw, seed=3)
        rig = RealCameras(lab, CameraModelConfig(mode=CameraMode.REAL, sensor=False), seed=5)

        def pose_arm(t_s):
            lab.show_joints(episode.drawn_joints_at(t_s))

        path = BallPath(throw, episode.drag_k_per_m)
        rig.follow(path, throw_id=0, pose_arm=pose_arm)
        steps = CELL.steps_per_frame
        for _ in range(steps):  # frame 1: the arm still at home (its first command not yet in effect)
            episode.step()
        for cam in ("cam2", "cam3"):
            drawn = rig.render(cam, 1, episode.t_s)
            rig.follow(path, throw_id=0)  # the same throw, the arm drawn at the tick
            assert np.array_equal(rig.render(cam, 1, episode.t_s).pixels, drawn.pixels)
            rig.follow(path, throw_id=0, pose_arm=pose_arm)
        episode.submit(Command(0, 1, _catch_q([-2.9, -0.6, 0.5])))  # far from home: the arm at speed
        offsets, errors, nearer = [], [], []
        for frame in range(2, 13):
            for _ in range(steps):
                episode.step()
            if frame < 7:
                continue  # the arm at 1-2 m/s from here on
            at_tick = lab.markers_world()  # (writes the posed joints)
            joints = pybullet.getJointStates(lab.robot, range(pybullet.getNumJoints(lab.robot)))
            for cam in ("cam2", "cam3"):
                shot = rig.render(cam, frame, episode.t_s)
                camera, dist = rig.true_cameras[cam], rig.dist_coeffs[cam]
                with lab.kept_joints():
                    lab.show_joints(episode.drawn_joints_at(shot.t_exposure_s))
                    uv_exposure = distort_pixels(camera.project(lab.markers_world()), camera.K, dist)
                np.testing.assert_allclose(shot.markers_uv, uv_exposure, atol=1e-9)
                uv_tick = distort_pixels(camera.project(at_tick), camera.K, dist)
                offsets.extend(np.linalg.norm(uv_tick - uv_exposure, axis=1))
                for k, uv in enumerate(uv_exposure):
                    found = _centroid(shot.pixels, k, uv)
                    if found is not None:
                        errors.append(np.linalg.norm(found[0] - uv))
                        nearer.append(np.linalg.norm(found[0] - uv_tick[k]) - errors[-1])
            after = pybullet.getJointStates(lab.robot, range(pybullet.getNumJoints(lab.robot)))
            assert after == joints  # the physics' joints put back bit for bit
    errors = np.array(errors)
    assert np.median(offsets) > 3.0, offsets  # drawn at the tick, the blobs would be pixels off
    assert min(nearer) > 2.0, nearer  # every blob is at its exposure's projection, none at its tick's
    # (a blob the arm starts to hide, violet's in cam3 at the last frames, drifts by ~1 px)
    assert len(errors) >= 40 and np.median(errors) <= 0.3 and np.quantile(errors, 0.9) <= 0.5, errors
