"""Controller time per frame pair, whole-image search against tracking, on the same frames in one run.

    .venv/bin/python benchmarks/controller.py [--throws 20] [--seed 1] [--passes 2] [--json out.json]
    .venv/bin/python benchmarks/controller.py --recording run.mcap [--estimator drag --planner intercept]
        [--calibration FILE] [--detector color|scene]

Frames: by default seeded throws rendered here by the world's own scene and cameras
(``world_server.lab.Lab``), every 30 Hz frame until the ball is 0.2 m past the catch plane; with
``--recording`` the image pairs of an MCAP recording (``catchlab run --record``) and its
calibration. The drag catcher of the real cell is timed on a recording of it::

    .venv/bin/catchlab run --profile real --estimator drag --planner intercept --throws 20 --record out/real.mcap
    .venv/bin/python benchmarks/controller.py --recording out/real.mcap --estimator drag --planner intercept

A run made with a calibration file (``catchlab run --calibration truth --log-dir L`` writes
``L/true-calibration.yaml``) is replayed with it given as ``--calibration``, as the live
controller caught with it. Each recorded frame pair is then planned with the loop latency its
trace says the live controller assumed (its robot's reports measure it), so on the first pass the
replay makes the live run's decisions: every command is compared with the recorded one (``recorded_commands_identical``;
later passes start from a drag prior the first pass taught, and differ).

Every frame pair goes through two ``CatchPlanner``s, one searching each image whole
(``PlannerConfig(tracking=None)``), one tracking, taking turns at going first. Each takes the
pair as the live controller does: it decodes its own copy of each encoded ``Image`` just before
searching it (untimed; the pixels are fresh in cache, as they are there), searches it at that
image's own stamp (free-running shutters stamp a pair's two images apart, and a calibration's
exposure times follow each camera's stamp), then plans the pair at the time the live controller
did (its trace's). Printed and
written as JSON: per stage (``STAGES``) the median and p99 in ms of both, the share of images
found in their window, whether every centroid and every command of the two is identical, and the
machine's load while it ran; beside the stages' wall-clock times, each frame pair's CPU time
(``frame_pair_cpu``), which holds better on a busy machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from collections import defaultdict
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import msgspec
import numpy as np

import protocol
from protocol.conventions import CAMERA_IDS, STAGES, projection
from vision_controller.__main__ import add_pipeline_arguments, pipeline_from_args
from vision_controller.cameras.calibration_file import read_calibration
from vision_controller.config import PlannerConfig, Profile
from vision_controller.node.calibration_client import rig_from
from vision_controller.pipeline import CatchPlanner, StereoRig


@dataclass(frozen=True)
class Pair:
    """One frame pair to replay: the time it is planned at (from a recording, the one the live
    controller's trace gives), its encoded ``Image`` per camera id in the order they came (each
    searched at its own stamp), and from a recording the loop latency the live controller assumed
    for it and the command it sent."""

    t_s: float
    images: dict[str, bytes]
    latency_s: float | None = None
    command: protocol.JointCommand | None = None


Frames = list[list[Pair]]  # per throw, its frame pairs in order


class StageTime(msgspec.Struct, forbid_unknown_fields=True):
    median_ms: float
    p99_ms: float
    samples: int


class Search(msgspec.Struct, forbid_unknown_fields=True):
    stages: dict[str, StageTime]
    windowed: int  # images whose ball was found in the tracking window
    images: int
    # The frame pair's CPU time (the thread's, decoding excluded): what holds on a loaded machine,
    # where the wall-clock stages also count the time other processes had the core.
    frame_pair_cpu: StageTime | None = None


class Machine(msgspec.Struct, forbid_unknown_fields=True):
    cpus: int
    processor: str
    python: str
    load_1min_before: float
    load_1min_after: float
    load_1min_max: float  # highest 1-minute load average sampled during the run


class Result(msgspec.Struct, forbid_unknown_fields=True):
    source: str
    estimator: str
    planner: str
    throws: int
    frame_pairs: int
    passes: int
    full: Search
    tracked: Search
    centroids_identical: bool
    commands_identical: bool
    # First pass, both planners: every replayed command the recorded one (None: none recorded).
    recorded_commands_identical: bool | None
    mismatches: list[str]
    machine: Machine


def rendered_throws(n: int, seed: int) -> tuple[StereoRig, Frames]:
    from world_server.cell.throws import generate_throws, position
    from world_server.lab import Lab

    throws: Frames = []
    with Lab() as lab:
        cameras = [lab.cameras[cam] for cam in CAMERA_IDS]
        rig = StereoRig(*CAMERA_IDS, *(projection(c.K, c.T_world_camera) for c in cameras))
        for throw_id, throw in enumerate(generate_throws(n, seed=seed)):
            frames = []
            for k in range(60):
                t_s = k / 30.0
                p_world = position(throw, t_s)
                if p_world[0] < -3.2 or p_world[2] < 0.0:
                    break
                lab.place_ball(p_world)
                images = {
                    cam: protocol.encode(
                        protocol.Image.from_pixels(
                            lab.render(cam), world_id="bench", camera_id=cam, throw_id=throw_id, frame=k, t_s=t_s
                        )
                    )
                    for cam in CAMERA_IDS
                }
                frames.append(Pair(t_s, images))
            throws.append(frames)
    return rig, throws


def recorded_throws(path: Path, calibration: Path | None = None, T_world_base=None) -> tuple[StereoRig, Frames]:
    try:
        from harness.mcap import read_messages
    except ImportError:  # before the recording package moved
        from harness.recording import read_messages

    infos: dict[str, protocol.CameraInfo] = {}
    pairs: dict[tuple[int, int], tuple[float, dict[str, bytes]]] = {}
    latency_s: dict[tuple[int, int], float | None] = {}
    decided_t_s: dict[tuple[int, int], float] = {}
    commands: dict[tuple[int, int], protocol.JointCommand] = {}
    with read_messages(path) as stream:
        for recorded in stream:
            message = recorded.message
            if isinstance(message, protocol.CameraInfo):
                infos[message.camera_id] = message
            elif isinstance(message, protocol.Image) and message.camera_id in CAMERA_IDS:
                pair = pairs.setdefault((message.throw_id, message.frame), (message.t_s, {}))
                pair[1][message.camera_id] = recorded.payload
            elif isinstance(message, protocol.ControllerTrace):
                latency_s[(message.throw_id, message.frame)] = message.latency_s
                decided_t_s[(message.throw_id, message.frame)] = message.t_s
            elif isinstance(message, protocol.JointCommand):
                commands[(message.throw_id, message.frame)] = message
    missing = [cam for cam in CAMERA_IDS if cam not in infos]
    if missing:
        raise SystemExit(f"{path}: no calibration (CameraInfo) for {', '.join(missing)}")
    if not pairs:
        raise SystemExit(f"{path}: no images")
    cell = None if calibration is None else read_calibration(calibration)
    rig = rig_from(infos, cell, T_world_base=T_world_base)
    by_throw: dict[int, list] = defaultdict(list)
    for key, (t_s, images) in sorted(pairs.items()):
        by_throw[key[0]].append(Pair(decided_t_s.get(key, t_s), images, latency_s.get(key), commands.get(key)))
    return rig, list(by_throw.values())


def _same_command(decision, command: protocol.JointCommand) -> bool:
    """Whether a replayed decision commands exactly what the recorded command did."""
    return (
        np.array_equal(decision.q_deg, command.q_deg)
        and decision.t_arrive_s == command.t_arrive_s
        and decision.t_close_s == command.t_close_s
    )


def _replay(planner: CatchPlanner, pair: Pair):
    """``pair`` through ``planner`` as the live controller answers it: each image decoded on
    receipt and searched at its own stamp (free-running shutters stamp the two cameras apart),
    in the order it came, then the pair planned at its decision time. Returns the decision and
    the thread's CPU seconds the pair took, decoding excluded."""
    found, cpu_s = {}, 0.0
    for cam, payload in pair.images.items():
        image = protocol.decode(payload, expected=protocol.Image)
        pixels = image.pixels()
        started = time.thread_time()
        found[cam] = planner.detect(cam, image.t_s, pixels)
        cpu_s += time.thread_time() - started
    started = time.thread_time()
    decision = planner.step_found(pair.t_s, found, latency_s=pair.latency_s)
    return decision, cpu_s + time.thread_time() - started


