"""MCAP recordings, replay: a recorded lockstep run replayed into fresh processes reproduces
every command and every verdict, names the frames whose commands differ, and fails clearly when
its peers are missing or die; bad replay settings are refused."""

from __future__ import annotations

import dataclasses
import re
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import zenoh
from conftest import endpoint, free_port, start_module, stop_process, wait_until, zenoh_config
from mcap.writer import Writer
from recording_helpers import THROWS, WORLD, WORLD_ARGS, _replay_into_controller
from recording_helpers import recorded as recorded  # a fixture: pytest finds it in this module's namespace

import protocol
from harness import mcap
from harness.console import format_replay
from harness.mcap.format import MESSAGE_ENCODING, SCHEMA_ENCODING, schema_data
from harness.settings import ReplaySettings, ReplaySide
from protocol import keys, transport

pytestmark = pytest.mark.slow


def _copy(src: Path, dst: Path, change=lambda r: r.payload) -> None:
    """Write ``src``'s messages into a new file, payload by payload through ``change``."""
    with open(dst, "wb") as f:
        writer = Writer(f)
        writer.start()
        ids: dict[str, int] = {}
        for r in mcap.read_messages(src):
            if r.topic not in ids:
                cls = protocol.SCHEMAS[r.schema_name]
                schema = writer.register_schema(cls.SCHEMA, SCHEMA_ENCODING, schema_data(cls))
                ids[r.topic] = writer.register_channel(r.topic, MESSAGE_ENCODING, schema)
            writer.add_message(ids[r.topic], log_time=r.log_time_ns, data=change(r), publish_time=r.publish_time_ns)
        writer.finish()


# -- replay -----------------------------------------------------------------------------------


def test_replay_into_a_fresh_controller_reproduces_every_command(recorded, tmp_path):
    result = _replay_into_controller(recorded.path, tmp_path / "controller.log", "replayed", check=True)
    commands = sum(k == keys.robot_command(WORLD) for k, _ in recorded.received)
    assert result.ok, format_replay(result)
    assert (result.settings_differences, result.settings_unchecked) == ([], None)
    assert (result.commands_compared, result.mismatch_count, result.missing, result.unrecorded) == (commands, 0, [], [])
    controller_side = ("/command", "/trace", "/controller/info")
    world_side = [r for r in mcap.read_messages(recorded.path) if not r.topic.endswith(controller_side)]
    assert result.published == len(world_side)
    assert "0 mismatches, 0 missing" in format_replay(result)


def test_check_names_the_frames_whose_commands_differ(recorded, tmp_path):
    doctored = tmp_path / "doctored.mcap"
    target = (1, 5)

    def change(r: mcap.RecordedMessage) -> bytes:
        m = r.message
        if isinstance(m, protocol.JointCommand) and (m.throw_id, m.frame) == target:
            return protocol.encode(dataclasses.replace(m, q_deg=m.q_deg + np.array([0, 0, 1e-9, 0, 0, 0])))
        return r.payload

    _copy(recorded.path, doctored, change)
    result = _replay_into_controller(doctored, tmp_path / "controller.log", WORLD, check=True)
    assert not result.ok and result.mismatch_count == 1 and not result.missing
    expected = r"throw 1 frame 5: q_deg: recorded \[.*\], live \[.*\] \(max difference 1e-09\)$"
    assert re.match(expected, result.mismatches[0])
    assert "mismatch throw 1 frame 5" in format_replay(result)


def test_the_recording_holds_the_controller_settings(recorded):
    infos = [r.message for r in mcap.read_messages(recorded.path) if isinstance(r.message, protocol.ControllerInfo)]
    assert len(infos) == 1 and infos[0].world_id == WORLD
    pipeline = infos[0].settings["pipeline"]  # the recorded controller ran the thesis's pipeline
    assert (pipeline["estimator"], pipeline["planner"]) == ("thesis", "plane")


