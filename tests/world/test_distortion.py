"""Lens distortion against OpenCV: points where ``cv2.projectPoints`` puts them; spots and a
checkerboard's corners, remapped from the wide ideal render, where OpenCV predicts within 0.1 px;
a ball rendered wide by PyBullet where its distorted image is predicted."""

import cv2
import numpy as np
import pybullet
import pytest

from world_server.cell.as_built import build_cell
from world_server.cell.layout import BALL_RADIUS_M, CAMERA_IDS, CAMERA_K, CAMERA_SIZE
from world_server.imaging.cameras import PinholeCamera
from world_server.imaging.distortion import (
    distort_image,
    distort_pixels,
    lens_remap,
    undistort_pixels,
)
from world_server.imaging.rendering import BALL_SUPERSAMPLING
from world_server.lab import Lab

# Published small industrial lenses (docs/cameras.md): the strongest and a milder one.
LENSES = [
    np.array([-0.31, 0.083, 1e-3, -2e-3, 0.0]),
    np.array([-0.16, 0.10, -4e-3, 3e-3, 0.0]),
]


def _project_cv(uv_ideal: np.ndarray, K: np.ndarray, dist_coeffs: np.ndarray) -> np.ndarray:
    """OpenCV's image of the rays through the ideal pixels ``uv_ideal``."""
    rays = np.column_stack([uv_ideal, np.ones(len(uv_ideal))]) @ np.linalg.inv(K).T
    uv, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K, dist_coeffs)
    return uv.reshape(-1, 2)


@pytest.mark.parametrize("cam", sorted(CAMERA_K))
@pytest.mark.parametrize("dist_coeffs", LENSES)
def test_points_are_distorted_as_opencv_projects_them(cam, dist_coeffs):
    K = CAMERA_K[cam]
    uv = np.random.default_rng(2).uniform([-40, -40], [360, 280], (500, 2))
    assert np.abs(distort_pixels(uv, K, dist_coeffs) - _project_cv(uv, K, dist_coeffs)).max() < 1e-9
    assert np.abs(undistort_pixels(distort_pixels(uv, K, dist_coeffs), K, dist_coeffs) - uv).max() < 1e-5


def test_a_strong_lens_moves_the_corners_by_many_pixels():
    K, (w, h) = CAMERA_K["cam2"], CAMERA_SIZE
    corners = np.array([[0.0, 0.0], [w - 1, 0.0], [0.0, h - 1], [w - 1, h - 1]])
    shift = np.linalg.norm(distort_pixels(corners, K, LENSES[0]) - corners, axis=1)
    assert shift.min() > 5.0


def _checkerboard(size: tuple[int, int], origin: np.ndarray, square_px: float, supersampling: int = 8) -> np.ndarray:
    """An ideal render of a black-and-white checkerboard aligned with the pixel grid, box-filtered
    over each pixel as a sensor integrates it; its corners are at origin + square_px * (i, j), which
    the samples resolve exactly when origin is a multiple of 1 / supersampling."""
    w, h = size
    offsets = (np.arange(supersampling) + 0.5) / supersampling - 0.5
    u = (np.arange(w)[:, None] + offsets[None, :]).reshape(-1) - origin[0]
    v = (np.arange(h)[:, None] + offsets[None, :]).reshape(-1) - origin[1]
    parity = (np.floor(v / square_px)[:, None] + np.floor(u / square_px)[None, :]) % 2
    fine = 40.0 + 180.0 * parity
    return fine.reshape(h, supersampling, w, supersampling).mean(axis=(1, 3)).astype(np.float32)


