"""``python -m vision_controller`` / ``vision-controller``: the catching controller as a Zenoh process."""

from __future__ import annotations

import argparse
import dataclasses
import enum
import logging
import sys
from pathlib import Path

import zenoh

from protocol import transport
from vision_controller.config import (
    CatchAt,
    Detector,
    Estimator,
    Learning,
    Planner,
    PlannerConfig,
    Profile,
    catching_at,
    pipeline_for,
)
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
        "learning": None if args.learning is None else Learning(args.learning),
        "ready_q_deg": args.ready_pose,
    }
    if args.catch_at is not None:
        given["intercept"] = catching_at(CatchAt(args.catch_at), base.intercept, base.X_P)
    return dataclasses.replace(base, **{name: value for name, value in given.items() if value is not None})


def cli(argv: list[str] | None = None) -> int:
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
