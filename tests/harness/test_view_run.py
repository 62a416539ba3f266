"""The Rerun view of real runs: a 2-throw lockstep run viewed live (a viewer process, saving to
.rrd) and recorded (MCAP, then viewed offline), both files checked with Rerun's own tools and
read back through its API, the same run made without a viewer to show the viewer changes nothing,
and a real-cell run viewed live in-process.

Every test runs with HOME and the XDG directories in a temporary folder (view_helpers.quiet_home).
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import threading
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pytest
import zenoh
from conftest import REPO, endpoint, free_port, start_module, stop_process, wait_until

rr = pytest.importorskip("rerun")

from view_helpers import _analytics_dirs, _chunks, _column, _quiet_env, _recorded, _rows, _rrd, _transforms  # noqa: E402
from view_helpers import quiet_home as quiet_home  # noqa: E402 (autouse: every test here runs in its own quiet HOME)

import protocol  # noqa: E402
from harness.mcap import Recorder  # noqa: E402
from harness.view import cli  # noqa: E402
from harness.view.cell import ARM_FRAME_PREFIX  # noqa: E402
from harness.view.live import DRAIN_S, LiveView  # noqa: E402
from harness.view.offline import log_recording, main_offline  # noqa: E402
from harness.view.output import close_recording, open_recording  # noqa: E402
from harness.view.settings import Display, ViewOutput, ViewSettings  # noqa: E402
from protocol import keys, transport  # noqa: E402
from world_server.robot import urdf as robot  # noqa: E402

pytestmark = pytest.mark.slow  # every test here starts the real processes

WORLD = "view"
THROWS = 2
WORLD_ARGS = ["--profile", "thesis", "--throws", str(THROWS), "--seed", "3", "--clock", "lockstep"]
TEMPORAL = ("run_time", "sim_time", "frame")


# -- a real run, viewed live and recorded ---------------------------------------------------------


@dataclasses.dataclass
class Run:
    out: Path
    mcap: Path
    live_rrd: Path | None
    ends: list[bytes]  # the ThrowEvent ends, as published
    commands: list[bytes]  # the JointCommands, as published
    viewer_code: int | None


def _run(out: Path, *, viewer: bool) -> Run:
    """One lockstep run of world and controller, recorded from the test; with ``viewer``, a
    ``python -m harness.view --save`` process watches it too, from before the first frame.

    The world listens, everyone else connects to it, as ``catchlab run`` and ``catchlab view
    --connect`` do; the test's session and the viewer also listen on a loopback port each, so the
    controller links to them directly (peers do not forward each other's messages).
    """
    out.mkdir(parents=True, exist_ok=True)
    home = out / "home"
    home.mkdir()
    ep = endpoint(free_port())
    mcap, live_rrd = out / "run.mcap", out / "live.rrd" if viewer else None
    heard: list[tuple[str, bytes]] = []
    world = start_module("world_server", "--world", WORLD, "--listen", ep, *WORLD_ARGS, log_path=out / "world.log")
    view = controller = None
    try:
        with zenoh.open(transport.zenoh_config(connect=[ep], listen=[endpoint(free_port())])) as session:
            if viewer:
                probe = session.declare_publisher(keys.truth(WORLD))  # nobody else here subscribes to truth
                with open(out / "viewer.log", "wb") as log:
                    view = subprocess.Popen(
                        [sys.executable, "-m", "harness.view", "--world", WORLD, "--connect", ep]
                        + ["--save", str(live_rrd), "--exit-after-throws", str(THROWS)],
                        cwd=REPO,
                        stdout=log,
                        stderr=subprocess.STDOUT,
                        env=_quiet_env(home),
                    )
                assert wait_until(lambda: probe.matching_status.matching, 60), "the viewer did not subscribe"
                probe.undeclare()
            session.declare_subscriber(
                keys.everything(WORLD), lambda s: heard.append((str(s.key_expr), s.payload.to_bytes()))
            )
            with Recorder(mcap, session, WORLD, settings={"throws": THROWS}):
                assert wait_until(lambda: transport.is_alive(session, WORLD, keys.ROLE_WORLD), 30), "no world"
                controller = start_module(
                    "vision_controller",
                    "--profile",
                    "thesis",
                    "--world",
                    WORLD,
                    "--connect",
                    ep,
                    log_path=out / "controller.log",
                )
                ends = lambda: [p for k, p in heard if k == keys.throw_event(WORLD) and b"end" in p]
                assert wait_until(lambda: len(ends()) == THROWS, 90), "the run stalled"
                assert world.wait(30) == 0
            viewer_code = view.wait(60) if view is not None else None
    finally:
        for proc in (world, controller, view):
            if proc is not None:
                stop_process(proc)
    decoded = [(k, protocol.decode(p), p) for k, p in heard]
    return Run(
        out=out,
        mcap=mcap,
        live_rrd=live_rrd,
        ends=[p for _, m, p in decoded if isinstance(m, protocol.ThrowEvent) and m.event == "end"],
        commands=[p for _, m, p in decoded if isinstance(m, protocol.JointCommand)],
        viewer_code=viewer_code,
    )


@pytest.fixture(scope="module")
def viewed(tmp_path_factory) -> Run:
    return _run(tmp_path_factory.mktemp("viewed"), viewer=True)


@pytest.fixture(scope="module")
def offline_rrd(viewed) -> Path:
    path = viewed.out / "offline.rrd"
    main_offline(viewed.mcap, ViewOutput(display=Display.NONE, save_path=path))
    return path


def test_the_viewer_saw_every_throw_and_exited_cleanly(viewed):
    assert viewed.viewer_code == 0, (viewed.out / "viewer.log").read_text()[-3000:]
    assert len(viewed.ends) == THROWS
    assert _analytics_dirs(viewed.out / "home") == []


@pytest.mark.parametrize("which", ["offline", "live"])
def test_rerun_verifies_the_files(viewed, offline_rrd, which):
    path = offline_rrd if which == "offline" else viewed.live_rrd
    verified = _rrd("verify", str(path))
    assert verified.returncode == 0, verified.stderr
    stats = _rrd("stats", str(path))
    assert stats.returncode == 0, stats.stderr
    assert "chunks" in (stats.stdout + stats.stderr).lower()


def test_the_offline_view_holds_one_of_everything_per_frame(viewed, offline_rrd):
    messages = _recorded(viewed.mcap)
    images = Counter(m.camera_id for m in messages if isinstance(m, protocol.Image))
    states = [m for m in messages if isinstance(m, protocol.RobotState)]
    ends = [m for m in messages if isinstance(m, protocol.ThrowEvent) and m.event == "end"]
    frames = sum(e.frames for e in ends)
    assert dict(images) == {"cam2": frames, "cam3": frames}  # the world lost no frame here
    assert len(states) == frames
    rows = _rows(offline_rrd)
    for cam in ("cam2", "cam3"):
        assert rows[(f"/world/{cam}/image", "Image:buffer")] == frames
        assert rows[(f"/world/{cam}/image/true_ball", "Boxes2D:centers")] == frames
        assert rows[(f"/world/{cam}", "Pinhole:image_from_camera")] == 1
    # One joint state per frame: the six joints' transforms, the six angles, the TCP.
    assert rows[("/world/arm/joints", "Transform3D:child_frame")] == 6 * frames
    for name in robot.JOINT_NAMES:
        assert rows[(f"/plots/joint_angle/{name}", "Scalars:scalars")] == frames
    assert rows[("/world/throw/tcp_track", "LineStrips3D:strips")] == frames
    assert rows[("/world/throw/ball", "Points3D:positions")] == frames
    assert rows[("/log/verdict", "TextLog:text")] == THROWS
    verdicts = [texts[0] for _, texts in _column(offline_rrd, "/log/verdict", "TextLog:text")]
    assert [v.split(":")[0] for v in verdicts] == [f"throw {e.throw_id}" for e in ends]
    for text, end in zip(verdicts, ends):
        assert ("CAUGHT" in text) == end.caught
    traces = [m for m in messages if isinstance(m, protocol.ControllerTrace)]
    assert len(traces) == frames  # the controller answered every frame pair, and the recorder heard it
    for end in ends:
        predicted = sum(t.grasp_world is not None for t in traces if t.throw_id == end.throw_id)
        assert predicted >= 5
        assert rows[(f"/plots/prediction_error_mm/throw_{end.throw_id}", "Scalars:scalars")] == predicted
    assert rows[("/world/throw/path_ahead", "LineStrips3D:strips")] == sum(t.estimate is not None for t in traces)
    for stage in ("segmentation", "triangulation", "identification", "prediction", "ik", "frame_pair"):
        assert rows[(f"/plots/stage_ms/{stage}", "Scalars:scalars")] == frames
    for cam in ("cam2", "cam3"):
        assert rows[(f"/world/{cam}/image/detected", "Points2D:positions")] == frames
    timelines = set().union(*(chunk.timeline_names for chunk in _chunks(offline_rrd)))
    assert timelines == set(TEMPORAL)
    reader = rr.chunk.RrdReader(offline_rrd)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1


def test_the_live_view_collected_every_frame_the_recording_holds(viewed, offline_rrd):
    live, offline = _rows(viewed.live_rrd), _rows(offline_rrd)
    temporal = {
        key for key in offline if key[0].startswith(("/world/cam2/image", "/world/cam3/image", "/plots", "/log"))
    }
    temporal |= {key for key in offline if key[0].startswith(("/world/arm/joints", "/world/throw"))}
    assert temporal
    assert {key: live[key] for key in temporal} == {key: offline[key] for key in temporal}


def test_the_viewer_changes_no_catch(viewed, tmp_path_factory):
    unviewed = _run(tmp_path_factory.mktemp("unviewed"), viewer=False)
    assert len(viewed.commands) >= THROWS * 10
    assert unviewed.ends == viewed.ends  # bit for bit: verdicts, misses, crossings
    assert unviewed.commands == viewed.commands


def test_the_arm_drawn_puts_its_tcp_where_the_world_has_it(viewed, offline_rrd):
    """Rerun's own URDF joint transforms, as logged, composed from the world frame to the TCP,
    against the TCP the world (PyBullet) reported in the same RobotState."""
    static: dict[str, tuple[str, np.ndarray]] = {}
    for entity in ("/world/arm/tf_static", "/world/arm/mount"):
        for chunk in _chunks(offline_rrd):
            if chunk.entity_path == entity:
                static.update(_transforms(chunk.to_record_batch()))
    moving: dict[int, dict[str, tuple[str, np.ndarray]]] = defaultdict(dict)
    for chunk in _chunks(offline_rrd):
        if chunk.entity_path == "/world/arm/joints":
            batch = chunk.to_record_batch()
            times = batch.column("run_time").cast("int64").to_pylist()
            for t_ns, (child, link) in zip(times, _transforms(batch, keep_order=True)):
                moving[t_ns][child] = link
    tcp_track = _column(offline_rrd, "/world/throw/tcp_track", "LineStrips3D:strips")
    assert len(tcp_track) == len(moving)
    for t_s, strips in tcp_track:
        frames = {**static, **moving[round(t_s * 1e9)]}
        T, frame = np.eye(4), ARM_FRAME_PREFIX + robot.TCP_LINK
        while frame in frames:
            parent, link = frames[frame]
            T, frame = link @ T, parent
        assert frame == "tf#/world"
        np.testing.assert_allclose(T[:3, 3], strips[0][-1], atol=2e-5)  # float32 on the wire


def test_the_true_ball_is_drawn_on_the_ball_in_each_image(viewed, offline_rrd):
    """The overlay against the image it is drawn on: the green pixels' centroid in the world's
    own rendering, where the ball is whole and large enough to have a centroid."""
    messages = _recorded(viewed.mcap)
    images = {(m.camera_id, m.throw_id, m.frame): m for m in messages if isinstance(m, protocol.Image)}
    truths = [m for m in messages if isinstance(m, protocol.GroundTruth)]
    errors = []
    for cam in ("cam2", "cam3"):
        boxes = _column(offline_rrd, f"/world/{cam}/image/true_ball", "Boxes2D:centers")
        assert len(boxes) == len(truths)
        for truth, (_, centers) in zip(truths, boxes):
            pixels = images[(cam, truth.throw_id, truth.frame)].pixels().astype(int)
            r, g, b = pixels[..., 0], pixels[..., 1], pixels[..., 2]
            rows, cols = np.nonzero((g > r + 60) & (g > b + 60))
            if rows.size < 20 or truth.frame > 8:  # too small, or the gripper may cover it
                continue
            centroid = np.array([cols.mean(), rows.mean()])
            errors.append(np.linalg.norm(np.asarray(centers[0]) - 0.5 - centroid))
    assert len(errors) >= 10
    assert np.median(errors) < 0.3, errors  # 0.5 px off if the pixel-centre offset were wrong


def test_a_cut_recording_is_viewed_up_to_the_cut(viewed, tmp_path):
    data = viewed.mcap.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    rec = open_recording(ViewOutput(display=Display.NONE, save_path=tmp_path / "cut.rrd"), name="cut")
    try:
        scene = log_recording(cut, rec)
    finally:
        close_recording(rec)
    whole = Counter(type(m).__name__ for m in _recorded(viewed.mcap))
    assert 0 < scene.counts["Image"] < whole["Image"]
    assert _rrd("verify", str(tmp_path / "cut.rrd")).returncode == 0


def test_a_file_that_is_no_recording_fails_clearly(tmp_path, capsys):
    bogus = tmp_path / "bogus.mcap"
    bogus.write_bytes(b"not an mcap file at all")
    settings = ViewSettings(ViewOutput(display=Display.NONE, save_path=tmp_path / "b.rrd"), source=bogus)
    assert cli.run_view(settings) == 1
    assert "not an MCAP file" in capsys.readouterr().err


@pytest.mark.parametrize("which", ["thesis", "real"])
def test_the_path_ahead_starts_at_the_ball(viewed, offline_rrd, real_rrd, which):
    """The identified path drawn from each trace against the true ball at that frame: thesis eq.
    1-3 from release, and the drag estimator's path from its first observation."""
    path = offline_rrd if which == "thesis" else real_rrd
    ball = dict(_column(path, "/world/throw/ball", "Points3D:positions"))
    starts = _column(path, "/world/throw/path_ahead", "LineStrips3D:strips")
    gaps = [np.linalg.norm(np.subtract(strips[0][0], ball[t][0])) for t, strips in starts]
    assert len(gaps) >= 20
    assert np.median(gaps) < 0.003, np.median(gaps)


@pytest.fixture(scope="module")
def real_rrd(tmp_path_factory) -> Path:
    """The real cell (drag, latency, moving fingers) with the drag-aware catcher, viewed live."""
    out = tmp_path_factory.mktemp("real")
    ep = endpoint(free_port())
    args = ["--world", WORLD, "--throws", str(THROWS), "--seed", "1", "--clock", "lockstep", "--profile", "real"]
    world = start_module("world_server", *args, "--listen", ep, log_path=out / "world.log")
    controller = None
    try:
        with zenoh.open(transport.zenoh_config(connect=[ep], listen=[endpoint(free_port())])) as session:
            output = ViewOutput(display=Display.NONE, save_path=out / "real.rrd")
            with LiveView(session, WORLD, output) as view:
                assert wait_until(lambda: transport.is_alive(session, WORLD, keys.ROLE_WORLD), 30), "no world"
                controller = start_module(
                    "vision_controller",
                    *("--profile", "real", "--world", WORLD, "--connect", ep),
                    log_path=out / "controller.log",
                )
                assert view.wait_for_throws(THROWS, threading.Event(), timeout_s=120), "the run stalled"
                time.sleep(DRAIN_S)
            assert view.failed is None
    finally:
        for proc in (world, controller):
            if proc is not None:
                stop_process(proc)
    return out / "real.rrd"


def test_the_real_cells_gripper_is_drawn_closing_and_its_catch_uncertainty_shown(real_rrd):
    rows = _rows(real_rrd)
    frames = rows[("/world/throw/ball", "Points3D:positions")]
    assert rows[("/world/arm/joints", "Transform3D:child_frame")] == 8 * frames  # six joints, two fingers
    closed = _column(real_rrd, "/plots/gripper_closed", "Scalars:scalars")
    assert len(closed) == frames
    t_most, (most,) = max(closed, key=lambda tv: tv[1][0])
    assert most > 0.1  # the fingers started to close on a ball
    fingers = {}
    for chunk in _chunks(real_rrd):
        if chunk.entity_path == "/world/arm/joints":
            batch = chunk.to_record_batch()
            times = batch.column("run_time").cast("int64").to_pylist()
            for t_ns, (child, (_, T)) in zip(times, _transforms(batch, keep_order=True)):
                fingers[(t_ns, child)] = T
    T = fingers[(round(t_most * 1e9), ARM_FRAME_PREFIX + robot.FINGER_LINKS[0])]
    assert T[1, 3] == pytest.approx(robot.FINGER_OPEN_Y_M - most * robot.FINGER_STROKE_M, abs=1e-6)
    assert rows[("/world/throw/grasp_sigma", "Ellipsoids3D:centers")] > 0
