"""Tracking windows: the ball found in a window is the full-frame ball, bit for bit, or the full
frame is searched."""

import numpy as np
import pytest

from protocol.conventions import projection
from vision_controller.config import PlannerConfig
from vision_controller.perception.color import GreenThreshold, PixelBox, detect_ball
from vision_controller.perception.tracking import BallTracker, TrackerConfig, detect_ball_in_window, search_window
from vision_controller.pipeline import CatchPlanner, StereoRig
from world_server.cell.throws import generate_throws, position
from world_server.lab import Lab, make_cameras


def _assert_same(detection, reference):
    assert (detection is None) == (reference is None)
    if reference is not None:
        np.testing.assert_array_equal(detection.uv, reference.uv)  # bit for bit
        assert detection.pixels == reference.pixels


@pytest.fixture(scope="module")
def throws():
    """Every 30 Hz frame pair (t_s, {cam: pixels}) of 10 seeded throws, to just past the catch plane."""
    rendered = []
    with Lab() as lab:
        for throw in generate_throws(10, seed=33):
            frames = []
            for k in range(22):
                t = k / 30.0
                p = position(throw, t)
                if p[0] < -3.2:
                    break
                lab.place_ball(p)
                frames.append((t, {cam: lab.render(cam) for cam in lab.cameras}))
            rendered.append(frames)
    return rendered


@pytest.mark.parametrize("every", [1, 3])
def test_tracked_centroids_are_the_full_frame_ones_over_seeded_throws(throws, every):
    # every=3: two frames of three lost, the window extrapolates over three frame times.
    tracker = BallTracker()
    tracked = windowed = 0
    for frames in throws:
        tracker.reset()
        for t, images in frames[::every]:
            for cam, pixels in images.items():
                found = tracker.detect(cam, t, pixels)
                _assert_same(found.detection, detect_ball(pixels))
                tracked += found.detection is not None
                windowed += found.windowed
    assert tracked >= (300 if every == 1 else 90)
    # The first two detections of a throw in each camera have no prediction yet.
    assert windowed >= tracked - 2 * 2 * len(throws) - (10 if every == 1 else 20)


def test_a_prediction_from_the_caller_is_used_after_one_detection(throws):
    tracker = BallTracker()
    (t0, first), (t1, second) = throws[0][:2]
    assert not tracker.detect("cam2", t0, first["cam2"]).windowed
    assert tracker.window("cam2", t1, second["cam2"].shape) is None
    predicted = detect_ball(second["cam2"]).uv + [1.5, -1.0]
    found = tracker.detect("cam2", t1, second["cam2"], predicted_uv=predicted)
    assert found.windowed
    _assert_same(found.detection, detect_ball(second["cam2"]))


def test_time_going_back_starts_a_new_track(throws):
    tracker = BallTracker()
    for t, images in throws[0][:4]:
        tracker.detect("cam3", t, images["cam3"])
    t, images = throws[1][0]
    assert tracker.window("cam3", t, images["cam3"].shape) is None
    found = tracker.detect("cam3", t, images["cam3"])
    assert not found.windowed
    _assert_same(found.detection, detect_ball(images["cam3"]))
    assert tracker.window("cam3", throws[1][1][0], images["cam3"].shape) is None  # one detection only


def test_a_non_finite_prediction_searches_the_whole_image(throws):
    tracker = BallTracker()
    (t0, first), (t1, second) = throws[0][:2]
    tracker.detect("cam2", t0, first["cam2"])
    assert tracker.window("cam2", t1, second["cam2"].shape, predicted_uv=np.array([np.nan, 3.0])) is None
    found = tracker.detect("cam2", t1, second["cam2"], predicted_uv=np.array([np.inf, 3.0]))
    assert not found.windowed
    _assert_same(found.detection, detect_ball(second["cam2"]))


