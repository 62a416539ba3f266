"""``vision-controller calibrate``: the cell's calibration over Zenoh against a calibration-task world:
board views in, the arm led through its stops and timing moves frame by frame, the file out
(docs/calibration.md, the procedure)."""

from __future__ import annotations

import datetime
import logging
import queue
import threading
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import zenoh
from tqdm import tqdm

import protocol
from protocol import keys
from protocol.checks import check_image_size, check_key_ids
from protocol.conventions import CAMERA_IDS
from protocol.fields import Rejection
from protocol.guard import Inbox, RateLimitedLog, Rejections
from vision_controller.arm.model import ArmModel
from vision_controller.cameras.calibration_file import write_calibration
from vision_controller.cameras.calibration_plan import plan_calibration
from vision_controller.cameras.calibration_solve import (
    BoardCalibration,
    CalibrationFailed,
    CellResult,
    calibrate_board,
    solve_calibration,
    timing_offsets,
)
from vision_controller.cameras.calibration_walk import CalibrationWalk, WalkSettings
from vision_controller.cameras.extrinsics import CameraModel
from vision_controller.node.calibration_client import fetch_calibration
from vision_controller.perception.target import detect_target

__all__ = ["CalibrateConfig", "CalibrateOutcome", "format_summary", "run_calibration"]

log = logging.getLogger("vision_controller.calibrate")

_INBOX = {protocol.Image: 64, protocol.RobotState: 4096, "presence": 4}
# A frame pair whose other image has not come this long after the first is answered without it
# (a lockstep world may wait for this answer before it publishes the next frame).
_PAIR_WAIT_S = 0.5
_VIEW_STOPS = 25  # --views: the images of every this-many-th stop


