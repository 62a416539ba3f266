"""The calibration procedure without a world: the plan of stops, settling, averaging, the target
detector, and a whole walk through a simulated cell solved into a calibration."""

from __future__ import annotations

import numpy as np
import pytest
from calibration_helpers import built_cell, synthetic_views

from vision_controller.arm.kinematics import forward
from vision_controller.arm.model import ArmLimits, ArmModel
from vision_controller.cameras.calibration_error import camera_error, catch_region_error
from vision_controller.cameras.calibration_file import (
    CameraCalibration,
    CellCalibration,
    read_calibration,
    write_calibration,
)
from vision_controller.cameras.calibration_plan import move_time_s, nearest_neighbour_order, plan_calibration
from vision_controller.cameras.calibration_solve import (
    BoardCalibration,
    CalibrationFailed,
    centroid_sigma_px,
    solve_calibration,
    timing_offsets,
)
from vision_controller.cameras.calibration_walk import CalibrationWalk, StopRecord, WalkSettings, settled_since
from vision_controller.cameras.extrinsics import project_px
from vision_controller.cameras.intrinsics import calibrate_intrinsics
from vision_controller.config import REAL_CELL_READY_Q_DEG
from vision_controller.perception.target import detect_target
from world_server.cell.layout import CAMERA_IDS, CAMERA_RATE_HZ, CAMERA_SIZE
from world_server.imaging.board import make_board

ARM = ArmModel()
Q_READY = np.deg2rad(REAL_CELL_READY_Q_DEG)
P_TOOL_TARGET = np.zeros(3)  # the ball in the palm, at the TCP, by the drawing


def _plan(cameras, stops=40, moves=4, seed=3, arm=ARM):
    return plan_calibration(
        arm=arm, cameras=cameras, size=CAMERA_SIZE, p_tool_target=P_TOOL_TARGET, stops=stops, moves=moves,
        q_start=Q_READY, seed=seed,
    )  # fmt: skip


def test_the_plan_keeps_reachable_poses_in_view_and_counts_the_rest():
    cell = built_cell(1)
    plan = _plan(cell.nominal)
    assert len(plan.q_stops) == 40 and len(plan.q_moves) == 1 + 4
    assert plan.unseen > 0 and plan.unreachable > 0 and plan.skipped == plan.unseen + plan.unreachable
    for q, T in zip(plan.q_stops, plan.T_base_tool):
        np.testing.assert_allclose(forward(ARM.geometry, q), T, atol=1e-9)  # the controller's IK of the pose
        for camera in cell.nominal.values():
            u, v = project_px(camera, T[None, :3, 3])[0]
            assert 10.0 <= u <= CAMERA_SIZE[0] - 11.0 and 10.0 <= v <= CAMERA_SIZE[1] - 11.0
    # The timing moves swing joint 1 alone from their start, alternately either way, up to 30 deg.
    swing = plan.q_moves[1:] - plan.q_moves[0]
    np.testing.assert_array_equal(swing[:, 1:], 0.0)
    assert np.all(np.sign(swing[:, 0]) == [1, -1, 1, -1]) and np.all(np.abs(swing[:, 0]) <= np.deg2rad(30.0))
    assert np.all(np.abs(np.diff(swing[:, 0])) > np.deg2rad(20.0))
    # An arm two metres further back reaches none of the region.
    T_far = ARM.T_world_base.copy()
    T_far[0, 3] -= 2.0
    nowhere = _plan(cell.nominal, stops=5, arm=ArmModel(T_world_base_rows=T_far))
    assert len(nowhere.q_stops) == 0 and nowhere.unreachable > 0 and nowhere.skipped > 100
    with pytest.raises(ValueError, match="stops and moves must be >= 0"):
        _plan(cell.nominal, stops=-1)