def test_the_planner_decides_the_same_with_tracking_and_says_where_it_looked(throws):
    c2, c3 = make_cameras()["cam2"], make_cameras()["cam3"]
    rig = StereoRig("cam2", "cam3", projection(c2.K, c2.T_world_camera), projection(c3.K, c3.T_world_camera))
    tracked, whole = CatchPlanner(rig), CatchPlanner(rig, PlannerConfig(tracking=None))
    windowed = 0
    for frames in throws:
        tracked.reset()
        whole.reset()
        for t, images in frames:
            a, b = tracked.step(t, images), whole.step(t, images)
            assert a.uv.keys() == b.uv.keys() and all(np.array_equal(a.uv[c], b.uv[c]) for c in a.uv)
            assert a.status is b.status and np.array_equal(a.q_deg, b.q_deg)
            assert b.window == {"cam2": False, "cam3": False}
            windowed += sum(a.window.values())
    assert windowed >= 250


def test_without_a_config_every_frame_is_searched_whole(throws):
    tracker = BallTracker(config=None)
    for t, images in throws[0]:
        found = tracker.detect("cam2", t, images["cam2"])
        assert not found.windowed
        _assert_same(found.detection, detect_ball(images["cam2"]))


def _scene(ball_uv=(150.3, 110.6), radius=6.0):
    """Grey floor, an anti-aliased green disc (121 px: the window's outside check samples every 4th
    row and every 41st column)."""
    fine_v, fine_u = (np.mgrid[: 240 * 4, : 320 * 4] + 0.5) / 4 - 0.5
    inside = (fine_u - ball_uv[0]) ** 2 + (fine_v - ball_uv[1]) ** 2 <= radius**2
    coverage = inside.reshape(240, 4, 320, 4).mean(axis=(1, 3))[..., None]
    return np.rint(coverage * [0, 200, 0] + (1 - coverage) * [140, 140, 148]).astype(np.uint8)


WINDOW = PixelBox(95, 127, 134, 167)  # around the ball of _scene, clear of its rim


def test_the_lone_ball_is_found_in_its_window():
    image = _scene()
    detection = detect_ball_in_window(image, WINDOW)
    assert detection is not None
    _assert_same(detection, detect_ball(image))


@pytest.mark.parametrize(
    "where",
    [
        (slice(101, 102), slice(10, 140)),  # a line between sampled rows, crossing sampled columns
        (slice(20, 150), slice(56, 57)),  # a column between sampled columns
        (slice(1, 4), slice(43, 84)),  # 3 x 41 px between sampled rows: only column 82 is sampled
        # Next to the window, sampled only on row 92 above it, row 128 below, column 123 left of
        # it or column 205 right of it.
        (slice(89, 95), slice(134, 164)),
        (slice(127, 132), slice(134, 164)),
        (slice(97, 100), slice(83, 134)),
        (slice(97, 100), slice(167, 216)),
    ],
)
def test_a_blob_as_large_outside_the_window_is_never_missed(where):
    image = _scene()
    image[where] = (0, 200, 0)
    assert detect_ball_in_window(image, WINDOW) is None
    other = detect_ball(image)  # the full frame takes the other blob
    assert not np.array_equal(other.uv, detect_ball(_scene()).uv) and other.pixels >= 121


def test_a_diagonal_larger_than_the_ball_outside_the_window_is_never_missed():
    image = _scene()
    for i in range(130):
        image[1 + i, 180 + i] = (0, 200, 0)  # 8-connected, on sampled rows only every 4th pixel
    assert detect_ball_in_window(image, WINDOW) is None
    assert detect_ball(image).pixels == 130


def test_a_smaller_blob_between_the_sampled_lines_keeps_the_window():
    image = _scene()
    image[13:16, 13:20] = (0, 200, 0)  # 21 px, rows 13-15 and columns 13-19: none sampled
    detection = detect_ball_in_window(image, WINDOW)
    assert detection is not None
    _assert_same(detection, detect_ball(image))


def test_a_blob_cut_by_the_window_edge_is_not_claimed():
    image = _scene()
    assert detect_ball_in_window(image, PixelBox(95, 127, 134, 152)) is None  # through the ball
    image[96:99, 160:175] = (0, 200, 0)  # a small blob reaching out of the window
    assert detect_ball_in_window(image, WINDOW) is None


def test_a_tie_in_the_window_is_left_to_the_full_frame():
    image = np.full((240, 320, 3), 140, np.uint8)
    image[100:104, 140:144] = (0, 200, 0)
    image[110:114, 150:154] = (0, 200, 0)
    assert detect_ball_in_window(image, PixelBox(90, 125, 130, 165)) is None
    image[110, 150] = 140
    _assert_same(detect_ball_in_window(image, PixelBox(90, 125, 130, 165)), detect_ball(image))