@dataclass(frozen=True)
class CalibrateConfig:
    """What ``vision-controller calibrate`` does: which world, the file, the plan and the walk."""

    out: Path
    world_id: str = "lab"
    views_dir: Path | None = None
    stops: int = 150
    moves: int = 12
    board_views: int | None = None  # use the first this many of each camera's views (None: all the world has)
    seed: int = 1
    walk: WalkSettings = WalkSettings()
    arm: ArmModel = ArmModel()
    search_px: float = 40.0  # half side of the square searched for the target around where it is expected
    timeout_s: float = 30.0  # for each reply of the world, and for its frames
    progress: bool = True

    def __post_init__(self) -> None:
        keys.check_chunk(self.world_id, "world id")
        if self.stops < 6 or self.moves < 2:
            raise ValueError(f"need at least 6 stops and 2 timing moves, got {self.stops} and {self.moves}")
        if self.board_views is not None and self.board_views < 3:
            raise ValueError(f"need at least 3 board views per camera, got {self.board_views}")
        if not (np.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise ValueError(f"timeout must be a finite number of s > 0, got {self.timeout_s}")


@dataclass(frozen=True, eq=False)
class CalibrateOutcome:
    """A finished calibration: its result, what the plan skipped, the frames by what they were spent
    on, how long the steps took (wall s) and the CPU time this process used."""

    result: CellResult
    stops_planned: int
    unseen: int
    unreachable: int
    given_up: int
    led: int
    frames: dict[str, int]
    wall_s: dict[str, float] = field(default_factory=dict)
    cpu_s: float = 0.0  # this process's


class _Failed(Exception):
    """The calibration cannot go on: the message says why; ``code`` is the exit code."""

    def __init__(self, message: str, code: int = 1) -> None:
        super().__init__(message)
        self.code = code


def _get_one(session: zenoh.Session, key: str, cls, timeout_s: float):
    """The first valid reply of type ``cls`` to a get on ``key``; _Failed naming what came instead."""
    errors = []
    for reply in session.get(key, timeout=timeout_s):
        if reply.ok is None:
            errors.append(reply.err.payload.to_string())
            continue
        try:
            return protocol.decode(reply.ok.payload.to_bytes(), expected=cls)
        except protocol.ProtocolError as exc:
            errors.append(str(exc))
    raise _Failed(f"no {cls.__name__} on {key} within {timeout_s:g} s" + (f": {'; '.join(errors)}" if errors else ""))


def _board(task: protocol.CalibrationTask) -> cv2.aruco.CharucoBoard:
    dictionary = getattr(cv2.aruco, task.board_dictionary, None)
    if not isinstance(dictionary, int):
        raise _Failed(f"the world's board uses {task.board_dictionary!r}, not an ArUco dictionary OpenCV knows")
    return cv2.aruco.CharucoBoard(
        (task.board_squares_x, task.board_squares_y),
        task.board_square_m,
        task.board_marker_m,
        cv2.aruco.getPredefinedDictionary(dictionary),
    )


def _nominal_cameras(infos: dict[str, protocol.CameraInfo], arm: ArmModel) -> dict[str, CameraModel]:
    """The drawing's cameras in the drawing's base frame, as the plan and the target search need them."""
    return {
        cam: CameraModel(np.asarray(info.K), np.zeros(5), arm.T_base_world @ np.asarray(info.T_world_camera))
        for cam, info in infos.items()
    }


def _write_png(path: Path, pixels: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(np.ascontiguousarray(pixels), cv2.COLOR_RGB2BGR))


class _Session:
    """The calibration session with the world: its messages in one ordered inbox, one command per frame out."""

    def __init__(self, session: zenoh.Session, config: CalibrateConfig, infos, rejections: Rejections) -> None:
        self.config, self.infos, self.rejections = config, infos, rejections
        self.inbox: Inbox = Inbox(_INBOX)
        w = config.world_id
        self._images = zenoh.KeyExpr(keys.camera_images(w))
        self._state_key = keys.robot_state(w)
        with ExitStack() as stack:
            self.publisher = stack.enter_context(
                session.declare_publisher(keys.robot_command(w), congestion_control=zenoh.CongestionControl.BLOCK)
            )
            stack.enter_context(
                session.declare_subscriber(keys.everything(w), self._on_sample, allowed_origin=zenoh.Locality.REMOTE)
            )
            stack.enter_context(
                session.liveliness().declare_subscriber(
                    keys.liveliness(w, keys.ROLE_WORLD), self._on_world_token, history=True
                )
            )
            # Declared last: the world starts the session once it sees the controller's token.
            stack.enter_context(session.liveliness().declare_token(keys.liveliness(w, keys.ROLE_CONTROLLER)))
            self._resources = stack.pop_all()

    def close(self) -> None:
        self._resources.close()

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = sample.key_expr
        if str(key) == self._state_key:
            cls = protocol.RobotState
        elif self._images.intersects(key):
            cls = protocol.Image
        else:
            return
        try:
            message = protocol.decode(sample.payload.to_bytes(), expected=cls)
            if cls is protocol.Image:
                check_key_ids(key, message)
                if message.camera_id not in self.infos:
                    raise protocol.ProtocolError(f"unknown camera {message.camera_id!r}", Rejection.UNKNOWN_CAMERA)
                check_image_size(message, self.infos[message.camera_id])
            if message.throw_id != 0:
                raise protocol.ProtocolError(
                    f"throw {message.throw_id}, the calibration session is throw 0", Rejection.THROW_ID
                )
        except protocol.ProtocolError as exc:
            self.rejections.reject(exc.kind, "rejected %s on %s: %s", cls.__name__, key, exc)
            return
        self.inbox.put(message, cls)

    def _on_world_token(self, sample: zenoh.Sample) -> None:
        self.inbox.put(sample.kind == zenoh.SampleKind.PUT, "presence")

    def command(self, frame: int, q_rad: np.ndarray) -> None:
        command = protocol.JointCommand(throw_id=0, frame=frame, q_deg=np.rad2deg(q_rad))
        self.publisher.put(protocol.encode(command))


def _know_delays(walk: CalibrationWalk, cameras, boards, config: CalibrateConfig, task) -> None:
    """Tell the walk each camera's delay as the timing moves show it through the board's lens and
    the drawing's pose (a camera without one keeps the walk's bound)."""
    early = {
        cam: CameraModel(boards[cam].intrinsics.K, boards[cam].intrinsics.dist, cameras[cam].T_base_camera)
        for cam in cameras
    }
    offsets = timing_offsets(walk.timing(), early, config.arm.geometry, task.target_tool_m)
    found = {cam: o.offset_s for cam, o in offsets.items() if o is not None}
    log.info("time offsets from the timing moves: %s", ", ".join(f"{cam} {1e3 * d:.1f} ms" for cam, d in found.items()))
    walk.know_delays({cam: d + config.walk.delay_margin_s for cam, d in found.items()})


def _walk(
    session: _Session,
    config: CalibrateConfig,
    task: protocol.CalibrationTask,
    cameras: dict[str, CameraModel],
    boards: dict[str, BoardCalibration],
    size: tuple[int, int],
    stop: threading.Event,
) -> tuple[CalibrationWalk, object]:
    """Lead the arm through the plan, answering every frame; the finished walk and its plan."""
    walk, plan = None, None
    pending: dict[int, dict[str, tuple[float, np.ndarray | None, np.ndarray]]] = {}
    first_seen: dict[int, float] = {}
    last_answered = -1
    bar = tqdm(total=config.stops + config.moves, desc="stops", unit="stop", disable=not config.progress, leave=False)
    world_seen = False
    last_message = time.monotonic()

    def answer(frame: int) -> None:
        nonlocal last_answered
        pair = pending.pop(frame)
        first_seen.pop(frame, None)
        before = len(walk.stops)
        timing_before = walk.timing_done
        walk.add_frame({cam: (t_s, uv) for cam, (t_s, uv, _) in pair.items()})
        if walk.timing_done and not timing_before:
            _know_delays(walk, cameras, boards, config, task)
        if config.views_dir is not None and len(walk.stops) > before and (before % _VIEW_STOPS == 0):
            for cam, (_, _, pixels) in pair.items():
                _write_png(config.views_dir / f"{cam}_stop_{before:03d}.png", pixels)
        session.command(frame, walk.target_q)
        last_answered = max(last_answered, frame)
        bar.n = walk.progress
        bar.refresh()

    try:
        while walk is None or not walk.done:
            if stop.is_set():
                raise _Failed("stopped")
            try:
                message = session.inbox.get(timeout=0.05)
            except queue.Empty:
                message = None
                if time.monotonic() - last_message > config.timeout_s:
                    raise _Failed(f"no frame from the world for {config.timeout_s:g} s") from None
            now = time.monotonic()
            if isinstance(message, bool):
                if message:
                    world_seen = True
                elif world_seen:
                    raise _Failed("the world went away during the calibration")
            elif isinstance(message, protocol.RobotState):
                last_message = now
                if walk is None:
                    plan = plan_calibration(
                        arm=config.arm,
                        cameras=cameras,
                        size=size,
                        p_tool_target=task.target_tool_m,
                        stops=config.stops,
                        moves=config.moves,
                        q_start=np.deg2rad(message.q_deg),
                        seed=config.seed,
                    )
                    if len(plan.q_stops) < 6 or len(plan.q_moves) < 3:
                        raise _Failed(
                            f"the plan found {len(plan.q_stops)} stops and {max(len(plan.q_moves) - 1, 0)} timing "
                            "moves the arm reaches and both cameras see: the nominal cameras miss the catch region"
                        )
                    walk = CalibrationWalk(
                        plan, arm=config.arm, cameras=cameras, p_tool_target=task.target_tool_m, settings=config.walk
                    )
                    bar.total = walk.total
                walk.add_state(message.t_s, np.deg2rad(message.q_deg))
            elif isinstance(message, protocol.Image):
                last_message = now
                if message.frame <= last_answered:
                    continue  # a pair already answered
                pixels = message.pixels()
                expected = None if walk is None else walk.expected_px(message.camera_id, message.t_s)
                found = None if expected is None else detect_target(pixels, expected, config.search_px)
                uv = None if found is None else found.uv
                pending.setdefault(message.frame, {})[message.camera_id] = (message.t_s, uv, pixels)
                first_seen.setdefault(message.frame, now)
            if walk is None:
                continue
            # Answer, in order, the pairs that are whole, lost a half (a newer frame came) or waited too long.
            for frame in sorted(pending):
                newest = max(pending)
                whole = len(pending[frame]) == len(CAMERA_IDS)
                if whole or frame < newest or now - first_seen[frame] > _PAIR_WAIT_S:
                    answer(frame)
                else:
                    break
    finally:
        bar.close()
    return walk, plan


def run_calibration(
    zenoh_config: zenoh.Config, config: CalibrateConfig, stop: threading.Event
) -> tuple[int, CalibrateOutcome | None]:
    """Calibrate the cell of world ``config.world_id`` and write ``config.out``; the exit code and,
    on success, the outcome (exit 2: the world does not serve the calibration task)."""
    rejections = Rejections(RateLimitedLog(log))
    wall: dict[str, float] = {}
    started = time.monotonic()
    with zenoh.open(zenoh_config) as session:
        try:
            infos = fetch_calibration(session, config.world_id, timeout_s=config.timeout_s, rejections=rejections)
            if infos is None:
                raise _Failed(f"no camera information from world {config.world_id!r} within {config.timeout_s:g} s", 2)
            tasks = {info.task or "catch" for info in infos.values()}
            if tasks != {"calibration"}:
                raise _Failed(
                    f"world {config.world_id!r} serves the {'/'.join(sorted(tasks))} task, not calibration "
                    "(start it with world-server --task calibration)",
                    2,
                )
            task = _get_one(session, keys.calibration_task(config.world_id), protocol.CalibrationTask, config.timeout_s)
            board = _board(task)
            views = task.board_views if config.board_views is None else min(config.board_views, task.board_views)
            info = infos[CAMERA_IDS[0]]
            size = (info.width, info.height)
            boards = {}
            bar = tqdm(total=len(CAMERA_IDS) * views, desc="board views", unit="view", disable=not config.progress)
            with bar:
                for cam in CAMERA_IDS:
                    images = []
                    for view in range(views):
                        key = keys.board_view(config.world_id, cam, view)
                        image = _get_one(session, key, protocol.Image, config.timeout_s)
                        images.append(image.pixels())
                        if config.views_dir is not None:
                            _write_png(config.views_dir / f"{cam}_board_{view:02d}.png", image.pixels())
                        bar.update()
                    boards[cam] = calibrate_board(images, board, size, K_guess=np.asarray(infos[cam].K))
            wall["board views"] = time.monotonic() - started
            cameras = _nominal_cameras(infos, config.arm)
            walk_started = time.monotonic()
            calibration_session = _Session(session, config, infos, rejections)
            try:
                walk, plan = _walk(calibration_session, config, task, cameras, boards, size, stop)
            finally:
                calibration_session.close()  # the world's session ends with the token
            wall["stops and moves"] = time.monotonic() - walk_started
        except (_Failed, CalibrationFailed) as exc:
            log.error("calibration failed: %s", exc)
            return getattr(exc, "code", 1), None
        finally:
            rejections.flush()
    solve_started = time.monotonic()
    date = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    try:
        result = solve_calibration(
            boards=boards,
            stops=walk.stops,
            timing=walk.timing(),
            geometry=config.arm.geometry,
            p_tool_target=task.target_tool_m,
            size=size,
            date=date,
        )
    except CalibrationFailed as exc:
        log.error("calibration failed: %s", exc)
        return 1, None
    wall["solve"] = time.monotonic() - solve_started
    write_calibration(config.out, result.calibration)
    log.info("calibration written to %s", config.out)
    if rejected := rejections.counts():
        log.info("rejected messages: %s", rejected)
    outcome = CalibrateOutcome(
        result,
        len(plan.q_stops),
        plan.unseen,
        plan.unreachable,
        walk.given_up,
        walk.led,
        dict(walk.frames),
        wall,
        time.process_time(),
    )
    return 0, outcome


def format_summary(outcome: CalibrateOutcome) -> str:
    """The calibration's summary for a person: per camera its figures, then the stops."""
    result = outcome.result
    lines = []
    for camera in result.calibration.cameras:
        cam = camera.camera_name
        model = camera.model()
        offset = result.time_offsets[cam]
        x, y, z = model.T_base_camera[:3, 3]
        lines.append(
            f"{cam}: {camera.views} board views, board RMS {camera.reprojection_rms_px:.3f} px, "
            f"stops RMS {result.extrinsics.rms_px[cam]:.3f} px over {result.stops_seen[cam]} stops"
        )
        lines.append(
            f"  f ({model.K[0, 0]:.2f}, {model.K[1, 1]:.2f}) px, c ({model.K[0, 2]:.2f}, {model.K[1, 2]:.2f}) px, "
            f"k1 {model.dist[0]:+.4f}, k2 {model.dist[1]:+.4f}"
        )
        lines.append(
            f"  T_base_camera position ({x:.4f}, {y:.4f}, {z:.4f}) m; "
            f"time offset {1e3 * offset.offset_s:.3f} +- {1e3 * offset.std_s:.3f} ms ({offset.frames} frames)"
        )
    target = result.extrinsics.p_flange_target
    lines.append(
        f"stops: {outcome.stops_planned} planned, "
        f"{outcome.stops_planned - outcome.given_up} used, {outcome.given_up} given up; drawn poses skipped: "
        f"{outcome.unseen} not in view, {outcome.unreachable} not reachable"
    )
    frames = outcome.frames
    lines.append(
        f"frames: {sum(frames.values())} answered; at the stops {frames['moving']} moving or settling, "
        f"{frames['waiting']} settled but perhaps exposed before, {frames['averaged']} averaged; "
        f"{frames['timing']} of timing moves; {outcome.led} stops left a frame early (the next commanded with their "
        "last frame on its way)"
    )
    lines.append(f"target on the tool: ({1e3 * target[0]:.2f}, {1e3 * target[1]:.2f}, {1e3 * target[2]:.2f}) mm")
    wall = ", ".join(f"{name} {s:.1f} s" for name, s in outcome.wall_s.items())
    lines.append(f"wall time: {wall}; the controller's CPU time {outcome.cpu_s:.1f} s")
    return "\n".join(lines)
