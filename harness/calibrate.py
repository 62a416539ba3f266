"""``catchlab calibrate``: a calibration-task world and ``vision-controller calibrate`` on loopback, the
file they produce judged against the world's truth (docs/calibration.md, "catchlab calibrate")."""

from __future__ import annotations

import json
import logging
import os
import resource
import shutil
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh

import protocol
from protocol import keys, transport
from vision_controller.cameras.calibration_file import CalibrationFileError, CellCalibration, read_calibration

from .calibration_judge import CalibrationJudgement, judge_calibration
from .processes import RunFailed, loopback_endpoint, start_module, stop, tail

__all__ = ["CalibrateSettings", "CalibrationRun", "run_calibration"]

log = logging.getLogger("harness.calibrate")

_PROMPT_RETRY = "#retry_period_init_ms=20;retry_period_max_ms=100;retry_period_increase_factor=1"
_POLL_S = 0.1
_TRUTH_WAIT_S = 5.0  # after the session started, its true calibrations are on their way


@dataclass(frozen=True)
class CalibrateSettings:
    """One ``catchlab calibrate``: the cell (``cell_seed``), the run (``seed``), where the file goes,
    and the controller's plan (None: its defaults)."""

    out: Path
    cell_seed: int = 1
    seed: int = 1
    stops: int | None = None
    moves: int | None = None
    frames_per_stop: int | None = None
    board_views: int | None = None
    views_dir: Path | None = None
    world_id: str = "lab"
    log_dir: Path | None = None
    # The whole calibration, wall clock: a guard against a hung process, not a speed limit (a
    # calibration takes ~1.5 min on an idle 2-core machine and over 20 min at load 30).
    timeout_s: float = 1800.0
    world_args: tuple[str, ...] = ()
    controller_args: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        keys.check_chunk(self.world_id, "world id")
        if self.cell_seed < 0:
            raise ValueError(f"cell seed must be >= 0, got {self.cell_seed}")
        if not self.timeout_s > 0:
            raise ValueError(f"timeout must be positive, got {self.timeout_s!r}")

    def controller_options(self) -> list[str]:
        given = {
            "--stops": self.stops,
            "--moves": self.moves,
            "--frames-per-stop": self.frames_per_stop,
            "--board-views": self.board_views,
            "--views": self.views_dir,
        }
        return [part for flag, value in given.items() if value is not None for part in (flag, str(value))]

    def report_settings(self) -> dict:
        return {
            "cell_seed": self.cell_seed,
            "seed": self.seed,
            "stops": self.stops,
            "moves": self.moves,
            "frames_per_stop": self.frames_per_stop,
            "board_views": self.board_views,
            "world_args": list(self.world_args),
            "controller_args": list(self.controller_args),
        }


@dataclass(frozen=True, eq=False)
class CalibrationRun:
    """The measured calibration, its judgement, the controller's printed summary, the wall time, the
    CPU time both processes used, the machine's 1-minute load at the end (other work slows the
    wall time, not the CPU time) and the world's time per frame tick by stage (ms)."""

    calibration: CellCalibration
    judgement: CalibrationJudgement
    summary: str
    wall_s: float
    cpu_s: float
    load_1min: float
    world_ms_per_tick: dict[str, float]


def run_calibration(settings: CalibrateSettings, cancel: threading.Event | None = None) -> CalibrationRun:
    """Run the calibration on loopback and judge it.

    Raises ``RunFailed`` when a process fails or the run takes longer than ``settings.timeout_s``.
    The processes' logs go to ``settings.log_dir``; without one, to a temporary folder removed after
    a run that completed and kept, named in the error, after one that failed.
    """
    if settings.log_dir is not None:
        return _run(settings, Path(settings.log_dir), cancel)
    log_dir = Path(tempfile.mkdtemp(prefix="catchlab-calibrate-"))
    try:
        run = _run(settings, log_dir, cancel)
    except RunFailed as exc:
        raise RunFailed(f"{exc}\n(the processes' logs: {log_dir})") from exc
    shutil.rmtree(log_dir, ignore_errors=True)
    return run


