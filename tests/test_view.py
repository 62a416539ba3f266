"""The Rerun view of a run (harness.view): the path math against independent references, a real
2-throw lockstep run viewed live (a viewer process, saving to .rrd) and recorded (MCAP, then
viewed offline), both files checked with Rerun's own tools and read back through its API, and
the same run made without a viewer to show the viewer changes nothing.

Every test runs with HOME and the XDG directories in a temporary folder and without ``CI`` in
the environment, so the view's own analytics switch is what keeps Rerun quiet: no test may
leave an analytics directory behind (Rerun creates one as soon as its pipeline starts).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pytest
import zenoh
from conftest import REPO, endpoint, free_port, start_module, stop_process, wait_until
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

rr = pytest.importorskip("rerun")

import protocol  # noqa: E402
from harness.mcap import Recorder, read_messages  # noqa: E402
from harness.net.observer import observer_config  # noqa: E402
from harness.view import cli, trajectory  # noqa: E402
from harness.view.cell import ARM_FRAME_PREFIX  # noqa: E402
from harness.view.live import DRAIN_S, LiveView  # noqa: E402
from harness.view.offline import log_recording, main_offline  # noqa: E402
from harness.view.output import ANALYTICS_OFF, close_recording, open_recording, stop_web_viewer  # noqa: E402
from harness.view.scene import Scene  # noqa: E402
from harness.view.settings import Display, ViewOutput, ViewSettings, web_viewer_url  # noqa: E402
from protocol import keys, transport  # noqa: E402
from world_server import robot  # noqa: E402
from world_server.layout import BALL_RADIUS_M, GRAVITY_M_S2  # noqa: E402
from world_server.throws import generate_throws, position, velocity  # noqa: E402

WORLD = "view"
THROWS = 2
WORLD_ARGS = ["--throws", str(THROWS), "--seed", "3", "--clock", "lockstep"]
RERUN = str(Path(sys.executable).with_name("rerun"))
TEMPORAL = ("run_time", "sim_time", "frame")


def _quiet_env(home: Path) -> dict[str, str]:
    """The environment of a process the tests start: its own HOME, no CI (the view must set it)."""
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env.update(HOME=str(home), XDG_CONFIG_HOME=str(home / ".config"), XDG_DATA_HOME=str(home / ".local/share"))
    return env


def _analytics_dirs(home: Path) -> list[Path]:
    return sorted(home.rglob("analytics*"))


@pytest.fixture(autouse=True)
def quiet_home(tmp_path, monkeypatch):
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.delenv("CI", raising=False)  # the view must switch analytics off itself
    for name, value in _quiet_env(home).items():
        monkeypatch.setenv(name, value)
    yield home
    assert _analytics_dirs(home) == [], "Rerun started its analytics pipeline"


# -- the path ahead -----------------------------------------------------------------------------


def _estimate(throw) -> np.ndarray:
    return np.array([throw.x0, throw.y0, throw.z0, throw.v0, throw.theta, throw.phi])


def test_the_vacuum_path_is_the_worlds_throw():
    t_s = np.linspace(0.0, 0.7, 71)
    for throw in generate_throws(50, seed=11):
        np.testing.assert_allclose(trajectory.positions(_estimate(throw), t_s), position(throw, t_s), atol=1e-12)


def test_the_drag_path_agrees_with_an_independent_ode_solver():
    k = 0.014  # 1/m, the real cell's nominal ball
    t_s = np.array([0.0, 0.013, 0.2, 0.2, 0.41, 0.6])  # uneven, with a repeat
    for throw in generate_throws(10, seed=12):
        p0, v0 = trajectory.release_state(_estimate(throw))

        def rhs(_, y):
            v = y[3:]
            return np.concatenate([v, [0.0, 0.0, -GRAVITY_M_S2] - k * np.linalg.norm(v) * v])

        times, back = np.unique(t_s, return_inverse=True)  # the solver wants strictly increasing times
        ref = solve_ivp(rhs, (0.0, t_s[-1]), np.concatenate([p0, v0]), t_eval=times, rtol=1e-11, atol=1e-12)
        expected = ref.y[:3].T[back]
        np.testing.assert_allclose(trajectory.positions(_estimate(throw), t_s, drag_k_per_m=k), expected, atol=1e-9)
        # Drag shortens the throw by centimetres, so the check above is not one of vacuum.
        assert np.linalg.norm(expected[-1] - position(throw, t_s[-1])) > 0.01


def test_a_drag_estimate_is_drawn_along_the_controllers_own_flight():
    """The drag estimator states its throw at its first observation (``t0_s``), in eq. 1-3's
    symbols; its own integrator (vision_controller.flight) from that state is the reference."""
    from vision_controller.flight import integrate

    rng = np.random.default_rng(14)
    for throw in generate_throws(10, seed=14):
        t0_s, k = rng.uniform(0.02, 0.12), rng.uniform(0.005, 0.03)
        p0, v0 = position(throw, t0_s), velocity(throw, t0_s)
        horizontal = np.hypot(v0[0], v0[1])
        estimate = [*p0, np.linalg.norm(v0), np.arctan2(v0[2], horizontal), np.arctan2(-v0[0], -v0[1])]
        t_s = np.linspace(t0_s, t0_s + 0.5, 11)
        reference = integrate([*p0, *v0, k], t0_s, t_s[-1], step_s=1e-3).at(t_s)[0]
        drawn = trajectory.positions(np.array(estimate), t_s, t0_s=t0_s, drag_k_per_m=k)
        np.testing.assert_allclose(drawn, reference, atol=1e-7)


def test_the_path_ahead_ends_at_the_grasp_or_at_the_floor():
    throw = generate_throws(1, seed=13)[0]
    path = trajectory.path_ahead(_estimate(throw), 0.1, t_to_s=0.45)
    np.testing.assert_allclose(path[0], position(throw, 0.1), atol=1e-12)
    np.testing.assert_allclose(path[-1], position(throw, 0.45), atol=1e-12)
    assert np.all(np.linalg.norm(np.diff(path, axis=0), axis=1) < 0.2)
    falling = trajectory.path_ahead(_estimate(throw), 0.1, horizon_s=5.0)
    assert falling[-1, 2] < BALL_RADIUS_M < falling[-2, 2]


@pytest.mark.parametrize(
    "estimate, t_s, kwargs, message",
    [
        (np.zeros(5), [0.0], {}, r"estimate: expected shape \(6,\)"),
        (np.zeros(6), [[0.0]], {}, r"t_s: expected shape \(N,\)"),
        (np.zeros(6), [0.2, 0.1], {}, "t_s: expected non-decreasing times"),
        (np.zeros(6), [-0.1, 0.1], {"drag_k_per_m": 0.01}, "the drag model starts at t0 = 0.000 s"),
    ],
)
def test_bad_paths_are_refused(estimate, t_s, kwargs, message):
    with pytest.raises(ValueError, match=message):
        trajectory.positions(estimate, np.array(t_s), **kwargs)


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
                    "vision_controller", "--world", WORLD, "--connect", ep, log_path=out / "controller.log"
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


def _recorded(path: Path) -> list[protocol.Message]:
    with read_messages(path) as stream:
        return [r.message for r in stream]


def _chunks(path: Path):
    return list(rr.chunk.RrdReader(path).stream())


def _rows(path: Path) -> Counter:
    """Non-empty rows per (entity, component) of a recording's data."""
    rows: Counter = Counter()
    for chunk in _chunks(path):
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" in name:
                column = batch.column(name)
                rows[(chunk.entity_path, name)] += len(column) - column.null_count
    return rows


