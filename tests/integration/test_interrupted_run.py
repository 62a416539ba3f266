"""A ``catchlab run`` ended by SIGTERM (a batch system's timeout, ``kill``) stops the world and the
controller it started, as Ctrl-C does, instead of leaving them running."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            status = (entry / "status").read_text()
        except OSError:
            continue
        fields = dict(line.split(":\t", 1) for line in status.splitlines() if ":\t" in line)
        if fields.get("PPid", "").strip() == str(pid):
            found.append(int(entry.name))
    return found


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_a_terminated_run_stops_the_processes_it_started(tmp_path):
    run = subprocess.Popen(
        [sys.executable, "-m", "harness", "run", "--profile", "thesis", "--throws", "200", "--seed", "5"],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        children: list[int] = []
        while len(children) < 2 and time.monotonic() < deadline and run.poll() is None:
            time.sleep(0.5)
            children = _children(run.pid)
        assert len(children) >= 2, "the run never started its world and controller"
        time.sleep(2.0)  # well inside the first throws
        os.kill(run.pid, signal.SIGTERM)
        assert run.wait(timeout=60) == 128 + signal.SIGTERM
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    time.sleep(0.5)
    assert [pid for pid in children if _running(pid)] == []
