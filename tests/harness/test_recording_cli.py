"""The README's record / replay / inspect / report workflow, command by command."""

from __future__ import annotations

import subprocess
import sys

import pytest
from conftest import REPO, endpoint, free_port, start_module, stop_process

from harness.mcap import read_messages
from harness.mcap.format import recorded_options

pytestmark = pytest.mark.slow  # every test here starts the real processes


def _catchlab(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "harness", *args], cwd=REPO, capture_output=True, text=True, timeout=timeout
    )


def test_a_recorded_20_throw_run_replays_bit_exactly_and_reports_from_the_file(tmp_path, process_log):
    mcap = tmp_path / "run.mcap"
    run = _catchlab("run", "--profile", "thesis", "--throws", "20", "--seed", "1", "--record", str(mcap))
    assert run.returncode == 0, run.stderr

    inspected = _catchlab("inspect", str(mcap))
    assert inspected.returncode == 0, inspected.stderr
    assert "complete (summary and footer present)" in inspected.stdout
    assert "throws: 20 started, 20 ended" in inspected.stdout

    with read_messages(mcap) as stream:
        for _ in stream:
            pass
    options = recorded_options(stream.metadata)["controller"]  # how the run started its controller
    assert "--estimator" in options and "--planner" in options
    assert "controller started with: " + " ".join(options) in inspected.stdout
    port = free_port()
    controller = start_module(
        "vision_controller", "--connect", endpoint(port), *options, log_path=process_log("controller")
    )
    try:
        replayed = _catchlab("replay", str(mcap), "--only", "world", "--fast", "--check", "--listen", endpoint(port))
    finally:
        stop_process(controller)
    assert replayed.returncode == 0, replayed.stdout + replayed.stderr
    assert " 0 mismatches, 0 missing" in replayed.stdout and "settings differ" not in replayed.stdout

    reported = _catchlab("report", str(mcap), "--plots", str(tmp_path / "plots"), "--report", str(tmp_path / "r.json"))
    assert reported.returncode == 0, reported.stderr
    assert (tmp_path / "r.json").stat().st_size > 0
    assert len(list((tmp_path / "plots").glob("*.png"))) >= 10


def test_bad_files_fail_clearly(tmp_path):
    text = tmp_path / "notes.mcap"
    text.write_text("hello, this is not a recording")
    for command in ("inspect", "report"):
        result = _catchlab(command, str(text))
        assert result.returncode == 1 and "not an MCAP file" in result.stderr
    missing = _catchlab("inspect", str(tmp_path / "absent.mcap"))
    assert missing.returncode == 1 and "absent.mcap" in missing.stderr
