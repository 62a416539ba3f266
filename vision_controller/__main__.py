"""``python -m vision_controller`` / ``vision-controller``: the catching controller as a Zenoh process;
``vision-controller calibrate --out cell.yaml`` calibrates the cell against a calibration-task world."""

from __future__ import annotations

import argparse
import dataclasses
import enum
import logging
import sys
from pathlib import Path

import zenoh

from protocol import transport
from vision_controller.cameras.calibration_walk import WalkSettings
from vision_controller.config import (
    REAL_CELL_THROW_PRIOR_BROADEN,
    REAL_CELL_THROWER,
    CatchAt,
    Detector,
    Estimator,
    Learning,
    Planner,
    PlannerConfig,
    Profile,
    Servo,
    catching_at,
    pipeline_for,
)
from vision_controller.estimation.throw_prior import throw_prior
from vision_controller.node.calibrate import CalibrateConfig, format_summary, run_calibration
from vision_controller.node.config import ControllerConfig
from vision_controller.node.controller import run

_THESIS, _REAL = pipeline_for(Profile.THESIS), pipeline_for(Profile.REAL)


def _add_choice(parser: argparse.ArgumentParser, flag: str, kind: type[enum.Enum], help: str, default: str) -> None:
    """An option choosing a member of ``kind`` by value, None (the profile's) unless given."""
    choices = [m.value for m in kind]
    parser.add_argument(flag, choices=choices, default=None, help=f"{help} (default: {default})")


def _profiles(value) -> str:
    """``value`` as the two profiles give it, for a help text."""
    thesis, real = value(_THESIS), value(_REAL)
    return f"{real} (real), {thesis} (thesis)" if thesis != real else f"{real}"


def _joint_angles(text: str) -> tuple[float, ...]:
    try:
        q = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 6 comma-separated angles in degrees, got {text!r}") from None
    if len(q) != 6:
        raise argparse.ArgumentTypeError(f"expected 6 comma-separated angles in degrees, got {len(q)}: {text!r}")
    return q


def add_pipeline_arguments(parser: argparse.ArgumentParser, profile: Profile = Profile.REAL) -> None:
    """The pipeline's options: ``--profile`` (default ``profile``) and the choices over it."""
    parser.add_argument(
        "--profile",
        choices=[p.value for p in Profile],
        default=profile.value,
        help="the cell served, and so every pipeline default below: real, the real cell and its catcher "
        f"(drag + intercept); thesis, the thesis's lab and pipeline (thesis + plane) (default: {profile.value})",
    )
    _add_choice(
        parser,
        "--detector",
        Detector,
        "how the ball is found in an image: color, the largest green blob (thesis 5.1); scene, the "
        "ball among the green things that move (a background per camera learns what stays), gated "
        "by its size and the track's prediction, its blur fitted",
        _profiles(lambda c: c.detector.value),
    )
    _add_choice(
        parser,
        "--servo",
        Servo,
        "open: believe the calibration and the arm's kinematics; closed: find the gripper's markers in "
        "both cameras, correct each camera's place online from them, and track and catch the ball in "
        "that corrected frame (needs the intercept planner and a world serving its markers)",
        _profiles(lambda c: c.servo.value),
    )
    _add_choice(
        parser,
        "--estimator",
        Estimator,
        "thesis: regression on triangulated samples (eq. 16); rays: the throw fitted "
        "to every image observation, one-camera frames included; drag: the throw in air (drag "
        "coefficient unknown) fitted robustly to every observation, with its covariance",
        _profiles(lambda c: c.estimator.value),
    )
    _add_choice(
        parser,
        "--planner",
        Planner,
        "plane: thesis 6.2, the crossing of X = -3, as fast as the arm goes; intercept: a catch "
        "point and time along the flight the arm reaches in time, gripper facing the ball, timed "
        "grasp (needs --estimator drag)",
        _profiles(lambda c: c.planner.value),
    )
    parser.add_argument(
        "--latency-ms",
        type=float,
        default=None,
        metavar="MS",
        help="intercept: the loop latency (capture to command in effect) assumed until the robot's "
        f"reports measure it (default: {_profiles(lambda c: f'{1e3 * c.latency_s:g}')})",
    )
    parser.add_argument(
        "--release-hold-ms",
        type=float,
        default=None,
        metavar="MS",
        help="how long before the release the thrower holds the ball still at its release point: "
        "images exposed then observe the release point; 0 leaves them out "
        f"(default: {_profiles(lambda c: f'{1e3 * c.release_hold_s:g}')})",
    )
    parser.add_argument(
        "--throw-prior",
        type=float,
        default=None,
        metavar="F",
        help="drag: the fit's prior on the release point and velocity, from the cell's thrower's "
        "assumed throws, their spread times F (0: none, a fit from two frame pairs; docs/catcher.md) "
        f"(default: {_profiles(lambda c: 0 if c.drag.prior is None else REAL_CELL_THROW_PRIOR_BROADEN)})",
    )
    parser.add_argument(
        "--prior-first-in-flight",
        type=int,
        default=None,
        metavar="N",
        help="with a throw prior: the first fit once N observations of the flight are in (0: from the "
        f"release point) (default: {_profiles(lambda c: c.prior_first_in_flight)})",
    )
    parser.add_argument(
        "--first-command-sigma-mm",
        type=float,
        default=None,
        metavar="MM",
        help="intercept: the arm waits at its ready pose until the catch's 1-sigma lateral uncertainty "
        f"is below MM (default: {_profiles(lambda c: f'{1e3 * c.first_command_sigma_m:g}')})",
    )
    parser.add_argument(
        "--pass-through",
        type=float,
        default=None,
        metavar="F",
        help="intercept: an arm too late to be at rest at its catch is sent this fraction of the way "
        "to the target whose motion passes the catch when the ball comes (0: to the catch itself; "
        f"docs/catcher.md) (default: {_profiles(lambda c: f'{c.intercept.pass_through:g}')})",
    )
    _add_choice(
        parser,
        "--catch-at",
        CatchAt,
        "intercept: where a catch counts in this cell: region, anywhere in the catch region the "
        "gripper holds the ball (a real cell); plane, only at the thesis's plane X = -3, where the "
        "thesis's lab judges it",
        CatchAt.REGION.value,
    )
    _add_choice(
        parser,
        "--learning",
        Learning,
        "what carries over from throw to throw: across-throws, the drag prior finished throws "
        "taught and the measured loop latency; per-throw, nothing, so every throw's result is "
        "independent of the throws before it",
        _profiles(lambda c: c.learning.value),
    )
    parser.add_argument(
        "--ready-pose",
        type=_joint_angles,
        default=None,
        metavar="J1,..,J6",
        help="where the cell's arm waits for a throw, deg: commanded before the first estimate, and "
        f"every motion plan's start (default: {_profiles(lambda c: ','.join(f'{q:g}' for q in c.ready_q_deg))})",
    )


