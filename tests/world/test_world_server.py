"""The world server as a real subprocess, driven from this test over Zenoh on loopback."""

from __future__ import annotations

import json

import numpy as np
import pytest
import zenoh
from conftest import endpoint, free_port, start_module, stop_process, wait_until, zenoh_config

import protocol
from protocol import keys, transport
from world_server.cell.throws import Throw, crossing
from world_server.robot import urdf as robot

pytestmark = pytest.mark.slow  # every test here starts the real processes

WORLD = "itest"
THROW = Throw(x0=0.02, y0=-0.03, z0=1.01, v0=6.3, theta=np.deg2rad(16.0), phi=np.deg2rad(92.0))
FRAME_STEP_DEG = np.rad2deg(robot.JOINT_SPEED_RAD_S) / 30.0  # per-frame motion at the speed limit


@pytest.fixture
def world(tmp_path, process_log):
    throws_file = tmp_path / "throws.json"
    throws_file.write_text(json.dumps([THROW.as_degrees_dict()]))
    port = free_port()
    proc = start_module(
        "world_server",
        "--profile",
        "thesis",
        "--world",
        WORLD,
        "--throws-file",
        str(throws_file),
        "--clock",
        "lockstep",
        "--listen",
        endpoint(port),
        "--command-timeout",
        "10",
        "--controller-timeout",
        "60",
        log_path=process_log("world"),
    )
    yield proc, port
    stop_process(proc)


def _fifo(session, key, size=1024):
    return session.declare_subscriber(key, zenoh.handlers.FifoChannel(size))


def _recv(sub, timeout_s=30.0):
    """Blocking receive with a deadline (FIFO handlers have no timeout of their own)."""
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        sample = sub.try_recv()
        if sample is not None:
            return sample
        time.sleep(0.002)
    raise AssertionError(f"nothing received on {sub.key_expr} within {timeout_s} s")


def test_world_serves_calibration_frames_and_follows_commands_at_the_speed_limit(world):
    proc, port = world
    with zenoh.open(zenoh_config(connect=[endpoint(port)])) as session:
        images = {cam: _fifo(session, keys.camera_image(WORLD, cam)) for cam in ("cam2", "cam3")}
        states = _fifo(session, keys.robot_state(WORLD))
        events = _fifo(session, keys.throw_event(WORLD))
        truth = _fifo(session, keys.truth(WORLD))
        command = session.declare_publisher(keys.robot_command(WORLD))

        infos = {}

        def fetch_calibration():
            for reply in session.get(keys.camera_infos(WORLD), timeout=1.0):
                if reply.ok is not None:
                    info = protocol.decode(reply.ok.payload.to_bytes(), expected=protocol.CameraInfo)
                    infos[info.camera_id] = info
            return len(infos) == 2

        assert wait_until(fetch_calibration, timeout_s=30.0, interval_s=0.2), f"calibration of {sorted(infos)} only"
        assert set(infos) == {"cam2", "cam3"}
        for info in infos.values():
            assert (info.width, info.height) == (320, 240)
            np.testing.assert_allclose(
                info.T_world_camera[:3, :3].T @ info.T_world_camera[:3, :3], np.eye(3), atol=1e-12
            )

        token = session.liveliness().declare_token(keys.liveliness(WORLD, "controller"))
        start = protocol.decode(_recv(events).payload.to_bytes(), expected=protocol.ThrowEvent)
        assert start.event == "start" and start.throw_id == 0
        assert start.v0 == pytest.approx(THROW.v0)

        target = robot.READY_Q_DEG + np.array([40.0, -20.0, -10.0, 60.0, -50.0, 90.0])
        bad = target.copy()
        bad[2] = 75.0  # joint 3 beyond +60 deg
        q_prev, rejected_seen, frames = None, 0, 0
        end = None
        while end is None:
            got = {}
            while len(got) < 2:
                for cam, sub in images.items():
                    sample = sub.try_recv()
                    if sample is not None:
                        got[cam] = protocol.decode(sample.payload.to_bytes(), expected=protocol.Image)
                sample = events.try_recv()
                if sample is not None:
                    end = protocol.decode(sample.payload.to_bytes(), expected=protocol.ThrowEvent)
                    break
                if proc.poll() is not None:
                    pytest.fail(f"world server exited with {proc.returncode}")
            if end is not None:
                break
            k = got["cam2"].frame
            assert got["cam3"].frame == k and got["cam2"].pixels().shape == (240, 320, 3)
            assert got["cam2"].t_s == pytest.approx(k / 30.0)
            state = protocol.decode(_recv(states).payload.to_bytes(), expected=protocol.RobotState)
            assert state.frame == k
            _recv(truth)
            if q_prev is None:
                np.testing.assert_allclose(state.q_deg, robot.READY_Q_DEG, atol=1e-9)
            else:
                # Each joint advanced toward the target by at most its speed limit per frame.
                expected = q_prev + np.clip(target - q_prev, -FRAME_STEP_DEG, FRAME_STEP_DEG)
                np.testing.assert_allclose(state.q_deg, expected, atol=1e-9)
            rejected_seen = state.commands_rejected
            if k == 3:
                command.put(b"\x93not a command")  # malformed: rejected, counted, no answer
                command.put(protocol.encode(protocol.JointCommand(throw_id=0, frame=k, q_deg=bad)))
                # Out of range: counted and no answer either, so the world waits on for this one.
                command.put(protocol.encode(protocol.JointCommand(throw_id=0, frame=k, q_deg=target)))
            else:
                command.put(protocol.encode(protocol.JointCommand(throw_id=0, frame=k, q_deg=target)))
            if k == 4:
                assert rejected_seen == 2  # the garbage and the out-of-range command
            q_prev = state.q_deg
            frames += 1
        token.undeclare()

    assert end.event == "end" and end.reason == "crossed" and end.frames == frames
    t_P, p_P = crossing(THROW)
    assert np.linalg.norm(end.crossing_world - p_P) <= 1e-3  # ground truth vs eq. 1-3
    assert end.t_cross_s == pytest.approx(t_P, abs=1e-4)
    assert end.miss_m == pytest.approx(np.linalg.norm(end.crossing_world - end.tcp_world))
    assert proc.wait(30) == 0


def test_an_awaited_observer_holds_the_first_throw_until_its_token_is_there(tmp_path, process_log):
    throws_file = tmp_path / "throws.json"
    throws_file.write_text(json.dumps([THROW.as_degrees_dict()]))
    port = free_port()
    proc = start_module(
        "world_server",
        "--profile",
        "thesis",
        *("--world", WORLD, "--throws-file", str(throws_file), "--listen", endpoint(port)),
        *("--controller-timeout", "60", "--await-observer"),
        log_path=process_log("world"),
    )
    try:
        with zenoh.open(zenoh_config(connect=[endpoint(port)])) as session:
            events = _fifo(session, keys.throw_event(WORLD))
            assert wait_until(lambda: transport.is_alive(session, WORLD, keys.ROLE_WORLD), timeout_s=30.0), "no world"
            controller = session.liveliness().declare_token(keys.liveliness(WORLD, keys.ROLE_CONTROLLER))
            with pytest.raises(AssertionError, match="nothing received"):
                _recv(events, timeout_s=1.5)  # a controller alone does not start the run
            observer = session.liveliness().declare_token(keys.liveliness(WORLD, keys.ROLE_OBSERVER))
            start = protocol.decode(_recv(events).payload.to_bytes(), expected=protocol.ThrowEvent)
            assert start.event == "start" and start.throw_id == 0
            observer.undeclare()
            controller.undeclare()
    finally:
        stop_process(proc)
