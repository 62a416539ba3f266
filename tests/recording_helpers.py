"""Shared by the MCAP recording tests (test_recording_*.py): one real lockstep run of world and
controller recorded from the test process, and replaying a file into a fresh controller.

``recorded`` is a module-scoped fixture: each module that imports it records its own run.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import zenoh
from conftest import endpoint, free_port, start_module, stop_process, wait_until, zenoh_config

import protocol
from harness import mcap
from harness.settings import ReplaySettings, ReplaySide
from protocol import keys, transport

__all__ = ["SETTINGS", "THROWS", "WORLD", "WORLD_ARGS", "Recorded", "_replay_into_controller", "recorded"]

WORLD = "rec"
THROWS = 3
SETTINGS = {"throws": THROWS, "seed": 1, "clock": "lockstep", "drop_frames": 0.1}
# The world drops camera frames (seeded), so the recording holds pairs the controller answered
# with one image: replay has to reproduce those too.
WORLD_ARGS = [
    "--profile",
    "thesis",
    "--throws",
    str(THROWS),
    "--seed",
    "1",
    "--clock",
    "lockstep",
    "--drop-frames",
    "0.1",
]


@dataclasses.dataclass
class Recorded:
    path: Path
    received: list[tuple[str, bytes]]  # what an independent subscriber on the same session saw
    ends: list[protocol.ThrowEvent]
    recorder_messages: int


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Recorded:
    """One real lockstep run of world and controller, recorded from the test process (which listens
    too, so the controller links to it directly: a peer does not forward another peer's samples)."""
    out = tmp_path_factory.mktemp("recorded")
    path = out / "run.mcap"
    ep = endpoint(free_port())
    received: list[tuple[str, bytes]] = []
    world = start_module("world_server", "--world", WORLD, "--listen", ep, *WORLD_ARGS, log_path=out / "world.log")
    controller = None
    try:
        with zenoh.open(zenoh_config(connect=[ep], listen=[endpoint(free_port())])) as session:
            session.declare_subscriber(
                keys.everything(WORLD), lambda s: received.append((str(s.key_expr), s.payload.to_bytes()))
            )
            with mcap.Recorder(path, session, WORLD, settings=SETTINGS) as recorder:
                # The recorder must hear frame 0: the controller (whose token starts the world)
                # comes only once the world is visible from the recorder's session.
                assert wait_until(lambda: transport.is_alive(session, WORLD, keys.ROLE_WORLD), 20), "no world"
                controller = start_module(
                    *("vision_controller", "--profile", "thesis", "--world", WORLD, "--connect", ep),
                    log_path=out / "controller.log",
                )
                ended = lambda: [protocol.decode(p) for k, p in received if k == keys.throw_event(WORLD)]
                assert wait_until(lambda: sum(e.event == "end" for e in ended()) == THROWS, 60), "run stalled"
                assert world.wait(20) == 0
    finally:
        stop_process(world)
        if controller is not None:
            stop_process(controller)
    ends = [e for e in ended() if e.event == "end"]
    return Recorded(path, list(received), ends, recorder.messages)


def _replay_into_controller(
    path: Path, log_path: Path, world: str, *, controller_args: tuple[str, ...] = (), **kwargs
) -> mcap.ReplayResult:
    """Replay the world side of ``path`` into a fresh controller of world ``world`` on a free port."""
    ep = endpoint(free_port())
    controller = start_module(
        "vision_controller",
        "--profile",
        "thesis",
        "--world",
        world,
        "--connect",
        ep,
        *controller_args,
        log_path=log_path,
    )
    try:
        return mcap.replay(zenoh_config(listen=[ep]), ReplaySettings(path, ReplaySide.WORLD, world, **kwargs))
    finally:
        assert stop_process(controller) == 0
