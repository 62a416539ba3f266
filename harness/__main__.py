"""``python -m harness`` / ``catchlab``: the command line only; each command turns its options into
typed settings (harness.settings) and calls one typed function."""

from __future__ import annotations

import argparse
import enum
import logging
import signal
import sys
from collections.abc import Callable
from pathlib import Path

import zenoh

from protocol import transport
from vision_controller.config import Detector
from world_server.cell.profile import Profile
from world_server.cell.throws import Window
from world_server.imaging.camera_model import CameraMode

from . import options
from .calibrate import CalibrateSettings
from .calibration import MEASURED, NOMINAL, TRUTH, kinematic_error, measured_calibration, world_cameras
from .compare import (
    CATCHER,
    NO_DISTURBANCE,
    THESIS_PIPELINE,
    VARIED,
    CompareSettings,
    Condition,
    Pipeline,
    compare,
    conditions,
    disturbance_settings,
)
from .net.pki import DEFAULT_DAYS, DEFAULT_HOSTS
from .settings import (
    WORLD,
    NoiseKind,
    RecordSettings,
    ReplaySettings,
    ReplaySide,
    RunSettings,
    SweepSettings,
    passed_fields,
)
from .view.cli import add_run_view_arguments, add_view_arguments

__all__ = ["cli"]

# A person at the command line replays at the recorded pace unless asking for --fast (lockstep) or --check.
_REPLAY_SPEED = 1.0


def _fail(command: str, problem: object) -> int:
    print(f"catchlab {command}: {problem}", file=sys.stderr)
    return 1


def _calibrate_first(settings, refresh: bool) -> None:
    """The cell's own calibration in the cache before any shard starts (and before the progress
    bar): measured if there is none, or afresh with ``refresh`` (``--calibrate``)."""
    world_args = settings.process_args(WORLD)
    cameras = world_cameras(world_args)
    if settings.calibration != MEASURED or cameras.mode is not CameraMode.REAL:
        if refresh:
            raise ValueError(f"--calibrate needs --cameras real and --calibration {MEASURED}")
        return
    if refresh:
        print(f"calibrating cell {cameras.cell_seed} first", file=sys.stderr)
    measured_calibration(cameras, arm_error=kinematic_error(world_args), refresh=refresh)


def _cmd_run(args: argparse.Namespace) -> int:
    from .console import Progress, summary_table
    from .evaluation import evaluate
    from .loopback import RunFailed
    from .view.cli import keep_serving, run_view_output
    from .view.output import ViewFailed

    try:
        view = run_view_output(args)
        settings = options.run_settings(args, report=args.report, plots=args.plots, record=args.record, view=view)
        _calibrate_first(settings, refresh=args.calibrate)
        print(
            f"{settings.profile.value} profile, {settings.cameras.value} cameras, {settings.run_detector.value}"
            f" detector, {settings.run_estimator.value} estimator, {settings.run_planner.value} planner,"
            f" calibration {settings.calibration}",
            file=sys.stderr,
        )
        with Progress(settings.expected_throws) as progress:
            evaluation = evaluate(settings, progress.update)
    except (RunFailed, ValueError, OSError, ViewFailed) as exc:
        return _fail("run", f"run failed: {exc}")
    except ImportError as exc:
        extra = "cluster" if args.ray is not None else "view"
        return _fail(
            "run", f"{exc}; --{'ray' if args.ray else 'view'} needs the optional extra: pip install 'catchlab[{extra}]'"
        )
    print()
    print(summary_table(evaluation.summary))
    if view is not None:
        keep_serving(view, transport.stop_on_signals())
    return 0


