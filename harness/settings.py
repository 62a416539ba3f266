"""The typed settings of the harness's commands; a run setting a process takes is one field
(docs/harness.md#settings)."""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

from protocol import keys
from protocol.conventions import Clock
from vision_controller.config import CatchAt, Detector, Estimator, Learning, Planner, Servo
from world_server.cell.profile import CellConfig, Profile
from world_server.cell.throws import Window
from world_server.imaging.camera_model import CameraMode, ShutterMode, Switch

from .calibration import MEASURED, check_calibration
from .camera_settings import CAMERA_PARTS, check_camera_settings
from .view.settings import ViewOutput

__all__ = [
    "CONTROLLER",
    "WORLD",
    "NoiseKind",
    "Passed",
    "RecordSettings",
    "ReplaySettings",
    "ReplaySide",
    "RunSettings",
    "SweepSettings",
    "passed",
    "passed_fields",
]

WORLD, CONTROLLER = "world", "controller"  # the process a passed setting goes to


@dataclass(frozen=True)
class Passed:
    """How a run setting reaches its process: ``option`` on the ``to`` process's command line."""

    option: str
    to: str
    help: str
    metavar: str | None = None
    kind: type | None = None  # the value's type where the default is None (None: not passed)

    def value_type(self, f: dataclasses.Field) -> type:
        return self.kind if self.kind is not None else type(f.default)


def passed(option: str, default, *, to: str, help: str, metavar: str | None = None, kind: type | None = None):
    """A ``RunSettings`` field handed to the world (``to=WORLD``) or the controller as ``option``.

    A field whose default is None (give its ``kind``) is passed only when set: the process's own
    default (e.g. the world profile's) applies otherwise.
    """
    if to not in (WORLD, CONTROLLER):
        raise ValueError(f"to must be {WORLD!r} or {CONTROLLER!r}, got {to!r}")
    if default is None and kind is None:
        raise ValueError(f"{option}: a None default needs its kind")
    return field(default=default, metadata={"passed": Passed(option, to, help, metavar, kind)})


def passed_fields(cls: type) -> list[tuple[dataclasses.Field, Passed]]:
    """The fields of a settings class made by ``passed``, in declaration order."""
    return [(f, f.metadata["passed"]) for f in dataclasses.fields(cls) if "passed" in f.metadata]


def _option_value(value) -> str:
    return value.value if isinstance(value, enum.Enum) else str(value)


def _report_value(value):
    if isinstance(value, enum.Enum):
        return value.value
    return str(value) if isinstance(value, Path) else value


_DISTURBANCES = ("knock_camera", "base_shift_mm", "kinematic_error")


class NoiseKind(enum.Enum):
    """The noise a sweep varies, by its ``RunSettings`` field (and report settings) name."""

    CENTROID = "centroid_noise_px"
    PIXEL = "pixel_noise"


class ReplaySide(enum.Enum):
    """Which side of a recording a replay republishes, standing in for its process(es)."""

    WORLD = "world"  # images, calibration, robot state, throw events, truth: feeds a live controller
    CONTROLLER = "controller"  # joint commands and traces: drives a live world
    ALL = "all"  # both, for passive subscribers such as another recorder