def test_a_ball_out_of_the_window_or_cut_by_the_image_is_left_to_the_full_frame():
    image = _scene()
    assert detect_ball_in_window(image, PixelBox(10, 40, 10, 40)) is None
    edge = _scene(ball_uv=(3.0, 110.0))
    assert detect_ball_in_window(edge, PixelBox(95, 127, 0, 20)) is None
    assert detect_ball(edge) is None


def test_random_scenes_never_claim_another_ball():
    # Blobs of every shape and size anywhere (discs, lines, diagonals, shaded), a window around one
    # of them of any size: the window either gives exactly the full-frame detection or declines.
    rng = np.random.default_rng(12)
    vs, us = np.mgrid[:240, :320]
    claimed = declined = 0
    for _ in range(600):
        image = np.full((240, 320, 3), (140, 140, 148), np.uint8)
        centres = []
        for _ in range(rng.integers(1, 6)):
            u, v, size = rng.uniform(0, 320), rng.uniform(0, 240), rng.uniform(0.5, 12)
            kind = rng.integers(3)
            if kind == 0:
                where = (us - u) ** 2 + (vs - v) ** 2 <= size**2
            elif kind == 1:
                where = (abs(vs - v) < 0.6) & (abs(us - u) < 10 * size)
            else:
                where = (abs((us - u) - (vs - v)) < 0.6) & (abs(us - u) < 5 * size)
            image[where] = (rng.integers(0, 30), rng.integers(80, 256), rng.integers(0, 30))
            centres.append((u, v, size))
        u, v, size = centres[rng.integers(len(centres))]
        window = search_window(np.array([u, v]) + rng.normal(0, 2, 2), rng.uniform(size, 3 * size + 20), image.shape)
        detection = None if window is None else detect_ball_in_window(image, window)
        if detection is None:
            declined += 1
        else:
            claimed += 1
            _assert_same(detection, detect_ball(image))
    assert claimed >= 30 and declined >= 30, (claimed, declined)


def test_search_window_is_cut_to_the_image():
    assert search_window(np.array([10.4, 20.6]), 5.0, (240, 320, 3)) == PixelBox(15, 27, 5, 17)
    assert search_window(np.array([-3.0, 238.0]), 5.0, (240, 320)) == PixelBox(233, 240, 0, 3)
    assert search_window(np.array([-30.0, 100.0]), 5.0, (240, 320)) is None


def test_non_finite_window_is_a_programmer_error():
    with pytest.raises(ValueError, match="window centre and size must be finite"):
        search_window(np.array([np.nan, 3.0]), 5.0, (240, 320))


@pytest.mark.parametrize("name", ["radius_factor", "motion_fraction", "margin_px"])
def test_negative_window_sizing_is_a_programmer_error(name):
    with pytest.raises(ValueError, match=f"{name} must be finite and >= 0, got -1.0"):
        TrackerConfig(**{name: -1.0})


def test_thresholds_carry_into_the_window():
    image = _scene()
    strict = GreenThreshold(min_pixels=500)
    assert detect_ball_in_window(image, WINDOW, strict) is None
    assert detect_ball(image, strict) is None


def test_images_searched_as_they_come_give_the_pairs_decision(throws):
    """The controller searches each image on arrival (cam3 first here) and decides once the pair is in."""
    c2, c3 = make_cameras()["cam2"], make_cameras()["cam3"]
    rig = StereoRig("cam2", "cam3", projection(c2.K, c2.T_world_camera), projection(c3.K, c3.T_world_camera))
    whole, by_image = CatchPlanner(rig), CatchPlanner(rig)
    for frames in throws:
        whole.reset()
        by_image.reset()
        for t, images in frames:
            found = {cam: by_image.detect(cam, t, images[cam]) for cam in ("cam3", "cam2")}
            a, b = whole.step(t, images), by_image.step_found(t, found)
            assert a.uv.keys() == b.uv.keys() and all(np.array_equal(a.uv[c], b.uv[c]) for c in a.uv)
            assert a.window == b.window and a.status is b.status and np.array_equal(a.q_deg, b.q_deg)
            assert by_image.timings["frame_pair"] >= by_image.timings["segmentation"] > 0
