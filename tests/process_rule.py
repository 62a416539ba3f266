"""A pytest plugin that fails a test not marked ``slow`` which starts a process, itself or through
a fixture, so ``pytest -m "not slow"`` stays the fast lane (loaded by the suite's conftest)."""

from __future__ import annotations

import functools
import multiprocessing.process
import subprocess

import pytest

__all__ = ["ProcessWatch"]

# What starts a process: every subprocess (run, Popen, check_output) ends in Popen._execute_child;
# multiprocessing's every start method goes through BaseProcess.start.
_WATCHED = ((subprocess.Popen, "_execute_child"), (multiprocessing.process.BaseProcess, "start"))


def _describe(target, args) -> str:
    if isinstance(target, subprocess.Popen):
        argv = args[0]
        text = argv if isinstance(argv, (str, bytes)) else " ".join(map(str, argv))
    else:
        text = f"multiprocessing {target.name}"
    return text if len(text) <= 160 else text[:157] + "..."


class ProcessWatch:
    """Notes every process started and fails the report of an unmarked test that started one."""

    def __init__(self) -> None:
        self.started: list[str] = []  # since the last report
        self.by_fixture: dict[tuple[str, str], str] = {}  # (baseid, name) -> the first process it started
        self._originals: list[tuple[type, str, object]] = []

    def install(self) -> None:
        for owner, name in _WATCHED:
            original = getattr(owner, name)

            @functools.wraps(original)
            def watched(target, *args, _original=original, **kwargs):
                self.started.append(_describe(target, args))
                return _original(target, *args, **kwargs)

            self._originals.append((owner, name, original))
            setattr(owner, name, watched)

    def uninstall(self) -> None:
        while self._originals:
            owner, name, original = self._originals.pop()
            setattr(owner, name, original)

    @pytest.hookimpl(hookwrapper=True)
    def pytest_fixture_setup(self, fixturedef):
        before = len(self.started)
        yield
        if len(self.started) > before:
            self.by_fixture.setdefault((fixturedef.baseid, fixturedef.argname), self.started[before])

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_makereport(self, item, call):
        outcome = yield
        report = outcome.get_result()
        started, self.started = self.started, []
        if item.get_closest_marker("slow") is not None or not report.passed:
            return
        if call.when == "setup":
            # A fixture an earlier (slow) test already set up started its processes then.
            started += [
                f"{what} (fixture {name})"
                for (base, name), what in self.by_fixture.items()
                if name in item.fixturenames and item.nodeid.startswith(base)
            ]
        if started:
            report.outcome = "failed"
            report.longrepr = (
                f"{item.nodeid} starts a process but is not marked slow (mark it @pytest.mark.slow): "
                + "; ".join(started)
            )


def pytest_configure(config: pytest.Config) -> None:
    watch = ProcessWatch()
    watch.install()
    config.pluginmanager.register(watch, "process-watch")


def pytest_unconfigure(config: pytest.Config) -> None:
    watch = config.pluginmanager.get_plugin("process-watch")
    if watch is not None:
        watch.uninstall()
        config.pluginmanager.unregister(watch)