def _levels(text: str) -> list[float]:
    try:
        levels = [float(x) for x in text.split(",") if x.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from exc
    if not levels or any(x < 0 for x in levels):
        raise argparse.ArgumentTypeError(f"expected non-negative noise levels, got {text!r}")
    return levels


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .console import Progress, sweep_table
    from .evaluation import sweep
    from .loopback import RunFailed

    kind = next(k for k in NoiseKind if getattr(args, _levels_dest(k)) is not None)
    level, progress = None, None

    def on_level(value: float) -> None:
        nonlocal level, progress
        if progress is not None:
            progress.close()
        level = value
        print(f"{kind.value} = {level:g}", file=sys.stderr)
        progress = Progress(settings.level_run(level).expected_throws, lines=False)

    try:
        levels = tuple(getattr(args, _levels_dest(kind)))
        # The swept noises are an ideal camera's (real cameras have their own sensor): ideal unless told.
        run = options.run_settings(args, cameras=args.cameras or CameraMode.IDEAL)
        settings = SweepSettings(run, kind, levels, report=args.report, plots=args.plots)
        result = sweep(settings, on_level, lambda record: progress.update(record))
    except (RunFailed, ValueError, OSError, ImportError) as exc:
        where = "" if level is None else f" at {kind.value} = {level:g}"
        return _fail("sweep", f"sweep failed{where}: {exc}")
    finally:
        if progress is not None:
            progress.close()
    print(sweep_table(kind.value, settings.levels, result.summaries))
    if result.plot is not None:
        print(f"robustness curves: {result.plot}")
    return 0


def _names(kind: type[enum.Enum]) -> Callable[[str], list]:
    def parse(text: str) -> list:
        try:
            return [kind(part.strip()) for part in text.split(",") if part.strip()]
        except ValueError:
            names = "|".join(m.value for m in kind)
            raise argparse.ArgumentTypeError(f"expected a comma-separated list of {names}") from None

    return parse


def _disturbances(text: str) -> list[str]:
    parts = [part.strip() for part in text.split(",") if part.strip()]
    try:
        for part in parts:
            disturbance_settings(part)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return parts


def _pipelines(text: str) -> list[Pipeline]:
    try:
        return [Pipeline.parse(part) for part in text.split(",") if part.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _cmd_compare(args: argparse.Namespace) -> int:
    from .console import Progress, compare_tables
    from .loopback import RunFailed

    progress = None

    def on_cell(condition: Condition, pipeline: Pipeline) -> None:
        nonlocal progress
        if progress is not None:
            progress.close()
        print(f"{condition.label}: {pipeline.name}", file=sys.stderr)
        progress = Progress(settings.run.expected_throws, lines=False)

    try:
        cells = conditions(
            profiles=args.profiles,
            windows=args.windows,
            noise_px=args.noise_levels,
            drops=args.drop_levels,
            cameras=args.camera_modes,
            calibrations=args.calibrations,
            detectors=args.detectors,
            disturbances=args.disturbances,
        )
        run = options.run_settings(args, cameras=CompareSettings.run_cameras(cells))
        settings = CompareSettings(run, cells, tuple(args.pipelines), report=args.report)
        result = compare(settings, on_cell, lambda record: progress.update(record))
    except (RunFailed, ValueError, OSError) as exc:
        return _fail("compare", exc)
    finally:
        if progress is not None:
            progress.close()
    print(compare_tables(result))
    return 0


def _levels_dest(kind: NoiseKind) -> str:
    return f"{kind.value}_levels"


def _cmd_router(args: argparse.Namespace) -> int:
    from .net.router import serve_router

    try:
        config = transport.config_from_args(args)
    except ValueError as exc:
        print(f"catchlab router: {exc}", file=sys.stderr)
        return 2
    try:
        return serve_router(config, transport.stop_on_signals())
    except zenoh.ZError as exc:  # e.g. the listen endpoint is taken
        print(f"catchlab router: zenoh: {str(exc).split(' at /')[0]}", file=sys.stderr)
        return 2


def _cmd_view(args: argparse.Namespace) -> int:
    from .net.observer import observer_config
    from .view.cli import run_view, view_settings

    try:
        settings = view_settings(args)
        config = None if settings.source is not None else observer_config(args)
    except ValueError as exc:
        return _fail("view", exc)
    return run_view(settings, config, transport.stop_on_signals())


def _cmd_record(args: argparse.Namespace) -> int:
    from .mcap import RecordingError, record
    from .net.observer import observer_config

    try:
        settings = RecordSettings(args.file, world_id=args.world, duration_s=args.duration)
        return record(observer_config(args), settings, transport.stop_on_signals())
    except (RecordingError, ValueError) as exc:
        return _fail("record", exc)


def _cmd_replay(args: argparse.Namespace) -> int:
    from .console import format_replay
    from .mcap import RecordingError, ReplayFailed, replay

    try:
        # A check reproduces commands to the bit, which only lockstep promises: it paces so unless told a speed.
        lockstep = args.fast or (args.check and args.speed is None)
        speed = None if lockstep else (_REPLAY_SPEED if args.speed is None else args.speed)
        settings = ReplaySettings(args.file, side=args.only, world_id=args.world, speed=speed, check=args.check)
        result = replay(transport.config_from_args(args), settings, transport.stop_on_signals())
    except (RecordingError, ReplayFailed, ValueError) as exc:
        return _fail("replay", exc)
    print(format_replay(result))
    return 0 if result.ok else 1


def _cmd_inspect(args: argparse.Namespace) -> int:
    from .console import format_inspection
    from .mcap import RecordingError, inspect

    try:
        print(format_inspection(inspect(args.file)))
    except RecordingError as exc:
        return _fail("inspect", exc)
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from .console import summary_table
    from .mcap import RecordingError, load_run
    from .report import build_report, write_report

    try:
        data = load_run(args.file)
    except RecordingError as exc:
        return _fail("report", exc)
    report = build_report(data)
    if args.report:
        write_report(report, args.report)
    if args.plots:
        from .figures import draw_figures

        for path in draw_figures(data, args.plots):
            print(path)
    print(summary_table(report["summary"]))
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from .calibrate import CalibrateSettings, run_calibration
    from .calibration_judge import calibration_report, judgement_table, write_calibration_report
    from .loopback import RunFailed

    try:
        settings = CalibrateSettings(
            out=args.out,
            cell_seed=args.cell_seed,
            seed=args.seed,
            stops=args.stops,
            moves=args.moves,
            frames_per_stop=args.frames_per_stop,
            board_views=args.board_views,
            views_dir=args.views,
            log_dir=args.log_dir,
            world_args=tuple(args.world_args),
            controller_args=tuple(args.controller_args),
            timeout_s=args.timeout,
        )
        print(f"calibrating cell {settings.cell_seed} (run seed {settings.seed}) on loopback", file=sys.stderr)
        run = run_calibration(settings, transport.stop_on_signals())
        if args.report is not None:
            report = calibration_report(
                run.judgement,
                settings=settings.report_settings(),
                calibration_file=str(args.out),
                wall_s=run.wall_s,
                cpu_s=run.cpu_s,
                load_1min=run.load_1min,
                world_ms_per_tick=run.world_ms_per_tick,
            )
            write_calibration_report(report, args.report)
    except (RunFailed, ValueError, OSError) as exc:
        return _fail("calibrate", exc)
    print(run.summary)
    print()
    print(judgement_table(run.judgement, run.wall_s))
    world = ", ".join(f"{name} {ms:.1f}" for name, ms in run.world_ms_per_tick.items())
    print(f"CPU {run.cpu_s:.1f} s (both processes), machine load {run.load_1min:.1f}; world per tick: {world} ms")
    return 0


def _cmd_gen_certs(args: argparse.Namespace) -> int:
    from .net.pki import gen_certs

    try:
        paths = gen_certs(
            args.directory,
            hosts=tuple(args.host or DEFAULT_HOSTS),
            days=args.days,
            extra=tuple(args.extra or ()),
            overwrite=args.overwrite,
        )
    except (FileExistsError, ValueError, OSError) as exc:
        return _fail("gen-certs", exc)
    for role, path in paths.items():
        print(f"{role:>16}: {path}")
    return 0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="catchlab", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)

    run = commands.add_parser("run", help="run throws with the world and controller on loopback")
    options.add_run_options(run)
    options.add_passed(run)
    options.add_calibration_option(run)
    run.add_argument(
        "--calibrate",
        action="store_true",
        help=f"calibrate the cell first (catchlab calibrate), into the cache --calibration {MEASURED} reads",
    )
    run.add_argument("--report", type=Path, metavar="FILE.json")
    run.add_argument("--plots", type=Path, metavar="DIR")
    run.add_argument("--record", type=Path, metavar="FILE.mcap", help="also record the run's traffic")
    add_run_view_arguments(run)
    run.set_defaults(func=_cmd_run)

    sweep = commands.add_parser("sweep", help="catch rate and miss against a noise level")
    options.add_run_options(sweep)
    options.add_passed(sweep, skip=tuple(k.value for k in NoiseKind))
    options.add_calibration_option(sweep)
    levels = sweep.add_mutually_exclusive_group(required=True)
    for kind in NoiseKind:
        how = dict((f.name, h) for f, h in passed_fields(RunSettings))[kind.value]
        levels.add_argument(how.option, dest=_levels_dest(kind), type=_levels, metavar="S1,S2,...", help=how.help)
    sweep.add_argument("--plots", type=Path, metavar="DIR")
    sweep.add_argument("--report", type=Path, metavar="FILE.json")
    sweep.set_defaults(func=_cmd_sweep)

    cmp = commands.add_parser("compare", help="pipelines side by side on the same throws, condition by condition")
    options.add_run_options(cmp)
    options.add_passed(cmp, skip=VARIED)
    grid = cmp.add_argument_group("the conditions: every combination of these (harness.compare)")
    grid.add_argument("--profiles", type=_names(Profile), default=list(Profile), metavar="P,..", help="(thesis,real)")
    grid.add_argument(
        "--windows", type=_names(Window), default=list(Window), metavar="W,..", help="(standard,extended)"
    )
    noise, drops = [0.0, 1.0, 2.0, 4.0], [0.0, 0.2]
    grid.add_argument(
        "--centroid-noise", dest="noise_levels", type=_levels, default=noise, metavar="PX,..", help="(0,1,2,4)"
    )
    grid.add_argument("--drop-frames", dest="drop_levels", type=_levels, default=drops, metavar="P,..", help="(0,0.2)")
    grid.add_argument("--cameras", dest="camera_modes", type=_names(CameraMode), default=[CameraMode.IDEAL])
    grid.add_argument(
        "--calibrations",
        type=lambda text: [part.strip() for part in text.split(",") if part.strip()],
        default=[MEASURED],
        metavar="C,..",
        help=f"what the controller catches with: {MEASURED}, {NOMINAL}, {TRUTH} (real cameras only) or "
        f"calibration files ({MEASURED})",
    )
    grid.add_argument(
        "--detectors",
        type=_names(Detector),
        default=[Detector.COLOR],
        metavar="D,..",
        help="how the controller finds the ball: color, the largest green blob; scene, among what moves (color)",
    )
    grid.add_argument(
        "--disturbances",
        type=_disturbances,
        default=[NO_DISTURBANCE],
        metavar="D,..",
        help="what happens to the real cell after calibration (docs/world.md): none, "
        "knock-camera=CAM:THROW:MM:DEG, base-shift=MM, kinematic-error (none)",
    )
    cmp.add_argument(
        "--pipelines",
        type=_pipelines,
        default=[THESIS_PIPELINE, CATCHER],
        metavar="E+P,..",
        help="estimator+planner[+servo] to compare, servo open|closed (thesis+plane,drag+intercept)",
    )
    cmp.add_argument("--report", type=Path, metavar="FILE.json", help="write every cell's figures here")
    cmp.set_defaults(func=_cmd_compare)
    router = commands.add_parser("router", help="run a Zenoh router for a hub of worlds and controllers")
    transport.add_zenoh_arguments(router, default_listen=[transport.DEFAULT_ENDPOINT], default_connect=None)
    router.set_defaults(func=_cmd_router)

    rec = commands.add_parser("record", help="record every message of a world into an MCAP file")
    rec.add_argument("file", type=Path, metavar="FILE.mcap")
    rec.add_argument("--world", default=options.default(RecordSettings, "world_id"))
    rec.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    transport.add_zenoh_arguments(rec, default_listen=None, default_connect=[transport.DEFAULT_ENDPOINT])
    rec.set_defaults(func=_cmd_record)

    rep = commands.add_parser("replay", help="republish a recording on Zenoh")
    rep.add_argument("file", type=Path, metavar="FILE.mcap")
    pace = rep.add_mutually_exclusive_group()
    pace.add_argument(
        "--speed",
        type=float,
        metavar="X",
        help="original pacing scaled by X (default 1; with --check, lockstep)",
    )
    pace.add_argument("--fast", action="store_true", help="as fast as the live side answers (lockstep)")
    side = options.default(ReplaySettings, "side")
    rep.add_argument(
        "--only", type=ReplaySide, choices=list(ReplaySide), default=side, metavar="{world,controller,all}"
    )
    rep.add_argument("--world", metavar="NEWID", help="republish under another world id")
    rep.add_argument("--check", action="store_true", help="compare the live commands with the recorded ones")
    transport.add_zenoh_arguments(rep, default_listen=[transport.DEFAULT_ENDPOINT], default_connect=None)
    rep.set_defaults(func=_cmd_replay)

    view = commands.add_parser("view", help="watch a world live, or a recording, in Rerun (docs/view.md)")
    add_view_arguments(view)
    view.set_defaults(func=_cmd_view)

    ins = commands.add_parser("inspect", help="channels, counts, time span and throws of a recording")
    ins.add_argument("file", type=Path, metavar="FILE.mcap")
    ins.set_defaults(func=_cmd_inspect)

    rpt = commands.add_parser("report", help="the report and figures of a recorded run, without a simulation")
    rpt.add_argument("file", type=Path, metavar="FILE.mcap")
    rpt.add_argument("--plots", type=Path, metavar="DIR")
    rpt.add_argument("--report", type=Path, metavar="FILE.json")
    rpt.set_defaults(func=_cmd_report)

    cal = commands.add_parser(
        "calibrate", help="calibrate a real cell on loopback and judge the result against the world's truth"
    )
    cal.add_argument("--out", type=Path, required=True, metavar="FILE.yaml", help="the calibration file to write")
    cal.add_argument("--report", type=Path, metavar="FILE.json", help="write the errors and targets here")
    cal.add_argument("--cell-seed", type=int, default=options.default(CalibrateSettings, "cell_seed"))
    cal.add_argument("--seed", type=int, default=options.default(CalibrateSettings, "seed"), help="the run's seed")
    cal.add_argument("--views", type=Path, metavar="DIR", help="the controller writes the views it used here")
    cal.add_argument("--stops", type=int, help="stops of the robot-held target (default: the controller's)")
    cal.add_argument("--moves", type=int, help="fast timing moves (default: the controller's)")
    cal.add_argument("--frames-per-stop", type=int, metavar="N", help="frames averaged a stop (the controller's)")
    cal.add_argument("--board-views", type=int, metavar="N", help="board views used per camera (default: all)")
    cal.add_argument("--log-dir", type=Path, help="where the processes' logs go (default: a temporary folder)")
    cal.add_argument(
        "--timeout",
        type=float,
        default=options.default(CalibrateSettings, "timeout_s"),
        metavar="S",
        help="give up after S seconds of wall time (default: %(default)g)",
    )
    cal.add_argument("--world-arg", dest="world_args", action="append", default=[], metavar="ARG")
    cal.add_argument("--controller-arg", dest="controller_args", action="append", default=[], metavar="ARG")
    cal.set_defaults(func=_cmd_calibrate)

    certs = commands.add_parser("gen-certs", help="make a test PKI: a CA and certificates for world and controller")
    certs.add_argument("directory", type=Path, metavar="DIR")
    certs.add_argument(
        "--host",
        action="append",
        metavar="NAME_OR_IP",
        help=f"a host name or address the sessions connect to, repeatable (default: {' and '.join(DEFAULT_HOSTS)})",
    )
    certs.add_argument("--days", type=int, default=DEFAULT_DAYS, help=f"validity (default: {DEFAULT_DAYS})")
    certs.add_argument(
        "--extra",
        action="append",
        metavar="NAME",
        help="one more identity, CN catchlab-NAME (e.g. observer), repeatable",
    )
    certs.add_argument("--overwrite", action="store_true", help="replace an existing PKI")
    certs.set_defaults(func=_cmd_gen_certs)
    return parser


def cli(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(name)s %(levelname)s %(message)s")
    args = _parser().parse_args(argv)
    return args.func(args)


def main() -> int:
    """The ``catchlab`` command: ``cli``, with SIGTERM ending it as Ctrl-C does, so that the world and
    controller processes it started are stopped on the way out instead of left running."""
    signal.signal(signal.SIGTERM, _exit_on_signal)
    return cli()


def _exit_on_signal(signum: int, _frame: object) -> None:
    raise SystemExit(128 + signum)


if __name__ == "__main__":
    sys.exit(main())
