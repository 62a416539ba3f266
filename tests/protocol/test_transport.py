"""Command-line options to zenoh.Config, and two real sessions talking over loopback."""

import argparse
import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from protocol import CameraInfo, Image, JointCommand, decode, encode, keys
from protocol.transport import DEFAULT_ENDPOINT, add_zenoh_arguments, config_from_args, zenoh_config

REPO = Path(__file__).resolve().parents[2]


def setting(config: zenoh.Config, key: str):
    return json.loads(config.get_json(key))


def world_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser, default_listen=[DEFAULT_ENDPOINT], default_connect=None)
    return parser


def controller_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser, default_listen=None, default_connect=[DEFAULT_ENDPOINT])
    return parser


def free_port() -> int:
    # Ask the OS for a port nobody holds, so parallel test runs do not collide.
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_default_endpoint():
    assert DEFAULT_ENDPOINT == "tcp/127.0.0.1:7447"


def test_caller_defaults_apply_without_options():
    world = config_from_args(world_parser().parse_args([]))
    assert setting(world, "listen/endpoints") == [DEFAULT_ENDPOINT]
    assert setting(world, "connect/endpoints") == []
    assert setting(world, "scouting/multicast/enabled") is False
    assert setting(world, "mode") is None  # Zenoh's default, peer
    controller = config_from_args(controller_parser().parse_args([]))
    assert setting(controller, "connect/endpoints") == [DEFAULT_ENDPOINT]
    assert setting(controller, "scouting/multicast/enabled") is False


def test_options_replace_the_defaults_rather_than_adding_to_them():
    args = world_parser().parse_args(
        [
            *("--mode", "router"),
            *("--listen", "tcp/127.0.0.1:17001"),
            *("--listen", "udp/127.0.0.1:17002"),
            *("--connect", "tcp/127.0.0.1:17003"),
        ]
    )
    config = config_from_args(args)
    assert setting(config, "mode") == "router"
    assert setting(config, "listen/endpoints") == ["tcp/127.0.0.1:17001", "udp/127.0.0.1:17002"]
    assert setting(config, "connect/endpoints") == ["tcp/127.0.0.1:17003"]
    again = config_from_args(world_parser().parse_args([]))  # no state leaks between parses
    assert setting(again, "listen/endpoints") == [DEFAULT_ENDPOINT]


def test_mode_choices_are_enforced_by_the_parser(capsys):
    with pytest.raises(SystemExit):
        world_parser().parse_args(["--mode", "bogus"])
    assert "invalid choice" in capsys.readouterr().err


def test_zenoh_config_sets_only_what_is_given():
    config = zenoh_config()
    assert setting(config, "mode") == "peer"
    assert setting(config, "scouting/multicast/enabled") is False
    assert setting(config, "connect/endpoints") == []
    config = zenoh_config(mode="client", connect=("tcp/127.0.0.1:17004",))
    assert setting(config, "mode") == "client"
    assert setting(config, "connect/endpoints") == ["tcp/127.0.0.1:17004"]


def test_config_file_is_the_base_and_options_override_it(tmp_path):
    path = tmp_path / "zenoh.json5"
    path.write_text(
        """{
          // Zenoh's own JSON5 format: comments and trailing commas allowed
          mode: "client",
          connect: { endpoints: ["tcp/127.0.0.1:17005"] },
          listen: { endpoints: ["tcp/127.0.0.1:17006"] },
          scouting: { multicast: { enabled: true } },
        }"""
    )
    from_file = config_from_args(world_parser().parse_args(["--zenoh-config", str(path)]))
    assert setting(from_file, "mode") == "client"
    assert setting(from_file, "connect/endpoints") == ["tcp/127.0.0.1:17005"]
    assert setting(from_file, "listen/endpoints") == ["tcp/127.0.0.1:17006"]  # not the caller's default
    assert setting(from_file, "scouting/multicast/enabled") is True
    argv = ["--zenoh-config", str(path), "--mode", "peer", "--connect", "tcp/127.0.0.1:17007"]
    overridden = config_from_args(controller_parser().parse_args(argv))
    assert setting(overridden, "mode") == "peer"
    assert setting(overridden, "connect/endpoints") == ["tcp/127.0.0.1:17007"]


def test_caller_defaults_fill_what_the_file_leaves_unset(tmp_path):
    path = tmp_path / "zenoh.json5"
    path.write_text("{ transport: { unicast: { max_links: 2 } } }")
    config = config_from_args(world_parser().parse_args(["--zenoh-config", str(path)]))
    assert setting(config, "listen/endpoints") == [DEFAULT_ENDPOINT]
    assert setting(config, "scouting/multicast/enabled") is False
    assert setting(config, "transport/unicast/max_links") == 2


