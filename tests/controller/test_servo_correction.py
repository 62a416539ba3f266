"""The gripper's pose from its markers, and each camera's correction learnt from them: a camera
moved after calibration is found within a few throws; with none, the correction stays none."""

import math
from dataclasses import replace

import numpy as np
import pytest

from protocol.conventions import projection
from vision_controller.cameras.triangulation import StereoPair
from vision_controller.servo.correction import (
    CorrectionConfig,
    PoseCorrection,
    corrected_projection,
    split_projection,
    update_correction,
)
from vision_controller.servo.gripper_pose import marker_points, project_points, rotation, solve_tool_pose
from world_server.cell.layout import CAMERA_IDS, CAMERA_K, T_WORLD_CAMERA

# A palm's back and the fingers' bases: 4 markers spread over ~12 cm of the tool frame.
MARKERS_TOOL_M = np.array([[-0.06, 0.0, -0.05], [0.04, 0.05, -0.04], [0.04, -0.05, -0.04], [-0.02, 0.0, -0.10]])
REGION = (np.array([-3.3, -0.5, 0.5]), np.array([-2.7, 0.3, 1.1]))


def _cameras():
    return {cam: projection(CAMERA_K[cam], T_WORLD_CAMERA[cam]) for cam in CAMERA_IDS}


def _moved(P, rotation_deg, offset_m, rng):
    """``P`` moved in its own frame by a rotation of ``rotation_deg`` about a random axis and a
    random offset of ``offset_m``."""
    axis = rng.normal(size=3)
    xi = np.concatenate([math.radians(rotation_deg) * axis / np.linalg.norm(axis), offset_m * rng.normal(size=3)])
    xi[3:] *= offset_m / np.linalg.norm(xi[3:])
    return corrected_projection(P, PoseCorrection(xi, np.eye(6), np.zeros((6, 6)), np.zeros(6))), xi


def _tool_poses(rng, count):
    """Tool poses facing the cameras over the catch region (the gripper along world +x, turned a little)."""
    R0 = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    poses = []
    for _ in range(count):
        T = np.eye(4)
        T[:3, :3] = rotation(rng.normal(scale=0.3, size=3)) @ R0
        T[:3, 3] = rng.uniform(*REGION)
        poses.append(T)
    return poses


def _region_points(rng, n=200):
    return rng.uniform(*REGION, size=(n, 3))


def test_split_projection_round_trip():
    for P in _cameras().values():
        K, T = split_projection(P)
        assert np.allclose(projection(K, np.linalg.inv(T)), P, atol=1e-6)
    with pytest.raises(ValueError, match="finite"):
        split_projection(np.full((3, 4), np.nan))


def test_tool_pose_from_both_cameras():
    rng = np.random.default_rng(240)
    cams = _cameras()
    for T_true in _tool_poses(rng, 30):
        p = marker_points(T_true, MARKERS_TOOL_M)
        uv = [project_points(P, p) + rng.normal(scale=0.2, size=(4, 2)) for P in cams.values()]
        uv[1][rng.integers(4)] = np.nan  # one marker hidden from one camera
        guess = T_true.copy()
        guess[:3, 3] += rng.normal(scale=0.01, size=3)
        guess[:3, :3] = rotation(rng.normal(scale=0.02, size=3)) @ guess[:3, :3]
        pose = solve_tool_pose(
            projections=list(cams.values()),
            uv=uv,
            sigma_px=[np.full(4, 0.2)] * 2,
            positions_tool_m=MARKERS_TOOL_M,
            T_world_tool_guess=guess,
        )
        assert pose is not None and pose.observations == 7
        error = pose.T_world_tool[:3, 3] - T_true[:3, 3]
        sigma = np.sqrt(np.diag(pose.covariance)[3:])
        assert np.all(np.abs(error) < 5 * sigma + 1e-4), (error, sigma)
        assert np.linalg.norm(error) < 0.02
    few = [np.full((4, 2), np.nan)] * 2
    assert (
        solve_tool_pose(
            projections=list(cams.values()),
            uv=few,
            sigma_px=[np.full(4, 0.2)] * 2,
            positions_tool_m=MARKERS_TOOL_M,
            T_world_tool_guess=np.eye(4),
        )
        is None
    )


