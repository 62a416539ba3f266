"""The scripts in ``examples/`` run and say what they should (docs/examples.md)."""

import json
import re
import runpy
import subprocess
import sys

import pytest
from conftest import REPO, endpoint, free_port, start_module, stop_process

EXAMPLES = REPO / "examples"


def _example(name: str) -> dict:
    """The example's module namespace, loaded without running its ``__main__`` block."""
    return runpy.run_path(str(EXAMPLES / name), run_name="example")


def test_the_planner_runs_offline_and_predicts_the_true_crossing(capsys):
    _example("01_planner_offline.py")["main"](seed=4, frames=12)
    out = capsys.readouterr().out
    statuses = re.findall(r"^frame +\d+ .* samples +\d+  (\w[\w ]*?) +q=", out, re.MULTILINE)
    assert statuses == ["collecting samples"] * 5 + ["predicted"] * 7
    error_mm = float(re.search(r"prediction error ([\d.]+) mm", out).group(1))
    assert error_mm < 5.0  # the thesis pipeline on noise-free frames: millimetres at the plane


@pytest.mark.slow
def test_the_outside_controller_moves_the_robot_to_its_target(process_log):
    ep, world_log = endpoint(free_port()), process_log("world")
    # The default cell (the real one): the example must not depend on the thesis's lab.
    world = start_module("world_server", "--world", "example", "--throws", "1", "--listen", ep, log_path=world_log)
    try:
        done = subprocess.run(
            [sys.executable, str(EXAMPLES / "02_outside_controller.py"), "--connect", ep, "--world", "example"],
            capture_output=True,
            text=True,
            timeout=180,
            cwd=REPO,
        )
        assert done.returncode == 0, done.stderr
        assert re.search(r"^throw 0 ended: \w+, \d+ frames$", done.stdout, re.MULTILINE), done.stdout
        error_deg = float(re.search(r"largest joint error to the target ([\d.]+) deg", done.stdout).group(1))
        assert error_deg < 0.5  # the real cell's interpolator has arrived by the throw's last frame
        assert world.wait(60) == 0  # the world served its throw, answered every frame, and ended
    finally:
        stop_process(world)
    assert "commands rejected 0, timed out 0" in world_log.read_text()


@pytest.mark.slow
def test_the_results_example_sums_up_a_report_and_a_recording(tmp_path, capsys):
    report, recording = tmp_path / "run.json", tmp_path / "run.mcap"
    argv = ["--throws", "2", "--seed", "1", "--report", str(report), "--record", str(recording)]
    done = subprocess.run(
        [sys.executable, "-m", "harness", "run", *argv], capture_output=True, text=True, timeout=600, cwd=REPO
    )
    assert done.returncode == 0, done.stderr[-2000:]
    _example("03_read_results.py")["main"](report, recording)
    out = capsys.readouterr().out
    throws = json.loads(report.read_text())["throws"]
    caught = sum(t["caught"] for t in throws)
    assert f"report: {caught} of 2 throws caught" in out
    for t in throws:
        verdict = "caught" if t["caught"] else "missed"
        assert re.search(rf"^recording: throw {t['throw_id']} {verdict}, [1-9]\d* joint commands$", out, re.MULTILINE)
    assert "file complete" in out
    assert re.search(r"^  catchlab\.Image +\d+$", out, re.MULTILINE)
