"""The parts that make the world fast and honest about time: frames built from a kept
ball-free render are the full render, pixel for pixel (the real cell's but at rare edge pixels);
the sphere's image bound it relies on; the realtime ledger's deadlines; the world's timing as a
run reports it; and the throughput benchmark's bound, which must do the run's own work."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import load_benchmark

from harness.evaluation import evaluate
from harness.settings import RunSettings
from protocol.conventions import Clock
from world_server.cell.layout import BALL_RADIUS_M
from world_server.cell.profile import CellConfig, Profile
from world_server.cell.throws import WINDOWS, generate_throws
from world_server.lab import Lab, make_cameras
from world_server.node.timing import LATE_FRAME_S, RealtimeLedger, StageTimes, deadline_step
from world_server.robot import urdf as robot
from world_server.robot.command_schedule import Command, latency_steps
from world_server.task.episode import Episode


def _drive(cell: CellConfig, throws: int, seed: int, on_frame) -> Lab:
    """Seeded throws through the episode, the arm sent to a new seeded target every few frames
    and held there (so it stands still for a while, then moves); ``on_frame(lab, frame)`` at
    each camera frame."""
    return _drive_lab(Lab(cell), cell, throws, seed, on_frame)


def _drive_lab(lab: Lab, cell: CellConfig, throws: int, seed: int, on_frame) -> Lab:
    """``_drive`` in a lab of one's own."""
    rng = np.random.default_rng(seed)
    lo, hi = robot.JOINT_LIMITS_RAD[:, 0] + 1e-3, robot.JOINT_LIMITS_RAD[:, 1] - 1e-3
    for throw_id, throw in enumerate(generate_throws(throws, seed, WINDOWS[cell.window])):
        episode, frame, outcome, target = Episode(lab, cell, throw_id, throw, seed), 0, None, robot.READY_Q_RAD
        while outcome is None:
            if episode.streaming:
                on_frame(lab, frame)
                if frame % 5 == 3:
                    target = np.clip(robot.READY_Q_RAD + rng.normal(0.0, 0.08, 6), lo, hi)
                episode.submit(Command(throw_id, frame, target))
            for _ in range(cell.steps_per_frame):
                if (outcome := episode.step()) is not None:
                    break
            frame += 1
    return lab


@pytest.mark.parametrize("profile", list(Profile))
def test_a_frame_built_on_a_kept_ball_free_render_is_the_full_render(profile):
    cell = CellConfig.for_profile(profile)
    shifts = np.random.default_rng(5)
    compared = []

    def on_frame(lab: Lab, frame: int) -> None:
        for cam in lab.cameras:
            # Every third frame with the ball shown displaced (centroid noise), as the world does.
            shift = shifts.normal(0.0, 2.0, 2) if frame % 3 == 2 else None
            fast, full = lab.render(cam, shift), lab.render(cam, shift, cached=False)
            compared.append(np.count_nonzero(np.any(fast != full, axis=2)))

    with _drive(cell, 5, 21, on_frame) as lab:
        stats = lab.render_cache_stats()
    assert len(compared) >= 150
    if cell.arm_windows:
        # The real cell's moved-arm frames re-render the arm's window alone, which TinyRenderer
        # rasterises a little differently at rare edge pixels (tests/world/test_arm_windows.py).
        # Measured: 8 pixels in 188 frames, at most 1 in a frame.
        assert sum(compared) <= 20 and max(compared) <= 2
    else:
        assert not any(compared)
    assert stats["hits"] + stats["misses"] == len(compared)  # no frame fell back to a full render
    # The arm stands still often enough (the ready pose, held targets) for the cache to work; the
    # real cell's interpolator takes longer to arrive at each held target.
    assert stats["hits"] >= (0.3 if profile is Profile.THESIS else 0.05) * len(compared)


def test_a_real_cell_arm_standing_still_renders_from_the_kept_ball_free_render():
    """The real gripper's fingers are held exactly open until the close starts: with the arm at rest
    every frame after the throw's first is a kept render plus the ball's patch."""
    cell = CellConfig.for_profile(Profile.REAL)
    throw = generate_throws(1, 8, WINDOWS[cell.window])[0]
    with Lab(cell) as lab:
        episode = Episode(lab, cell, 0, throw, 8)
        for _ in range(12):
            for cam in lab.cameras:
                lab.render(cam)
            for _ in range(cell.steps_per_frame):
                episode.step()
        assert lab.render_cache_stats() == {"hits": 22, "misses": 2}


