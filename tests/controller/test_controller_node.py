"""The vision controller as a real subprocess, fed by this test acting as the world over Zenoh."""

from __future__ import annotations

import numpy as np
import pytest
import zenoh
from conftest import endpoint, free_port, start_module, stop_process, wait_until, zenoh_config

import protocol
from protocol import keys
from vision_controller.config import READY_Q_DEG
from world_server.lab import Lab

pytestmark = pytest.mark.slow  # every test here starts the real processes

WORLD = "ctest"


def test_controller_without_a_world_exits_with_a_clear_error(process_log):
    log = process_log("controller")
    proc = start_module(
        "vision_controller",
        "--world",
        WORLD,
        "--connect",
        endpoint(free_port()),
        "--calibration-timeout",
        "2",
        log_path=log,
    )
    try:
        assert proc.wait(60) == 2
    finally:
        stop_process(proc)
    assert "no camera calibration from world 'ctest' within 2 s" in log.read_text()


def test_controller_answers_pairs_and_survives_bad_images(process_log):
    port = free_port()
    with Lab() as lab:
        lab.place_ball([-1.2, -0.05, 1.05])
        frames = {cam: lab.render(cam) for cam in ("cam2", "cam3")}
        infos = {
            cam: protocol.CameraInfo(WORLD, cam, c.width, c.height, c.K, c.T_world_camera)
            for cam, c in lab.cameras.items()
        }
        true_uv = {cam: lab.cameras[cam].project(np.array([-1.2, -0.05, 1.05])) for cam in frames}

    def answer(query):
        for cam, info in infos.items():
            key = keys.camera_info(WORLD, cam)
            if query.key_expr.intersects(zenoh.KeyExpr(key)):
                query.reply(key, protocol.encode(info))

    log = process_log("controller")
    with zenoh.open(zenoh_config(listen=[endpoint(port)])) as session:
        session.declare_queryable(keys.camera_infos(WORLD), answer)
        world_token = session.liveliness().declare_token(keys.liveliness(WORLD, keys.ROLE_WORLD))  # noqa: F841 - kept alive
        commands = session.declare_subscriber(keys.robot_command(WORLD), zenoh.handlers.FifoChannel(64))
        traces = session.declare_subscriber(keys.controller_trace(WORLD), zenoh.handlers.FifoChannel(64))
        # BLOCK, as the lockstep world publishes: Zenoh's default drops a large put that meets a
        # momentarily full queue.
        images = {
            cam: session.declare_publisher(
                keys.camera_image(WORLD, cam), congestion_control=zenoh.CongestionControl.BLOCK
            )
            for cam in frames
        }
        # The thesis's pipeline: it answers each pair at once, with no robot state to wait for.
        proc = start_module(
            "vision_controller", "--profile", "thesis", "--world", WORLD, "--connect", endpoint(port), log_path=log
        )
        try:
            token = keys.liveliness(WORLD, keys.ROLE_CONTROLLER)
            assert wait_until(
                lambda: any(r.ok is not None for r in session.liveliness().get(token, timeout=0.5)), 60
            ), "controller never became ready"

            images["cam2"].put(b"\xc1 garbage")
            images["cam2"].put(protocol.encode(protocol.GroundTruth(0, 0, 0.0, np.zeros(3), np.zeros(3))))
            for frame in range(3):
                for cam, pixels in frames.items():
                    images[cam].put(
                        protocol.encode(
                            protocol.Image.from_pixels(
                                pixels, world_id=WORLD, camera_id=cam, throw_id=0, frame=frame, t_s=frame / 30
                            )
                        )
                    )

            got = []

            def three_answers():
                sample = commands.try_recv()
                if sample is not None:
                    got.append(sample)
                return len(got) >= 3

            assert wait_until(three_answers, 30), f"{len(got)} of 3 commands came"
            assert proc.poll() is None, "controller died"
            answers = [protocol.decode(s.payload.to_bytes(), expected=protocol.JointCommand) for s in got]
            assert [(c.throw_id, c.frame) for c in answers] == [(0, 0), (0, 1), (0, 2)]
            for c in answers:
                np.testing.assert_array_equal(c.q_deg, READY_Q_DEG)  # fewer than 6 samples: ready pose
                assert c.grasp_world is None
            sample = wait_until(traces.try_recv, 10)
            assert sample is not None, "no trace"
            trace = protocol.decode(sample.payload.to_bytes(), expected=protocol.ControllerTrace)
            assert trace.frame == 0 and trace.samples == 1 and trace.status == "collecting samples"
            assert np.linalg.norm(trace.uv_cam2 - true_uv["cam2"]) < 0.3
            assert np.linalg.norm(trace.p_world - [-1.2, -0.05, 1.05]) < 5e-3
        finally:
            code = stop_process(proc)
    assert code == 0
    text = log.read_text()
    assert "rejected Image" in text and "rejected messages: {'malformed': 2}" in text
    assert "timing frame_pair" in text
