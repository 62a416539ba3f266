"""``python -m world_server`` / ``world-server``: the simulated cell as a Zenoh process (the real cell by
default, ``--profile thesis`` for the thesis's lab)."""

from __future__ import annotations

import argparse
import logging
import math
import sys

import zenoh

from protocol import transport
from protocol.conventions import Clock
from world_server.cell.profile import DEFAULT_PROFILE, CellConfig, Profile
from world_server.cell.throws import WINDOWS, Window, generate_throws, load_throws
from world_server.imaging.noise import NoiseConfig
from world_server.node.camera_options import add_camera_arguments, cameras_from_args
from world_server.node.config import Task, WorldConfig
from world_server.node.disturbance_options import add_disturbance_arguments, disturbances_from_args
from world_server.node.server import run
from world_server.robot.interpolator import JointLimits

_SWITCH = {"on": True, "off": False}


def _parser() -> argparse.ArgumentParser:
    parser = transport.OneLineErrorParser(prog="world-server", description=__doc__)
    parser.add_argument(
        "--world",
        default=WorldConfig.world_id,
        help=f"world id, the namespace of every key (default: {WorldConfig.world_id})",
    )
    parser.add_argument(
        "--task",
        choices=[t.value for t in Task],
        default=WorldConfig.task.value,
        help="catch: serve throws; calibration: a ChArUco board per camera and the ball held in the gripper, "
        'for `vision-controller calibrate` (needs --cameras real; docs/protocol.md, "The calibration task") '
        f"(default: {WorldConfig.task.value})",
    )
    parser.add_argument(
        "--session-limit",
        type=float,
        default=WorldConfig.session_limit_s,
        metavar="S",
        help="the calibration task: end the session after this many seconds of simulated time "
        f"(default: {WorldConfig.session_limit_s:g})",
    )
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--throws", type=int, default=10, help="number of seeded throws (default: 10)")
    source.add_argument("--throws-file", help='JSON list of {"x0","y0","z0","v0","theta_deg","phi_deg"}')
    parser.add_argument(
        "--seed", type=int, default=WorldConfig.seed, help=f"seed of the throw generator (default: {WorldConfig.seed})"
    )
    parser.add_argument(
        "--throw-slice",
        metavar="START:STOP",
        help="serve only throws START..STOP-1 of the list, under their ids in it (noise and drag are seeded "
        "by throw id, so a slice's throws are the whole run's): one shard of a parallel run",
    )
    parser.add_argument("--clock", choices=[c.value for c in Clock], default=WorldConfig.clock.value)
    parser.add_argument(
        "--command-timeout",
        type=float,
        default=WorldConfig.command_timeout_s,
        metavar="S",
        help="lockstep: seconds to wait for the command answering a frame "
        f"(default: {WorldConfig.command_timeout_s:g})",
    )
    parser.add_argument(
        "--controller-timeout",
        type=float,
        default=WorldConfig.controller_timeout_s,
        metavar="S",
        help=f"seconds to wait for a controller to appear (default: {WorldConfig.controller_timeout_s:g})",
    )
    parser.add_argument(
        "--await-observer",
        action="store_true",
        help="begin the first throw only once an observer's liveliness token (catch/<world>/alive/observer)"
        " is there too, within --controller-timeout: a follower started alongside hears the whole run",
    )
    noise = parser.add_argument_group("measurement noise (thesis 7.6; the controller is not told)")
    noise.add_argument(
        "--centroid-noise",
        type=float,
        default=NoiseConfig.centroid_sigma_px,
        metavar="SIGMA_PX",
        help=f"Gaussian displacement of the ball in each image, pixels (default: {NoiseConfig.centroid_sigma_px:g})",
    )
    noise.add_argument(
        "--pixel-noise",
        type=float,
        default=NoiseConfig.pixel_sigma,
        metavar="SIGMA",
        help=f"Gaussian noise on every pixel value, 0..255 units (default: {NoiseConfig.pixel_sigma:g})",
    )
    noise.add_argument(
        "--drop-frames",
        type=float,
        default=NoiseConfig.drop_probability,
        metavar="P",
        help=f"probability that a camera frame is lost (default: {NoiseConfig.drop_probability:g})",
    )
    noise.add_argument("--noise-seed", type=int, default=None, help="seed of the noise (default: --seed)")
    cell = parser.add_argument_group(
        "the lab (docs/lab.md): --profile sets the defaults, each switch below overrides one part"
    )
    cell.add_argument(
        "--profile",
        choices=[p.value for p in Profile],
        default=DEFAULT_PROFILE.value,
        help="real: drag, latency, interpolator, gripper, extended window; thesis: the thesis's virtual lab "
        f"(default: {DEFAULT_PROFILE.value})",
    )
    cell.add_argument("--drag", choices=list(_SWITCH), help="quadratic air drag on the ball (real: on)")
    cell.add_argument(
        "--drag-spread",
        type=float,
        metavar="F",
        help=f"each throw's Cd uniform within this fraction of nominal (default: {CellConfig.drag_spread})",
    )
    cell.add_argument(
        "--latency-ms",
        type=float,
        metavar="L",
        help="frame capture to command effect, ms of simulated time (real: 60, thesis: 0)",
    )
    cell.add_argument(
        "--interpolator", choices=list(_SWITCH), help="jerk-limited ruckig motion instead of the speed clamp (real: on)"
    )
    cell.add_argument(
        "--joint-acc",
        metavar="A1,...,A6",
        help="interpolator acceleration limits, rad/s^2 (default: "
        + ",".join(f"{v:g}" for v in JointLimits.acceleration_rad_s2)
        + ")",
    )
    cell.add_argument(
        "--joint-jerk",
        metavar="J1,...,J6",
        help="interpolator jerk limits, rad/s^3 (default: 10 x the accelerations)",
    )
    cell.add_argument("--gripper", choices=list(_SWITCH), help="palm and fingers the ball collides with (real: on)")
    cell.add_argument(
        "--window",
        choices=[w.value for w in Window],
        help="catch window of generated throws (real: extended, thesis: standard)",
    )
    cell.add_argument(
        "--physics-hz",
        type=int,
        metavar="HZ",
        help="physics rate, a multiple of 30 (default: 960 with the gripper, else 240)",
    )
    add_camera_arguments(parser)
    add_disturbance_arguments(parser)
    parser.add_argument(
        "--stats-file", metavar="FILE.json", help="write the run's timing there at the end (per-stage, realtime)"
    )
    parser.add_argument("--log-level", type=str.upper, choices=transport.LOG_LEVELS, default="INFO")
    transport.add_zenoh_arguments(parser, default_listen=[transport.DEFAULT_ENDPOINT], default_connect=None)
    return parser


