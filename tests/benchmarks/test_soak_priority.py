"""Realtime scheduling for the soak: the SCHED_FIFO prefix, every process a run starts
put behind it, and clear failures for a bad priority or a system that refuses it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest
from conftest import REPO

from harness import processes


def test_the_fifo_prefix_is_chrt_at_the_priority():
    assert processes.fifo_prefix(50) == ("chrt", "-f", "50")
    assert processes.fifo_prefix(1) == ("chrt", "-f", "1")
    assert processes.fifo_prefix(99) == ("chrt", "-f", "99")


@pytest.mark.parametrize("priority", [0, 100, -5, "50", 50.0, True, None])
def test_a_priority_outside_sched_fifo_s_range_is_refused(priority):
    with pytest.raises(ValueError, match=rf"SCHED_FIFO priority must be an integer in 1\.\.99, got {priority!r}"):
        processes.fifo_prefix(priority)


def test_every_process_started_inside_the_block_runs_behind_the_prefix(monkeypatch, tmp_path):
    started = []

    class Popen:
        def __init__(self, argv, **kwargs):
            started.append(argv)

    monkeypatch.setattr(processes.subprocess, "Popen", Popen)
    log = tmp_path / "log"
    with processes.prefixed(processes.fifo_prefix(7)):
        processes.start_module("world_server", "--world", "w", log_path=log)
        with processes.prefixed(("nice", "-n", "1")):
            processes.start(["-c", "pass"], log, prefix=("ip", "netns", "exec", "a"))
    processes.start(["-c", "pass"], log)
    assert started == [
        ["chrt", "-f", "7", sys.executable, "-m", "world_server", "--world", "w"],
        ["chrt", "-f", "7", "nice", "-n", "1", "ip", "netns", "exec", "a", sys.executable, "-c", "pass"],
        [sys.executable, "-c", "pass"],
    ]


def test_the_prefix_is_restored_when_the_block_fails(monkeypatch, tmp_path):
    started = []
    monkeypatch.setattr(processes.subprocess, "Popen", lambda argv, **kwargs: started.append(argv))
    with pytest.raises(KeyError), processes.prefixed(("chrt", "-f", "3")):
        raise KeyError("run failed")
    processes.start(["-c", "pass"], tmp_path / "log")
    assert started == [[sys.executable, "-c", "pass"]]


@pytest.mark.slow
def test_a_prefix_that_fails_says_why():
    with pytest.raises(RuntimeError, match="cannot run processes behind sh -c .*: nope"):
        processes.check_prefix(("sh", "-c", "echo nope >&2; exit 3", "sh"))
    with pytest.raises(RuntimeError, match="cannot run no-such-program-here: no-such-program-here is not installed"):
        processes.check_prefix(("no-such-program-here",))


needs_root_and_setpriv = pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which("setpriv") is None or shutil.which("chrt") is None,
    reason="needs root, chrt and setpriv (to take CAP_SYS_NICE away)",
)


@needs_root_and_setpriv
@pytest.mark.slow
def test_realtime_scheduling_works_here_and_fails_clearly_without_cap_sys_nice():
    processes.check_prefix(processes.fifo_prefix(10))
    without = ("setpriv", "--bounding-set=-sys_nice", *processes.fifo_prefix(10))
    with pytest.raises(RuntimeError, match="chrt -f 10: chrt: failed to set pid 0's policy: Operation not permitted"):
        processes.check_prefix(without)


def _soak(*args: str, prefix: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    command = [*prefix, sys.executable, str(REPO / "benchmarks" / "soak.py"), *args]
    return subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=120)


@pytest.mark.slow
def test_the_soak_refuses_a_bad_priority_before_it_starts():
    done = _soak("--priority", "0")
    assert done.returncode == 2
    assert "--priority: SCHED_FIFO priority must be an integer in 1..99, got 0" in done.stderr


@needs_root_and_setpriv
@pytest.mark.slow
def test_the_soak_says_where_realtime_scheduling_is_not_permitted():
    done = _soak("--priority", "5", prefix=("setpriv", "--bounding-set=-sys_nice"))
    assert done.returncode == 2
    assert "--priority 5: cannot run processes behind chrt -f 5: chrt: failed to set pid 0's policy" in done.stderr