def _stage_time(seconds: list[float]) -> StageTime:
    return StageTime(1e3 * float(np.median(seconds)), 1e3 * float(np.percentile(seconds, 99)), len(seconds))


def _summary(timings: dict[str, list[float]], windowed: int, images: int) -> Search:
    stages = {stage: _stage_time(timings[stage]) for stage in STAGES if timings[stage]}
    return Search(stages, windowed, images, _stage_time(timings["cpu"]) if timings["cpu"] else None)


def measure(rig: StereoRig, throws: Frames, passes: int, config: PlannerConfig, source: str) -> Result:
    cv2.setNumThreads(1)  # as the controller process runs OpenCV
    load_before = os.getloadavg()[0]
    load_max = load_before
    planners = {"full": CatchPlanner(rig, replace(config, tracking=None)), "tracked": CatchPlanner(rig, config)}
    timings = {name: defaultdict(list) for name in planners}
    windowed = dict.fromkeys(planners, 0)
    images = 0
    mismatches: list[str] = []
    centroids_identical = commands_identical = True
    recorded = any(pair.command is not None for frames in throws for pair in frames)
    recorded_identical = True if recorded else None
    turn = 0
    for pass_index in range(passes):
        for throw_index, frames in enumerate(throws):
            for planner in planners.values():
                planner.reset()
            for frame, pair in enumerate(frames):
                order = ("full", "tracked") if turn % 2 == 0 else ("tracked", "full")
                turn += 1
                decisions = {}
                for name in order:
                    decisions[name], cpu_s = _replay(planners[name], pair)
                    timings[name]["cpu"].append(cpu_s)
                    for stage, seconds in planners[name].timings.items():
                        timings[name][stage].append(seconds)
                    windowed[name] += sum(decisions[name].window.values())
                images += len(pair.images)
                full, tracked = decisions["full"], decisions["tracked"]
                same_uv = full.uv.keys() == tracked.uv.keys() and all(
                    np.array_equal(full.uv[cam], tracked.uv[cam]) for cam in full.uv
                )
                same_command = full.status is tracked.status and np.array_equal(full.q_deg, tracked.q_deg)
                centroids_identical &= same_uv
                commands_identical &= same_command
                if not (same_uv and same_command) and len(mismatches) < 20:
                    mismatches.append(f"throw {throw_index} frame {frame}: uv {full.uv} vs {tracked.uv}")
                if pass_index == 0 and pair.command is not None:
                    as_recorded = all(_same_command(d, pair.command) for d in decisions.values())
                    recorded_identical &= as_recorded
                    if not as_recorded and len(mismatches) < 20:
                        mismatches.append(f"throw {throw_index} frame {frame}: not the recorded command")
            load_max = max(load_max, os.getloadavg()[0])
    return Result(
        source=source,
        estimator=config.estimator.value,
        planner=config.planner.value,
        throws=len(throws),
        frame_pairs=sum(len(frames) for frames in throws),
        passes=passes,
        full=_summary(timings["full"], windowed["full"], images),
        tracked=_summary(timings["tracked"], windowed["tracked"], images),
        centroids_identical=centroids_identical,
        commands_identical=commands_identical,
        recorded_commands_identical=recorded_identical,
        mismatches=mismatches,
        machine=Machine(
            cpus=os.cpu_count() or 0,
            processor=platform.processor() or platform.machine(),
            python=platform.python_version(),
            load_1min_before=load_before,
            load_1min_after=os.getloadavg()[0],
            load_1min_max=load_max,
        ),
    )


