"""`catchlab run` as a user runs it: exit codes, summary, report, figures, and a killed process."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import REPO, wait_until

from harness.report import validate_report

pytestmark = pytest.mark.slow  # every test here starts the real processes


def _catchlab(*args: str, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "harness", *args],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kwargs,
    )


def _children_running(parent: int, fragment: str) -> list[int]:
    """Child processes of ``parent`` whose command line contains ``fragment``."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
                status = (entry / "status").read_text()
            except OSError:
                continue
            ppid = int(next(line.split()[1] for line in status.splitlines() if line.startswith("PPid:")))
            if ppid == parent and fragment in cmdline:
                pids.append(int(entry.name))
    return pids


def test_run_writes_a_valid_report_and_the_figures(tmp_path):
    proc = _catchlab(
        "run", "--throws", "3", "--seed", "2", "--report", str(tmp_path / "r.json"), "--plots", str(tmp_path / "plots")
    )
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert sum(line.startswith("throw ") for line in out.splitlines()) == 3
    assert "real profile, real cameras, scene detector, drag estimator, intercept planner, calibration measured" in err
    assert "throws per minute" in out and "3/3 throws" in err  # summary table; progress bar on stderr
    report = json.loads((tmp_path / "r.json").read_text())
    validate_report(report)
    assert report["summary"]["throws"] == 3
    pngs = sorted((tmp_path / "plots").glob("*.png"))
    assert len(pngs) >= 10 and all(p.stat().st_size > 1000 for p in pngs)


def test_a_killed_controller_fails_the_run_with_a_message_not_a_hang(tmp_path):
    log_dir = tmp_path / "logs"
    proc = _catchlab("run", "--throws", "200", "--seed", "3", "--log-dir", str(log_dir))
    try:
        assert wait_until(
            lambda: (
                (log_dir / "controller.log").exists() and "throw 2 started" in (log_dir / "controller.log").read_text()
            ),
            120,
        )
        pids = _children_running(proc.pid, "-m vision_controller")
        assert pids
        for pid in pids:
            os.kill(pid, signal.SIGKILL)
        started = time.monotonic()
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1
    assert "run failed" in err and "vision controller exited" in err
    # The duration is the feature (a failure, not a hang): the 200 throws would take minutes; 60 s
    # leaves a loaded 2-core machine ample time to notice the exit and stop the world.
    assert time.monotonic() - started < 60


def test_a_router_on_a_taken_port_is_a_one_line_error():
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        proc = _catchlab("router", "--listen", f"tcp/127.0.0.1:{port}")
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert err.strip().splitlines()[-1].startswith("catchlab router: zenoh: ")
    assert "Address already in use" in err and "Traceback" not in err
