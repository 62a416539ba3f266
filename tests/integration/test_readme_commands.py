"""The README's own commands and links, so the README and docs/ cannot drift from the code."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO

BIN = Path(sys.executable).parent
STAMP = ".venv/.installed"  # the Makefile's mark of an installed environment
PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


@pytest.mark.slow
def test_make_demo_catches_and_prints_a_line_per_throw():
    # In the environment this test runs in, as installed: ``-o`` keeps make from installing it
    # again (so no package registry is reached), BIN runs the demo with this interpreter.
    command = ["make", "--no-print-directory", "-o", STAMP, "demo", f"BIN={BIN}"]
    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.splitlines()[0] == f"{BIN}/python -m harness run --throws 10 --seed 1"  # nothing else ran
    lines = [line for line in result.stdout.splitlines() if re.match(r"throw +\d+ +(CAUGHT|missed)", line)]
    assert len(lines) == 10
    assert all("miss" in line and "final prediction error" in line and "samples" in line for line in lines)
    caught = re.search(r"^caught +(\d+) ", result.stdout, re.MULTILINE)
    assert caught and int(caught.group(1)) >= 9  # the real cell's extended window (95.5 % of 200 throws)


@pytest.mark.slow
def test_console_scripts_exist_and_document_their_options():
    for script, options in (
        ("world-server", ("--throws-file", "--clock", "--centroid-noise", "--zenoh-config")),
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
