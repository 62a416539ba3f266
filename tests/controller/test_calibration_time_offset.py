"""Each camera's time offset against the robot's clock, from the target's motion during a few moves."""

from __future__ import annotations

import numpy as np
import pytest
from calibration_helpers import built_cell

from vision_controller.cameras.extrinsics import project_px
from vision_controller.cameras.time_offset import estimate_time_offset
from world_server.cell.layout import CAMERA_IDS, CAMERA_RATE_HZ

# Eight moves between points of the catch region (world frame), 0.5 s each with 0.2 s rests.
STOPS_WORLD = np.array(
    [
        [-3.0, -0.3, 0.6],
        [-3.0, 0.2, 1.0],
        [-2.9, -0.4, 1.1],
        [-3.1, 0.1, 0.5],
        [-3.0, -0.5, 0.8],
        [-3.0, 0.3, 0.7],
        [-2.9, -0.3, 1.1],
        [-3.1, 0.2, 0.5],
        [-3.0, -0.2, 0.9],
    ]
)
MOVE_S, REST_S = 0.5, 0.2
ROBOT_RATE_HZ = 250.0


def _trajectory(T_world_base: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """The target's base-frame position at ``t_s``: quintic point-to-point moves, then rests."""
    T_base_world = np.linalg.inv(T_world_base)
    stops = STOPS_WORLD @ T_base_world[:3, :3].T + T_base_world[:3, 3]
    k = np.clip((t_s // (MOVE_S + REST_S)).astype(int), 0, len(stops) - 2)
    s = np.clip((t_s - k * (MOVE_S + REST_S)) / MOVE_S, 0.0, 1.0)
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5
    return stops[k] + blend[:, None] * (stops[k + 1] - stops[k])


def _recording(seed: int, cam: str, delay_s: float, sigma_px: float = 0.3, bias_px=(0.0, 0.0)):
    """A camera's frames and the robot's reports during the moves, as a free-running camera sees them."""
    rng = np.random.default_rng(seed)
    cell = built_cell(seed)
    duration_s = (MOVE_S + REST_S) * (len(STOPS_WORLD) - 1)
    t_robot = np.arange(0.0, duration_s, 1.0 / ROBOT_RATE_HZ) + rng.uniform(0.0, 1.0 / ROBOT_RATE_HZ)
    p_robot = _trajectory(cell.T_world_base, t_robot) + rng.normal(0.0, 2e-5, (len(t_robot), 3))  # encoders
    phase_s = rng.uniform(0.0, 1.0 / CAMERA_RATE_HZ)
    t_exposure = phase_s + np.arange(0.0, duration_s, 1.0 / CAMERA_RATE_HZ) * (1.0 + 5e-5)  # 50 ppm drift
    uv = project_px(cell.true[cam], _trajectory(cell.T_world_base, t_exposure))
    uv += rng.normal(0.0, sigma_px, uv.shape) + np.asarray(bias_px)
    t_stamp = t_exposure + delay_s + rng.normal(0.0, 1e-3, len(t_exposure))  # transport delay and jitter
    return t_stamp, uv, t_robot, p_robot, cell.true[cam]


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_the_offset_is_found_within_half_a_millisecond(seed):
    rng = np.random.default_rng(100 + seed)
    for cam in CAMERA_IDS:
        delay_s = rng.uniform(0.02, 0.06)
        result = estimate_time_offset(*_recording(seed, cam, delay_s))
        assert abs(result.offset_s - delay_s) < 0.5e-3, (cam, result.offset_s - delay_s)
        assert 0.05e-3 < result.std_s < 0.3e-3
        assert result.rms_px < 0.6 and result.frames > 100


def test_a_constant_pixel_bias_does_not_pose_as_a_delay():
    result = estimate_time_offset(*_recording(6, "cam2", 0.04, bias_px=(1.5, -1.0)))
    assert abs(result.offset_s - 0.04) < 0.5e-3


def test_no_motion_or_too_few_frames_gives_no_offset():
    t_stamp, uv, t_robot, p_robot, camera = _recording(7, "cam3", 0.03)
    still = np.repeat(p_robot[:1], len(p_robot), axis=0)
    assert estimate_time_offset(t_stamp, uv, t_robot, still, camera) is None
    unseen = np.full_like(uv, np.nan)
    unseen[:5] = uv[:5]
    assert estimate_time_offset(t_stamp, unseen, t_robot, p_robot, camera) is None


def test_bad_inputs_are_refused():
    t_stamp, uv, t_robot, p_robot, camera = _recording(8, "cam2", 0.03)
    with pytest.raises(ValueError, match="t_robot_s: expected strictly increasing times"):
        estimate_time_offset(t_stamp, uv, t_robot[::-1], p_robot, camera)
    with pytest.raises(ValueError, match=r"t_stamp_s \(K,\) and uv \(K, 2\) expected"):
        estimate_time_offset(t_stamp, uv[:-1], t_robot, p_robot, camera)
    with pytest.raises(ValueError, match="search_s must be"):
        estimate_time_offset(t_stamp, uv, t_robot, p_robot, camera, search_s=(0.1, 0.0))
