"""The suite's own rules: every ``wait_until`` result is asserted (read from the source), and a test
that starts a process without the ``slow`` mark fails (``process_rule``, tried on planted tests)."""

from __future__ import annotations

import ast
import textwrap
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent


def _unasserted_waits(source: str) -> list[int]:
    """Lines of ``wait_until(...)`` calls whose result no ``assert`` checks: the call sits in an
    assert, or its result is assigned to a name that the very next statement asserts on."""
    tree = ast.parse(source)
    checked: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Assert):
            checked |= {id(n) for n in ast.walk(node)}
        for field in ("body", "orelse", "finalbody"):
            body = getattr(node, field, None)
            if not isinstance(body, list):
                continue
            for stmt, after in zip(body, body[1:]):
                if (
                    isinstance(stmt, ast.Assign)
                    and isinstance(stmt.value, ast.Call)
                    and len(stmt.targets) == 1
                    and isinstance(stmt.targets[0], ast.Name)
                    and isinstance(after, ast.Assert)
                    and any(isinstance(n, ast.Name) and n.id == stmt.targets[0].id for n in ast.walk(after))
                ):
                    checked.add(id(stmt.value))
    return [
        node.lineno
        for node in ast.walk(tree)
        if isinstance(node, ast.Call)
        and isinstance(node.func, ast.Name)
        and node.func.id == "wait_until"
        and id(node) not in checked
    ]


def test_the_wait_check_finds_a_planted_unasserted_wait():
    source = textwrap.dedent(
        """
        assert wait_until(ready, 5), "never ready"
        sample = wait_until(sub.try_recv, 5)
        assert sample is not None
        wait_until(ready, 5)
        page = wait_until(fetch, 5)
        print(page)
        trace = decode(wait_until(traces.try_recv, 5).payload)
        assert trace.frame == 0
        """
    )
    assert _unasserted_waits(source) == [5, 6, 8]


def test_every_wait_until_result_is_asserted():
    unasserted = {
        f"{path.relative_to(TESTS)}:{line}"
        for path in sorted(TESTS.rglob("*.py"))
        for line in _unasserted_waits(path.read_text())
    }
    assert not unasserted, f"wait_until results not asserted at {sorted(unasserted)}"


PLANTED = """
import subprocess
import sys

import pytest


@pytest.fixture(scope="module")
def server():
    subprocess.run([sys.executable, "-c", "pass"], check=True)


def test_unmarked_starts_one():
    subprocess.run([sys.executable, "-c", "pass"], check=True)


@pytest.mark.slow
def test_marked_starts_one():
    subprocess.run([sys.executable, "-c", "pass"], check=True)


@pytest.mark.slow
def test_marked_sets_up_the_fixture(server):
    pass


def test_unmarked_uses_the_fixture_a_slow_test_set_up(server):
    pass


def test_unmarked_starts_none():
    pass
"""


@pytest.mark.slow  # the planted tests start processes, and pytest runs them in one
def test_a_test_that_starts_a_process_unmarked_fails(pytester, monkeypatch):
    monkeypatch.setenv("PYTHONPATH", str(TESTS))
    pytester.makeconftest('pytest_plugins = ("process_rule",)')
    pytester.makeini("[pytest]\nmarkers =\n    slow: starts processes\n")
    pytester.makepyfile(test_planted=PLANTED)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    result.assert_outcomes(passed=3, failed=1, errors=1)  # a failing setup is an error
    result.stdout.fnmatch_lines(
        [
            "*test_unmarked_uses_the_fixture_a_slow_test_set_up starts a process but is not marked slow*"
            "(fixture server)",
            "*test_unmarked_starts_one starts a process but is not marked slow*-c pass",
        ]
    )  # pytest lists the errors before the failures
