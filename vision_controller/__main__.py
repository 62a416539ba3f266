"""``python -m vision_controller`` / ``vision-controller``: the catching controller as a Zenoh process."""

from __future__ import annotations

import argparse
import enum
import logging
import sys

import zenoh

from protocol import transport
from vision_controller.config import READY_Q_DEG, CatchAt, ControllerConfig, Estimator, Learning, Planner
from vision_controller.node.controller import run


def _add_choice(parser: argparse.ArgumentParser, flag: str, default: enum.Enum, help: str) -> None:
    """An option choosing a member of ``default``'s enum by value, the default named in its help."""
    choices = [m.value for m in type(default)]
    parser.add_argument(flag, choices=choices, default=default.value, help=f"{help} (default: {default.value})")


def _joint_angles(text: str) -> tuple[float, ...]:
    try:
        q = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 6 comma-separated angles in degrees, got {text!r}") from None
    if len(q) != 6:
        raise argparse.ArgumentTypeError(f"expected 6 comma-separated angles in degrees, got {len(q)}: {text!r}")
    return q


def _parser() -> argparse.ArgumentParser:
    parser = transport.OneLineErrorParser(prog="vision-controller", description=__doc__)
    parser.add_argument("--world", default="lab", help="world id to serve (default: lab)")
    parser.add_argument(
        "--calibration-timeout",
        type=float,
        default=30.0,
        metavar="S",
        help="seconds to wait for the world's camera calibration (default: 30)",
    )
    _add_choice(
        parser,
        "--estimator",
        ControllerConfig.estimator,
        "thesis: regression on triangulated samples (eq. 16); rays: the throw fitted "
        "to every image observation, one-camera frames included; drag: the throw in air (drag "
        "coefficient unknown) fitted robustly to every observation, with its covariance",
    )
    _add_choice(
        parser,
        "--planner",
        ControllerConfig.planner,
        "plane: thesis 6.2, the crossing of X = -3, as fast as the arm goes; intercept: a catch "
        "point and time along the flight the arm reaches in time, gripper facing the ball, timed "
        "grasp (needs --estimator drag)",
    )
    parser.add_argument(
        "--latency-ms",
        type=float,
        default=1e3 * ControllerConfig.latency_s,
        metavar="MS",
        help="intercept: the loop latency (capture to command in effect) assumed until the robot's "
        "reports measure it (default: 0)",
    )
    _add_choice(
        parser,
        "--catch-at",
        ControllerConfig.catch_at,
        "intercept: where a catch counts in this cell: region, anywhere in the catch region the "
        "gripper holds the ball (a real cell); plane, only at the thesis's plane X = -3, where the "
        "thesis's lab judges it",
    )
    _add_choice(
        parser,
        "--learning",
        ControllerConfig.learning,
        "what carries over from throw to throw: across-throws, the drag prior finished throws "
        "taught and the measured loop latency; per-throw, nothing, so every throw's result is "
        "independent of the throws before it",
    )
    parser.add_argument(
        "--ready-pose",
        type=_joint_angles,
        default=ControllerConfig.ready_q_deg,
        metavar="J1,..,J6",
        help="where the cell's arm waits for a throw, deg: commanded before the first estimate, and "
        f"every motion plan's start (default: the thesis's ready pose, {','.join(f'{q:g}' for q in READY_Q_DEG)})",
    )
    parser.add_argument("--log-level", type=str.upper, choices=transport.LOG_LEVELS, default="INFO")
    transport.add_zenoh_arguments(parser, default_listen=None, default_connect=[transport.DEFAULT_ENDPOINT])
    return parser


def cli(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        zenoh_config = transport.config_from_args(args)
        config = ControllerConfig(
            world_id=args.world,
            calibration_timeout_s=args.calibration_timeout,
            estimator=Estimator(args.estimator),
            planner=Planner(args.planner),
            latency_s=1e-3 * args.latency_ms,
            learning=Learning(args.learning),
            catch_at=CatchAt(args.catch_at),
            ready_q_deg=args.ready_pose,
        )
        config.planner_config()  # a bad combination of options fails here, before any network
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