def test_nearest_neighbour_order_shortens_the_walk():
    cell = built_cell(2)
    plan = _plan(cell.nominal, stops=60)
    ordered = plan.q_stops  # already in the plan's order
    rng = np.random.default_rng(4)
    shuffled = ordered[rng.permutation(len(ordered))]
    again = shuffled[nearest_neighbour_order(shuffled, Q_READY, ARM.limits)]

    def walk_s(q):
        return float(move_time_s(Q_READY, q[0], ARM.limits) + move_time_s(q[:-1], q[1:], ARM.limits).sum())

    assert walk_s(again) < 0.7 * walk_s(shuffled)
    assert sorted(map(tuple, again)) == sorted(map(tuple, shuffled))
    # A joint's trapezoid: 1 rad at 1 rad/s and 1 rad/s^2 takes 2 s; 0.25 rad takes 1 s.
    unit = ArmLimits(velocity_rad_s=(1.0,) * 6, acceleration_rad_s2=(1.0,) * 6, jerk_rad_s3=(10.0,) * 6)
    assert move_time_s(np.zeros(6), np.r_[1.0, np.zeros(5)], unit) == pytest.approx(2.0)
    assert move_time_s(np.zeros(6), np.r_[0.0, -0.25, np.zeros(4)], unit) == pytest.approx(1.0)


def test_settled_needs_still_reports_near_the_target():
    settings = WalkSettings(still_reports=4, still_deg=0.01, near_deg=0.5)
    t = np.arange(10) / 240.0
    target = np.full(6, 10.0)
    moving = target + np.linspace(3.0, 0.0, 10)[:, None] * np.ones(6)
    assert settled_since(t, moving, target, settings) is None
    arrived = np.vstack([moving[:6], np.repeat(target[None], 4, axis=0)])
    assert settled_since(t, arrived, target, settings) == pytest.approx(t[6])
    elsewhere = np.repeat((target + 1.0)[None], 10, axis=0)  # still, but not where commanded
    assert settled_since(t, elsewhere, target, settings) is None
    assert settled_since(t[:3], arrived[-3:], target, settings) is None  # too few reports
    with pytest.raises(ValueError, match="min_seen must be in 1..frames_per_stop"):
        WalkSettings(frames_per_stop=3, min_seen=4)


def test_a_stop_averages_its_frames_and_pools_their_scatter():
    rng = np.random.default_rng(5)
    stops = []
    for k in range(30):
        frames = {"cam2": np.array([100.0 + k, 50.0]) + rng.normal(0.0, 0.3, (9, 2)), "cam3": np.zeros((2, 2))}
        stops.append(StopRecord(np.eye(4), frames, min_seen=5))
    assert np.all(np.abs(stops[3].uv("cam2") - [103.0, 50.0]) < 0.3)
    assert np.all(np.isnan(stops[3].uv("cam3")))  # found in 2 frames of 9: not seen there
    assert np.all(np.isnan(stops[3].uv("cam4")))
    assert centroid_sigma_px(stops, "cam2") == pytest.approx(0.3, rel=0.1)
    assert centroid_sigma_px(stops, "cam3") is None