def _run(settings: CalibrateSettings, log_dir: Path, cancel: threading.Event | None) -> CalibrationRun:
    log_dir.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    deadline = started + settings.timeout_s
    world_id, endpoint = settings.world_id, loopback_endpoint()
    world_log, controller_log = log_dir / "world.log", log_dir / "controller.log"
    world = start_module(
        "world_server",
        *("--task", "calibration", "--cameras", "real", "--world", world_id, "--listen", endpoint),
        *("--cell-seed", str(settings.cell_seed), "--seed", str(settings.seed), "--await-observer"),
        *("--controller-timeout", str(settings.timeout_s), "--stats-file", str(log_dir / "world-stats.json")),
        *settings.world_args,
        log_path=world_log,
    )
    processes = {"world server": (world, world_log)}
    truths: dict[str, protocol.TrueCalibration] = {}

    def on_truth(sample: zenoh.Sample) -> None:
        try:
            truth = protocol.decode(sample.payload.to_bytes(), expected=protocol.TrueCalibration)
        except protocol.ProtocolError as exc:
            log.warning("passed over a true calibration that does not decode: %s", exc)
            return
        if truth.world_id != world_id or str(sample.key_expr) != keys.true_calibration(world_id, truth.camera_id):
            log.warning(
                "passed over a true calibration of %s/%s on %s", truth.world_id, truth.camera_id, sample.key_expr
            )
            return
        truths[truth.camera_id] = truth

    try:
        to_world = endpoint + _PROMPT_RETRY
        controller = start_module(
            "vision_controller",
            *("calibrate", "--out", str(settings.out), "--world", world_id, "--connect", to_world, "--no-progress"),
            *settings.controller_options(),
            *settings.controller_args,
            log_path=controller_log,
        )
        processes["vision controller"] = (controller, controller_log)
        config = transport.zenoh_config(connect=[to_world])
        with zenoh.open(config) as session:
            with session.declare_subscriber(keys.true_calibrations(world_id), on_truth):
                _await_world(session, world_id, world, world_log, deadline)
                # Subscribed and linked: the world may start its session (and put its truth) once the
                # controller's token comes too.
                with session.liveliness().declare_token(keys.liveliness(world_id, keys.ROLE_OBSERVER)):
                    code = _wait(controller, deadline, cancel, processes)
                    if code != 0:
                        raise RunFailed(f"vision controller exited with code {code}:\n{tail(controller_log)}")
                    truth_deadline = time.monotonic() + _TRUTH_WAIT_S
                    while len(truths) < 2 and time.monotonic() < truth_deadline:
                        time.sleep(_POLL_S)
        code = _wait(world, deadline, cancel, {"world server": processes["world server"]})
        if code != 0:
            raise RunFailed(f"world server exited with code {code}:\n{tail(world_log)}")
    finally:
        for proc, _ in processes.values():
            stop(proc)
    wall_s = time.monotonic() - started
    used = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_s = (used.ru_utime - children.ru_utime) + (used.ru_stime - children.ru_stime)
    try:
        calibration = read_calibration(settings.out)
        judgement = judge_calibration(calibration, truths)
    except (CalibrationFileError, ValueError) as exc:
        raise RunFailed(f"cannot judge the calibration: {exc}") from exc
    return CalibrationRun(
        calibration,
        judgement,
        _summary(controller_log),
        wall_s,
        cpu_s,
        os.getloadavg()[0],
        _world_ms_per_tick(log_dir / "world-stats.json"),
    )


def _world_ms_per_tick(path: Path) -> dict[str, float]:
    """The world's mean time per frame tick by stage (physics, render, publish, wait), ms; empty if
    it wrote no timing."""
    try:
        stages = json.loads(path.read_text())["stages"]
        return {name: 1e3 * s / max(stages["ticks"], 1) for name, s in stages["seconds"].items()}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        log.warning("no world timing from %s: %s", path, exc)
        return {}


def _await_world(session: zenoh.Session, world_id: str, world: subprocess.Popen, world_log: Path, deadline: float):
    present = threading.Event()

    def on_token(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            present.set()

    key = keys.liveliness(world_id, keys.ROLE_WORLD)
    with session.liveliness().declare_subscriber(key, on_token, history=True):
        while not present.wait(_POLL_S):
            if world.poll() is not None:
                raise RunFailed(f"world server exited with code {world.returncode}:\n{tail(world_log)}")
            if time.monotonic() > deadline:
                raise RunFailed("world server did not come up")


def _wait(proc: subprocess.Popen, deadline: float, cancel: threading.Event | None, processes: dict) -> int:
    """Wait for ``proc`` to exit; RunFailed if another of ``processes`` fails, on cancel or past the deadline."""
    while True:
        try:
            return proc.wait(_POLL_S)
        except subprocess.TimeoutExpired:
            pass
        if cancel is not None and cancel.is_set():
            raise RunFailed("stopped")
        if time.monotonic() > deadline:
            raise RunFailed("the calibration did not finish in time")
        for name, (other, log_path) in processes.items():
            if other is not proc and other.poll() is not None and other.returncode != 0:
                raise RunFailed(f"{name} exited with code {other.returncode}:\n{tail(log_path)}")


def _summary(controller_log: Path) -> str:
    """The summary the controller printed (its stdout lines, not its log records)."""
    lines = Path(controller_log).read_text(errors="replace").splitlines()
    printed = [line for line in lines if not line[:4].isdigit()]  # log records start with the date
    return "\n".join(line for line in printed if "pybullet build time" not in line)
