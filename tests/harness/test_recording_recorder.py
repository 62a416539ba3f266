"""MCAP recordings, the recorder: a recorder process stopped by SIGINT leaves a complete file, by
SIGKILL a readable one; on its own it skips payloads that are not protocol messages and stops
after its duration."""

from __future__ import annotations

import dataclasses
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from conftest import REPO, endpoint, free_port, stop_process, wait_until, zenoh_config
from recording_helpers import recorded as recorded  # a fixture: pytest finds it in this module's namespace

import protocol
from harness import mcap
from harness.mcap.format import CHUNK_SIZE
from harness.settings import RecordSettings, ReplaySettings, ReplaySide
from protocol import keys

pytestmark = pytest.mark.slow


# -- killed recorders -------------------------------------------------------------------------


RECORDER = """
import sys
from pathlib import Path
from harness import mcap
from harness.settings import RecordSettings
from protocol import transport
stop = transport.stop_on_signals()
config = transport.zenoh_config(mode="peer", connect=[sys.argv[1]])
sys.exit(mcap.record(config, RecordSettings(Path(sys.argv[2]), sys.argv[3]), stop))
"""


def _recorder_process(ep: str, path: Path, world: str, log_path: Path) -> subprocess.Popen:
    log = open(log_path, "wb")
    command = [sys.executable, "-c", RECORDER, ep, str(path), world]
    return subprocess.Popen(command, cwd=REPO, stdout=log, stderr=subprocess.STDOUT)


def _settled(path: Path) -> bool:
    """True once ``path`` has not grown for half a second: the recorder has written what it has."""
    size = path.stat().st_size if path.exists() else -1
    time.sleep(0.5)
    return size > 0 and path.stat().st_size == size


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_a_recorder_process_stopped_by_a_signal_leaves_a_readable_file(recorded, tmp_path, sig):
    """SIGINT: a complete file with every message; SIGKILL: no footer, at most the last chunk lost."""
    ep = endpoint(free_port())
    path = tmp_path / "again.mcap"
    proc = _recorder_process(ep, path, "again", tmp_path / "recorder.log")
    try:
        result = mcap.replay(zenoh_config(listen=[ep]), ReplaySettings(recorded.path, ReplaySide.ALL, "again"))
        assert wait_until(lambda: _settled(path), 10)
        if sig == signal.SIGINT:
            proc.send_signal(sig)
            assert proc.wait(10) == 0
        else:
            proc.kill()
            proc.wait(10)
    finally:
        stop_process(proc)
    # Calibration and controller settings are served on query, not published: recorded when asked.
    served = (protocol.CameraInfo, protocol.ControllerInfo)
    everything = [r.message for r in mcap.read_messages(recorded.path)]
    original = [m for m in everything if not isinstance(m, served)]
    expected = [dataclasses.replace(m, world_id="again") if isinstance(m, protocol.Image) else m for m in original]
    with mcap.read_messages(path) as stream:
        again = [r.message for r in stream if not isinstance(r.message, served)]
        end = stream.end
    settings_told = sum(isinstance(m, protocol.ControllerInfo) for m in everything)
    assert settings_told == 1 and result.published == recorded.recorder_messages - settings_told
    if sig == signal.SIGINT:
        assert not end.truncated and again == expected
    else:
        assert end.truncated and end.reason == "no footer: the recorder did not finish the file"
        assert 0 < len(again) < len(expected) and again == expected[: len(again)]
        lost = sum(len(protocol.encode(m)) for m in expected[len(again) :])
        assert lost < CHUNK_SIZE


# -- the recorder on its own ----------------------------------------------------------------------


def test_recorder_skips_payloads_that_are_not_protocol_messages(tmp_path):
    ep = endpoint(free_port())
    path = tmp_path / "skips.mcap"
    rng = np.random.default_rng(3)
    good = protocol.GroundTruth(
        throw_id=2, frame=4, t_s=0.125, ball_world=rng.normal(size=3), tcp_world=rng.normal(size=3)
    )
    with zenoh.open(zenoh_config(listen=[ep])) as sender, zenoh.open(zenoh_config(connect=[ep])) as session:
        with mcap.Recorder(path, session, "solo") as recorder:
            publisher = sender.declare_publisher(keys.truth("solo"))
            assert wait_until(lambda: publisher.matching_status.matching, 10)
            publisher.put(b"not msgpack \xc1")
            sender.put("catch/solo/other", protocol.encode(good))
            publisher.put(protocol.encode(good))
            assert wait_until(lambda: recorder.messages == 2 and recorder.skipped == 1, 10)
    messages = list(mcap.read_messages(path))
    assert [(r.topic, r.message) for r in messages] == [("catch/solo/other", good), (keys.truth("solo"), good)]
    assert all(r.publish_time_ns == 125_000_000 for r in messages)


def test_recorder_passes_over_the_warm_up_bytes_without_counting_them(tmp_path):
    ep = endpoint(free_port())
    path = tmp_path / "warm.mcap"
    good = protocol.GroundTruth(throw_id=0, frame=0, t_s=0.0, ball_world=np.zeros(3), tcp_world=np.ones(3))
    with zenoh.open(zenoh_config(listen=[ep])) as sender, zenoh.open(zenoh_config(connect=[ep])) as session:
        with mcap.Recorder(path, session, "solo") as recorder:
            warm, truth = sender.declare_publisher(keys.warm_up("solo")), sender.declare_publisher(keys.truth("solo"))
            assert wait_until(lambda: warm.matching_status.matching and truth.matching_status.matching, 10)
            warm.put(bytes(230_500))  # what a realtime world puts before its first throw
            truth.put(protocol.encode(good))  # after it on the same link: recorded once it is
            assert wait_until(lambda: recorder.messages == 1, 10)
            assert recorder.skipped == 0
    assert [(r.topic, r.message) for r in mcap.read_messages(path)] == [(keys.truth("solo"), good)]


def test_record_settings_reject_a_non_positive_duration(tmp_path):
    with pytest.raises(ValueError, match=re.escape("duration_s must be positive, got 0")):
        RecordSettings(tmp_path / "x.mcap", "lab", duration_s=0)


def test_record_stops_after_its_duration(tmp_path):
    path = tmp_path / "short.mcap"
    started = time.monotonic()
    settings = RecordSettings(path, "quiet", duration_s=0.3, run_settings={"seed": 4})
    assert mcap.record(zenoh_config(listen=[endpoint(free_port())]), settings, threading.Event()) == 0
    # The duration is the feature: it records at least its 0.3 s, then stops by itself; the 5 s
    # bound only tells stopping from hanging, with room for a session's start on a loaded machine.
    assert 0.3 <= time.monotonic() - started < 5
    inspection = mcap.inspect(path)
    assert not inspection.end.truncated and inspection.messages == 0
    assert mcap.load_run(path).settings == {"seed": 4}