class _SimulatedCell:
    """A built cell run frame by frame: the arm reaches each command after a latency at its joints'
    top speeds, its joints reported at 240 Hz to 0.001 deg; each camera exposes with its phase and
    stamps after its delay; the target's centroid is projected through the true camera with noise."""

    LATENCY_S, REPORT_HZ, DT_S = 0.06, 240.0, 1e-3

    def __init__(self, seed: int, frames: int):
        self.rng = np.random.default_rng(seed)
        self.cell = built_cell(seed)
        self.p_tool_true = P_TOOL_TARGET + self.rng.normal(0.0, 1e-3 / np.sqrt(3.0), 3)
        self.delay_s = {cam: self.rng.uniform(0.02, 0.06) for cam in CAMERA_IDS}
        self.phase_s = {cam: self.rng.uniform(0.0, 1.0 / CAMERA_RATE_HZ) for cam in CAMERA_IDS}
        self.step = np.asarray(ARM.limits.velocity_rad_s) * 0.8 * self.DT_S
        self.q = np.zeros((int(frames / CAMERA_RATE_HZ / self.DT_S) + 2, 6))
        self.q[0] = Q_READY
        self.steps = 0
        self.target: np.ndarray | None = None
        self.commands: list[tuple[int, np.ndarray]] = []  # (step it takes effect, joints)

    def _run_to(self, t_s: float) -> None:
        while self.steps < round(t_s / self.DT_S):
            n = self.steps + 1
            while self.commands and self.commands[0][0] <= n:
                self.target = self.commands.pop(0)[1]
            q = self.q[n - 1]
            self.q[n] = q if self.target is None else q + np.clip(self.target - q, -self.step, self.step)
            self.steps = n

    def q_at(self, t_s: float) -> np.ndarray:
        x = t_s / self.DT_S
        i = min(int(x), self.steps - 1)
        return self.q[i] + (x - i) * (self.q[i + 1] - self.q[i])

    def run(self, walk: CalibrationWalk) -> int:
        for k in range(1, int((len(self.q) - 2) * self.DT_S * CAMERA_RATE_HZ)):
            t_k = k / CAMERA_RATE_HZ
            self._run_to(t_k)
            for j in range(1, 9):  # 240 Hz: 8 reports a frame
                t_r = t_k - (8 - j) / self.REPORT_HZ
                walk.add_state(t_r, np.deg2rad(np.round(np.rad2deg(self.q_at(t_r)), 3)))
            seen = {}
            for cam in CAMERA_IDS:
                t_exposure = t_k - self.phase_s[cam]
                T = forward(ARM.geometry, self.q_at(t_exposure))
                uv = project_px(self.cell.true[cam], (T[:3, :3] @ self.p_tool_true + T[:3, 3])[None])[0]
                seen[cam] = (t_exposure + self.delay_s[cam], uv + self.rng.normal(0.0, 0.15, 2))
            timing_before = walk.timing_done
            walk.add_frame(seen)
            if walk.timing_done and not timing_before:  # as the shell does: the stops wait less
                self.early = timing_offsets(walk.timing(), self.cell.nominal, ARM.geometry, P_TOOL_TARGET)
                walk.know_delays({cam: o.offset_s + 0.005 for cam, o in self.early.items()})
            self.commands.append((round((t_k + self.LATENCY_S) / self.DT_S), walk.target_q))
            if walk.done:
                return k
        raise AssertionError("the walk did not finish")


def test_a_walk_through_a_simulated_cell_calibrates_it():
    sim = _SimulatedCell(seed=11, frames=1200)
    plan = _plan(sim.cell.nominal, stops=40, moves=6, seed=11)
    walk = CalibrationWalk(plan, arm=ARM, cameras=sim.cell.nominal, p_tool_target=P_TOOL_TARGET)
    sim.run(walk)  # within 30 frames a stop: its move, its settling and its frames, no more
    assert len(walk.stops) == 40 and walk.given_up == 0
    assert walk.frames["averaged"] == 2 * 40 and walk.frames["waiting"] < 40
    for cam, early in sim.early.items():  # from the drawing's cameras: within a few ms
        assert abs(early.offset_s - sim.delay_s[cam]) < 3e-3, (cam, early)
    board = make_board()
    boards = {}
    for k, cam in enumerate(CAMERA_IDS):
        views = synthetic_views(board, sim.cell.true[cam], 20, 40 + k, 0.15)
        boards[cam] = BoardCalibration(calibrate_intrinsics(views, CAMERA_SIZE), tuple(views), ())
    result = solve_calibration(
        boards=boards, stops=walk.stops, timing=walk.timing(), geometry=ARM.geometry,
        p_tool_target=P_TOOL_TARGET, size=CAMERA_SIZE, date="2026-12-22T04:00:00+00:00",
    )  # fmt: skip
    assert result.stops_seen == {"cam2": 40, "cam3": 40}
    assert 0.05 < result.sigma_px < 0.2  # 0.15 px per frame over 2 frames
    true = [
        CameraCalibration.from_model(cam, sim.cell.true[cam], CAMERA_SIZE, sim.delay_s[cam], 0.0, 0)
        for cam in CAMERA_IDS
    ]
    region = catch_region_error(result.calibration.cameras, true, sim.cell.T_world_base)
    assert region.catch_region_rms_error_m < 0.004 and region.catch_region_max_error_m < 0.01, region
    for measured, truth in zip(result.calibration.cameras, true):
        error = camera_error(measured, truth)
        assert error.time_offset_error_s < 1e-3, (measured.camera_name, error)
        assert error.focal_error_rel < 0.01 and error.reprojection_rms_px < 0.3
    assert np.linalg.norm(result.extrinsics.p_flange_target - sim.p_tool_true) < 1.5e-3
    assert all(b.views == 20 for b in result.calibration.cameras)


