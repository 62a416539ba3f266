"""``world-server --task calibration`` as a process: its offer and board views on query, a session
that follows a scripted calibrating controller and ends when it leaves, and a catching controller
that meets it and exits 2."""

from __future__ import annotations

import numpy as np
import pytest
import zenoh
from conftest import endpoint, free_port, start_module, stop_process, wait_until, zenoh_config

import protocol
from protocol import keys
from world_server.cell.profile import CellConfig, Profile

pytestmark = pytest.mark.slow  # starts the real processes

CELL = CellConfig.for_profile(Profile.REAL)
FRAMES = 20


def _decode_all(sub, expected):
    out = []
    while (sample := sub.try_recv()) is not None:
        out.append(protocol.decode(sample.payload.to_bytes(), expected=expected))
    return out


def test_a_calibration_world_serves_its_views_and_a_session_and_a_catcher_exits_2(process_log):
    port, world_id = free_port(), "calib1"
    ep = endpoint(port)
    world = start_module(
        "world_server",
        "--task",
        "calibration",
        "--cameras",
        "real",
        "--world",
        world_id,
        "--session-limit",
        "60",
        "--listen",
        ep,
        log_path=process_log("world"),
    )
    catcher = None
    try:
        with zenoh.open(zenoh_config(connect=[ep])) as session:
            world_token = keys.liveliness(world_id, keys.ROLE_WORLD)
            assert wait_until(
                lambda: any(r.ok is not None for r in session.liveliness().get(world_token, timeout=0.5)), 60
            )
            catcher_log = process_log("catcher")
            catcher = start_module("vision_controller", "--world", world_id, "--connect", ep, log_path=catcher_log)
            assert catcher.wait(60) == 2
            assert "serves the calibration task: run `vision-controller calibrate`" in catcher_log.read_text()

            (task,) = [
                protocol.decode(r.ok.payload.to_bytes(), expected=protocol.CalibrationTask)
                for r in session.get(keys.calibration_task(world_id), timeout=10)
                if r.ok is not None
            ]
            assert task.board_views == 40 and task.robot_state_hz == 240.0
            infos = [
                protocol.decode(r.ok.payload.to_bytes(), expected=protocol.CameraInfo)
                for r in session.get(keys.camera_infos(world_id), timeout=10)
                if r.ok is not None
            ]
            assert sorted(i.camera_id for i in infos) == ["cam2", "cam3"]
            assert all(i.task == "calibration" and i.nominal for i in infos)
            (view,) = [
                protocol.decode(r.ok.payload.to_bytes(), expected=protocol.Image)
                for r in session.get(keys.board_view(world_id, "cam3", 7), timeout=30)
                if r.ok is not None
            ]
            assert (view.camera_id, view.throw_id, view.frame, view.t_s) == ("cam3", -1, 7, 0.0)
            for cam, number, message in (("cam2", 40, b"cam2 has 40 board views (0..39)"), ("cam4", 0, b"no camera")):
                replies = list(session.get(keys.board_view(world_id, cam, number), timeout=10))
                assert [r.ok for r in replies] == [None]
                assert replies[0].err.payload.to_bytes().startswith(message)
            replies = list(session.get(f"catch/{world_id}/calibration/board/cam2/*", timeout=10))
            assert [r.err.payload.to_bytes().startswith(b"ask for one board view") for r in replies] == [True]

            images = session.declare_subscriber(keys.camera_images(world_id), zenoh.handlers.FifoChannel(256))
            states = session.declare_subscriber(keys.robot_state(world_id), zenoh.handlers.FifoChannel(4096))
            events = session.declare_subscriber(keys.throw_event(world_id), zenoh.handlers.FifoChannel(16))
            token = session.liveliness().declare_token(keys.liveliness(world_id, keys.ROLE_CONTROLLER))
            q_home = np.rad2deg(CELL.home_q_rad)
            q_goal = q_home + np.array([6.0, 3.0, 0.0, 0.0, 0.0, 0.0])
            pairs: dict[int, list] = {}
            answered = 0
            while answered < FRAMES:
                sample = images.recv()
                image = protocol.decode(sample.payload.to_bytes(), expected=protocol.Image)
                pairs.setdefault(image.frame, []).append(image)
                if len(pairs[image.frame]) == 2:
                    command = protocol.JointCommand(throw_id=0, frame=image.frame, q_deg=q_goal)
                    session.put(keys.robot_command(world_id), protocol.encode(command))
                    answered += 1
            # Lockstep: the world publishes frame FRAMES only once the answer to FRAMES - 1 is in.
            assert wait_until(lambda: images.try_recv() is not None, 30)
            token.undeclare()
            assert world.wait(60) == 0

            for frame in range(FRAMES):
                stamps = [i.t_s for i in pairs[frame]]
                assert all(i.throw_id == 0 for i in pairs[frame])
                assert all(abs(t - frame / 30.0) < 1.0 / 30.0 for t in stamps)  # free-running host stamps
            reports = [s for s in _decode_all(states, protocol.RobotState) if s.frame < FRAMES]
            t_s = np.array([s.t_s for s in reports])
            np.testing.assert_allclose(t_s, np.arange(len(t_s)) / 240.0, atol=1e-9)
            assert len(reports) == 1 + (FRAMES - 1) * 8
            q_deg = np.array([s.q_deg for s in reports])
            np.testing.assert_allclose(q_deg / 1e-3, np.round(q_deg / 1e-3), atol=1e-6)
            np.testing.assert_allclose(q_deg[0], np.round(q_home / 1e-3) * 1e-3, atol=1e-9)
            assert q_deg[-1, 0] > q_deg[0, 0] + 0.1  # following the command, through latency and interpolator
            start, end = _decode_all(events, protocol.ThrowEvent)
            assert (start.event, end.event, end.reason, end.caught) == ("start", "end", "calibration_done", False)
            assert end.frames >= FRAMES
    finally:
        if catcher is not None:
            stop_process(catcher)
        stop_process(world)