@pytest.mark.parametrize("cam", sorted(CAMERA_K))
@pytest.mark.parametrize("dist_coeffs", LENSES)
def test_remapped_checker_corners_land_where_opencv_predicts(cam, dist_coeffs):
    K = CAMERA_K[cam]
    remap = lens_remap(K, dist_coeffs, CAMERA_SIZE)
    square_px, origin = 24.0, np.array([3.25, 5.625])
    # Blurred as a lens blurs (sigma 1 px, an assumption): bilinear resampling of a pixel-sharp edge
    # moves it by up to ~0.1 px by itself, the geometry aside (docs/cameras.md).
    render = cv2.GaussianBlur(_checkerboard(remap.render_size, origin, square_px), (0, 0), 1.0)
    image = distort_image(render, remap)
    assert image.shape == (CAMERA_SIZE[1], CAMERA_SIZE[0])
    # Every inner corner of the render, in the real camera's ideal pixels (render_K shifts them).
    n_u, n_v = (np.array(remap.render_size) - origin) // square_px
    i, j = np.meshgrid(np.arange(1, n_u), np.arange(1, n_v))
    corners_render = origin + square_px * np.column_stack([i.ravel(), j.ravel()])
    corners_ideal = corners_render - remap.render_K[:2, 2] + K[:2, 2]
    expected = _project_cv(corners_ideal, K, dist_coeffs)
    inside = np.all((expected > 8) & (expected < np.array(CAMERA_SIZE) - 9), axis=1)
    assert inside.sum() > 50
    # Start half a pixel off and let OpenCV's sub-pixel corner finder find each saddle.
    start = (expected[inside] + 0.5).astype(np.float32).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
    found = cv2.cornerSubPix(image, start, (4, 4), (-1, -1), criteria).reshape(-1, 2)
    assert np.linalg.norm(found - expected[inside], axis=1).max() < 0.1