def print_result(result: Result) -> None:
    m = result.machine
    print(
        f"{result.source}, {result.estimator} + {result.planner}: {result.throws} throws,"
        f" {result.frame_pairs} frame pairs x {result.passes} passes;"
        f" {m.cpus} CPUs ({m.processor}), load (1 min) {m.load_1min_before:.2f} before,"
        f" {m.load_1min_max:.2f} at most, {m.load_1min_after:.2f} after"
    )
    print(f"{'stage':<15}{'full median':>12}{'p99':>10}{'tracked median':>16}{'p99':>10}{'median ratio':>14}")
    for stage in STAGES:
        f, t = result.full.stages.get(stage), result.tracked.stages.get(stage)
        if f is None or t is None:
            continue
        ratio = f.median_ms / t.median_ms if t.median_ms > 0 else float("nan")
        full, tracked = f"{f.median_ms:>9.3f} ms{f.p99_ms:>7.3f} ms", f"{t.median_ms:>13.3f} ms{t.p99_ms:>7.3f} ms"
        print(f"{stage:<15}{full}{tracked}{ratio:>13.2f}x")
    tracked = result.tracked
    f, t = result.full.frame_pair_cpu, tracked.frame_pair_cpu
    if f is not None and t is not None:
        full, cpu = f"{f.median_ms:>9.3f} ms{f.p99_ms:>7.3f} ms", f"{t.median_ms:>13.3f} ms{t.p99_ms:>7.3f} ms"
        print(f"{'frame pair CPU':<15}{full}{cpu}{f.median_ms / t.median_ms:>13.2f}x")
    share = tracked.windowed / max(tracked.images, 1)
    print(f"images found in their window: {tracked.windowed} of {tracked.images} ({share:.1%})")
    print(f"centroids identical: {result.centroids_identical}; commands identical: {result.commands_identical}")
    if result.recorded_commands_identical is not None:
        print(f"first pass's commands identical to the recording's: {result.recorded_commands_identical}")
    for line in result.mismatches:
        print(f"  mismatch: {line}")


