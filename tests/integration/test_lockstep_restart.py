"""A lockstep run whose controller stalls mid-throw (a machine stopped, a process paused), past its
link's lease or past the world's command timeout, serves the interrupted throw again once the
controller is back: the report is the one an uninterrupted run writes, throw for throw."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from protocol.transport import LINK_LEASE_MS

pytestmark = pytest.mark.slow

_TIMING = {"controller_frame_pair_ms", "stage_median_ms", "wall_s", "throws_per_minute"}


def _run(tmp_path: Path, name: str, argv: list[str]) -> subprocess.Popen:
    command = [sys.executable, "-m", "harness", "run", *argv, "--report", str(tmp_path / f"{name}.json")]
    return subprocess.Popen(
        [*command, "--log-dir", str(tmp_path / name)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )


def _controller(harness_pid: int) -> int:
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            status = (entry / "status").read_text()
            cmdline = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        parent = next((line.split()[1] for line in status.splitlines() if line.startswith("PPid:")), None)
        if parent == str(harness_pid) and b"vision_controller" in cmdline:
            return int(entry.name)
    raise AssertionError("the run started no controller")


def _report(path: Path) -> dict:
    report = json.loads(path.read_text())
    for name in _TIMING:
        report["summary"].pop(name, None)
    return report


# The controller stopped past its link's lease (the world loses it), or within the lease but past the
# world's command timeout (the world waits for an answer that does not come in time).
LEASE = ("lost", 2.5 * LINK_LEASE_MS / 1e3, [])
TIMEOUT = ("silent", 0.8, ["--world-arg=--command-timeout=0.5"])


@pytest.mark.parametrize(
    "cameras, stall",
    [
        (["--cameras", "ideal"], LEASE),
        (["--cameras", "real", "--calibration", "truth"], LEASE),
        (["--cameras", "ideal"], TIMEOUT),
    ],
    ids=["ideal cameras, lost", "real cameras, lost", "ideal cameras, silent"],
)
def test_a_controller_stalled_mid_throw_leaves_the_report_as_it_was(tmp_path, cameras, stall):
    how, stalled_s, world_args = stall
    argv = ["--throws", "4", "--seed", "3", "--window", "standard", "--learning", "per-throw", *cameras, *world_args]
    undisturbed = _run(tmp_path, "undisturbed", argv)
    assert undisturbed.wait(timeout=300) == 0, undisturbed.stderr.read()[-3000:]

    run = _run(tmp_path, "stalled", argv)
    try:
        world_log = tmp_path / "stalled" / "world.log"
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and run.poll() is None:
            if world_log.exists() and "throw 1 started" in world_log.read_text():
                break
            time.sleep(0.02)
        controller = _controller(run.pid)
        os.kill(controller, signal.SIGSTOP)  # mid-throw: the world publishes and waits for its answers
        time.sleep(stalled_s)
        os.kill(controller, signal.SIGCONT)
        assert run.wait(timeout=300) == 0, run.stderr.read()[-3000:]
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    log = world_log.read_text()
    if how == "lost":
        assert "controller lost" in log and "throw 1: the controller is back, serving the throw again" in log
    else:
        assert "controller lost" not in log
        assert re.search(r"no command for throw 1 frame \d+ within 0.5 s: serving the throw again", log), log
    assert "ended (controller_lost)" not in log and "holding the last one" not in log
    stats = json.loads((tmp_path / "stalled" / "world-stats.json").read_text())
    assert stats["throws_restarted"] >= 1 and stats["command_timeouts"] == 0
    assert _report(tmp_path / "stalled.json") == _report(tmp_path / "undisturbed.json")
