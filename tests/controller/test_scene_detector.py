"""The scene detector on real-camera frames rendered here (the world's RealCameras in a cluttered
room: the green mug on the bench, the swinging cable, sensor noise, blur, lens): it finds the ball
and never the mug, fits a blurred ball's centre and direction, and a change of light makes no
detection. The truth each frame is judged by comes from the world's cameras; the detector gets
the pixels and the stamp only."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.conventions import projection
from vision_controller.config import Detector, PlannerConfig
from vision_controller.perception.background import BackgroundConfig, GreenBackground
from vision_controller.perception.color import PixelBox
from vision_controller.perception.scene import SceneConfig, SceneDetector, fit_smear
from vision_controller.perception.tracking import BallTracker
from vision_controller.pipeline import CatchPlanner, StereoRig
from world_server.cell.clutter import LightingConfig, throw_lighting
from world_server.cell.layout import CAMERA_IDS, CAMERA_K, CAMERA_RATE_HZ, T_WORLD_CAMERA
from world_server.cell.profile import CellConfig, Profile
from world_server.cell.throws import WINDOWS, generate_throws
from world_server.imaging.camera_model import CameraMode, CameraModelConfig
from world_server.lab import Lab
from world_server.real_cameras import RealCameras

CELL = CellConfig.for_profile(Profile.REAL)
SEED = 7
THROWS = generate_throws(3, 5, WINDOWS[CELL.window])
FRAMES = 18
MUG_UV_CAM2 = np.array([231.0, 134.0])  # the green mug's image in cam2 (docs/cameras.md)


@pytest.fixture(scope="module")
def lab():
    with Lab(CELL) as lab:
        yield lab


def _frames(rig: RealCameras, throw_id: int):
    """(camera id, frame, its CameraFrame) of one throw, the cameras' images in tick order."""
    rig.throw_started(throw_id, THROWS[throw_id], 0.012)
    for frame in range(FRAMES):
        for cam in CAMERA_IDS:
            yield cam, frame, rig.render(cam, frame, frame / CAMERA_RATE_HZ)


@pytest.fixture(scope="module")
def shots(lab):
    """Three throws of the real cameras, every part on (the mug and the cable in view)."""
    rig = RealCameras(lab, CameraModelConfig(mode=CameraMode.REAL), seed=SEED)
    return [list(_frames(rig, throw_id)) for throw_id in range(len(THROWS))]


def test_the_scene_detector_finds_the_ball_and_never_the_mug(shots):
    scene, color = SceneDetector(), BallTracker()
    visible = found = 0
    color_chose_the_mug = 0
    for throw in shots:
        scene.reset(), color.reset()
        for cam, frame, shot in throw:
            detection = scene.detect(cam, shot.stamp_s, shot.pixels).detection
            theirs = color.detect(cam, shot.stamp_s, shot.pixels).detection
            if theirs is not None and cam == "cam2" and np.linalg.norm(theirs.uv - MUG_UV_CAM2) < 6.0:
                color_chose_the_mug += 1
            if detection is not None:
                # Whatever it finds is the ball, within the centroid's accuracy: never the mug.
                assert shot.uv is not None and np.linalg.norm(detection.uv - shot.uv) < 1.5, (cam, frame)
            if shot.in_view:
                visible += 1
                found += detection is not None
    assert color_chose_the_mug > 10  # the clutter is there: the largest green blob is often the mug
    # Lost: the first frames the background knows nothing of (the ball then still in the hand),
    # a ball touching the frame's edge or the mug.
    assert visible > 90 and found >= visible - 6, (found, visible)


def test_the_centroid_keeps_the_colour_detectors_accuracy(shots):
    scene = SceneDetector()
    errors = []
    for throw in shots:
        scene.reset()
        for cam, _, shot in throw:
            detection = scene.detect(cam, shot.stamp_s, shot.pixels).detection
            if detection is not None:
                errors.append(np.linalg.norm(detection.uv - shot.uv))
    assert np.median(errors) < 0.3 and np.percentile(errors, 99) < 1.0, (np.median(errors), max(errors))


def test_the_scene_detector_tracks_in_a_window(shots):
    scene = SceneDetector()
    windowed = [scene.detect(cam, shot.stamp_s, shot.pixels).windowed for cam, _, shot in shots[1]]
    assert sum(windowed) > 0.7 * len(windowed)