def test_check_says_which_controller_settings_differ_before_the_commands(recorded, tmp_path):
    result = _replay_into_controller(
        recorded.path, tmp_path / "controller.log", WORLD, controller_args=("--learning", "per-throw"), check=True
    )
    assert result.commands_compared > 0  # said first, then the commands compared all the same
    assert result.settings_differences == ["pipeline.learning: recorded across-throws, live per-throw"]
    text = format_replay(result)
    assert text.index("pipeline.learning: recorded across-throws, live per-throw") < text.index("check:")


def test_replay_of_the_controller_side_into_a_fresh_world_reproduces_the_verdicts(recorded, tmp_path):
    ep = endpoint(free_port())
    world = start_module(
        "world_server", "--world", "again", "--listen", ep, *WORLD_ARGS, log_path=tmp_path / "world.log"
    )
    ends = []
    try:
        with zenoh.open(zenoh_config(connect=[ep])) as session:
            session.declare_subscriber(
                keys.throw_event("again"), lambda s: ends.append(protocol.decode(s.payload.to_bytes()))
            )
            assert wait_until(lambda: transport.is_alive(session, "again", keys.ROLE_WORLD), 20)
            settings = ReplaySettings(recorded.path, ReplaySide.CONTROLLER, world_id="again")
            result = mcap.replay(zenoh_config(connect=[ep]), settings)
            assert wait_until(lambda: sum(e.event == "end" for e in ends) == THROWS, 10)
        assert world.wait(20) == 0
    finally:
        stop_process(world)
    assert result.ok and result.published == sum(k.endswith(("/command", "/trace")) for k, _ in recorded.received)
    assert [e for e in ends if e.event == "end"] == recorded.ends


def test_replay_without_a_controller_fails_clearly(recorded):
    ep = endpoint(free_port())
    expected = f"the controller \\({keys.liveliness('nobody', keys.ROLE_CONTROLLER)}\\) did not appear within 1 s"
    with pytest.raises(mcap.ReplayFailed, match=expected):
        mcap.replay(zenoh_config(listen=[ep]), ReplaySettings(recorded.path, world_id="nobody", peer_timeout_s=1.0))


def test_replay_fails_clearly_when_the_controller_dies_midway(recorded, tmp_path):
    ep = endpoint(free_port())
    controller = start_module(
        "vision_controller", "--profile", "thesis", "--world", WORLD, "--connect", ep, log_path=tmp_path / "c.log"
    )
    answered = []
    try:
        with zenoh.open(zenoh_config(connect=[ep], listen=[endpoint(free_port())])) as session:
            session.declare_subscriber(keys.robot_command(WORLD), lambda s: answered.append(s))
            with ThreadPoolExecutor(1) as pool:
                settings = ReplaySettings(recorded.path, answer_timeout_s=1.0)
                replaying = pool.submit(mcap.replay, zenoh_config(listen=[ep]), settings)
                assert wait_until(lambda: len(answered) >= 5, 20), f"{len(answered)} of 5 answers came"
                controller.kill()
                with pytest.raises(mcap.ReplayFailed, match=r"the live controller went away at throw \d+ frame \d+$"):
                    replaying.result(timeout=120)
    finally:
        stop_process(controller)


def test_a_stopped_replay_returns_at_once(recorded):
    stop = threading.Event()
    stop.set()
    result = mcap.replay(zenoh_config(listen=[endpoint(free_port())]), ReplaySettings(recorded.path), stop)
    assert (result.published, result.interrupted, result.ok) == (0, True, False)
    assert "interrupted before the end of the recording" in format_replay(result)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"side": "robot"}, "side must be a ReplaySide (world, controller, all), got 'robot'"),
        ({"speed": 0.0}, "speed must be positive, got 0.0"),
        (
            {"side": ReplaySide.CONTROLLER, "check": True},
            "check compares a live controller's commands: it needs the world side",
        ),
        ({"world_id": "a/b"}, "world id: 'a/b' is not one Zenoh key chunk"),
    ],
)
def test_replay_settings_reject_bad_arguments(tmp_path, kwargs, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        ReplaySettings(tmp_path / "run.mcap", **kwargs)