def test_a_board_calibration_may_hold_k3_at_zero_and_its_covariance_pins_it():
    cell = built_cell(14)
    views = synthetic_views(make_board(), cell.true["cam3"], 20, 2, 0.15)
    held = calibrate_intrinsics(views, CAMERA_SIZE, fix_k3=True)
    assert held.dist[4] == 0.0 and held.std[8] == pytest.approx(1e-6, rel=1e-3)
    free = calibrate_intrinsics(views, CAMERA_SIZE)
    assert free.dist[4] != 0.0 and free.std[8] > 1e-3
    np.testing.assert_allclose(held.K, cell.true["cam3"].K, rtol=0.005, atol=2.0)


def test_the_assembled_calibration_round_trips_through_the_file(tmp_path):
    cell = built_cell(12)
    cameras = tuple(
        CameraCalibration.from_model(cam, cell.true[cam], CAMERA_SIZE, 0.03 + 0.01 * k, 0.12, 24)
        for k, cam in enumerate(CAMERA_IDS)
    )
    calibration = CellCalibration(cameras, "2026-12-22T04:00:00+00:00")
    write_calibration(tmp_path / "cell.yaml", calibration)
    assert read_calibration(tmp_path / "cell.yaml") == calibration


def test_too_little_to_calibrate_is_refused():
    cell = built_cell(13)
    board = make_board()
    views = synthetic_views(board, cell.true["cam2"], 10, 1, 0.15)
    boards = {"cam2": BoardCalibration(calibrate_intrinsics(views, CAMERA_SIZE), tuple(views), ())}
    timing = CalibrationWalk(
        _plan(cell.nominal, stops=6, moves=2), arm=ARM, cameras=cell.nominal, p_tool_target=P_TOOL_TARGET
    ).timing()
    kwargs = dict(boards=boards, timing=timing, geometry=ARM.geometry, p_tool_target=P_TOOL_TARGET, size=CAMERA_SIZE)
    with pytest.raises(CalibrationFailed, match="no stop was recorded"):
        solve_calibration(stops=[], date="2026-12-22", **kwargs)
    blind = [StopRecord(np.eye(4), {"cam2": np.zeros((1, 2))}, min_seen=5)] * 8
    with pytest.raises(CalibrationFailed, match="camera 'cam2' saw the target at 0 stops"):
        solve_calibration(stops=blind, date="2026-12-22", **kwargs)


def _disc(image: np.ndarray, centre, radius: float) -> None:
    v, u = np.mgrid[: image.shape[0], : image.shape[1]]
    image[(u - centre[0]) ** 2 + (v - centre[1]) ** 2 <= radius**2] = (20, 200, 20)


def test_the_target_is_the_green_blob_nearest_where_it_is_expected():
    image = np.full((240, 320, 3), 90, np.uint8)
    _disc(image, (100.0, 120.0), 4.0)  # the held ball
    _disc(image, (130.0, 110.0), 8.0)  # a larger green mug nearby
    found = detect_target(image, (98.0, 118.0), 40.0)
    assert found is not None and np.allclose(found.uv, (100.0, 120.0), atol=0.05)
    assert np.allclose(detect_target(image, (128.0, 112.0), 40.0).uv, (130.0, 110.0), atol=0.05)
    assert detect_target(image, (250.0, 50.0), 40.0) is None  # nothing green there
    assert detect_target(image, (100.0, 100.0), 18.0) is None  # the ball cut by the square's edge
    assert detect_target(image, (-100.0, -100.0), 40.0) is None  # the square off the image
