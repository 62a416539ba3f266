"""Shared helpers for tests that run the real processes over Zenoh on loopback.

Starting and stopping processes is the harness's own code (harness.processes), so the tests
exercise what the harness does. A test that starts a process must be marked ``slow``
(``process_rule`` fails it otherwise), so ``make test-fast`` runs only the rest.
"""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import ModuleType

import pytest

from harness import processes
from harness.processes import free_port

__all__ = [
    "REPO",
    "endpoint",
    "free_port",
    "load_benchmark",
    "start_module",
    "stop_process",
    "wait_until",
    "zenoh_config",
]

REPO = Path(__file__).resolve().parents[1]

pytest_plugins = ("pytester", "process_rule")


def load_benchmark(script: str, name: str | None = None) -> ModuleType:
    """``benchmarks/<script>.py`` imported as the module ``name`` (default ``script``), registered in
    ``sys.modules`` before it runs: its dataclasses look their module up by name."""
    spec = importlib.util.spec_from_file_location(name or script, REPO / "benchmarks" / f"{script}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def endpoint(port: int) -> str:
    return processes.loopback_endpoint(port)


def zenoh_config(*, connect=(), listen=()):
    from protocol import transport

    return transport.zenoh_config(mode="peer", connect=list(connect), listen=list(listen))


def start_module(module: str, *args: str, log_path: Path) -> subprocess.Popen:
    """Start ``python -m module args`` in the checkout as its own OS process, output to ``log_path``."""
    return processes.start_module(module, *args, log_path=log_path, cwd=REPO)


def stop_process(proc: subprocess.Popen, timeout_s: float = 20.0) -> int:
    """SIGINT, then wait; SIGKILL if it hangs (the code is then -9, failing the caller's expectations)."""
    return processes.stop(proc, timeout_s, signal.SIGINT)


def wait_until(predicate, timeout_s: float, interval_s: float = 0.05):
    """Poll ``predicate`` until it returns something true or ``timeout_s`` passes; its last value.
    Assert the result: a timeout returns it false and says nothing itself."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval_s)
    return predicate()


@pytest.fixture(scope="session", autouse=True)
def default_cell_calibration(tmp_path_factory):
    """A calibration cache holding the default cell's calibration, for every run of the session:
    ``catchlab run`` (real cameras, the cell's own calibration by default) would otherwise calibrate
    the cell first, two minutes. The file is the cell's truth, as the harness writes it for
    ``--calibration truth``: these runs test what they run, not the calibration, which has its own
    tests (tests/integration/test_calibrate_loopback.py, tests/harness/test_calibration.py)."""
    from harness.calibration import CACHE_ENV, measured_calibration, true_calibration
    from vision_controller.cameras.calibration_file import write_calibration
    from world_server.imaging.camera_model import CameraMode, CameraModelConfig

    before = os.environ.get(CACHE_ENV)
    os.environ[CACHE_ENV] = str(tmp_path_factory.mktemp("catchlab-cache"))
    measured_calibration(
        CameraModelConfig(mode=CameraMode.REAL),
        calibrate=lambda out, cameras, _: write_calibration(out, true_calibration(cameras)),
    )
    yield
    if before is None:
        del os.environ[CACHE_ENV]
    else:
        os.environ[CACHE_ENV] = before


@pytest.fixture
def process_log(tmp_path, request):
    """Paths for process logs; their tails are printed when a test fails."""
    paths = []

    def make(name: str) -> Path:
        path = tmp_path / f"{name}.log"
        paths.append(path)
        return path

    yield make
    if request.node.rep_call.failed if hasattr(request.node, "rep_call") else False:
        for path in paths:
            if path.exists():
                print(f"--- {path.name} (tail) ---")
                print(path.read_text(errors="replace")[-4000:])


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    setattr(item, "rep_" + report.when, report)
