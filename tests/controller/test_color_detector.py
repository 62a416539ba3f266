"""Feature points (thesis 5.1) on rendered frames and on hand-made images."""

import cv2
import numpy as np
import pytest
from scipy import ndimage

from protocol.conventions import projection
from vision_controller.cameras.triangulation import triangulate
from vision_controller.perception.color import GreenThreshold, detect_ball, segment_green
from world_server.cell.throws import generate_throws, position
from world_server.lab import Lab


def _reference_segment(pixels, threshold=GreenThreshold()):
    """The segmentation rule as written: widen, subtract, compare."""
    rgb = pixels.astype(np.int16)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    m = threshold.min_margin
    return (g >= threshold.min_green) & (g - r >= m) & (g - b >= m)


def _reference_detect(pixels, threshold=GreenThreshold()):
    """The detector as first written (whole-image labelling, float weights, scipy.ndimage)."""
    count, labels, stats, _ = cv2.connectedComponentsWithStats(
        _reference_segment(pixels, threshold).astype(np.uint8), connectivity=8
    )
    if count <= 1:
        return None
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    x, y, w, h, area = stats[best]
    height, width = labels.shape
    if area < threshold.min_pixels or x == 0 or y == 0 or x + w == width or y + h == height:
        return None
    r0, r1, c0, c1 = max(y - 2, 0), min(y + h + 2, height), max(x - 2, 0), min(x + w + 2, width)
    blob = labels[r0:r1, c0:c1] == best
    rgb = pixels[r0:r1, c0:c1].astype(float)
    margin = rgb[..., 1] - np.maximum(rgb[..., 0], rgb[..., 2])
    interior = ndimage.binary_erosion(blob)
    full = ndimage.maximum_filter(np.where(interior, margin, 0.0), size=5)
    full = np.where(full > 0, full, ndimage.maximum_filter(np.where(blob, margin, 0.0), size=3))
    weight = np.clip(margin / np.maximum(full, 1.0), 0.0, 1.0)
    weight[~ndimage.binary_dilation(blob, iterations=2)] = 0.0
    weight[interior] = 1.0
    vs, us = np.mgrid[r0:r1, c0:c1]
    return np.array([(weight * us).sum() / weight.sum(), (weight * vs).sum() / weight.sum()]), int(area)


def _assert_same_detection(detection, reference):
    assert (detection is None) == (reference is None)
    if reference is not None:
        np.testing.assert_array_equal(detection.uv, reference[0])  # bit for bit, not approximately
        assert detection.pixels == reference[1]