def _run(rng, true_cams, cal_cams, throws, frames_per_throw=12, config=CorrectionConfig(), start=None):
    corrections = start or {cam: PoseCorrection.none(config) for cam in cal_cams}
    history = []
    for _ in range(throws):
        for T in _tool_poses(rng, frames_per_throw):
            p = marker_points(T, MARKERS_TOOL_M)
            for cam in cal_cams:
                uv = project_points(true_cams[cam], p) + rng.normal(scale=0.2, size=(4, 2))
                K, T = split_projection(cal_cams[cam])
                corrections[cam] = update_correction(
                    corrections[cam], K=K, T_camera_world=T, p_world=p, uv=uv, sigma_px=np.full(4, 0.2), config=config
                ).correction
        history.append(dict(corrections))
    return corrections, history


def _catch_error_m(rng, true_cams, cal_cams, corrections):
    """RMS over the catch region of points seen by the true cameras, triangulated by the corrected ones."""
    pts = _region_points(rng)
    pair = StereoPair(*(corrected_projection(cal_cams[c], corrections[c]) for c in CAMERA_IDS))
    uv = {c: project_points(true_cams[c], pts) for c in CAMERA_IDS}
    est = np.array([pair.triangulate(uv["cam2"][i], uv["cam3"][i]) for i in range(len(pts))])
    return float(np.sqrt(np.mean(np.sum((est - pts) ** 2, axis=1))))


@pytest.mark.parametrize("knocked", ["cam2", "cam3"])
def test_knocked_camera_found_within_a_few_throws(knocked):
    rng = np.random.default_rng(31 if knocked == "cam2" else 32)
    cal = _cameras()
    true = dict(cal)
    true[knocked], xi = _moved(cal[knocked], 0.5, 0.01, rng)
    none = {c: PoseCorrection.none() for c in CAMERA_IDS}
    before = _catch_error_m(rng, true, cal, none)
    assert before > 0.01  # open loop: a centimetre or more off
    corrections, history = _run(rng, true, cal, throws=3)
    after = [_catch_error_m(rng, true, cal, h) for h in history]
    assert after[-1] < 0.005, after  # the shift part of the knock explained by a turn
    # the image the corrected camera predicts over the region is the true camera's
    pts = _region_points(rng)
    shift = project_points(corrected_projection(cal[knocked], corrections[knocked]), pts) - project_points(
        true[knocked], pts
    )
    assert np.abs(shift).max() < 0.3


def test_no_error_stays_no_correction():
    rng = np.random.default_rng(33)
    cal = _cameras()
    corrections, _ = _run(rng, cal, cal, throws=5)
    assert _catch_error_m(rng, cal, cal, corrections) < 0.0015
    for c in CAMERA_IDS:
        pts = _region_points(rng)
        shift = project_points(corrected_projection(cal[c], corrections[c]), pts) - project_points(cal[c], pts)
        assert np.abs(shift).max() < 0.1


def test_correction_within_its_noise_is_not_applied_a_knock_is():
    """With no error the learnt correction is noise under its own covariance and the ball's cameras
    take none of it (the calibration as it was); a knock's stands out and is applied at once."""
    rng = np.random.default_rng(35)
    cal = _cameras()
    config = CorrectionConfig()
    corrections, history = _run(rng, cal, cal, throws=5)
    for c in CAMERA_IDS:
        assert np.any(corrections[c].xi != 0.0)  # learnt something: the noise
        for learnt in history:
            assert learnt[c].significance < config.apply_gate
            assert np.all(learnt[c].applied(config).xi == 0.0)
            assert learnt[c].applied(config).updates == learnt[c].updates  # what it knows kept
    true = dict(cal)
    true["cam3"], _ = _moved(cal["cam3"], 0.5, 0.01, rng)
    corrections, history = _run(rng, true, cal, throws=1)
    assert history[0]["cam3"].significance > 100.0 * config.apply_gate
    assert history[0]["cam3"].applied(config) is history[0]["cam3"]
    assert np.all(history[0]["cam2"].applied(config).xi == 0.0)
    applied = {c: corrections[c].applied(config) for c in CAMERA_IDS}
    assert _catch_error_m(rng, true, cal, applied) < 0.005
    with pytest.raises(ValueError, match="apply_gate"):
        CorrectionConfig(apply_gate=0.0)


