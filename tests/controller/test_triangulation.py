import cv2
import numpy as np
import pytest

from protocol.conventions import projection
from vision_controller.cameras.triangulation import StereoPair, triangulate
from world_server.cell.layout import CAMERA_K, CAMERA_SIZE, T_WORLD_CAMERA

P_A = projection(CAMERA_K["cam2"], T_WORLD_CAMERA["cam2"])
P_B = projection(CAMERA_K["cam3"], T_WORLD_CAMERA["cam3"])


def project(P, p_world):
    h = np.column_stack([p_world, np.ones(len(p_world))]) @ P.T
    return h[:, :2] / h[:, 2:], h[:, 2]


def visible_points(seed, n):
    """Seeded points in the flight volume that both thesis cameras see inside their images."""
    rng = np.random.default_rng(seed)
    p = np.column_stack([rng.uniform(-3.5, 0.5, 4 * n), rng.uniform(-1.0, 1.0, 4 * n), rng.uniform(0.2, 2.0, 4 * n)])
    keep = np.ones(len(p), dtype=bool)
    for P in (P_A, P_B):
        uv, depth = project(P, p)
        keep &= (depth > 0.5) & np.all((uv >= 0) & (uv <= np.array(CAMERA_SIZE) - 1), axis=1)
    assert keep.sum() >= n
    return p[keep][:n]


def triangulate_all(P_a, P_b, uv_a, uv_b):
    """Every pair of detections through one ``StereoPair``: the points (NaN where none), and which."""
    pair = StereoPair(P_a, P_b)
    points = [pair.triangulate(a, b) for a, b in zip(uv_a, uv_b)]
    valid = np.array([p is not None for p in points], dtype=bool)
    return np.array([np.full(3, np.nan) if p is None else p for p in points]).reshape(-1, 3), valid


def opencv_triangulate(uv_a, uv_b):
    h = cv2.triangulatePoints(P_A, P_B, uv_a.T.copy(), uv_b.T.copy())
    return (h[:3] / h[3]).T


def test_noise_free_projections_triangulate_back_to_the_point():
    p_world = visible_points(seed=1, n=500)
    uv_a, _ = project(P_A, p_world)
    uv_b, _ = project(P_B, p_world)
    for p, a, b in zip(p_world, uv_a, uv_b):
        np.testing.assert_allclose(triangulate(P_A, P_B, a, b), p, rtol=0, atol=1e-9)


def test_scale_of_the_projection_matrices_does_not_matter():
    p_world = visible_points(seed=3, n=50)
    uv_a = project(P_A, p_world)[0] + 0.3
    uv_b = project(P_B, p_world)[0] - 0.3
    reference, _ = triangulate_all(P_A, P_B, uv_a, uv_b)
    scaled, valid = triangulate_all(-2.5 * P_A, 1e-3 * P_B, uv_a, uv_b)
    assert valid.all()
    np.testing.assert_allclose(scaled, reference, rtol=0, atol=1e-12)


def test_agrees_with_opencv_on_noise_free_detections():
    p_world = visible_points(seed=4, n=500)
    uv_a, _ = project(P_A, p_world)
    uv_b, _ = project(P_B, p_world)
    ours, valid = triangulate_all(P_A, P_B, uv_a, uv_b)
    assert valid.all()
    np.testing.assert_allclose(ours, opencv_triangulate(uv_a, uv_b), rtol=0, atol=1e-7)


def test_agrees_with_opencv_on_noisy_detections():
    # OpenCV's DLT minimises depth-weighted pixel error, we the distance to the rays; the two
    # weight the cameras differently (their focal lengths differ by ~1.4x), so on 0.3 px of noise
    # they differ by up to ~2 mm, while each is centimetres from the truth and equally accurate.
    rng = np.random.default_rng(5)
    p_world = visible_points(seed=5, n=1000)
    uv_a = project(P_A, p_world)[0] + rng.normal(0.0, 0.3, (1000, 2))
    uv_b = project(P_B, p_world)[0] + rng.normal(0.0, 0.3, (1000, 2))
    ours, valid = triangulate_all(P_A, P_B, uv_a, uv_b)
    assert valid.all()
    reference = opencv_triangulate(uv_a, uv_b)
    apart = np.linalg.norm(ours - reference, axis=1)
    assert np.percentile(apart, 99) < 1.5e-3 and apart.max() < 3e-3
    error = np.linalg.norm(ours - p_world, axis=1)
    error_reference = np.linalg.norm(reference - p_world, axis=1)
    assert error.max() < 0.05 and error_reference.max() < 0.05
    rms, rms_reference = np.sqrt(np.mean(error**2)), np.sqrt(np.mean(error_reference**2))
    assert abs(rms - rms_reference) < 0.02 * rms_reference


