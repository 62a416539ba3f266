"""Listen only where asked: a session, and each real process, listens on the endpoints its
configuration names and on nothing else (the controller, by default, on none).

Sockets are read from /proc: the process's socket inodes from ``/proc/<pid>/fd`` against the
listening TCP sockets and bound UDP sockets of ``/proc/<pid>/net/{tcp,tcp6,udp,udp6}``.
"""

import ipaddress
import os
import socket
import time
from pathlib import Path

import pytest
import zenoh
from conftest import endpoint, free_port, start_module, stop_process, wait_until
from test_transport import controller_parser, world_parser

from protocol.transport import config_from_args, zenoh_config

pytestmark = pytest.mark.skipif(not Path("/proc/self/net/tcp").exists(), reason="needs Linux /proc")

_TCP_LISTEN = "0A"


def _address(hex_address: str) -> tuple[str, int]:
    host, port = hex_address.split(":")
    raw = bytes.fromhex(host)
    if len(raw) == 4:
        ip = socket.inet_ntop(socket.AF_INET, raw[::-1])
    else:  # four little-endian 32-bit words
        ip = socket.inet_ntop(socket.AF_INET6, b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4)))
    return str(ipaddress.ip_address(ip)), int(port, 16)


def listening(pid: int) -> set[tuple[str, str, int]]:
    """(protocol, address, port) of every TCP socket ``pid`` listens on and every UDP socket it bound."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:  # closed meanwhile
            continue
        if target.startswith("socket:["):
            inodes.add(target[len("socket:[") : -1])
    found = set()
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        path = Path(f"/proc/{pid}/net/{proto}")
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            fields = line.split()
            local, state, inode = fields[1], fields[3], fields[9]
            if inode in inodes and (proto.startswith("udp") or state == _TCP_LISTEN):
                found.add((proto.rstrip("6"), *_address(local)))
    return found


def settled_listening(pid: int) -> set:
    # Zenoh opens its listeners while the session starts; read twice until two reads agree.
    previous = None
    for _ in range(50):
        current = listening(pid)
        if current == previous:
            return current
        previous = current
        time.sleep(0.1)
    return current


def test_reading_proc_finds_a_socket_we_listen_on():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert ("tcp", "127.0.0.1", port) in listening(os.getpid())
    assert ("tcp", "127.0.0.1", port) not in listening(os.getpid())


def test_a_session_listens_nowhere_unless_asked():
    before = listening(os.getpid())
    with zenoh.open(zenoh_config(mode="peer")):
        assert settled_listening(os.getpid()) == before  # Zenoh's default would be tcp/[::]:<any>
    port = free_port()
    with zenoh.open(zenoh_config(mode="peer", listen=[endpoint(port)])):
        assert settled_listening(os.getpid()) - before == {("tcp", "127.0.0.1", port)}


def test_command_line_defaults_listen_only_where_the_process_says():
    assert config_from_args(controller_parser().parse_args([])).get_json("listen/endpoints") == "[]"
    port = free_port()
    world = config_from_args(world_parser().parse_args(["--listen", endpoint(port)]))
    assert world.get_json("listen/endpoints") == f'["{endpoint(port)}"]'
    # Told to connect somewhere, the world does not also take its default port, nor Zenoh's.
    told = config_from_args(world_parser().parse_args(["--connect", endpoint(port)]))
    assert told.get_json("listen/endpoints") == "[]"


@pytest.mark.slow
def test_real_processes_listen_only_where_asked(process_log):
    port = free_port()
    ep = endpoint(port)
    world = start_module(
        "world_server",
        "--profile",
        "thesis",
        "--world",
        "listen",
        "--throws",
        "1",
        "--listen",
        ep,
        log_path=process_log("world"),
    )
    controller = None
    try:
        # The world waits for a controller before its throw: its sockets are those of a running world.
        assert wait_until(lambda: ("tcp", "127.0.0.1", port) in listening(world.pid), 60.0), "world never listened"
        assert settled_listening(world.pid) == {("tcp", "127.0.0.1", port)}
        controller_log = process_log("controller")
        controller = start_module(
            "vision_controller", "--profile", "thesis", "--world", "listen", "--connect", ep, log_path=controller_log
        )
        assert wait_until(lambda: "ready" in controller_log.read_text(errors="replace"), 60.0)
        assert settled_listening(controller.pid) == set()
    finally:
        if controller is not None:
            stop_process(controller)
        stop_process(world)