@dataclass(frozen=True)
class RunSettings:
    """One loopback run: the throws, how the world and the controller run, and what to write.

    Throws: ``throws`` seeded ones (``seed``) or, if given, those of ``throws_file``. The
    ``passed`` fields go to the processes as their options; ``world_args`` and
    ``controller_args`` are more options handed over as they are (last, so they win).
    ``calibration``: what the controller catches with (harness.calibration): ``"measured"`` (real
    cameras: the cell's own calibration, measured once and cached; ideal ones: their exact camera
    info), ``"nominal"`` (the world's camera info), ``"truth"`` (the real cameras' truth, written to
    a file for it) or a calibration file's path.
    Outputs: the report (``report``, JSON), the figures (``plots``, a directory), a recording
    of the traffic (``record``, MCAP) and a live view in Rerun (``view``, harness.view); None
    makes none.

    Parallel runs (harness.shards, docs/speed.md): ``jobs`` world/controller pairs share the
    throws, each a contiguous slice of them (``throw_slice``, start and stop, is one such slice);
    on a Ray cluster with ``ray`` ("auto", "local" or an address), ``ray_cpus_per_shard`` CPUs
    each. ``jobs`` None is one pair here, and on Ray as many as the cluster has room for.
    """

    throws: int = 10
    seed: int = 1
    throws_file: Path | None = None
    clock: Clock = passed("--clock", Clock.LOCKSTEP, to=WORLD, help="the world's clock")
    centroid_noise_px: float = passed(
        "--centroid-noise",
        0.0,
        to=WORLD,
        help="Gaussian displacement of the ball in each image, px",
        metavar="SIGMA_PX",
    )
    pixel_noise: float = passed(
        "--pixel-noise", 0.0, to=WORLD, help="Gaussian noise on every pixel, 0..255 units", metavar="SIGMA"
    )
    drop_frames: float = passed(
        "--drop-frames", 0.0, to=WORLD, help="probability that a camera frame is lost", metavar="P"
    )
    detector: Detector | None = passed(
        "--detector",
        None,
        to=CONTROLLER,
        help="how the controller finds the ball in an image (see vision-controller --help; default: color,"
        " the largest green blob; scene finds it among what moves)",
        kind=Detector,
    )
    servo: Servo | None = passed(
        "--servo",
        None,
        to=CONTROLLER,
        help="the controller's servo loop (see vision-controller --help; default: open, the calibration and"
        " kinematics believed; closed corrects each camera from the gripper's markers)",
        kind=Servo,
    )
    estimator: Estimator | None = passed(
        "--estimator",
        None,
        to=CONTROLLER,
        help="the controller's throw identification (see vision-controller --help; default: the profile's:"
        " thesis in the thesis's lab, drag in the real cell)",
        kind=Estimator,
    )
    planner: Planner | None = passed(
        "--planner",
        None,
        to=CONTROLLER,
        help="the controller's catch planning (see vision-controller --help; default: the profile's:"
        " plane in the thesis's lab, intercept in the real cell)",
        kind=Planner,
    )
    catch_at: CatchAt | None = passed(
        "--catch-at",
        None,
        to=CONTROLLER,
        help="where the intercept planner may catch (default: the profile's task: plane in the thesis's lab,"
        " which judges at X = -3, region in the real cell)",
        kind=CatchAt,
    )
    learning: Learning = passed(
        "--learning",
        Learning.ACROSS_THROWS,
        to=CONTROLLER,
        help="what the controller carries from throw to throw; per-throw: nothing, so each throw's result"
        " is independent of the others and --jobs N gives the one-job run's results",
    )
    profile: Profile = passed(
        "--profile",
        Profile.REAL,
        to=WORLD,
        help="the lab: a real cell, or the thesis's, whose pipeline it then runs too, as the thesis did (docs/lab.md)",
    )
    window: Window | None = passed(
        "--window", None, to=WORLD, help="catch window of generated throws (default: the profile's)", kind=Window
    )
    latency_ms: float | None = passed(
        "--latency-ms",
        None,
        to=WORLD,
        help="loop latency, ms of simulated time (default: the profile's)",
        metavar="L",
        kind=float,
    )
    cameras: CameraMode | None = passed(
        "--cameras",
        None,
        to=WORLD,
        help="ideal or real (docs/cameras.md; default: the profile's: real in the real cell, with its own"
        " calibration, ideal in the thesis's lab)",
        kind=CameraMode,
    )
    sensor: Switch | None = passed("--sensor", None, to=WORLD, help="real cameras: the sensor", kind=Switch)
    blur: Switch | None = passed("--blur", None, to=WORLD, help="real cameras: exposure blur", kind=Switch)
    distortion: Switch | None = passed("--distortion", None, to=WORLD, help="real cameras: the lens", kind=Switch)
    shutters: ShutterMode | None = passed("--shutters", None, to=WORLD, help="real cameras", kind=ShutterMode)
    cell_as_built: Switch | None = passed("--cell-as-built", None, to=WORLD, help="real cameras", kind=Switch)
    distractors: Switch | None = passed("--distractors", None, to=WORLD, help="real cameras: clutter", kind=Switch)
    cell_seed: int | None = passed("--cell-seed", None, to=WORLD, help="real cameras", metavar="N", kind=int)
    exposure_ms: float | None = passed("--exposure-ms", None, to=WORLD, help="real cameras", metavar="MS", kind=float)
    # Disturbances after calibration (docs/world.md, "Disturbances"), passed to the world as they are.
    knock_camera: str | None = passed(
        "--knock-camera",
        None,
        to=WORLD,
        help="camera CAM knocked from throw THROW on",
        metavar="CAM:THROW:MM:DEG",
        kind=str,
    )
    base_shift_mm: float | None = passed(
        "--base-shift", None, to=WORLD, help="the robot base moved after calibration", metavar="MM", kind=float
    )
    kinematic_error: Switch | None = passed(
        "--kinematic-error", None, to=WORLD, help="the arm's kinematics off its model by ~1 mm / 0.1 deg", kind=Switch
    )
    calibration: str = MEASURED
    world_id: str = "lab"
    log_dir: Path | None = None
    world_args: tuple[str, ...] = ()
    controller_args: tuple[str, ...] = ()
    stall_timeout_s: float = 30.0
    report: Path | None = None
    plots: Path | None = None
    record: Path | None = None
    view: ViewOutput | None = None
    jobs: int | None = None
    ray: str | None = None
    ray_cpus_per_shard: float = 1.0
    throw_slice: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        for f, how in passed_fields(type(self)):
            kind, value = how.value_type(f), getattr(self, f.name)
            if value is not None and issubclass(kind, enum.Enum) and not isinstance(value, kind):
                raise ValueError(f"{f.name}: expected a {kind.__name__}, got {getattr(self, f.name)!r}")
        keys.check_chunk(self.world_id, "world id")
        if self.cameras is None:
            # Real cameras in the real cell, unless the run asks for an ideal camera's noises.
            ideal = self.profile is Profile.THESIS or bool(self.centroid_noise_px or self.pixel_noise)
            object.__setattr__(self, "cameras", CameraMode.IDEAL if ideal else CameraMode.REAL)
        check_camera_settings(self)
        check_calibration(self.calibration, real_cameras=self.cameras is CameraMode.REAL)
        if self.throws_file is None and self.throws < 1:
            raise ValueError(f"throws: expected at least 1, got {self.throws}")
        if not self.stall_timeout_s > 0:
            raise ValueError(f"stall_timeout_s must be positive, got {self.stall_timeout_s!r}")
        for name in ("world_args", "controller_args"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        if self.jobs is not None and (isinstance(self.jobs, bool) or not isinstance(self.jobs, int) or self.jobs < 1):
            raise ValueError(f"jobs: expected a whole number >= 1, got {self.jobs!r}")
        if not (isinstance(self.ray_cpus_per_shard, (int, float)) and self.ray_cpus_per_shard > 0):
            raise ValueError(f"ray_cpus_per_shard must be positive, got {self.ray_cpus_per_shard!r}")
        if self.ray is not None and (not isinstance(self.ray, str) or not self.ray.strip()):
            raise ValueError(f'ray: expected "auto", "local" or a cluster address, got {self.ray!r}')
        if self.throw_slice is not None:
            start, stop = self.throw_slice
            if not 0 <= start < stop:
                raise ValueError(f"throw_slice: expected 0 <= start < stop, got {self.throw_slice!r}")
            object.__setattr__(self, "throw_slice", (int(start), int(stop)))
        if (self.jobs or 1) > 1 or self.ray is not None:
            for name in ("record", "view"):
                if getattr(self, name) is not None:
                    raise ValueError(f"{name} needs the run's traffic in one place: run it with one job, not on Ray")

    @property
    def cell(self) -> CellConfig:
        """The cell the world will simulate: its profile's, with the window and latency given."""
        given = {"window": self.window, "latency_s": None if self.latency_ms is None else 1e-3 * self.latency_ms}
        return CellConfig.for_profile(self.profile, **{k: v for k, v in given.items() if v is not None})

    @property
    def nominal_latency_ms(self) -> float:
        """The loop latency the world will have: ``latency_ms``, else its profile's."""
        if self.latency_ms is not None:
            return float(self.latency_ms)
        return 1e3 * self.cell.latency_s

    @property
    def run_detector(self) -> Detector:
        """The controller's detector: ``detector``, else the cameras': the scene detector for real
        ones, the colour one (the thesis's) for ideal ones."""
        if self.detector is not None:
            return self.detector
        return Detector.SCENE if self.cameras is CameraMode.REAL else Detector.COLOR

    @property
    def run_estimator(self) -> Estimator:
        """The controller's estimator: ``estimator``, else the profile's (the thesis's regression in
        its lab, the drag-aware fit in the real cell)."""
        if self.estimator is not None:
            return self.estimator
        return Estimator.THESIS if self.profile is Profile.THESIS else Estimator.DRAG

    @property
    def run_planner(self) -> Planner:
        """The controller's planner: ``planner``, else the profile's (the thesis's plane in its lab,
        interception in the real cell)."""
        if self.planner is not None:
            return self.planner
        return Planner.PLANE if self.profile is Profile.THESIS else Planner.INTERCEPT

    @property
    def profile_catch_at(self) -> CatchAt:
        """Where the profile's cell counts a catch: the thesis's lab at its plane, a real cell anywhere."""
        return CatchAt.PLANE if self.profile is Profile.THESIS else CatchAt.REGION

    @property
    def expected_throws(self) -> int:
        """How many throws the world will serve (reads ``throws_file``; ValueError if it is bad)."""
        total = self.listed_throws
        if self.throw_slice is None:
            return total
        start, stop = self.throw_slice
        if stop > total:
            raise ValueError(f"throw_slice: {start}:{stop} runs past the {total} throws")
        return stop - start

    @property
    def listed_throws(self) -> int:
        """How many throws the run's list holds, any ``throw_slice`` aside."""
        if self.throws_file is None:
            return self.throws
        from world_server.cell.throws import load_throws

        return len(load_throws(self.throws_file))

    def throw_args(self) -> list[str]:
        """The world server's options choosing the throws."""
        if self.throws_file is not None:
            args = ["--throws-file", str(self.throws_file)]
        else:
            args = ["--throws", str(self.throws), "--seed", str(self.seed)]
        if self.throw_slice is not None:
            args += ["--throw-slice", f"{self.throw_slice[0]}:{self.throw_slice[1]}"]
        return args

    def process_args(self, to: str) -> list[str]:
        """The ``passed`` settings of process ``to`` as its command-line options, then the extra ones."""
        args = []
        for f, how in passed_fields(type(self)):
            if how.to == to and getattr(self, f.name) is not None:
                args += [how.option, _option_value(getattr(self, f.name))]
        if to == CONTROLLER:
            # The controller knows the cell's nominal latency as a prior (a datasheet figure); it
            # measures the real one from the robot's reports.
            args += ["--latency-ms", _option_value(self.nominal_latency_ms)]
            args += ["--ready-pose", ",".join(repr(float(q)) for q in self.cell.home_q_deg)]
            if self.detector is None:
                args += ["--detector", _option_value(self.run_detector)]
            if self.estimator is None:
                args += ["--estimator", _option_value(self.run_estimator)]
            if self.planner is None:
                args += ["--planner", _option_value(self.run_planner)]
            if self.catch_at is None:
                args += ["--catch-at", _option_value(self.profile_catch_at)]
        return args + list(self.world_args if to == WORLD else self.controller_args)

    def report_settings(self) -> dict:
        """How the run was made, as the report's and the recording's ``settings`` record it."""
        seeded = self.throws_file is None
        settings = {
            "throws": self.expected_throws,
            "seed": self.seed if seeded else None,
            "throws_file": None if seeded else str(self.throws_file),
        }
        for f, _ in passed_fields(type(self)):
            if f.name in CAMERA_PARTS and self.cameras is CameraMode.IDEAL:
                continue  # an ideal-camera run's settings stay as they were before real cameras
            if f.name in _DISTURBANCES and getattr(self, f.name) is None:
                continue  # an undisturbed run's settings stay as they were before disturbances
            if f.name == "servo" and self.servo is None:
                continue  # a run without it reports as before there was a servo loop
            settings[f.name] = _report_value(getattr(self, f.name))
        settings["estimator"], settings["planner"] = self.run_estimator.value, self.run_planner.value  # those used
        settings["detector"] = self.run_detector.value
        settings["calibration"] = self.calibration
        return settings


@dataclass(frozen=True)
class SweepSettings:
    """A noise sweep: one run of ``run`` per level of ``kind`` (the other kind off), its
    summaries in ``report`` (JSON) and its robustness curves in ``plots`` (a directory)."""

    run: RunSettings
    kind: NoiseKind
    levels: tuple[float, ...]
    report: Path | None = None
    plots: Path | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "levels", tuple(float(x) for x in self.levels))
        if not self.levels or any(not x >= 0 for x in self.levels):
            raise ValueError(f"levels: expected non-negative noise levels, got {list(self.levels)}")

    def level_run(self, level: float) -> RunSettings:
        """The settings of the run at ``level``: this noise at that level, the other swept kind off,
        no outputs, a log folder of its own."""
        noise = {kind.value: level if kind is self.kind else 0.0 for kind in NoiseKind}
        log_dir = None if self.run.log_dir is None else Path(self.run.log_dir) / f"{self.kind.value}_{level:g}"
        return dataclasses.replace(self.run, **noise, log_dir=log_dir, report=None, plots=None, record=None, view=None)