def _parser() -> argparse.ArgumentParser:
    parser = transport.OneLineErrorParser(prog="vision-controller", description=__doc__)
    defaults = ControllerConfig()
    parser.add_argument("--world", default=defaults.world_id, help=f"world id to serve (default: {defaults.world_id})")
    parser.add_argument(
        "--calibration-timeout",
        type=float,
        default=defaults.calibration_timeout_s,
        metavar="S",
        help=f"seconds to wait for the world's camera calibration (default: {defaults.calibration_timeout_s:g})",
    )
    parser.add_argument(
        "--calibration",
        type=Path,
        metavar="FILE",
        help="the cell's calibration file (docs/calibration.md): measured cameras, lenses undistorted, "
        "exposure times corrected (default: the world's camera info as it says, nominal in a real cell)",
    )
    add_pipeline_arguments(parser)
    parser.add_argument("--log-level", type=str.upper, choices=transport.LOG_LEVELS, default="INFO")
    transport.add_zenoh_arguments(parser, default_listen=None, default_connect=[transport.DEFAULT_ENDPOINT])
    return parser


def pipeline_from_args(args: argparse.Namespace) -> PlannerConfig:
    """The profile's pipeline with the options given (raises ValueError on a bad combination)."""
    base = pipeline_for(Profile(args.profile))
    given = {
        "detector": None if args.detector is None else Detector(args.detector),
        "estimator": None if args.estimator is None else Estimator(args.estimator),
        "planner": None if args.planner is None else Planner(args.planner),
        "latency_s": None if args.latency_ms is None else 1e-3 * args.latency_ms,
        "release_hold_s": None if args.release_hold_ms is None else 1e-3 * args.release_hold_ms,
        "learning": None if args.learning is None else Learning(args.learning),
        "ready_q_deg": args.ready_pose,
        "servo": None if args.servo is None else Servo(args.servo),
    }
    if args.catch_at is not None:
        given["intercept"] = catching_at(CatchAt(args.catch_at), base.intercept, base.X_P)
    if args.throw_prior is not None:
        if args.throw_prior < 0:
            raise ValueError(f"--throw-prior must be >= 0, got {args.throw_prior:g}")
        prior = throw_prior(REAL_CELL_THROWER, args.throw_prior) if args.throw_prior > 0 else None
        given["drag"] = dataclasses.replace(base.drag, prior=prior)
    if args.first_command_sigma_mm is not None:
        given["first_command_sigma_m"] = 1e-3 * args.first_command_sigma_mm
    if args.prior_first_in_flight is not None:
        given["prior_first_in_flight"] = args.prior_first_in_flight
    if args.pass_through is not None:
        intercept = given.get("intercept", base.intercept)
        given["intercept"] = dataclasses.replace(intercept, pass_through=args.pass_through)
    return dataclasses.replace(base, **{name: value for name, value in given.items() if value is not None})


