"""The run options of ``catchlab run`` and ``sweep``, made from the typed settings: every
``passed`` field of ``RunSettings`` becomes its option (flag, default, choices, help), and the
parsed options become a ``RunSettings`` again."""

from __future__ import annotations

import argparse
import dataclasses
import enum
from pathlib import Path

from .calibration import MEASURED, NOMINAL, TRUTH, cache_dir
from .settings import Passed, RunSettings, passed_fields

__all__ = ["add_calibration_option", "add_passed", "add_passed_option", "add_run_options", "default", "run_settings"]


def default(cls: type, name: str):
    return next(f.default for f in dataclasses.fields(cls) if f.name == name)


def add_passed(parser: argparse.ArgumentParser, skip: tuple[str, ...] = ()) -> None:
    """An option per ``passed`` field of RunSettings: its flag, default, choices and help."""
    for f, how in passed_fields(RunSettings):
        if f.name in skip:
            continue
        add_passed_option(parser, f, how)


def _shown(value) -> str:
    if isinstance(value, enum.Enum):
        return value.value
    return f"{value:g}" if isinstance(value, float) else str(value)


def add_passed_option(parser: argparse.ArgumentParser, f: dataclasses.Field, how: Passed) -> None:
    help = how.help if f.default is None else f"{how.help} (default: {_shown(f.default)})"
    kind = how.value_type(f)
    if issubclass(kind, enum.Enum):
        metavar = "{" + ",".join(m.value for m in kind) + "}"
        parser.add_argument(
            how.option, dest=f.name, type=kind, choices=list(kind), default=f.default, metavar=metavar, help=help
        )
    else:
        parser.add_argument(how.option, dest=f.name, type=kind, default=f.default, metavar=how.metavar, help=help)


def add_run_options(parser: argparse.ArgumentParser) -> None:
    source = parser.add_mutually_exclusive_group()
    throws = default(RunSettings, "throws")
    source.add_argument("--throws", type=int, default=throws, help=f"seeded throws in the standard window ({throws})")
    source.add_argument("--throws-file", type=Path, help='JSON list of {"x0","y0","z0","v0","theta_deg","phi_deg"}')
    parser.add_argument("--seed", type=int, default=default(RunSettings, "seed"))
    parser.add_argument("--log-dir", type=Path, help="where the processes' logs go (default: a temporary folder)")
    parser.add_argument(
        "--world-arg",
        dest="world_args",
        action="append",
        default=[],
        metavar="ARG",
        help="one more world-server option, passed as is (repeatable; e.g. --world-arg=--command-timeout=5)",
    )
    parser.add_argument(
        "--controller-arg",
        dest="controller_args",
        action="append",
        default=[],
        metavar="ARG",
        help="one more vision-controller option, passed as is (repeatable)",
    )
    speed = parser.add_argument_group(
        "parallel runs (docs/speed.md): the throws shared by several world/controller pairs"
    )
    speed.add_argument(
        "--jobs",
        type=int,
        metavar="N",
        help="world/controller pairs sharing the throws (default: 1; on Ray, as many as the cluster holds)",
    )
    speed.add_argument(
        "--ray",
        metavar="auto|local|ADDRESS",
        help="run the pairs as Ray tasks: auto joins this machine's cluster, local starts one here, "
        "or a cluster address (HOST:6379, ray://HOST:10001); needs catchlab[cluster]",
    )
    cpus = default(RunSettings, "ray_cpus_per_shard")
    speed.add_argument(
        "--ray-cpus-per-shard", type=float, default=cpus, metavar="C", help=f"CPUs Ray reserves per pair ({cpus:g})"
    )


def add_calibration_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--calibration",
        default=default(RunSettings, "calibration"),
        metavar=f"{MEASURED}|{NOMINAL}|{TRUTH}|FILE",
        help=f"what the controller catches with: {MEASURED}, with real cameras the cell's own calibration "
        f"(catchlab calibrate, run once per cell and camera settings and cached in {cache_dir()}; "
        f"$CATCHLAB_CACHE moves it), with ideal ones their exact camera info; {NOMINAL}, the world's "
        f"camera info; {TRUTH}, the real cameras' truth written to a calibration file (for comparisons only); "
        f"or a calibration file (docs/calibration.md) (default: {default(RunSettings, 'calibration')})",
    )


def run_settings(args: argparse.Namespace, **overrides) -> RunSettings:
    """The run the options ask for, ``overrides`` taking precedence."""
    values = {f.name: getattr(args, f.name) for f, _ in passed_fields(RunSettings) if hasattr(args, f.name)}
    if hasattr(args, "calibration"):
        values["calibration"] = args.calibration
    values.update(overrides)
    return RunSettings(
        throws=args.throws,
        seed=args.seed,
        throws_file=args.throws_file,
        log_dir=args.log_dir,
        world_args=tuple(args.world_args),
        controller_args=tuple(args.controller_args),
        jobs=args.jobs,
        ray=args.ray,
        ray_cpus_per_shard=args.ray_cpus_per_shard,
        **values,
    )