@dataclass(frozen=True)
class RecordSettings:
    """Record world ``world_id`` into ``path`` until stopped or for ``duration_s``; ``run_settings``
    (how the recorded run was made) go into the file's metadata."""

    path: Path
    world_id: str = "lab"
    duration_s: float | None = None
    # Left out of the hash (a mapping has none) but compared, so equal settings hash alike.
    run_settings: Mapping = field(default_factory=dict, hash=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "run_settings", MappingProxyType(dict(self.run_settings)))
        keys.check_chunk(self.world_id, "world id")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ValueError(f"duration_s must be positive, got {self.duration_s!r}")


@dataclass(frozen=True)
class ReplaySettings:
    """Replay ``side`` of the recording ``path``, under ``world_id`` if given.

    ``speed``: the recorded gaps divided by it; None replays in lockstep, as fast as the live
    peer answers (waiting up to ``answer_timeout_s`` per answer). ``check`` (world side only)
    compares the live controller's commands with the recorded ones. The live counterpart has
    ``peer_timeout_s`` to appear.
    """

    path: Path
    side: ReplaySide = ReplaySide.WORLD
    world_id: str | None = None
    speed: float | None = None
    check: bool = False
    peer_timeout_s: float = 30.0
    answer_timeout_s: float = 5.0

    def __post_init__(self) -> None:
        if not isinstance(self.side, ReplaySide):
            raise ValueError(f"side must be a ReplaySide ({', '.join(s.value for s in ReplaySide)}), got {self.side!r}")
        if self.speed is not None and not self.speed > 0:
            raise ValueError(f"speed must be positive, got {self.speed!r}")
        if self.check and self.side is not ReplaySide.WORLD:
            raise ValueError("check compares a live controller's commands: it needs the world side")
        if self.world_id is not None:
            keys.check_chunk(self.world_id, "world id")
