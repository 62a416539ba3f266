"""Real cameras on two hosts: the world (``--cameras real``) and the controller in two network
namespaces joined by a veth pair; every throw is served and answered over TCP."""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest
from conftest import REPO, stop_process

from harness import processes
from harness.net.netns import VethPair, veth_pair

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        os.geteuid() != 0 or shutil.which("ip") is None,
        reason="needs root and iproute2 to create network namespaces (ip netns, veth)",
    ),
]

ADDR_WORLD, ADDR_CONTROLLER = "10.231.8.1", "10.231.8.2"
PORT = 7447


def _start_in(ns: str, args: list[str], log_path) -> subprocess.Popen:
    return processes.start(args, log_path, prefix=VethPair.prefix(ns), cwd=REPO)


def test_real_cameras_on_two_hosts(process_log):
    world_log = process_log("world")
    with veth_pair(ADDR_WORLD, ADDR_CONTROLLER) as hosts:
        world = _start_in(
            hosts.a,
            ["-m", "world_server", "--cameras", "real", "--world", "realcams", "--throws", "2", "--seed", "3"]
            + ["--listen", f"tcp/{ADDR_WORLD}:{PORT}"],
            world_log,
        )
        controller = _start_in(
            hosts.b,
            ["-m", "vision_controller", "--world", "realcams", "--connect", f"tcp/{ADDR_WORLD}:{PORT}"],
            process_log("controller"),
        )
        try:
            assert world.wait(300) == 0, world_log.read_text()[-3000:]
            text = world_log.read_text()
            assert text.count(" started: ") == 2 and "done: " in text
            assert "timed out 0" in text, text[-3000:]  # every frame pair was answered over the link
        finally:
            stop_process(world)
            assert stop_process(controller) == 0