def _column(path: Path, entity: str, component: str) -> list[tuple[float, object]]:
    """``(run_time in s, batch)`` of every row of ``component`` at ``entity``, in time order."""
    values = []
    for chunk in _chunks(path):
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names:
            continue
        times = batch.column("run_time").cast("int64").to_pylist()
        for t_ns, value in zip(times, batch.column(component).to_pylist()):
            if value is not None:
                values.append((t_ns / 1e9, value))
    return sorted(values, key=lambda tv: tv[0])


def _rrd(*args: str) -> subprocess.CompletedProcess:
    """Rerun's command line; it too starts the analytics pipeline unless told not to."""
    env = {**os.environ, **ANALYTICS_OFF}
    return subprocess.run([RERUN, "rrd", *args], capture_output=True, text=True, timeout=120, env=env)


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


def _transforms(batch, keep_order: bool = False):
    """child frame -> (parent frame, 4x4) of the Transform3D rows of one record batch."""
    names = batch.schema.names
    rows = []
    for i in range(batch.num_rows):
        row = {n: batch.column(n)[i].as_py() for n in names if n.startswith("Transform3D:")}
        if not row.get("Transform3D:child_frame"):
            continue
        for j, child in enumerate(row["Transform3D:child_frame"]):
            T = np.eye(4)
            if row.get("Transform3D:translation"):
                T[:3, 3] = row["Transform3D:translation"][j]
            if row.get("Transform3D:quaternion"):
                T[:3, :3] = Rotation.from_quat(row["Transform3D:quaternion"][j]).as_matrix()
            if row.get("Transform3D:mat3x3"):
                T[:3, :3] = np.reshape(row["Transform3D:mat3x3"][j], (3, 3), order="F")
            rows.append((child, (row["Transform3D:parent_frame"][j], T)))
    return rows if keep_order else dict(rows)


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