def _random_blobs_image(rng):
    """Grey floor with 1-6 green blobs (discs, squares, lines, single pixels; shaded, some equal in
    size), anywhere including the border rows and columns, and an orange patch."""
    image = np.full((240, 320, 3), (140, 140, 148), np.uint8)
    top = rng.integers(0, 200)
    image[top : top + 30, 100:140] = (230, 110, 20)
    shape = None
    for _ in range(rng.integers(1, 7)):
        if shape is None or rng.random() < 0.5:  # else repeat the last shape: a tie
            kind, size = rng.integers(4), rng.integers(1, 9)
            shade = rng.integers(60, 256)
            shape = kind, size, shade
        kind, size, shade = shape
        v, u = rng.integers(0, 240), rng.integers(0, 320)
        vs, us = np.mgrid[:240, :320]
        if kind == 0:
            where = (us - u) ** 2 + (vs - v) ** 2 <= size**2
        elif kind == 1:
            where = (abs(us - u) < size) & (abs(vs - v) < size)
        elif kind == 2:
            where = (us - u == vs - v) & (abs(us - u) < 3 * size)
        else:
            where = (us == u) & (vs == v)
        image[where] = (rng.integers(0, 20), shade, rng.integers(0, 20))
        rim = ndimage.binary_dilation(where) & ~where  # half-green rim pixels
        image[rim] = (image[rim].astype(int) + [0, shade // 2, 0]).clip(0, 255)
    return image


@pytest.fixture(scope="module")
def lab():
    with Lab() as lab:
        yield lab


@pytest.fixture(scope="module")
def throw_frames(lab):
    """(p_world, {cam: pixels}) at every 30 Hz frame of 8 seeded throws, up to the catch plane."""
    frames = []
    for throw in generate_throws(8, seed=21):
        for k in range(0, 19):
            p = position(throw, k / 30.0)
            if p[0] < -3.0:
                break
            lab.place_ball(p)
            frames.append((p, {cam: lab.render(cam) for cam in lab.cameras}))
    return frames


def test_centroid_matches_the_true_projection_over_throws(lab, throw_frames):
    errors = []
    for p, images in throw_frames:
        for cam, pixels in images.items():
            detection = detect_ball(pixels)
            if detection is not None:
                errors.append(np.linalg.norm(detection.uv - lab.cameras[cam].project(p)))
    errors = np.array(errors)
    assert len(errors) >= 200
    assert np.median(errors) <= 0.3
    assert np.percentile(errors, 95) <= 0.6


def test_rendered_frames_triangulate_within_5mm_over_the_catch_window(lab, throw_frames):
    P = {cam: projection(c.K, c.T_world_camera) for cam, c in lab.cameras.items()}
    errors = []
    for p, images in throw_frames:
        d2, d3 = detect_ball(images["cam2"]), detect_ball(images["cam3"])
        if d2 is None or d3 is None:
            continue
        errors.append(np.linalg.norm(triangulate(P["cam2"], P["cam3"], d2.uv, d3.uv) - p))
    assert len(errors) >= 100
    assert max(errors) <= 5e-3, max(errors)


def test_detection_is_bit_identical_to_the_reference_on_rendered_frames(throw_frames):
    for _, images in throw_frames:
        for pixels in images.values():
            _assert_same_detection(detect_ball(pixels), _reference_detect(pixels))
            np.testing.assert_array_equal(segment_green(pixels), _reference_segment(pixels))


def test_detection_is_bit_identical_to_the_reference_on_random_blobs():
    # Ties between equally large blobs at rows of either parity: the choice must be the reference's.
    rng = np.random.default_rng(8)
    found = 0
    for _ in range(400):
        image = _random_blobs_image(rng)
        reference = _reference_detect(image)
        _assert_same_detection(detect_ball(image), reference)
        found += reference is not None
    assert found >= 200


@pytest.mark.parametrize("top", [20, 21])
def test_ties_fall_as_on_the_whole_image(top):
    # OpenCV numbers blobs as its scan meets them, two rows at a time, not in pixel order: of two
    # equal blobs whose top rows share a row pair, the left one comes first even if it starts a row
    # lower. The largest blob on a tie is the first so numbered, whatever part of the image is scanned.
    for dv in (-1, 1):
        for left_lower in (True, False):
            image = np.full((240, 320, 3), 140, np.uint8)
            image[top, 5] = (0, 200, 0)  # the topmost green pixel sets the parity of a cropped scan
            for u, v in ((100, 60 + (dv if left_lower else 0)), (140, 60 + (0 if left_lower else dv))):
                image[v : v + 3, u : u + 3] = (0, 200, 0)
            _assert_same_detection(detect_ball(image), _reference_detect(image))


@pytest.mark.parametrize(
    "threshold",
    [GreenThreshold(), GreenThreshold(0, 1), GreenThreshold(255, 255), GreenThreshold(30, 40), GreenThreshold(120, 7)],
)
def test_segmentation_follows_the_rule_on_every_colour(threshold):
    rgb = np.arange(1 << 24, dtype=np.uint32)
    image = np.stack([rgb >> 16, (rgb >> 8) & 255, rgb & 255], -1).astype(np.uint8).reshape(4096, 4096, 3)
    mask = segment_green(image, threshold)
    assert mask.dtype == bool and mask.shape == (4096, 4096)
    np.testing.assert_array_equal(mask, _reference_segment(image, threshold))


@pytest.mark.parametrize("shape", [(1, 1, 3), (1, 7, 3), (7, 1, 3), (2, 2, 3), (3, 5, 3)])
def test_segmentation_of_tiny_images(shape):
    rng = np.random.default_rng(sum(shape))
    for _ in range(50):
        image = rng.integers(0, 256, shape, dtype=np.uint8)
        image[..., 1] |= 0x80  # bright green often enough to see both outcomes
        np.testing.assert_array_equal(segment_green(image), _reference_segment(image))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"min_green": 256}, r"min_green must be in 0\.\.255, got 256"),
        ({"min_green": -1}, r"min_green must be in 0\.\.255, got -1"),
        ({"min_margin": 0}, r"min_margin must be in 1\.\.255, got 0"),
        ({"min_pixels": 0}, r"min_pixels must be >= 1, got 0"),
    ],
)
def test_threshold_out_of_range_is_a_programmer_error(kwargs, message):
    with pytest.raises(ValueError, match=message):
        GreenThreshold(**kwargs)