def _capsule(uv0, uv1, radius_px: float, shape=(60, 80), supersample: int = 8) -> np.ndarray:
    """Coverage (h, w) of a disc swept uniformly from ``uv0`` to ``uv1`` (pixel centres at integers)."""
    h, w = shape
    s = supersample
    v, u = (np.mgrid[0 : h * s, 0 : w * s] + 0.5) / s - 0.5
    covered = np.zeros((h * s, w * s))
    for f in np.linspace(0.0, 1.0, 41):
        c = (1 - f) * np.asarray(uv0) + f * np.asarray(uv1)
        covered += (u - c[0]) ** 2 + (v - c[1]) ** 2 <= radius_px**2
    return (covered / 41).reshape(h, s, w, s).mean(axis=(1, 3))


@pytest.mark.parametrize("angle_deg", [0.0, 35.0, 100.0, 160.0])
def test_a_capsules_fit_gives_its_centre_length_and_direction(angle_deg):
    rng = np.random.default_rng(3)
    for length_px in (0.0, 4.0, 10.0):
        centre = np.array([40.0, 30.0]) + rng.uniform(-0.5, 0.5, 2)
        direction = np.array([math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))])
        weight = _capsule(centre - 0.5 * length_px * direction, centre + 0.5 * length_px * direction, 5.0)
        uv, radius_px, smear = fit_smear(weight, 0, 0)
        np.testing.assert_allclose(uv, centre, atol=0.02)
        # The length comes from a difference of variances (the pixel grid's share is ~0.02 px^2):
        # compared squared; 41 instants spread a little wider than a continuous sweep (42 / 40).
        assert smear.length_px**2 == pytest.approx(length_px**2 * 42 / 40, abs=0.5)
        assert radius_px == pytest.approx(5.0, abs=0.1)
        if length_px:
            assert abs(float(smear.direction @ direction)) > math.cos(math.radians(1.0))


def test_fit_smear_rejects_what_is_no_image():
    with pytest.raises(ValueError, match="expected an \\(h, w\\) weight image"):
        fit_smear(np.ones(5), 0, 0)
    with pytest.raises(ValueError, match="the weights cover nothing"):
        fit_smear(np.zeros((4, 4)), 0, 0)


def test_a_blurred_balls_centre_and_direction_against_the_truth(lab):
    """A 10 ms exposure smears the ball near the cameras by up to 16 px: the fitted centre is the
    ball at mid-exposure, the major axis the way it went. (Sensor off: at 10 ms it saturates the
    room, docs/cameras.md.)"""
    exposure_s = 0.010
    config = CameraModelConfig(mode=CameraMode.REAL, exposure_s=exposure_s, sensor=False)
    rig = RealCameras(lab, config, seed=SEED)
    scene = SceneDetector()
    errors, angles_deg, ratios = [], [], []
    for throw_id in range(len(THROWS)):
        scene.reset()
        rig.throw_started(throw_id, THROWS[throw_id], 0.012)
        for frame in range(10):
            for cam in CAMERA_IDS:
                shot = rig.render(cam, frame, frame / CAMERA_RATE_HZ)
                detection = scene.detect(cam, shot.stamp_s, shot.pixels).detection
                if detection is None or shot.t_exposure_s < exposure_s:
                    continue  # not found, or still in the hand when the shutter opened
                errors.append(np.linalg.norm(detection.uv - shot.uv))
                opened, _ = rig.truth(cam, shot.t_exposure_s - 0.5 * exposure_s)
                closed, _ = rig.truth(cam, shot.t_exposure_s + 0.5 * exposure_s)
                length_px = float(np.linalg.norm(closed - opened))
                if length_px < 6.0:
                    continue  # shorter, the lens and the perspective shape the image as much
                cosine = abs(float(detection.smear.direction @ (closed - opened))) / length_px
                angles_deg.append(math.degrees(math.acos(min(cosine, 1.0))))
                ratios.append(detection.smear.length_px / length_px)
    assert len(errors) > 40 and np.median(errors) < 0.3 and max(errors) < 1.0, (np.median(errors), max(errors))
    assert len(angles_deg) >= 10 and max(angles_deg) < 12.0, angles_deg
    # The colour threshold flattens the streak's partly covered ends: its length comes out long.
    assert 0.8 < min(ratios) and max(ratios) < 2.2, ratios


def _empty_room_frames(lab: Lab, throw_ids) -> list[tuple[str, float, np.ndarray]]:
    """Frames of the cluttered room with the ball far out of view, each throw at its own light."""
    rig = RealCameras(lab, CameraModelConfig(mode=CameraMode.REAL), seed=SEED)

    class _Away:
        def at(self, t_s):
            return np.array([40.0, 0.0, -20.0])

    frames = []
    for throw_id in throw_ids:
        rig.follow(_Away(), throw_id=throw_id)
        for frame in range(4):
            for cam in CAMERA_IDS:
                frames.append((cam, frame / CAMERA_RATE_HZ, rig.render(cam, frame, frame / CAMERA_RATE_HZ).pixels))
    return frames