def test_the_ball_free_render_of_a_pose_is_kept_across_throws():
    """Every throw starts at the ready pose: its first frames are kept renders from the first throw."""
    cell = CellConfig()
    first_frames = []

    def on_frame(lab: Lab, frame: int) -> None:
        before = lab.render_cache_stats()["hits"]
        for cam in lab.cameras:
            lab.render(cam)
        if frame == 0:
            first_frames.append(lab.render_cache_stats()["hits"] - before)

    _drive(cell, 3, 4, on_frame).close()
    assert first_frames == [0, 2, 2]


def test_sphere_bounds_are_the_exact_extent_of_its_image():
    rng = np.random.default_rng(9)
    cameras = make_cameras()
    directions = rng.normal(size=(200_000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    for _ in range(20):
        cam = cameras[rng.choice(list(cameras))]
        centre = np.array([rng.uniform(-3.2, 0.2), rng.uniform(-1.0, 0.5), rng.uniform(0.2, 1.6)])
        radius = rng.uniform(0.01, 0.2)
        uv = cam.project(centre + radius * directions)
        u_min, v_min, u_max, v_max = cam.sphere_bounds(centre, radius)
        assert u_min <= uv[:, 0].min() and uv[:, 0].max() <= u_max
        assert v_min <= uv[:, 1].min() and uv[:, 1].max() <= v_max
        # Tight: the extreme points of 2e5 samples come within a hundredth of a pixel.
        assert np.allclose([u_min, v_min], uv.min(axis=0), atol=0.01)
        assert np.allclose([u_max, v_max], uv.max(axis=0), atol=0.01)


def test_sphere_bounds_need_the_sphere_in_front_of_the_camera():
    cam = make_cameras()["cam2"]
    behind = cam.T_world_camera[:3, 3] - 0.5 * cam.T_world_camera[:3, 2]
    assert cam.sphere_bounds(behind, BALL_RADIUS_M) is None
    assert cam.sphere_bounds(cam.T_world_camera[:3, 3], BALL_RADIUS_M) is None  # the camera inside it


def test_segmentation_mask_off_leaves_the_colours_as_they_were():
    import pybullet

    from world_server.imaging.cameras import opengl_projection, opengl_view

    with Lab() as lab:
        lab.place_ball(np.array([-1.5, -0.1, 1.0]))
        for cam in lab.cameras.values():
            with_mask = pybullet.getCameraImage(
                cam.width,
                cam.height,
                viewMatrix=opengl_view(cam.T_world_camera).T.reshape(-1).tolist(),
                projectionMatrix=opengl_projection(cam.K, cam.width, cam.height, cam.near_m, cam.far_m)
                .T.reshape(-1)
                .tolist(),
                renderer=pybullet.ER_TINY_RENDERER,
                shadow=0,
                physicsClientId=lab._client,
            )[2]
            rgb = np.asarray(with_mask, dtype=np.uint8).reshape(cam.height, cam.width, 4)[:, :, :3]
            assert np.array_equal(rgb, cam.render(pybullet, lab._client))


@pytest.mark.parametrize(
    ("latency_s", "physics_hz", "frame", "deadline", "tick"),
    [
        (0.0, 240, 0, 8, 1),  # under one frame: the world steps on at once, the next tick it is
        (0.0, 240, 7, 64, 8),
        (0.020, 240, 3, 32, 4),
        (0.060, 960, 0, 58, 1),  # 58 steps: in the next frame's steps (32 to 63)
        (0.060, 960, 10, 378, 11),
        (0.100, 960, 2, 160, 5),  # 96 steps, exactly three frames
        (0.120, 960, 2, 180, 5),
    ],
)
def test_a_command_is_due_by_its_effect_step_and_not_before_the_next_frame(
    latency_s, physics_hz, frame, deadline, tick
):
    steps_per_frame = physics_hz // 30
    effect = frame * steps_per_frame + latency_steps(latency_s, 1.0 / physics_hz)
    assert deadline_step(frame, effect, steps_per_frame) == deadline
    # Taken at the start of the tick holding that step, the command is on time; a tick later it is not.
    assert deadline // steps_per_frame == tick
    assert tick * steps_per_frame <= deadline < (tick + 1) * steps_per_frame


def test_deadline_of_nonsense_is_refused():
    with pytest.raises(ValueError, match="steps_per_frame >= 1"):
        deadline_step(0, 0, 0)


@pytest.mark.parametrize("profile", list(Profile))
def test_a_warmed_up_lab_renders_every_frame_as_before_and_finds_the_first_one_kept(profile):
    """The warm-up keeps the start pose's ball-free render a throw's first frame would make: the
    first throw's first frame is then a kept render, as every later throw's is, and no pixel of
    any frame changes (the real cell's moved-arm windows are built on the same kept renders)."""
    cell = CellConfig.for_profile(profile)
    runs = {}
    for warm in (False, True):
        frames = []

        def on_frame(lab: Lab, frame: int, frames=frames) -> None:
            frames.append([lab.render(cam) for cam in lab.cameras])

        lab = Lab(cell)
        if warm:
            lab.warm_up()
            assert lab.render_cache_stats() == {"hits": 0, "misses": 0}  # the warm-up is no frame
        _drive_lab(lab, cell, 2, 21, on_frame)
        runs[warm] = (frames, lab.render_cache_stats())
        lab.close()
    (cold, cold_stats), (warm_frames, warm_stats) = runs[False], runs[True]
    assert len(cold) == len(warm_frames) > 20
    assert all(np.array_equal(a, b) for pair_a, pair_b in zip(cold, warm_frames) for a, b in zip(pair_a, pair_b))
    cameras = len(make_cameras())
    assert warm_stats == {"hits": cold_stats["hits"] + cameras, "misses": cold_stats["misses"] - cameras}


def test_the_ledger_counts_what_is_late_and_only_that():
    ledger = RealtimeLedger()
    for lag_s in (0.0, 0.004, LATE_FRAME_S, 0.0051, 0.030):
        ledger.frame_started(lag_s)
    assert (ledger.frames, ledger.frames_late, ledger.max_frame_lag_s) == (5, 2, 0.030)
    assert [ledger.command_taken(step, 128, 32) for step in (96, 128, 129)] == [False, False, True]
    assert ledger.as_dict() == {
        "frames": 5,
        "frames_late": 2,
        "max_frame_lag_s": 0.030,
        "commands": 3,
        "commands_late": 1,
    }


def test_stage_times_add_up_and_know_their_stages():
    times = StageTimes()
    times.add("render", 0.5)
    times.add("render", 0.25)
    times.ticks, times.frames = 4, 3
    assert times.as_dict() == {
        "ticks": 4,
        "frames": 3,
        "seconds": {"physics": 0.0, "render": 0.75, "publish": 0.0, "wait": 0.0},
    }
    with pytest.raises(ValueError, match="stage must be one of physics, render, publish, wait"):
        times.add("thinking", 1.0)


@pytest.mark.slow
def test_a_realtime_run_reports_its_clock_and_a_lockstep_run_does_not():
    realtime = evaluate(RunSettings(throws=2, seed=3, clock=Clock.REALTIME, profile=Profile.THESIS))
    lockstep = evaluate(RunSettings(throws=1, seed=3, profile=Profile.THESIS))
    assert lockstep.summary["realtime"] is None and lockstep.data.world_stats["realtime"] is None
    summary, records = realtime.summary["realtime"], realtime.data.finished
    assert summary["frames"] == sum(r.end.frames for r in records)  # every published frame was judged
    assert 0 <= summary["frames_late"] <= summary["frames"] and summary["max_frame_lag_ms"] >= 0.0
    # The world takes at most one command per frame of the throw running, of those the controller sent.
    assert 0 < summary["commands"] <= sum(len(r.commands) for r in records)
    assert 0 <= summary["commands_late"] <= summary["commands"]
    latency = summary["frame_to_command_ms"]
    assert 0.0 < latency["median"] <= latency["p99"] <= latency["max"]
    stages = realtime.data.world_stats["stages"]
    assert stages["frames"] == summary["frames"] <= stages["ticks"]
    assert all(v >= 0.0 for v in stages["seconds"].values())


def _throughput():
    return load_benchmark("throughput")


@pytest.mark.parametrize("profile", list(Profile))
@pytest.mark.slow
def test_the_benchmarks_bound_does_the_runs_own_work(profile):
    """The render-and-physics bound replays the run's commands through the world's own episode:
    every throw ends exactly as it did in the run, so the bound renders the same frames."""
    throughput = _throughput()
    case = throughput.CASES[profile]
    evaluation = evaluate(throughput.run_settings(case, throws=2, seed=5))
    bound = throughput.bound(case, evaluation.data, seed=5)
    assert bound.frames == sum(r.end.frames for r in evaluation.data.finished) > 0
    for record, result in zip(evaluation.data.finished, bound.results):
        assert (result.throw_id, result.reason, result.frames) == (
            record.throw_id,
            record.end.reason,
            record.end.frames,
        )
        assert result.caught == record.end.caught
        run_miss = record.end.miss_m
        assert (result.crossing is None) == (run_miss is None)
        if run_miss is not None:
            assert result.crossing.miss_m == run_miss  # bit for bit
    assert math.isfinite(bound.seconds) and bound.seconds > 0