def main(
    throws: int,
    seed: int,
    passes: int,
    recording: Path | None,
    json_path: Path | None,
    config: PlannerConfig,
    calibration: Path | None = None,
) -> int:
    if recording is None:
        rig, frames = rendered_throws(throws, seed)
        source = f"rendered, seed {seed}"
    else:
        rig, frames = recorded_throws(recording, calibration, config.arm.T_world_base)
        source = str(recording)
    result = measure(rig, frames, passes, config, source)
    print_result(result)
    if json_path is not None:
        json_path.write_bytes(msgspec.json.format(msgspec.json.encode(result)) + b"\n")
    identical = result.centroids_identical and result.commands_identical
    return 0 if identical and result.recorded_commands_identical is not False else 1


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--throws", type=int, default=20, help="seeded throws to render (default 20)")
    parser.add_argument("--seed", type=int, default=1, help="throw seed (default 1)")
    parser.add_argument("--passes", type=int, default=2, help="passes over the frames (default 2)")
    parser.add_argument("--recording", type=Path, help="replay this MCAP recording's frames instead")
    parser.add_argument(
        "--calibration",
        type=Path,
        metavar="FILE",
        help="with --recording: the calibration file the live controller caught with (catchlab run "
        "--calibration truth writes true-calibration.yaml in its --log-dir)",
    )
    parser.add_argument("--json", type=Path, help="write the figures here")
    # The thesis's lab by default: the frames rendered are its cameras' (docs/speed.md's figures).
    add_pipeline_arguments(parser, profile=Profile.THESIS)
    args = parser.parse_args()
    if args.throws < 1 or args.passes < 1:
        parser.error("--throws and --passes must be >= 1")
    if args.calibration is not None and args.recording is None:
        parser.error("--calibration needs --recording")
    try:
        planner_config = pipeline_from_args(args)
    except ValueError as exc:
        parser.error(str(exc))
    sys.exit(main(args.throws, args.seed, args.passes, args.recording, args.json, planner_config, args.calibration))
