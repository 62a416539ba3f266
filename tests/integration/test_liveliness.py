"""Each process notices the other's loss and return through Zenoh liveliness tokens."""

from __future__ import annotations

import signal
import time

import pytest
import zenoh
from conftest import endpoint, free_port, start_module, stop_process, wait_until, zenoh_config

import protocol
from protocol import keys
from protocol.transport import LINK_LEASE_MS

pytestmark = pytest.mark.slow  # every test here starts the real processes


def _events(session, world):
    return session.declare_subscriber(keys.throw_event(world), zenoh.handlers.FifoChannel(256))


def _next_event(sub, timeout_s=30.0):
    sample = wait_until(sub.try_recv, timeout_s, 0.01)
    assert sample is not None, "no throw event"
    return protocol.decode(sample.payload.to_bytes(), expected=protocol.ThrowEvent)


def test_world_holds_and_ends_the_throw_when_the_controller_dies_then_carries_on(process_log):
    port, world_id = free_port(), "live1"
    ep = endpoint(port)
    world = start_module(
        "world_server",
        "--profile",
        "thesis",
        "--world",
        world_id,
        "--clock",
        "realtime",
        "--throws",
        "3",
        "--seed",
        "4",
        "--listen",
        ep,
        log_path=process_log("world"),
    )
    controllers = []
    try:
        with zenoh.open(zenoh_config(connect=[ep])) as session:
            events = _events(session, world_id)
            states = session.declare_subscriber(keys.robot_state(world_id), zenoh.handlers.FifoChannel(4096))
            world_token = keys.liveliness(world_id, keys.ROLE_WORLD)
            assert wait_until(
                lambda: any(r.ok is not None for r in session.liveliness().get(world_token, timeout=0.5)), 60
            )
            controllers.append(
                start_module(
                    "vision_controller",
                    "--profile",
                    "thesis",
                    "--world",
                    world_id,
                    "--connect",
                    ep,
                    log_path=process_log("controller1"),
                )
            )
            assert _next_event(events).event == "start"
            # Kill the controller mid-flight (frame 5), the hard way: no goodbye on the wire.
            assert wait_until(
                lambda: (s := states.try_recv()) is not None and protocol.decode(s.payload.to_bytes()).frame >= 5,
                30,
                0.005,
            ), "the world never reached frame 5"
            controllers[0].send_signal(signal.SIGKILL)
            killed_at = time.monotonic()
            end = _next_event(events, 10)
            noticed_s = time.monotonic() - killed_at
            assert end.event == "end" and end.throw_id == 0 and end.reason == "controller_lost"
            assert end.caught is False
            # The duration is the feature: a dead controller stops the robot within the link lease
            # (LINK_LEASE_MS, 1 s; a killed process's socket even closes at once). The 0.5 s beyond
            # it is for a loaded 2-core machine, where the world's event loop may wait its turn.
            assert noticed_s < LINK_LEASE_MS / 1000 + 0.5, noticed_s
            # No frames while nobody is there to catch.
            time.sleep(1.0)
            while states.try_recv() is not None:
                pass
            time.sleep(0.5)
            assert states.try_recv() is None
            controllers.append(
                start_module(
                    "vision_controller",
                    "--profile",
                    "thesis",
                    "--world",
                    world_id,
                    "--connect",
                    ep,
                    log_path=process_log("controller2"),
                )
            )
            results = []
            while len(results) < 2:
                event = _next_event(events, 60)
                if event.event == "end":
                    results.append(event)
            assert [e.throw_id for e in results] == [1, 2]
            assert all(e.caught for e in results), [(e.reason, e.miss_m) for e in results]
        assert world.wait(30) == 0
    finally:
        for proc in [world, *controllers]:
            stop_process(proc)


def test_controller_starts_afresh_when_the_world_dies_and_returns(process_log):
    port, world_id = free_port(), "live2"
    ep, observer_ep = endpoint(port), endpoint(free_port())
    # Each world also connects to this test's session, which subscribes before the world starts: a
    # lockstep world can run both throws before a session that connects to it has subscribed.
    world_args = ("--profile", "thesis", "--world", world_id, "--throws", "2", "--seed", "5")
    world_args += ("--listen", ep, "--connect", observer_ep)
    controller_log = process_log("controller")
    controller = start_module(
        "vision_controller", "--profile", "thesis", "--world", world_id, "--connect", ep, log_path=controller_log
    )
    worlds = []
    try:
        with zenoh.open(zenoh_config(listen=[observer_ep])) as session:
            states = session.declare_subscriber(keys.robot_state(world_id), zenoh.handlers.FifoChannel(4096))
            events = _events(session, world_id)
            worlds.append(start_module("world_server", *world_args, log_path=process_log("world1")))
            assert wait_until(
                lambda: (s := states.try_recv()) is not None and protocol.decode(s.payload.to_bytes()).frame >= 8,
                60,
                0.005,
            ), "the world never reached frame 8"
            worlds[0].send_signal(signal.SIGKILL)
            assert wait_until(lambda: "world lost" in controller_log.read_text(), 10)
            assert controller.poll() is None
            while events.try_recv() is not None:  # the first world's events, before it was killed
                pass
            worlds.append(start_module("world_server", *world_args, log_path=process_log("world2")))
            ends = []
            while len(ends) < 2:
                event = _next_event(events, 60)
                if event.event == "end":
                    ends.append(event)
            assert all(e.caught for e in ends)
            assert worlds[1].wait(30) == 0
        assert "world back: starting afresh" in controller_log.read_text()
    finally:
        for proc in [*worlds, controller]:
            stop_process(proc)