def test_pixel_rows_count_from_the_top():
    # A ball higher up images nearer row 0; rows counted from the bottom (Matlab's origin, thesis
    # 8.2) put the rays elsewhere entirely.
    p_high = np.array([[-2.0, 0.0, 1.8]])
    p_low = np.array([[-2.0, 0.0, 0.4]])
    for P in (P_A, P_B):
        assert project(P, p_high)[0][0, 1] < project(P, p_low)[0][0, 1]
    uv_a, uv_b = project(P_A, p_high)[0][0], project(P_B, p_high)[0][0]
    np.testing.assert_allclose(triangulate(P_A, P_B, uv_a, uv_b), p_high[0], rtol=0, atol=1e-9)
    height = CAMERA_SIZE[1]
    from_bottom = triangulate(P_A, P_B, [uv_a[0], height - uv_a[1]], [uv_b[0], height - uv_b[1]])
    assert from_bottom is not None and np.linalg.norm(from_bottom - p_high[0]) > 0.1  # the rays meet, lower down


def test_identical_cameras_give_none():
    p_world = visible_points(seed=6, n=20)
    uv_a, _ = project(P_A, p_world)
    for a in uv_a:
        assert triangulate(P_A, P_A, a, a) is None  # the same ray twice: rank 4
        assert triangulate(P_A, P_A, a, a + [0.3, -0.2]) is None  # rays meet only at the centre
    for uv_b in (uv_a, uv_a + 0.3):
        p, valid = triangulate_all(P_A, P_A, uv_a, uv_b)
        assert not valid.any() and np.isnan(p).all()


def test_parallel_rays_give_none():
    # Two cameras side by side with one orientation: their optical axes are parallel.
    K = CAMERA_K["cam2"]
    T = T_WORLD_CAMERA["cam2"].copy()
    T_b = T.copy()
    T_b[:3, 3] += [0.0, 1.0, 0.0]
    P_a, P_b = projection(K, T), projection(K, T_b)
    uv = K[:2, 2]  # the principal point: each camera's optical axis
    assert triangulate(P_a, P_b, uv, uv) is None


def test_point_behind_the_cameras_gives_none():
    p_behind = np.array([[3.0, -0.2, 1.0], [2.5, 0.3, 1.5]])
    uv_a, depth_a = project(P_A, p_behind)
    uv_b, depth_b = project(P_B, p_behind)
    assert np.all(depth_a < 0) and np.all(depth_b < 0)
    for a, b in zip(uv_a, uv_b):
        assert triangulate(P_A, P_B, a, b) is None
    p, valid = triangulate_all(P_A, P_B, uv_a, uv_b)
    assert not valid.any()


def test_many_flags_only_the_bad_rows():
    p_world = visible_points(seed=7, n=5)
    uv_a, _ = project(P_A, p_world)
    uv_b, _ = project(P_B, p_world)
    uv_b[2] = project(P_B, np.array([[3.0, -0.2, 1.0]]))[0][0]
    uv_a[2] = project(P_A, np.array([[3.0, -0.2, 1.0]]))[0][0]
    p, valid = triangulate_all(P_A, P_B, uv_a, uv_b)
    np.testing.assert_array_equal(valid, [True, True, False, True, True])
    np.testing.assert_allclose(p[valid], p_world[valid], atol=1e-9)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((P_A[:, :3], P_B, [1.0, 2.0], [3.0, 4.0]), r"P_a: expected a 3x4 .* got shape \(3, 3\)"),
        ((P_A, P_B.T, [1.0, 2.0], [3.0, 4.0]), r"P_b: expected a 3x4 .* got shape \(4, 3\)"),
        ((P_A, P_B, [1.0, 2.0, 1.0], [3.0, 4.0]), r"uv_a: expected .* \(2,\), got \(3,\)"),
        ((P_A, P_B, [1.0, 2.0], [[3.0, 4.0]]), r"uv_b: expected .* \(2,\), got \(1, 2\)"),
        ((P_A, P_B, [np.nan, 2.0], [3.0, 4.0]), r"uv_a: contains non-finite"),
        ((np.zeros((3, 4)), P_B, [1.0, 2.0], [3.0, 4.0]), r"P_a: left 3x3 block is singular"),
    ],
)
def test_single_rejects_bad_arguments(args, match):
    with pytest.raises(ValueError, match=match):
        triangulate(*args)


def test_a_stereo_pair_is_checked_once_and_gives_what_triangulate_gives():
    p_world = visible_points(seed=8, n=50)
    uv_a, _ = project(P_A, p_world)
    uv_b, _ = project(P_B, p_world)
    pair = StereoPair(P_A, P_B)
    for a, b in zip(uv_a, uv_b):
        assert np.array_equal(pair.triangulate(a, b), triangulate(P_A, P_B, a, b))
    with pytest.raises(ValueError, match="P_b: contains non-finite"):
        StereoPair(P_A, np.full((3, 4), np.nan))