def test_a_lighting_step_makes_no_detection(lab):
    levels = {i: throw_lighting(LightingConfig(), SEED, i).level for i in range(40)}
    dim, bright = min(levels, key=levels.get), max(levels, key=levels.get)
    assert levels[bright] - levels[dim] > 0.4  # a step of most of the ±30 % the room's light varies by
    frames = _empty_room_frames(lab, [dim, bright, dim])
    scene = SceneDetector()
    assert all(scene.detect(cam, t_s, pixels).detection is None for cam, t_s, pixels in frames)
    # A sudden global change the throws' draws do not make: the frames scaled by 0.6 and 1.4.
    for gain in (0.6, 1.4):
        for cam, t_s, pixels in frames[:8]:
            scaled = np.clip(pixels * gain, 0, 255).astype(np.uint8)
            assert scene.detect(cam, t_s + 1.0, scaled).detection is None


def test_a_moving_arm_makes_no_candidate(lab):
    rig = RealCameras(lab, CameraModelConfig(mode=CameraMode.REAL), seed=SEED)
    scene = SceneDetector()

    class _Away:
        def at(self, t_s):
            return np.array([40.0, 0.0, -20.0])

    rig.follow(_Away(), throw_id=0)
    rng = np.random.default_rng(5)
    try:
        for frame in range(10):
            lab.set_joints(np.asarray(CELL.home_q_rad) + rng.uniform(-0.4, 0.4, 6))
            for cam in CAMERA_IDS:
                shot = rig.render(cam, frame, frame / CAMERA_RATE_HZ)
                assert scene.detect(cam, shot.stamp_s, shot.pixels).detection is None
    finally:
        lab.set_joints(CELL.home_q_rad)


def test_the_background_learns_what_stays_but_not_the_ball():
    config = BackgroundConfig()
    background = GreenBackground(config)
    frame = np.full((40, 60, 3), 90, np.uint8)
    frame[10:16, 10:16] = (20, 150, 20)  # a green thing that stays
    assert not background.ready and not background.static(PixelBox(0, 40, 0, 60)).any()
    ball = PixelBox(20, 30, 30, 40)
    for n in range(30):
        assert background.settled is (n >= 20)  # the first 1 / learning_rate frames weigh equally
        shown = frame.copy()
        shown[ball.r0 : ball.r1, ball.c0 : ball.c1] = (20, 150, 20)  # the ball, found there each frame
        background.update(shown, keep_out=ball)
    assert background.static(PixelBox(11, 15, 11, 15)).all()
    assert not background.static(ball).any()
    # Lit 40 % brighter or darker, the green thing stays background and nothing else becomes it.
    for gain in (0.6, 1.4):
        background.update(np.clip(frame * gain, 0, 255).astype(np.uint8))
        assert background.static(PixelBox(11, 15, 11, 15)).all() and not background.static(PixelBox(0, 8, 0, 60)).any()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"learning_rate": 0.0}, "learning_rate must be in"),
        ({"static_level": 1.0}, "static_level must be in"),
        ({"green_chroma": -0.1}, "green_chroma must be finite and > 0"),
        ({"decimation": 0}, "decimation must be an integer in 1..8"),
        ({"guard_px": -1}, "guard_px must be an integer >= 0"),
    ],
)
def test_bad_background_settings_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        BackgroundConfig(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"size_ratio": 1.0}, "size_ratio must be finite and > 1"), ({"min_radius_px": -1.0}, "min_radius_px must be")],
)
def test_bad_scene_settings_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SceneConfig(**kwargs)


def test_a_bad_image_is_rejected():
    with pytest.raises(ValueError, match="expected an \\(h, w, 3\\) uint8 image"):
        SceneDetector().detect("cam2", 0.0, np.zeros((24, 32), np.uint8))


def test_the_pipeline_runs_the_detector_its_config_names(shots):
    rig = StereoRig(*CAMERA_IDS, *(projection(CAMERA_K[c], T_WORLD_CAMERA[c]) for c in CAMERA_IDS))
    planner = CatchPlanner(rig, PlannerConfig(detector=Detector.SCENE))
    assert isinstance(planner._tracker, SceneDetector)
    assert isinstance(CatchPlanner(rig, PlannerConfig())._tracker, BallTracker)
    for cam, _, shot in shots[0][:6]:
        planner.detect(cam, shot.stamp_s, shot.pixels)
    backgrounds = dict(planner._tracker._backgrounds)
    planner.reset()  # a new throw: the room's backgrounds stay learnt
    assert planner._tracker._backgrounds == backgrounds and all(b.frames == 3 for b in backgrounds.values())
    with pytest.raises(ValueError, match="detector must be one of Detector"):
        PlannerConfig(detector="scene")
