"""The README's own commands and links, so the README and docs/ cannot drift from the code."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO, endpoint, free_port, start_module, stop_process

from vision_controller.config import Planner
from vision_controller.node.config import ControllerConfig

BIN = Path(sys.executable).parent
STAMP = ".venv/.installed"  # the Makefile's mark of an installed environment
PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


@pytest.mark.slow
def test_make_demo_catches_and_prints_what_decides_a_real_catch():
    # In the environment this test runs in, as installed: ``-o`` keeps make from installing it
    # again (so no package registry is reached), BIN runs the demo with this interpreter.
    command = ["make", "--no-print-directory", "-o", STAMP, "demo", f"BIN={BIN}"]
    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.splitlines()[0] == f"{BIN}/python -m harness run --throws 10 --seed 1"  # nothing else ran
    lines = [line for line in result.stdout.splitlines() if re.match(r"throw +\d+ +(CAUGHT|missed)", line)]
    assert len(lines) == 10
    # The real cell's line: the contact (or its absence) and the catch's prediction error, not the plane's.
    assert all("catch prediction error" in line and "samples" in line for line in lines)
    assert all(re.search(r" on \w+ ", line) or "no contact" in line for line in lines)
    assert not any("plane miss" in line or "final prediction error" in line for line in lines)
    caught = re.search(r"^caught +(\d+) ", result.stdout, re.MULTILINE)
    # The real cell's extended window with real cameras: 8 of these 10 with the cell's measured
    # calibration and with its truth (which the session's cache holds, tests/conftest.py); 10 with ideal ones.
    assert caught and int(caught.group(1)) >= 7
    summary = result.stdout[caught.start() :]
    judge = summary.index("the thesis's geometric judge")
    assert summary.index("catch prediction error") < judge < summary.index("final prediction error")


@pytest.mark.slow
@pytest.mark.xfail(
    ControllerConfig().pipeline.planner is not Planner.INTERCEPT,
    reason="vision-controller does not default to the real cell's catcher yet",
    strict=True,
)
def test_the_readme_replay_check_passes_for_a_default_recording_and_a_default_controller(tmp_path):
    recording = tmp_path / "run.mcap"
    run = subprocess.run(
        [str(BIN / "catchlab"), "run", "--cameras", "ideal", "--throws", "2", "--record", str(recording)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    ep = endpoint(free_port())
    controller = start_module("vision_controller", "--connect", ep, log_path=tmp_path / "controller.log")
    try:
        replay = subprocess.run(
            [str(BIN / "catchlab"), "replay", str(recording), "--only", "world", "--check", "--listen", ep],
            capture_output=True,
            text=True,
            timeout=600,
        )
    finally:
        assert stop_process(controller) == 0
    assert replay.returncode == 0, replay.stdout[-3000:] + replay.stderr[-3000:]
    assert "settings differ" not in replay.stdout and " 0 mismatches, 0 missing" in replay.stdout


@pytest.mark.slow
def test_console_scripts_exist_and_document_their_options():
    for script, options in (
        ("world-server", ("--profile", "--throws-file", "--clock", "--centroid-noise", "--zenoh-config")),
        ("vision-controller", ("--calibration-timeout", "--estimator", "--connect")),
        ("catchlab", ("run", "sweep", "router", "record", "replay", "view", "inspect", "report", "gen-certs")),
    ):
        result = subprocess.run([str(BIN / script), "--help"], capture_output=True, text=True, timeout=60)
        assert result.returncode == 0, result.stderr
        for option in options:
            assert option in result.stdout, (script, option)


@pytest.mark.slow
def test_every_catchlab_subcommand_in_the_readme_and_docs_exists():
    text = "\n".join(page.read_text() for page in PAGES)
    used = set(re.findall(r"\bcatchlab ([a-z][a-z-]*)\b", text)) - {"is", "the"}
    result = subprocess.run([str(BIN / "catchlab"), "--help"], capture_output=True, text=True, timeout=60)
    offered = set(re.search(r"\{([a-z,-]+)\}", result.stdout)[1].split(","))
    assert {"run", "sweep", "router", "record", "replay", "inspect", "report", "gen-certs"} <= offered
    assert used <= offered, used - offered


def test_every_relative_link_resolves():
    broken = []
    for page in PAGES:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if "://" not in target and not (page.parent / target).exists():
                broken.append(f"{page.relative_to(REPO)}: {target}")
    assert not broken, broken


def test_the_readme_links_every_docs_page():
    readme = (REPO / "README.md").read_text()
    unlinked = [page.name for page in PAGES[1:] if f"(docs/{page.name})" not in readme]
    assert not unlinked, unlinked
