"""``world-server --profile real`` as a subprocess over Zenoh, driven by a scripted controller that
holds the arm at its ready pose and closes the gripper at the right moment: a hand-scripted catch.

Lockstep: the controller withholds its answer to frame k until frame k+1 has arrived, which only a
world that simulates on to t_k + L before it needs answer k can serve without timing out.
Realtime: every command takes effect no earlier than t_k + L (simulated time; no wall-clock checks).
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
import zenoh
from conftest import endpoint, free_port, start_module, stop_process, wait_until, zenoh_config
from test_grasp_physics import CELL, PERFECT_CLOSE, T_ARRIVE, _arriving

import protocol
from protocol import keys
from world_server.lab import Lab
from world_server.physics.drag import draw_drag_k
from world_server.robot import urdf as robot

pytestmark = pytest.mark.slow  # every test here starts the real processes

WORLD = "realtest"
SEED = 5
LATENCY_S = 0.060
HELD_BACK = 4  # frames whose answer waits for the next frame


@pytest.fixture(scope="module")
def throw_file(tmp_path_factory):
    with Lab(CELL) as lab:
        throw = _arriving(lab, k=draw_drag_k(SEED, 0))
    path = tmp_path_factory.mktemp("real") / "throw.json"
    path.write_text(json.dumps([throw.as_degrees_dict()]))
    return path


def _world(throw_file, clock, process_log):
    port = free_port()
    args = ["--world", WORLD, "--throws-file", str(throw_file), "--seed", str(SEED), "--clock", clock]
    # The standard window's cell: the arm waits in the ready pose the scripted controller commands.
    args += ["--profile", "real", "--window", "standard", "--listen", endpoint(port), "--command-timeout", "10"]
    return start_module("world_server", *args, log_path=process_log(f"world-{clock}")), port


def _drive(port, proc, hold_back: bool):
    """Run the scripted controller until the throw's end; (robot states, truths, end event)."""
    states, truths, end = [], [], None
    with zenoh.open(zenoh_config(connect=[endpoint(port)])) as session:
        fifo = zenoh.handlers.FifoChannel
        images = session.declare_subscriber(keys.camera_images(WORLD), fifo(1024))
        state_sub = session.declare_subscriber(keys.robot_state(WORLD), fifo(4096))
        truth_sub = session.declare_subscriber(keys.truth(WORLD), fifo(4096))
        events = session.declare_subscriber(keys.throw_event(WORLD), fifo(64))
        command = session.declare_publisher(keys.robot_command(WORLD))
        assert wait_until(lambda: any(r.ok for r in session.liveliness().get(keys.liveliness(WORLD, "world"))), 60)
        token = session.liveliness().declare_token(keys.liveliness(WORLD, "controller"))

        def answer(frame):
            cmd = protocol.JointCommand(
                throw_id=0, frame=frame, q_deg=robot.READY_Q_DEG, t_arrive_s=0.5, t_close_s=PERFECT_CLOSE
            )
            command.put(protocol.encode(cmd))

        seen: dict[int, int] = {}
        deadline = time.monotonic() + 120
        while end is None and time.monotonic() < deadline:
            assert proc.poll() is None, f"world exited with {proc.returncode}"
            if (sample := images.try_recv()) is not None:
                image = protocol.decode(sample.payload.to_bytes(), expected=protocol.Image)
                seen[image.frame] = seen.get(image.frame, 0) + 1
                k = image.frame
                if seen[k] == 2:  # the pair is complete
                    if not hold_back or k >= HELD_BACK:
                        answer(k)
                    if hold_back and 1 <= k <= HELD_BACK:
                        answer(k - 1)  # only now, with frame k in hand
            for sub, out, cls in ((state_sub, states, protocol.RobotState), (truth_sub, truths, protocol.GroundTruth)):
                while (sample := sub.try_recv()) is not None:
                    out.append(protocol.decode(sample.payload.to_bytes(), expected=cls))
            if (sample := events.try_recv()) is not None:
                event = protocol.decode(sample.payload.to_bytes(), expected=protocol.ThrowEvent)
                end = event if event.event == "end" else None
            time.sleep(0.001)
        token.undeclare()
    assert end is not None, "no end event"
    return states, truths, end


def _check_latency(states):
    dt = 1.0 / CELL.rate_hz
    applied = [s for s in states if s.command_frame is not None]
    assert applied, "no command took effect while frames were published"
    for s in applied:
        t_k = s.command_frame / 30.0
        assert t_k + LATENCY_S - 1e-9 <= s.command_t_s <= s.t_s
    return applied, dt


def test_lockstep_real_profile_runs_ahead_by_the_latency_and_catches(throw_file, process_log):
    proc, port = _world(throw_file, "lockstep", process_log)
    try:
        states, truths, end = _drive(port, proc, hold_back=True)
        assert proc.wait(60) == 0
    finally:
        stop_process(proc)
    assert states[-1].commands_timed_out == 0  # frame k+1 came before answer k was needed
    applied, dt = _check_latency(states)
    # lockstep: each answer lands on its own step, the first one at or after t_k + L
    for s in applied:
        assert s.command_t_s < s.command_frame / 30.0 + LATENCY_S + dt + 1e-9
    assert all(s.qd_deg_s is not None and s.on_time in (None, True) for s in states)
    assert any(s.on_time for s in states)
    assert states[0].gripper_closed == 0.0 and max(s.gripper_closed for s in states) > 0.5
    assert {t.drag_k_per_m for t in truths} == {draw_drag_k(SEED, 0)}
    assert end.caught and end.caught_geometric and end.miss_reason is None and end.reason == "crossed"
    assert end.contact_link in robot.GRIPPER_LINKS
    assert end.contact_t_s == pytest.approx(T_ARRIVE, abs=0.003)
    assert end.contact_speed_m_s == pytest.approx(6.0, abs=0.1)
    # frames stop at the first contact: the grip test that follows steers nothing
    assert end.frames == len(states) and end.frames <= int(T_ARRIVE * 30) + 2
    assert np.linalg.norm(end.crossing_world - end.tcp_world) < 1e-3


def test_realtime_commands_never_take_effect_before_t_k_plus_latency(throw_file, process_log):
    proc, port = _world(throw_file, "realtime", process_log)
    try:
        states, _, end = _drive(port, proc, hold_back=False)
        assert proc.wait(60) == 0
    finally:
        stop_process(proc)
    _check_latency(states)
    assert end.event == "end" and end.caught_geometric is not None and end.frames >= 1