def _peak(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """The sub-pixel maximum near ``uv`` of a smooth spot: a quadratic fitted to the log of the 3x3
    pixels around the brightest pixel (exact for a sampled Gaussian, sheared or not)."""
    u0, v0 = np.round(uv).astype(int)
    window = image[v0 - 2 : v0 + 3, u0 - 2 : u0 + 3]
    dv, du = np.unravel_index(np.argmax(window), window.shape)
    u0, v0 = u0 + du - 2, v0 + dv - 2
    dx, dy = np.meshgrid([-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0])
    A = np.column_stack([dx.ravel() ** 2, dy.ravel() ** 2, (dx * dy).ravel(), dx.ravel(), dy.ravel(), np.ones(9)])
    c = np.linalg.lstsq(A, np.log(image[v0 - 1 : v0 + 2, u0 - 1 : u0 + 2]).ravel(), rcond=None)[0]
    hessian = np.array([[2 * c[0], c[2]], [c[2], 2 * c[1]]])
    return np.array([u0, v0]) + np.linalg.solve(hessian, -c[3:5])


@pytest.mark.parametrize("cam", sorted(CAMERA_K))
@pytest.mark.parametrize("dist_coeffs", LENSES)
def test_remapped_spots_peak_where_opencv_predicts(cam, dist_coeffs):
    K = CAMERA_K[cam]
    remap = lens_remap(K, dist_coeffs, CAMERA_SIZE)
    (w, h), rng = remap.render_size, np.random.default_rng(5)
    grid = np.stack(np.meshgrid(np.arange(10.0, w - 10, 16), np.arange(10.0, h - 10, 16)), axis=-1).reshape(-1, 2)
    spots = grid + rng.uniform(-0.5, 0.5, grid.shape)
    render = np.full((h, w), 1.0, np.float32)
    for p in spots:  # Gaussian spots of sigma 2 px, 16 px apart: each one's peak is unmoved by the others
        u0, v0 = int(p[0]) - 8, int(p[1]) - 8
        u, v = np.meshgrid(np.arange(u0, u0 + 17), np.arange(v0, v0 + 17))
        render[v0 : v0 + 17, u0 : u0 + 17] += 200 * np.exp(-((u - p[0]) ** 2 + (v - p[1]) ** 2) / 8.0)
    image = distort_image(render, remap)
    expected = _project_cv(spots - remap.render_K[:2, 2] + K[:2, 2], K, dist_coeffs)
    inside = np.all((expected > 4) & (expected < np.array(CAMERA_SIZE) - 5), axis=1)
    assert inside.sum() > 200
    errors = np.array([np.linalg.norm(_peak(image, uv) - uv) for uv in expected[inside]])
    assert errors.max() < 0.1 and np.median(errors) < 0.02


def test_the_render_covers_every_ray_of_the_frame():
    for K in CAMERA_K.values():
        remap = lens_remap(K, LENSES[0], CAMERA_SIZE)
        w, h = remap.render_size
        assert w > CAMERA_SIZE[0] and h > CAMERA_SIZE[1]
        # A render that is 1 everywhere stays 1 everywhere: no pixel reads beyond it.
        assert (distort_image(np.ones((h, w), np.float32), remap) == 1.0).all()
        x, y = cv2.convertMaps(remap.map1, remap.map2, cv2.CV_32FC1)
        assert x.min() >= 1 and y.min() >= 1 and x.max() <= w - 2 and y.max() <= h - 2


def test_bad_inputs_are_rejected():
    K = CAMERA_K["cam2"]
    with pytest.raises(ValueError, match=r"dist_coeffs \(k1, k2, p1, p2, k3\)"):
        distort_pixels(np.zeros((1, 2)), K, [0.1, 0.0])
    with pytest.raises(ValueError, match="3x3 K"):
        distort_pixels(np.zeros((1, 2)), np.eye(2), LENSES[0])
    with pytest.raises(ValueError, match=r"pixel points of shape \(\.\.\., 2\)"):
        distort_pixels(np.zeros((1, 3)), K, LENSES[0])
    remap = lens_remap(K, LENSES[0], CAMERA_SIZE)
    with pytest.raises(ValueError, match="expected a render of"):
        distort_image(np.zeros((240, 320, 3), np.uint8), remap)
    with pytest.raises(ValueError, match="did not converge"):
        undistort_pixels(np.array([[2000.0, 2000.0]]), K, [-1.5, 0.0, 0.0, 0.0, 0.0])


def _ball_centroid(image: np.ndarray) -> np.ndarray:
    """The green ball's centroid (u, v), weighted by how much greener than red and blue a pixel is."""
    rgb = image.astype(float)
    weight = np.clip(rgb[..., 1] - np.maximum(rgb[..., 0], rgb[..., 2]) - 50.0, 0.0, None)
    v, u = np.indices(weight.shape)
    return np.array([(u * weight).sum(), (v * weight).sum()]) / weight.sum()


def test_a_ball_rendered_wide_by_pybullet_lands_where_its_distorted_image_is_predicted():
    cell = build_cell(1)
    with Lab() as lab:
        for cam in CAMERA_IDS:
            K, dist_coeffs = cell.K[cam], cell.dist_coeffs[cam]
            remap = lens_remap(K, dist_coeffs, CAMERA_SIZE)
            wide = PinholeCamera(cam, remap.render_K, cell.T_world_camera[cam], *remap.render_size)
            for ball in ([-1.0, 0.3, 1.4], [-2.0, -0.2, 0.9], [-0.5, -0.2, 1.2]):
                lab.place_ball(np.array(ball))
                render = wide.render(pybullet, lab._client)
                region = wide.region_around(np.array(ball), BALL_RADIUS_M)
                wide.render_supersampled(pybullet, lab._client, render, region, BALL_SUPERSAMPLING)
                # The blob's own centroid, carried through the lens: the sphere's perspective offset
                # (up to ~0.4 px here between centroid and projected centre) cancels.
                ideal = _ball_centroid(render) - remap.render_K[:2, 2] + K[:2, 2]
                found = _ball_centroid(distort_image(render, remap))
                assert np.linalg.norm(found - distort_pixels(ideal, K, dist_coeffs)) < 0.1