def test_shaded_disc_is_segmented_whole():
    image = np.full((60, 80, 3), 140, np.uint8)  # grey floor
    vs, us = np.mgrid[:60, :80]
    disc = (us - 40.3) ** 2 + (vs - 25.6) ** 2 <= 8.0**2
    shade = np.clip(255 - 3 * (us - 32), 70, 255)  # lit on the left, dark on the right
    image[disc] = np.stack([np.zeros_like(shade), shade, np.zeros_like(shade)], -1)[disc]
    image[5:15, 5:20] = (230, 110, 20)  # orange arm
    assert segment_green(image).sum() == disc.sum()
    detection = detect_ball(image)
    np.testing.assert_allclose(detection.uv, [us[disc].mean(), vs[disc].mean()], atol=0.05)
    assert detection.pixels == disc.sum()


def test_unshaded_binary_disc_gives_the_binary_centroid():
    image = np.full((60, 80, 3), 140, np.uint8)
    vs, us = np.mgrid[:60, :80]
    disc = (us - 40.3) ** 2 + (vs - 25.6) ** 2 <= 6.0**2
    image[disc] = (0, 180, 0)
    np.testing.assert_allclose(detect_ball(image).uv, [us[disc].mean(), vs[disc].mean()], atol=1e-12)


def test_antialiased_disc_centroid_is_sub_tenth_pixel():
    rng = np.random.default_rng(4)
    for _ in range(50):
        centre = rng.uniform([20, 20], [60, 40])
        radius = rng.uniform(3.0, 8.0)
        factor = 8
        fine_v, fine_u = (np.mgrid[: 60 * factor, : 80 * factor] + 0.5) / factor - 0.5
        inside = (fine_u - centre[0]) ** 2 + (fine_v - centre[1]) ** 2 <= radius**2
        coverage = inside.reshape(60, factor, 80, factor).mean(axis=(1, 3))
        background = np.array([140.0, 140.0, 148.0])
        ball = np.array([0.0, 200.0, 0.0])
        image = np.rint(coverage[..., None] * ball + (1 - coverage[..., None]) * background).astype(np.uint8)
        assert np.linalg.norm(detect_ball(image).uv - centre) <= 0.05


def test_no_ball_is_no_detection():
    assert detect_ball(np.full((240, 320, 3), 128, np.uint8)) is None


def test_speck_is_not_a_ball():
    image = np.zeros((240, 320, 3), np.uint8)
    image[100, 100] = (0, 200, 0)
    assert detect_ball(image) is None
    assert detect_ball(image, GreenThreshold(min_pixels=1)) is not None


def test_ball_cut_by_the_image_border_is_a_lost_sample():
    image = np.zeros((240, 320, 3), np.uint8)
    image[100:110, 0:6] = (0, 200, 0)
    assert detect_ball(image) is None


def test_largest_blob_wins():
    image = np.zeros((240, 320, 3), np.uint8)
    image[50:52, 50:52] = (0, 200, 0)
    image[100:110, 200:210] = (0, 200, 0)
    np.testing.assert_allclose(detect_ball(image).uv, [204.5, 104.5])


@pytest.mark.parametrize("bad", [np.zeros((240, 320), np.uint8), np.zeros((240, 320, 3), np.float32)])
def test_wrong_image_is_a_programmer_error(bad):
    with pytest.raises(ValueError, match=r"expected an \(h, w, 3\) uint8 image"):
        detect_ball(bad)
