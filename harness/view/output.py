"""Where a view goes: Rerun's native viewer, its web viewer for a browser, an ``.rrd`` file
(docs/harness.md#viewers-and-analytics)."""

from __future__ import annotations

import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import webbrowser
from pathlib import Path

import rerun as rr

from .blueprint import blueprint
from .settings import Display, ViewOutput, web_viewer_url

__all__ = [
    "ANALYTICS_OFF",
    "APPLICATION_ID",
    "ViewFailed",
    "close_recording",
    "open_recording",
    "spawn_viewer",
    "spawn_web_viewer",
    "stop_web_viewer",
    "viewer_environment",
]

log = logging.getLogger("harness.view")

APPLICATION_ID = "catchlab"
# Rerun starts no analytics pipeline when this variable is set (crates/utils/re_analytics).
ANALYTICS_OFF = {"CI": "1"}
_VIEWER_START_S = 20.0
_STOP_S = 5.0
# The web viewers this process started, by gRPC port: stop_web_viewer ends them.
_web_viewers: dict[int, subprocess.Popen] = {}


class ViewFailed(RuntimeError):
    """A viewer could not be started."""


def viewer_environment() -> dict[str, str]:
    """This process's environment with Rerun's usage analytics off, for a Rerun process it starts."""
    return {**os.environ, **ANALYTICS_OFF}


def _rerun_command() -> str:
    # The viewer ships in the wheel, beside this interpreter: found even when the virtual
    # environment is not on PATH.
    beside = Path(sys.executable).with_name("rerun")
    found = str(beside) if beside.exists() else shutil.which("rerun")
    if found is None:
        raise ViewFailed("Rerun's viewer (the rerun command) was not found: install catchlab[view]")
    return found


def _host(bind: str) -> str:
    """Where this host reaches a server bound to ``bind``."""
    return "127.0.0.1" if bind in ("0.0.0.0", "::") else bind


def _listening(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=0.2):
            return True
    except OSError:
        return False


def _start(what: str, args: list[str], host: str, port: int) -> subprocess.Popen | None:
    """Start ``rerun args`` in a session of its own unless something listens on ``port`` already;
    return once it listens there. ViewFailed, naming its log, if it exits or never listens."""
    if _listening(host, port):
        return None
    log_path = Path(tempfile.gettempdir()) / f"catchlab-{what.replace(' ', '-')}-{port}.log"
    with open(log_path, "wb") as out:  # the viewer keeps its own copy of the descriptor
        proc = subprocess.Popen(
            [_rerun_command(), *args],
            env=viewer_environment(),
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    deadline = time.monotonic() + _VIEWER_START_S
    while not _listening(host, port):
        if proc.poll() is not None:
            raise ViewFailed(f"Rerun's {what} exited with code {proc.returncode}; its log: {log_path}")
        if time.monotonic() > deadline:
            raise ViewFailed(f"Rerun's {what} did not listen on port {port} within {_VIEWER_START_S:.0f} s")
        time.sleep(0.1)
    log.info("Rerun's %s listens on port %d (log: %s)", what, port, log_path)
    return proc


def spawn_viewer(output: ViewOutput) -> subprocess.Popen | None:
    """Start Rerun's native viewer reading on ``output.grpc_port``, bound to ``output.bind`` (None
    if something listens there already). It outlives this process, as a window should."""
    args = ["--port", str(output.grpc_port), "--bind", output.bind, "--hide-welcome-screen", "--expect-data-soon"]
    return _start("viewer", args, _host(output.bind), output.grpc_port)


def spawn_web_viewer(output: ViewOutput) -> subprocess.Popen | None:
    """Start ``rerun --serve-web`` for ``output`` (None if something listens on its gRPC port).

    It serves the web viewer on ``output.web_port`` and the stream on ``output.grpc_port``, bound to
    ``output.bind``, and keeps what it was sent for browsers that connect later; it runs until
    ``stop_web_viewer(output)``.
    """
    proc = _start(
        "web viewer",
        [
            "--serve-web",
            "--port",
            str(output.grpc_port),
            "--web-viewer-port",
            str(output.web_port),
            "--bind",
            output.bind,
        ],
        _host(output.bind),
        output.grpc_port,
    )
    if proc is not None:
        _web_viewers[output.grpc_port] = proc
    return proc


def stop_web_viewer(output: ViewOutput) -> None:
    """End the web viewer this process started for ``output``, if it did; return once its ports
    are closed."""
    proc = _web_viewers.pop(output.grpc_port, None)
    if proc is None:
        return
    # `rerun` is a launcher around the viewer binary: signal the whole session it leads.
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        deadline = time.monotonic() + _STOP_S
        while _listening(_host(output.bind), output.grpc_port) and time.monotonic() < deadline:
            time.sleep(0.05)
        if not _listening(_host(output.bind), output.grpc_port):
            break
    proc.wait()


def open_recording(output: ViewOutput, *, name: str) -> rr.RecordingStream:
    """A Rerun recording stream (named ``name`` in the viewer) sent to ``output`` with the
    catchlab layout, its viewer started if none runs yet. Finish it with ``close_recording``."""
    rec = rr.RecordingStream(APPLICATION_ID)
    rec.set_log_time_enabled(False)  # the receive wall clock means nothing here: simulated time does
    rec.send_recording_name(name)
    sinks: list = []
    if output.save_path is not None:
        Path(output.save_path).parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(output.save_path)))
    if output.display is Display.NATIVE:
        spawn_viewer(output)
    elif output.display is Display.WEB:
        spawn_web_viewer(output)
        if output.open_browser:
            webbrowser.open(web_viewer_url(output))
    if output.display is not Display.NONE:
        sinks.append(rr.GrpcSink(f"rerun+http://{_host(output.bind)}:{output.grpc_port}/proxy"))
    rec.set_sinks(*sinks, default_blueprint=blueprint())
    return rec


def close_recording(rec: rr.RecordingStream) -> None:
    """Send what is still buffered and close the stream's file and connections (not its viewer)."""
    rec.flush()
    rec.disconnect()