def test_knock_after_learning_is_relearned():
    """Learnt a camera's place, then it is knocked again: the change is seen and learnt afresh."""
    rng = np.random.default_rng(34)
    cal = _cameras()
    true = dict(cal)
    true["cam3"], _ = _moved(cal["cam3"], 0.5, 0.01, rng)
    corrections, _ = _run(rng, true, cal, throws=4)
    true["cam3"], _ = _moved(true["cam3"], 0.5, 0.01, rng)
    corrections, history = _run(rng, true, cal, throws=2, start=corrections)
    assert _catch_error_m(rng, true, cal, history[-1]) < 0.005


def test_correction_refusals():
    with pytest.raises(ValueError, match="forgetting"):
        CorrectionConfig(forgetting=1.5)
    K, T = split_projection(_cameras()["cam2"])
    with pytest.raises(ValueError, match="expected p_world"):
        update_correction(
            PoseCorrection.none(),
            K=K,
            T_camera_world=T,
            p_world=np.zeros((2, 3)),
            uv=np.zeros((3, 2)),
            sigma_px=np.ones(3),
        )
    # nothing seen: forgets, learns nothing
    up = update_correction(
        PoseCorrection.none(),
        K=K,
        T_camera_world=T,
        p_world=np.zeros((1, 3)) + [-3, 0, 1],
        uv=np.full((1, 2), np.nan),
        sigma_px=[0.2],
    )
    assert not up.used.any() and math.isnan(up.nis) and np.all(up.correction.xi == 0)


def test_lens_and_pose_converge_to_the_true_k1():
    """Nominal cameras (no distortion, the drawing's focal length and pose) against true ones
    with k1, a focal length off and a mounting error: the 8-parameter correction learns k1 and
    the focal length, and the corrected rig images the catch region as the true cameras do."""
    import cv2

    from vision_controller.cameras.intrinsics import undistort_px
    from vision_controller.servo.correction import corrected_intrinsics

    config = CorrectionConfig(
        prior_roll_rad=math.radians(0.5),
        prior_translation_m=0.01,
        prior_depth_m=0.1,
        prior_k1=0.3,
        prior_focal_rel=0.02,
    )
    truth = {"cam2": (-0.17, 0.015), "cam3": (-0.29, -0.012)}
    for seed in range(3):
        rng = np.random.default_rng(260 + seed)
        nominal = _cameras()
        lenses, corrections = {}, {cam: PoseCorrection.none(config) for cam in CAMERA_IDS}
        for cam, (k1, focal_rel) in truth.items():
            moved, _ = _moved(nominal[cam], 0.4, 0.008, rng)
            K_true, T_true = split_projection(moved)
            K_true[:2, :2] *= 1.0 + focal_rel
            lenses[cam] = (K_true, np.array([k1, 0.0, 0.0, 0.0, 0.0]), T_true)

        def seen(cam, p, lenses=lenses):
            K, dist, T = lenses[cam]
            rvec = cv2.Rodrigues(T[:3, :3])[0]
            return cv2.projectPoints(p.reshape(-1, 1, 3), rvec, T[:3, 3], K, dist)[0].reshape(-1, 2)

        for T_tool in _tool_poses(rng, 60):
            p = marker_points(T_tool, MARKERS_TOOL_M)
            for cam in CAMERA_IDS:
                K, T = split_projection(nominal[cam])
                uv = seen(cam, p) + rng.normal(scale=0.2, size=(4, 2))
                corrections[cam] = update_correction(
                    corrections[cam], K=K, T_camera_world=T, p_world=p, uv=uv, sigma_px=np.full(4, 0.2), config=config
                ).correction
        for cam, (k1, focal_rel) in truth.items():
            assert corrections[cam].learns_lens
            assert abs(corrections[cam].k1 - k1) < 0.03, (cam, corrections[cam].k1, k1)
            # At 5 m a focal length off looks like the camera nearer: the two trade, held by the prior,
            # so the focal length is learnt loosely; the region's images below are what counts.
            assert abs(corrections[cam].focal_rel - focal_rel) < 0.02, (cam, corrections[cam].focal_rel)
        # The catch region through the true lenses, undistorted by the learnt ones, triangulated.
        pts = _region_points(rng)
        pair = StereoPair(*(corrected_projection(nominal[c], corrections[c]) for c in CAMERA_IDS))
        uv = {}
        for c in CAMERA_IDS:
            K_learnt = corrected_intrinsics(split_projection(nominal[c])[0], corrections[c])
            uv[c] = undistort_px(seen(c, pts), K_learnt, np.array([corrections[c].k1, 0.0, 0.0, 0.0, 0.0]))
        est = np.array([pair.triangulate(uv["cam2"][i], uv["cam3"][i]) for i in range(len(pts))])
        rms_m = float(np.sqrt(np.mean(np.sum((est - pts) ** 2, axis=1))))
        assert rms_m < 0.003, rms_m


