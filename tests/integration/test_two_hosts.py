"""Two hosts for real: the world and the controller in two network namespaces joined by a veth pair.

The addresses exist only inside the namespaces this test creates; nothing leaves them.
"""

from __future__ import annotations

import datetime
import json
import os
import re
import shutil
import subprocess
import time

import numpy as np
import pytest
from conftest import REPO, stop_process, wait_until

from harness import processes
from harness.net.netns import VethPair, veth_pair

pytestmark = [
    pytest.mark.slow,  # every test here starts the real processes
    pytest.mark.skipif(
        os.geteuid() != 0 or shutil.which("ip") is None,
        reason="needs root and iproute2 to create network namespaces (ip netns, veth)",
    ),
]

ADDR_WORLD, ADDR_CONTROLLER = "10.231.7.1", "10.231.7.2"
PORT = 7447


@pytest.fixture
def hosts():
    """Namespaces ``a`` (the world's) and ``b`` (the controller's) joined by veth; always torn down."""
    with veth_pair(ADDR_WORLD, ADDR_CONTROLLER) as pair:
        yield pair


def _start_in(ns: str, args: list[str], log_path) -> subprocess.Popen:
    return processes.start(args, log_path, prefix=VethPair.prefix(ns), cwd=REPO)


def _log_time(stamp: str) -> float:
    """Epoch seconds of a log line's ``%(asctime)s`` (local time, as the processes log it)."""
    return datetime.datetime.strptime(stamp, "%Y-%m-%d %H:%M:%S,%f").timestamp()


def _caught(world_log) -> tuple[int, int]:
    text = world_log.read_text()
    return text.count(" CAUGHT: "), text.count(" started: ")


def test_world_and_controller_on_two_hosts_catch_over_tcp(hosts, process_log):
    world_log = process_log("world")
    world = _start_in(
        hosts.a,
        [
            "-m",
            "world_server",
            "--profile",
            "thesis",
            "--world",
            "twohost",
            "--throws",
            "10",
            "--seed",
            "3",
            "--listen",
            f"tcp/{ADDR_WORLD}:{PORT}",
        ],
        world_log,
    )
    controller = _start_in(
        hosts.b,
        [
            "-m",
            "vision_controller",
            "--profile",
            "thesis",
            "--world",
            "twohost",
            "--connect",
            f"tcp/{ADDR_WORLD}:{PORT}",
        ],
        process_log("controller"),
    )
    try:
        assert world.wait(180) == 0
        caught, started = _caught(world_log)
        assert started == 10 and caught >= 9, world_log.read_text()[-3000:]
    finally:
        stop_process(world)
        assert stop_process(controller) == 0


def test_a_two_second_link_cut_is_survived(hosts, process_log, tmp_path):
    world_log, probe_out = process_log("world"), tmp_path / "probe.jsonl"
    local = "tcp/127.0.0.1:7450"
    world = _start_in(
        hosts.a,
        [
            "-m",
            "world_server",
            "--profile",
            "thesis",
            "--world",
            "cut",
            "--throws",
            "12",
            "--seed",
            "8",
            "--clock",
            "realtime",
            "--listen",
            f"tcp/{ADDR_WORLD}:{PORT}",
            "--listen",
            local,
        ],
        world_log,
    )
    probe = _start_in(
        hosts.a,
        [str(REPO / "tests" / "integration" / "netns_probe.py"), local, "cut", str(probe_out)],
        process_log("probe"),
    )
    controller = None
    try:
        assert wait_until(lambda: probe_out.exists() and "probe_ready" in probe_out.read_text(), 60)
        time.sleep(1.0)  # the probe's subscriptions reach the world
        controller = _start_in(
            hosts.b,
            [
                "-m",
                "vision_controller",
                "--profile",
                "thesis",
                "--world",
                "cut",
                "--connect",
                f"tcp/{ADDR_WORLD}:{PORT}",
            ],
            process_log("controller"),
        )

        def records():
            return [json.loads(line) for line in probe_out.read_text().splitlines() if line.strip()]

        # Cut the link in the middle of the fourth throw.
        assert wait_until(
            lambda: any(r["kind"] == "state" and r["throw"] == 3 and r["frame"] >= 6 for r in records()), 120
        )
        cut_at = time.time()
        hosts.set_link(up=False)
        time.sleep(2.0)
        hosts.set_link(up=True)
        restored_at = time.time()

        assert world.wait(180) == 0
        assert controller.poll() is None, "the controller must survive the cut"
        text = world_log.read_text()
        assert text.count(" started: ") == 12 and "done: " in text
        # Commands stopped with the link: the watchdog held the robot, and it did not move from
        # then to the end of that throw (after which the world waited for the controller). The
        # world's own log says where the robot was at both instants; the probe's states, as many
        # as crossed loopback during the cut, must agree.
        holds = [
            (throw, frame, q_hold)
            for stamp, throw, frame, q_hold in re.findall(
                r"^(\S+ \S+) world_server WARNING throw (\d+) frame (\d+): no command for [\d.]+ s, "
                r"holding the robot still at (\[.*?\]) deg",
                text,
                re.MULTILINE,
            )
            if cut_at <= _log_time(stamp) <= restored_at  # the cut's hold, not a passing stall
        ]
        assert holds, text[-3000:]
        log = records()
        for throw, frame, q_hold in holds:
            q_hold = np.array(json.loads(q_hold))
            end = re.search(rf"throw {throw} (?:CAUGHT|missed|ended).*robot at (\[.*?\]) deg", text)
            assert end and np.allclose(json.loads(end.group(1)), q_hold, atol=2e-6)
            after = [
                r["q_deg"] for r in log if r["kind"] == "state" and r["throw"] == int(throw) and r["frame"] > int(frame)
            ]
            assert all(np.allclose(q, q_hold, atol=2e-6) for q in after)
        # The world noticed the loss within the 1 s lease and waited; every throw it started once
        # the controller was back was caught.
        assert "controller lost" in text
        back = text.rindex("controller present")
        started = re.findall(r"throw (\d+) started", text[back:])
        assert len(started) >= 3
        for n in started:
            assert re.search(rf"throw {n} CAUGHT", text), text[back:]
    finally:
        for proc in (world, controller, probe):
            if proc is not None:
                stop_process(proc)