def test_the_scene_logs_messages_without_zenoh_and_passes_over_commands(tmp_path):
    rec = open_recording(ViewOutput(display=Display.NONE, save_path=tmp_path / "s.rrd"), name="unit")
    scene = Scene(rec)
    scene.log_cell()
    params = dict(x0=0.0, y0=0.0, z0=1.0, v0=6.0, theta=0.3, phi=1.6)
    scene.log(protocol.ThrowEvent(throw_id=4, event="start", t_s=0.0, **params))
    scene.log(protocol.JointCommand(throw_id=4, frame=0, q_deg=robot.READY_Q_DEG))
    scene.log(protocol.ThrowEvent(throw_id=4, event="end", t_s=0.5, reason="ground", caught=False, frames=3, **params))
    close_recording(rec)
    assert scene.counts == {"ThrowEvent": 2} and scene.skipped == 1
    verdicts = [texts[0] for _, texts in _column(tmp_path / "s.rrd", "/log/verdict", "TextLog:text")]
    assert verdicts == ["throw 4: missed (ground)"]


def _state(**optional) -> protocol.RobotState:
    return protocol.RobotState(
        throw_id=0, frame=0, t_s=0.0, q_deg=robot.READY_Q_DEG, T_world_tool=np.eye(4), **optional
    )


@pytest.mark.parametrize("closed, y_m", [(0.0, robot.FINGER_OPEN_Y_M), (1.0, robot.FINGER_CLOSED_Y_M)])
def test_the_real_cells_fingers_move_between_their_datasheet_positions(tmp_path, closed, y_m):
    path = tmp_path / "g.rrd"
    rec = open_recording(ViewOutput(display=Display.NONE, save_path=path), name="gripper")
    scene = Scene(rec)
    scene.log_cell()
    scene.log(_state(gripper_closed=closed))
    close_recording(rec)
    fingers = {}
    for chunk in _chunks(path):
        if chunk.entity_path == "/world/arm/joints":
            fingers.update(_transforms(chunk.to_record_batch()))
    for link, side in zip(robot.FINGER_LINKS, (1.0, -1.0)):
        parent, T = fingers[ARM_FRAME_PREFIX + link]
        assert parent == ARM_FRAME_PREFIX + robot.GRIPPER_LINK
        # The finger frame sits on its inner face, at the TCP along tool0 z.
        np.testing.assert_allclose(T[:3, 3], [0.0, side * y_m, robot.TOOL_LENGTH_M], atol=1e-6)


def test_the_thesis_gripper_has_no_moving_fingers(tmp_path):
    path = tmp_path / "t.rrd"
    rec = open_recording(ViewOutput(display=Display.NONE, save_path=path), name="thesis gripper")
    scene = Scene(rec)
    scene.log_cell()
    scene.log(_state())
    close_recording(rec)
    moving = {
        child
        for chunk in _chunks(path)
        if chunk.entity_path == "/world/arm/joints"
        for child in _transforms(chunk.to_record_batch())
    }
    assert moving == {ARM_FRAME_PREFIX + f"link_{j}" for j in range(1, 7)}


def test_a_drag_trace_is_drawn_from_the_throws_first_observation(tmp_path):
    from vision_controller.flight import integrate

    throw, k, dt = generate_throws(1, seed=15)[0], 0.014, 1.0 / 30.0
    first = 2  # the controller found the ball from frame 2 on
    p0, v0 = position(throw, first * dt), velocity(throw, first * dt)
    estimate = [*p0, np.linalg.norm(v0), np.arctan2(v0[2], np.hypot(v0[0], v0[1])), np.arctan2(-v0[0], -v0[1])]
    path = tmp_path / "drag.rrd"
    rec = open_recording(ViewOutput(display=Display.NONE, save_path=path), name="drag")
    scene = Scene(rec)
    scene.log_cell()
    for frame in range(7):
        seen = frame >= first
        scene.log(
            protocol.ControllerTrace(
                throw_id=0,
                frame=frame,
                t_s=frame * dt,
                samples=max(0, frame - first + 1),
                status="predicted" if frame == 6 else "collecting samples",
                stage_ms=np.zeros(6),
                uv_cam2=np.array([100.0, 100.0]) if seen else None,
                estimate=np.array(estimate) if frame == 6 else None,
                drag_k_per_m=k if frame == 6 else None,
            )
        )
    close_recording(rec)
    (_, strips), *_ = reversed(_column(path, "/world/throw/path_ahead", "LineStrips3D:strips"))
    expected = integrate([*p0, *v0, k], first * dt, 6 * dt, step_s=1e-3).at([6 * dt])[0][0]
    np.testing.assert_allclose(strips[0][0], expected, atol=1e-5)  # float32 on the wire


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
                    *("--world", WORLD, "--connect", ep, "--estimator", "drag", "--planner", "intercept"),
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