def test_lens_prior_refusal():
    with pytest.raises(ValueError, match="prior_k1 must be finite and > 0"):
        CorrectionConfig(prior_k1=-0.1)


def test_lens_projection_derivatives_with_k2():
    """The analytic derivatives of the radial lens by the point, k1, focal_rel and k2 against
    central differences."""
    from vision_controller.servo.correction import lens_projection

    rng = np.random.default_rng(281)
    K = CAMERA_K["cam2"]
    q = np.column_stack([rng.uniform(-1.5, 1.5, 20), rng.uniform(-1.0, 1.0, 20), rng.uniform(4.0, 6.0, 20)])
    k1, focal_rel, k2 = -0.21, 0.012, 0.09
    _, J = lens_projection(K, k1, focal_rel, q, k2)
    assert J.shape == (20, 2, 6)
    h = 1e-6
    for i in range(3):
        dq = np.zeros(3)
        dq[i] = h
        num = (lens_projection(K, k1, focal_rel, q + dq, k2)[0] - lens_projection(K, k1, focal_rel, q - dq, k2)[0]) / (
            2 * h
        )
        assert np.allclose(J[:, :, i], num, rtol=1e-5, atol=1e-4)
    for j, (dk1, df, dk2) in enumerate([(h, 0, 0), (0, h, 0), (0, 0, h)]):
        up = lens_projection(K, k1 + dk1, focal_rel + df, q, k2 + dk2)[0]
        down = lens_projection(K, k1 - dk1, focal_rel - df, q, k2 - dk2)[0]
        assert np.allclose(J[:, :, 3 + j], (up - down) / (2 * h), rtol=1e-5, atol=1e-4)