def _six_positive(option: str, text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"{option} must be 6 comma-separated numbers, got {text!r}") from None
    if len(values) != 6 or not all(math.isfinite(v) and v > 0 for v in values):
        raise ValueError(f"{option} must be 6 finite numbers > 0, got {text!r}")
    return values


def cell_from_args(args: argparse.Namespace) -> CellConfig:
    """The lab's configuration: the profile's defaults, then each switch given. ValueError (the
    option's or ``CellConfig``'s) says what is wrong."""
    overrides = {}
    for name in ("drag", "interpolator", "gripper"):
        if getattr(args, name) is not None:
            overrides[name] = _SWITCH[getattr(args, name)]
    if args.drag_spread is not None:
        overrides["drag_spread"] = args.drag_spread
    if args.latency_ms is not None:
        overrides["latency_s"] = args.latency_ms / 1e3
    if args.joint_acc is not None or args.joint_jerk is not None:
        acc = JointLimits.acceleration_rad_s2
        if args.joint_acc is not None:
            acc = _six_positive("--joint-acc", args.joint_acc)
        jerk = tuple(10.0 * a for a in acc)
        if args.joint_jerk is not None:
            jerk = _six_positive("--joint-jerk", args.joint_jerk)
        overrides["limits"] = JointLimits(acceleration_rad_s2=acc, jerk_rad_s3=jerk)
    if args.window is not None:
        overrides["window"] = Window(args.window)
    if args.physics_hz is not None:
        overrides["physics_hz"] = args.physics_hz
    return CellConfig.for_profile(Profile(args.profile), **overrides)


def _throw_slice(text: str | None, count: int) -> tuple[int, int]:
    """(start, stop) of ``--throw-slice START:STOP`` within ``count`` throws (all without one)."""
    if text is None:
        return 0, count
    start, sep, stop = text.partition(":")
    try:
        start, stop = int(start), int(stop)
    except ValueError:
        raise ValueError(f"--throw-slice must be START:STOP (two integers), got {text!r}") from None
    if not sep or not 0 <= start < stop <= count:
        raise ValueError(f"--throw-slice must satisfy 0 <= START < STOP <= {count} (the throws), got {text!r}")
    return start, stop


def cli(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        for option, value in (("--throws", args.throws), ("--seed", args.seed), ("--noise-seed", args.noise_seed)):
            if value is not None and value < 0:
                raise ValueError(f"{option} must be >= 0, got {value}")
        cell = cell_from_args(args)
        cameras = cameras_from_args(args)
        if args.throws_file:
            throws = load_throws(args.throws_file)
        else:
            throws = generate_throws(args.throws, args.seed, WINDOWS[cell.window])
        first, end = _throw_slice(args.throw_slice, len(throws))
        zenoh_config = transport.config_from_args(args)
        config = WorldConfig(
            world_id=args.world,
            clock=Clock(args.clock),
            command_timeout_s=args.command_timeout,
            controller_timeout_s=args.controller_timeout,
            noise=NoiseConfig(
                centroid_sigma_px=args.centroid_noise,
                pixel_sigma=args.pixel_noise,
                drop_probability=args.drop_frames,
                seed=args.seed if args.noise_seed is None else args.noise_seed,
            ),
            cell=cell,
            cameras=cameras,
            seed=args.seed,
            first_throw_id=first,
            await_observer=args.await_observer,
            task=Task(args.task),
            session_limit_s=args.session_limit,
            disturbances=disturbances_from_args(args),
        )
    except ValueError as exc:
        print(f"world-server: {exc}", file=sys.stderr)
        return 2
    stop = transport.stop_on_signals()
    try:
        return run(zenoh_config, config, throws=throws[first:end], stop=stop, stats_path=args.stats_file)
    except zenoh.ZError as exc:  # e.g. the endpoint is taken or unreachable in client mode
        print(f"world-server: zenoh: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(cli())
