"""The Rerun view's settings and command line, and its web viewer served on this host.

Every test runs with HOME and the XDG directories in a temporary folder (view_helpers.quiet_home).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import urllib.request
from pathlib import Path

import pytest
from conftest import free_port, wait_until

rr = pytest.importorskip("rerun")

from view_helpers import quiet_home as quiet_home  # noqa: E402 (autouse: every test here runs in its own quiet HOME)

from harness.net.observer import observer_config  # noqa: E402
from harness.view import cli  # noqa: E402
from harness.view.output import close_recording, open_recording, stop_web_viewer  # noqa: E402
from harness.view.settings import Display, ViewOutput, ViewSettings, web_viewer_url  # noqa: E402

# -- settings and command line --------------------------------------------------------------------


def _view_args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    cli.add_view_arguments(parser)
    return parser.parse_args(list(argv))


def _run_args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    cli.add_run_view_arguments(parser)
    return parser.parse_args(list(argv))


def test_options_become_typed_settings(tmp_path):
    live = cli.view_settings(_view_args("--world", "lab2", "--web", "--web-port", "9100", "--exit-after-throws", "3"))
    assert live == ViewSettings(
        output=ViewOutput(display=Display.WEB, web_port=9100), world_id="lab2", exit_after_throws=3
    )
    saved = cli.view_settings(_view_args(str(tmp_path / "a.mcap"), "--save", str(tmp_path / "a.rrd")))
    assert saved.source == tmp_path / "a.mcap"
    assert saved.output == ViewOutput(display=Display.NONE, save_path=tmp_path / "a.rrd")
    assert cli.view_settings(_view_args()).output.display is Display.NATIVE
    assert cli.run_view_output(_run_args()) is None
    assert cli.run_view_output(_run_args("--view")) == ViewOutput(display=Display.NATIVE)
    assert cli.run_view_output(_run_args("--web", "--save-view", "v.rrd")) == ViewOutput(
        display=Display.WEB, save_path=Path("v.rrd")
    )
    assert cli.run_view_output(_run_args("--save-view", "v.rrd")).display is Display.NONE


def test_a_live_view_listens_on_loopback_unless_told_where():
    """So that the controller, which only connects to the world, can link to it (see harness.net.observer)."""

    def listen(*argv: str) -> list[str]:
        return json.loads(observer_config(_view_args(*argv)).get_json("listen/endpoints"))

    (default,) = listen("--connect", "tcp/127.0.0.1:7447")
    assert default.startswith("tcp/127.0.0.1:")
    assert listen("--listen", "tcp/127.0.0.1:7555") == ["tcp/127.0.0.1:7555"]
    assert listen("--mode", "client", "--connect", "tcp/127.0.0.1:7447") == []


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: ViewOutput(display=Display.NONE), "a view without a viewer needs a file to save to"),
        (lambda: ViewOutput(grpc_port=70000), "grpc_port: expected a TCP port 0..65535, got 70000"),
        (lambda: ViewSettings(ViewOutput(), exit_after_throws=0), "exit_after_throws: expected at least 1, got 0"),
        (lambda: ViewSettings(ViewOutput(), world_id="a/b"), "world id: 'a/b' is not one Zenoh key chunk"),
        (
            lambda: ViewSettings(ViewOutput(), source=Path("x.mcap"), exit_after_throws=2),
            "exit_after_throws is for a live view",
        ),
    ],
)
def test_bad_settings_are_refused(make, message):
    with pytest.raises(ValueError, match=message):
        make()


@pytest.mark.slow
def test_the_web_viewer_serves_the_stream_after_it_ended_and_stops_when_told(quiet_home):
    output = ViewOutput(display=Display.WEB, web_port=free_port(), grpc_port=free_port())
    rec = open_recording(output, name="web test")
    try:
        url = web_viewer_url(output)
        assert url == (
            f"http://127.0.0.1:{output.web_port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{output.grpc_port}%2Fproxy"
        )
        rec.log("log/verdict", rr.TextLog("hello"))
    finally:
        close_recording(rec)
    page = wait_until(lambda: _get(f"http://127.0.0.1:{output.web_port}/"), 10)
    assert page is not None and b"<html" in page.lower()
    assert _listening(output.grpc_port), "the stream's server went with the stream"
    assert "CI" not in os.environ  # the switch went to the server's environment, not this process's
    stop_web_viewer(output)
    assert not _listening(output.grpc_port) and _get(f"http://127.0.0.1:{output.web_port}/") is None


def _listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.5):
            return True
    except OSError:
        return False


def _get(url: str) -> bytes | None:
    try:
        with urllib.request.urlopen(url, timeout=2) as response:
            return response.read()
    except OSError:
        return None