def test_the_lens_prior_has_a_mean():
    """With the field's lens prior the correction starts at its mean, stays there while nothing is
    seen, and goes back to it when what the images said is dropped."""
    from vision_controller.servo.observer import ServoConfig

    config = replace(ServoConfig().uncalibrated, prior_k2=0.03, prior_k2_mean=0.095)
    none = PoseCorrection.none(config)
    assert len(none.xi) == 9 and none.learns_lens
    assert (none.k1, none.k2) == (config.prior_k1_mean, config.prior_k2_mean)
    assert np.array_equal(none.dist, [config.prior_k1_mean, config.prior_k2_mean, 0.0, 0.0, 0.0])
    K, T = split_projection(_cameras()["cam2"])
    p = marker_points(_tool_poses(np.random.default_rng(282), 1)[0], MARKERS_TOOL_M)
    blind = update_correction(
        none, K=K, T_camera_world=T, p_world=p, uv=np.full((4, 2), np.nan), sigma_px=np.full(4, 0.2), config=config
    )
    assert np.array_equal(blind.correction.xi, none.xi)
    # An image taken as if the lens had none: it pulls k1 and k2 toward 0; forgotten, back at the mean.
    uv = project_points(K @ T[:3], p)
    learnt = update_correction(
        none, K=K, T_camera_world=T, p_world=p, uv=uv, sigma_px=np.full(4, 0.2), config=config
    ).correction
    assert not np.allclose(learnt.xi, none.xi)
    assert np.array_equal(learnt.forgotten().xi, none.xi)
    nominal = PoseCorrection.none(ServoConfig().uncalibrated)  # the nominal calibration's: k1 only
    assert len(nominal.xi) == 8 and (nominal.k1, nominal.k2) == (-0.235, 0.0)
    with pytest.raises(ValueError, match="prior_k2 needs prior_k1"):
        CorrectionConfig(prior_k2=0.03)


def test_lens_with_k2_learnt_under_the_field_prior():
    """True lenses with k2 (the world's kind: k1 and k2 both): with markers all over the catch
    region the 9-parameter correction under the field's prior learns k1 and k2, and the region
    triangulated through the learnt lenses is within 3 mm RMS."""
    import cv2

    from vision_controller.cameras.intrinsics import undistort_px
    from vision_controller.servo.correction import corrected_intrinsics
    from vision_controller.servo.observer import ServoConfig

    field = replace(ServoConfig().uncalibrated, prior_k2=0.03, prior_k2_mean=0.095)
    truth = {"cam2": (-0.14, 0.012, 0.11), "cam3": (-0.27, -0.01, 0.05)}
    rng = np.random.default_rng(283)
    nominal = _cameras()
    lenses = {}
    for cam, (k1, focal_rel, k2) in truth.items():
        moved, _ = _moved(nominal[cam], 0.4, 0.008, rng)
        K_true, T_true = split_projection(moved)
        K_true[:2, :2] *= 1.0 + focal_rel
        lenses[cam] = (K_true, np.array([k1, k2, 0.0, 0.0, 0.0]), T_true)

    def seen(cam, p):
        K, dist, T = lenses[cam]
        return cv2.projectPoints(p.reshape(-1, 1, 3), cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], K, dist)[0].reshape(-1, 2)

    def learnt(config, poses):
        corrections = {cam: PoseCorrection.none(config) for cam in CAMERA_IDS}
        for T_tool in poses:
            p = marker_points(T_tool, MARKERS_TOOL_M)
            for cam in CAMERA_IDS:
                K, T = split_projection(nominal[cam])
                corrections[cam] = update_correction(
                    corrections[cam],
                    K=K,
                    T_camera_world=T,
                    p_world=p,
                    uv=seen(cam, p) + rng.normal(scale=0.2, size=(4, 2)),
                    sigma_px=np.full(4, 0.2),
                    config=config,
                ).correction
        return corrections

    def region_rms_m(corrections):
        pair = StereoPair(*(corrected_projection(nominal[c], corrections[c]) for c in CAMERA_IDS))
        uv = {
            c: undistort_px(
                seen(c, pts), corrected_intrinsics(split_projection(nominal[c])[0], corrections[c]), corrections[c].dist
            )
            for c in CAMERA_IDS
        }
        est = np.array([pair.triangulate(uv["cam2"][i], uv["cam3"][i]) for i in range(len(pts))])
        return float(np.sqrt(np.mean(np.sum((est - pts) ** 2, axis=1))))

    pts = _region_points(rng)
    everywhere = learnt(field, _tool_poses(rng, 80))
    for cam, (k1, _, k2) in truth.items():
        assert abs(everywhere[cam].k1 - k1) < 0.05, (cam, everywhere[cam].k1, k1)
        assert abs(everywhere[cam].k2 - k2) < 0.05, (cam, everywhere[cam].k2, k2)
    assert region_rms_m(everywhere) < 0.003
