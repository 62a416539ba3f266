"""The world server's disturbance switches (``--knock-camera``, ``--base-shift``,
``--kinematic-error``), turned into ``Disturbances`` and back into options; a bad value is a
ValueError naming the option."""

from __future__ import annotations

import argparse

from world_server.cell.disturbances import Disturbances, parse_knock

__all__ = ["add_disturbance_arguments", "disturbance_options", "disturbances_from_args"]


def add_disturbance_arguments(parser: argparse.ArgumentParser) -> None:
    """The disturbance options, in a group of their own."""
    group = parser.add_argument_group('disturbances after calibration (real cell; docs/world.md, "Disturbances")')
    group.add_argument(
        "--knock-camera",
        action="append",
        metavar="CAM:THROW:MM:DEG",
        help="from throw THROW on, camera CAM's true pose is moved by MM mm and turned by DEG deg (directions "
        "seeded by --seed); needs --cameras real; once per camera",
    )
    group.add_argument(
        "--base-shift",
        type=float,
        metavar="MM",
        help="the robot base stands MM mm from where the calibration saw it, in a floor-plane direction "
        "seeded by the cell seed (the catch task only)",
    )
    group.add_argument(
        "--kinematic-error",
        action="store_true",
        default=None,
        help="the arm's upper arm is 1 mm off and joint 2 or 3 off by 0.1 deg against its model "
        "(seeded by the cell seed; also in the calibration task: it is the arm's)",
    )


def disturbances_from_args(args: argparse.Namespace) -> Disturbances:
    """The disturbances the options ask for; ValueError naming the option that is wrong."""
    try:
        knocks = tuple(parse_knock(text) for text in args.knock_camera or ())
    except ValueError as exc:
        raise ValueError(f"--knock-camera: {exc}") from None
    try:
        return Disturbances(
            knocks=knocks, base_shift_mm=args.base_shift or 0.0, kinematic_error=bool(args.kinematic_error)
        )
    except ValueError as exc:
        option = "--knock-camera" if "knock" in str(exc) else "--base-shift"
        raise ValueError(f"{option}: {exc}") from None


def disturbance_options(disturbances: Disturbances) -> list[str]:
    """The options that give ``disturbances`` (``disturbances_from_args`` reads them back)."""
    options = []
    for k in disturbances.knocks:
        options += ["--knock-camera", f"{k.camera_id}:{k.throw_id}:{k.offset_mm!r}:{k.rotation_deg!r}"]
    if disturbances.base_shift_mm:
        options += ["--base-shift", repr(disturbances.base_shift_mm)]
    if disturbances.kinematic_error:
        options.append("--kinematic-error")
    return options
