"""The cell as built: its errors are what the cell seed drew, repeat per seed, depend on nothing a
run draws, stay within the stated tolerances, and give lenses the distortion model can invert."""

import cv2
import numpy as np
import pytest

from world_server.cell.as_built import DEFAULT_CELL_SEED, BuildTolerance, build_cell, rotation_from_vector
from world_server.cell.layout import CAMERA_IDS, CAMERA_K, CAMERA_SIZE, T_WORLD_BASE, T_WORLD_CAMERA
from world_server.cell.throws import generate_throws
from world_server.imaging.distortion import lens_remap

TOL = BuildTolerance()


def _same(a, b) -> bool:
    return (
        a.cell_seed == b.cell_seed
        and all(np.array_equal(a.T_world_camera[c], b.T_world_camera[c]) for c in CAMERA_IDS)
        and all(np.array_equal(a.K[c], b.K[c]) for c in CAMERA_IDS)
        and all(np.array_equal(a.dist_coeffs[c], b.dist_coeffs[c]) for c in CAMERA_IDS)
        and np.array_equal(a.T_world_base, b.T_world_base)
    )


def _rotation_vector(R: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(R)[0].ravel()


def test_a_cell_repeats_per_seed_and_depends_on_nothing_a_run_draws():
    first = build_cell(5)
    np.random.seed(123)  # the legacy global stream, and a run's throws, drawn in between
    generate_throws(20, seed=5)
    assert _same(build_cell(5), first)
    assert not _same(build_cell(6), first)
    assert _same(build_cell(), build_cell(DEFAULT_CELL_SEED))


def test_the_errors_are_what_the_seed_drew():
    cell = build_cell(11)
    for cam in CAMERA_IDS:
        error = cell.camera_error[cam]
        T_nominal_true = np.linalg.inv(T_WORLD_CAMERA[cam]) @ cell.T_world_camera[cam]
        assert T_nominal_true[:3, 3] == pytest.approx(error.offset_m, abs=1e-12)
        assert _rotation_vector(T_nominal_true[:3, :3]) == pytest.approx(error.rotation_rad, abs=1e-9)
        K, K0 = cell.K[cam], CAMERA_K[cam]
        assert [K[0, 0] / K0[0, 0], K[1, 1] / K0[1, 1]] == pytest.approx([1 + error.focal_rel] * 2, rel=1e-12)
        assert K[:2, 2] - K0[:2, 2] == pytest.approx(error.principal_point_px, abs=1e-12)
        assert K[2] == pytest.approx([0.0, 0.0, 1.0]) and K[0, 1] == K[1, 0] == 0.0
    assert cell.T_world_base[:3, 3] - T_WORLD_BASE[:3, 3] == pytest.approx(cell.base_offset_m, abs=1e-12)
    R_turn = cell.T_world_base[:3, :3] @ T_WORLD_BASE[:3, :3].T
    assert _rotation_vector(R_turn) == pytest.approx([0.0, 0.0, cell.base_yaw_rad], abs=1e-12)


def test_the_errors_stay_within_the_tolerances_with_the_stated_spread():
    cells = [build_cell(seed) for seed in range(600)]
    errors = [cell.camera_error[cam] for cell in cells for cam in CAMERA_IDS]
    offsets = np.array([e.offset_m for e in errors])
    rotations = np.array([e.rotation_rad for e in errors])
    assert np.abs(offsets).max() <= TOL.camera_offset_m and np.abs(rotations).max() <= TOL.camera_rotation_rad
    # Uniform in +-b per axis: the error vector's rms length is b (~1 cm, ~0.5 deg).
    assert np.sqrt((offsets**2).sum(axis=1).mean()) == pytest.approx(0.01, rel=0.05)
    assert np.rad2deg(np.sqrt((rotations**2).sum(axis=1).mean())) == pytest.approx(0.5, rel=0.05)
    assert max(abs(e.focal_rel) for e in errors) <= TOL.focal_rel
    assert np.abs([e.principal_point_px for e in errors]).max() <= TOL.principal_point_px
    lenses = np.array([cell.dist_coeffs[cam] for cell in cells for cam in CAMERA_IDS])
    assert lenses[:, 0].min() >= -0.3 and lenses[:, 0].max() <= -0.05
    assert lenses[:, 1].min() >= 0.0 and lenses[:, 1].max() <= 0.12
    assert np.abs(lenses[:, 2:4]).max() <= TOL.tangential_max and (lenses[:, 4] == 0).all()
    assert np.abs([cell.base_offset_m for cell in cells]).max() <= 0.003
    assert np.rad2deg(np.abs([cell.base_yaw_rad for cell in cells]).max()) <= 0.2
    # The base stays on the floor's level: it only turns about the vertical.
    assert all(cell.T_world_base[:3, 2] == pytest.approx([0.0, 0.0, 1.0]) for cell in cells)


def test_every_lens_drawn_can_be_remapped():
    for seed in range(4):
        cell = build_cell(seed)
        for cam in CAMERA_IDS:
            remap = lens_remap(cell.K[cam], cell.dist_coeffs[cam], CAMERA_SIZE)
            assert remap.render_size[0] >= CAMERA_SIZE[0] and remap.render_size[1] >= CAMERA_SIZE[1]


def test_rotation_from_vector_matches_opencv():
    for w in np.random.default_rng(3).normal(0.0, 1.0, (20, 3)):
        assert rotation_from_vector(w) == pytest.approx(cv2.Rodrigues(w)[0], abs=1e-12)
    assert np.array_equal(rotation_from_vector(np.zeros(3)), np.eye(3))
    with pytest.raises(ValueError, match=r"rotation vector of shape \(3,\)"):
        rotation_from_vector(np.zeros(4))


@pytest.mark.parametrize(
    "bad, match",
    [
        (dict(camera_offset_m=-0.01), "camera_offset_m"),
        (dict(base_yaw_rad=-1.0), "base_yaw_rad"),
        (dict(k1_range=(-0.05, -0.3)), "k1_range"),
    ],
)
def test_bad_tolerances_are_rejected(bad, match):
    with pytest.raises(ValueError, match=match):
        BuildTolerance(**bad)