def test_missing_or_unparsable_config_file_names_the_path(tmp_path):
    missing = tmp_path / "absent.json5"
    with pytest.raises(ValueError, match=f"cannot read zenoh config {missing}"):
        zenoh_config(config_file=missing)
    broken = tmp_path / "broken.json5"
    broken.write_text("{ mode: ")
    with pytest.raises(ValueError, match=f"cannot read zenoh config {broken}"):
        config_from_args(world_parser().parse_args(["--zenoh-config", str(broken)]))
    unknown = tmp_path / "unknown.json5"
    unknown.write_text("{ no_such_setting: 1 }")
    with pytest.raises(ValueError, match=f"cannot read zenoh config {unknown}"):
        zenoh_config(config_file=str(unknown))


def test_invalid_mode_or_endpoint_is_a_value_error():
    with pytest.raises(ValueError, match="zenoh mode must be one of peer, client, router, got 'bogus'"):
        zenoh_config(mode="bogus")
    with pytest.raises(ValueError, match="invalid zenoh setting listen/endpoints"):
        zenoh_config(listen=["not-an-endpoint"])
    with pytest.raises(ValueError, match="invalid zenoh setting connect/endpoints"):
        config_from_args(controller_parser().parse_args(["--connect", "tcp-no-slash"]))


def test_two_sessions_exchange_a_message_over_loopback():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    world = config_from_args(world_parser().parse_args(["--listen", endpoint]))
    controller = config_from_args(controller_parser().parse_args(["--connect", endpoint]))
    key = keys.robot_command("transport-test")
    sent = JointCommand(4, 17, np.linspace(-90.0, 90.0, 6), grasp_world=[-3.0, 0.2, 1.1], t_P_s=0.61)
    with zenoh.open(world) as world_session, zenoh.open(controller) as controller_session:
        subscriber = world_session.declare_subscriber(key, zenoh.handlers.FifoChannel(64))
        publisher = controller_session.declare_publisher(key)
        sample = None
        deadline = time.monotonic() + 10.0  # the link and the subscription take a moment to form
        while sample is None and time.monotonic() < deadline:
            publisher.put(encode(sent))
            time.sleep(0.05)
            sample = subscriber.try_recv()
        assert sample is not None, f"nothing received over {endpoint}"
        assert str(sample.key_expr) == key
        assert decode(sample.payload.to_bytes(), expected=JointCommand) == sent


def test_a_client_started_before_its_router_waits_for_it():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    routers = []
    late = threading.Timer(1.5, lambda: routers.append(zenoh.open(zenoh_config(mode="router", listen=[endpoint]))))
    late.start()
    try:
        with zenoh.open(zenoh_config(mode="client", connect=[endpoint])) as session:
            assert routers, "the client connected before any router listened"
            assert str(session.zid())
    finally:
        late.join()
        for router in routers:
            router.close()


def test_a_client_whose_router_never_comes_gives_up_with_a_zenoh_error():
    config = zenoh_config(mode="client", connect=[f"tcp/127.0.0.1:{free_port()}"])
    config.insert_json5("connect/timeout_ms", json.dumps({"router": -1, "peer": -1, "client": 300}))
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(config)


@pytest.mark.slow
def test_the_documented_client_example_runs(tmp_path):
    """docs/protocol.md's client example, against a stand-in world built from this package."""
    text = (REPO / "docs" / "protocol.md").read_text()
    example = text.split("```python\n", 1)[1].split("```", 1)[0]
    assert DEFAULT_ENDPOINT in example
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    script = tmp_path / "example.py"
    script.write_text(example.replace(DEFAULT_ENDPOINT, endpoint))

    world_id = "lab"
    K = np.diag([456.0, 485.0, 1.0])
    infos = {cam: CameraInfo(world_id, cam, 320, 240, K, np.eye(4)) for cam in ("cam2", "cam3")}
    pixels = np.zeros((240, 320, 3), np.uint8)
    pixels[120, 160] = (10, 20, 30)

    def answer(query):
        for cam, info in infos.items():
            key = keys.camera_info(world_id, cam)
            if query.key_expr.intersects(zenoh.KeyExpr(key)):
                query.reply(key, encode(info))

    with zenoh.open(zenoh_config(listen=[endpoint])) as session:
        session.declare_queryable(keys.camera_infos(world_id), answer)
        publisher = session.declare_publisher(keys.camera_image(world_id, "cam2"))
        proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        try:
            frame, deadline = 0, time.monotonic() + 60.0
            while proc.poll() is None and time.monotonic() < deadline:
                publisher.put(
                    encode(
                        Image.from_pixels(
                            pixels, world_id=world_id, camera_id="cam2", throw_id=0, frame=frame, t_s=frame / 30.0
                        )
                    )
                )
                frame += 1
                time.sleep(1 / 30)
        finally:
            if proc.poll() is None:
                proc.kill()
            output = proc.communicate()[0].decode()
    assert proc.returncode == 0, output
    assert "cam2 320x240 fx = 456.0" in output and "cam3 320x240" in output
    assert "centre pixel RGB: (10, 20, 30)" in output