def _calibrate_parser() -> argparse.ArgumentParser:
    parser = transport.OneLineErrorParser(
        prog="vision-controller calibrate",
        description="Calibrate the cell against a world serving the calibration task (docs/calibration.md): "
        "each camera's intrinsics and lens from board views, the cameras against the robot from the "
        "robot-held target at many stops, each camera's time offset from fast moves; the file out.",
    )
    defaults, walk = CalibrateConfig(out=Path()), WalkSettings()
    parser.add_argument("--out", type=Path, required=True, metavar="FILE.yaml", help="the calibration file to write")
    parser.add_argument("--views", type=Path, metavar="DIR", help="write the board views and a few stops' images here")
    parser.add_argument("--world", default=defaults.world_id, help=f"world id (default: {defaults.world_id})")
    parser.add_argument(
        "--stops", type=int, default=defaults.stops, help=f"stops of the target (default: {defaults.stops})"
    )
    parser.add_argument(
        "--moves", type=int, default=defaults.moves, help=f"fast timing moves (default: {defaults.moves})"
    )
    parser.add_argument(
        "--board-views",
        type=int,
        metavar="N",
        help="use the first N board views of each camera (default: all the world offers)",
    )
    parser.add_argument(
        "--frames-per-stop",
        type=int,
        default=walk.frames_per_stop,
        metavar="N",
        help=f"frames averaged at each stop once the arm settled (default: {walk.frames_per_stop})",
    )
    parser.add_argument(
        "--plan-seed", type=int, default=defaults.seed, help=f"seed of the stops' plan (default: {defaults.seed})"
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=defaults.timeout_s,
        metavar="S",
        help=f"seconds to wait for each reply of the world and for its frames (default: {defaults.timeout_s:g})",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    parser.add_argument("--log-level", type=str.upper, choices=transport.LOG_LEVELS, default="INFO")
    transport.add_zenoh_arguments(parser, default_listen=None, default_connect=[transport.DEFAULT_ENDPOINT])
    return parser


def _calibrate(argv: list[str]) -> int:
    args = _calibrate_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        zenoh_config = transport.config_from_args(args)
        frames = args.frames_per_stop
        walk = WalkSettings(frames_per_stop=frames, min_seen=min(WalkSettings.min_seen, frames))
        config = CalibrateConfig(
            out=args.out,
            world_id=args.world,
            views_dir=args.views,
            stops=args.stops,
            moves=args.moves,
            board_views=args.board_views,
            seed=args.plan_seed,
            walk=walk,
            timeout_s=args.timeout,
            progress=not args.no_progress,
        )
    except ValueError as exc:
        print(f"vision-controller calibrate: {exc}", file=sys.stderr)
        return 2
    stop = transport.stop_on_signals()
    try:
        code, outcome = run_calibration(zenoh_config, config, stop)
    except zenoh.ZError as exc:
        print(f"vision-controller calibrate: zenoh: {exc}", file=sys.stderr)
        return 2
    if outcome is not None:
        print(format_summary(outcome))
        print(f"written: {config.out}")
    return code


def cli(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["calibrate"]:
        return _calibrate(argv[1:])
    args = _parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        zenoh_config = transport.config_from_args(args)
        config = ControllerConfig(
            world_id=args.world,
            calibration_timeout_s=args.calibration_timeout,
            pipeline=pipeline_from_args(args),
            calibration=args.calibration,
        )
    except ValueError as exc:
        print(f"vision-controller: {exc}", file=sys.stderr)
        return 2
    stop = transport.stop_on_signals()
    try:
        return run(zenoh_config, config, stop)
    except zenoh.ZError as exc:  # e.g. the endpoint is taken or unreachable in client mode
        print(f"vision-controller: zenoh: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(cli())
