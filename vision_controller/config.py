"""The per-frame pipeline's settings (``PlannerConfig``), its choices as enums, and each profile's
pipeline (``pipeline_for``); importable without Zenoh."""

from __future__ import annotations

import enum
from dataclasses import dataclass, replace

import numpy as np

from protocol.conventions import Profile
from vision_controller.arm.ik_selection import within_limits
from vision_controller.arm.model import ArmModel
from vision_controller.estimation.drag_fit import DragFitConfig
from vision_controller.estimation.prediction import CATCH_PLANE_X_M
from vision_controller.estimation.throw_prior import ThrowerAssumption, throw_prior
from vision_controller.perception.color import GreenThreshold
from vision_controller.perception.scene import SceneConfig
from vision_controller.perception.tracking import TrackerConfig
from vision_controller.planning.interception import InterceptConfig
from vision_controller.servo.observer import ServoConfig

__all__ = [
    "READY_Q_DEG",
    "REAL_CELL_LATENCY_S",
    "REAL_CELL_RELEASE_HOLD_S",
    "REAL_CELL_READY_Q_DEG",
    "REAL_CELL_THROWER",
    "REAL_CELL_THROW_PRIOR_BROADEN",
    "CatchAt",
    "Detector",
    "Estimator",
    "Learning",
    "Planner",
    "PlannerConfig",
    "Profile",
    "Servo",
    "catching_at",
    "pipeline_for",
]

# The thesis's ready pose: the front/no-flip IK solution for the window centre (-3, -0.1, 0.8).
READY_Q_DEG = np.array([14.70, 3.65, 57.98, -11.67, -62.13, 5.52])
READY_Q_DEG.setflags(write=False)
# The real cell, as its set-up sheet gives it (the world's real profile, extended window): where
# its arm waits for a throw, deg, and its nominal loop latency, s.
REAL_CELL_READY_Q_DEG = (7.4, 35.4, 30.6, -15.6, -89.2, 6.9)
REAL_CELL_LATENCY_S = 0.060
# How long before the release the real cell's thrower is known to hold the ball still at its
# release point, s (docs/catcher.md, "The cameras' delay").
REAL_CELL_RELEASE_HOLD_S = 0.1
# What the real cell's thrower is assumed to throw (the extended window's throws, docs/world.md),
# and how much broader than their spread the drag fit's prior on the throws is
# (docs/catcher.md, "A prior on the cell's throws").
REAL_CELL_THROWER = ThrowerAssumption()
REAL_CELL_THROW_PRIOR_BROADEN = 1.0


class Detector(enum.Enum):
    """How the ball is found in an image."""

    COLOR = "color"  # the largest green blob (thesis 5.1)
    # The ball among the green things that move: a green background per camera, candidates gated
    # by size and the track's prediction, the blur fitted (perception.scene)
    SCENE = "scene"


class Estimator(enum.Enum):
    """How the throw is identified from the observations."""

    THESIS = "thesis"  # regression on triangulated samples (eq. 16)
    RAYS = "rays"  # the throw fitted straight to every image observation (identify_from_rays)
    DRAG = "drag"  # the throw in air fitted robustly to every observation (identify_with_drag)


class Planner(enum.Enum):
    """How the catch is planned from the identified throw."""

    PLANE = "plane"  # thesis 6.2-6.3: the crossing of X = X_P, gripper along world +x
    INTERCEPT = "intercept"  # a catch along the flight reachable in time, timed grasp (interception)


class CatchAt(enum.Enum):
    """Where a catch counts, as the cell defines its task: where the intercept planner may catch."""

    REGION = "region"  # anywhere in the catch region the gripper holds the ball (a real cell)
    PLANE = "plane"  # at the thesis's plane X = X_P only, where its lab judges a catch (thesis 6.2)


class Servo(enum.Enum):
    """Whether the controller checks where the arm and the cameras really are (docs/servo.md)."""

    OPEN = "open"  # it believes the calibration and the arm's kinematics
    # Each camera's place corrected online from the gripper's markers it sees, so the ball is
    # tracked and caught in the frame where ball and gripper were measured together.
    CLOSED = "closed"


class Learning(enum.Enum):
    """What the controller carries from one throw to the next (the drag-aware catcher learns)."""

    # The drag prior finished throws taught, the measured loop latency, the servo's camera corrections.
    ACROSS_THROWS = "across-throws"
    # Nothing: every throw starts from the priors alone (the servo learns each throw's cameras from
    # that throw's own images), so its result does not depend on the throws before it (and a run
    # split into shards gives the single run's results).
    PER_THROW = "per-throw"


@dataclass(frozen=True)
class PlannerConfig:
    """The pipeline's settings; the defaults are the thesis's pipeline (``pipeline_for``)."""

    arm: ArmModel = ArmModel()
    # Where the cell's arm waits for a throw (deg): the pose commanded before the first estimate
    # and the one every motion plan of a throw starts from.
    ready_q_deg: tuple[float, ...] = tuple(READY_Q_DEG.tolist())
    X_P: float = CATCH_PLANE_X_M
    first_prediction_sample: int = 6  # thesis 6.2: samples 1..6 give the first prediction
    threshold: GreenThreshold = GreenThreshold()
    detector: Detector = Detector.COLOR
    scene: SceneConfig = SceneConfig()  # the SCENE detector's settings
    # Where to look for the ball in each image; None searches every image whole (same centroids).
    tracking: TrackerConfig | None = TrackerConfig()
    # RAYS starts predicting from as many observations as ``first_prediction_sample`` two-camera
    # samples would give.
    estimator: Estimator = Estimator.THESIS
    planner: Planner = Planner.PLANE
    # DRAG starts on a rough estimate from two frame pairs, so the arm is moving early.
    drag_first_observations: int = 4
    drag: DragFitConfig = DragFitConfig()
    # With a prior on the throws (``drag.prior``), the first fit comes once this many observations
    # of the flight (t > 0) are in (0: from the release point alone, the prior's catch).
    prior_first_in_flight: int = 1
    # INTERCEPT: the first command waits for a catch whose 1-sigma lateral uncertainty is below this (m).
    first_command_sigma_m: float = float("inf")
    # ACROSS_THROWS learns the cell's k over the throws (DragPrior), with this throw-to-throw
    # spread of k (1/m) assumed, and keeps the measured loop latency.
    learning: Learning = Learning.ACROSS_THROWS
    drag_spread_per_m: float = 0.0015
    intercept: InterceptConfig = InterceptConfig()
    latency_s: float = 0.0  # the loop latency assumed until the robot's reports measure it
    # The cell's thrower holds the ball still at its release point until it lets go: an image
    # exposed up to this long before the release observes the release point (at t = 0). 0: the
    # images before the release are left out (a hand that moves the ball before letting go).
    release_hold_s: float = 0.0
    # The fingers are shut this long after the ball reaches the palm. The real cell's gripper, at
    # rest, holds a ball whose fingers shut 0 to 100 ms after it lands on the palm; an arm still
    # moving lets the ball roll off the palm sooner, so early in that range.
    shut_after_s: float = 0.02
    horizon_s: float = 1.0  # how far ahead of a command's effect the flight is predicted
    servo: Servo = Servo.OPEN
    servo_loop: ServoConfig = ServoConfig()  # CLOSED: the markers' detector and the corrections' learning

    def __post_init__(self) -> None:
        for name, kind in (
            ("detector", Detector),
            ("estimator", Estimator),
            ("planner", Planner),
            ("learning", Learning),
            ("servo", Servo),
        ):
            if not isinstance(value := getattr(self, name), kind):
                members = ", ".join(m.value for m in kind)
                raise ValueError(f"{name} must be one of {kind.__name__} ({members}), got {value!r}")
        if self.planner is Planner.INTERCEPT and self.estimator is not Estimator.DRAG:
            raise ValueError(
                f"planner {self.planner.value} needs estimator {Estimator.DRAG.value} (it plans with the"
                f" estimate's covariance), got estimator {self.estimator.value}"
            )
        if self.servo is Servo.CLOSED and self.planner is not Planner.INTERCEPT:
            raise ValueError(
                f"servo {self.servo.value} needs planner {Planner.INTERCEPT.value} (it follows the robot's"
                f" states for the joints its images show), got planner {self.planner.value}"
            )
        if not (np.isfinite(self.latency_s) and 0.0 <= self.latency_s <= 1.0):
            raise ValueError(f"latency must be in [0, 1000] ms, got {1e3 * self.latency_s:g} ms")
        if not (np.isfinite(self.release_hold_s) and 0.0 <= self.release_hold_s <= 1.0):
            raise ValueError(f"release hold must be in [0, 1000] ms, got {1e3 * self.release_hold_s:g} ms")
        if not self.first_command_sigma_m > 0:
            raise ValueError(f"first_command_sigma_m must be > 0, got {self.first_command_sigma_m}")
        if self.prior_first_in_flight < 0:
            raise ValueError(f"prior_first_in_flight must be >= 0, got {self.prior_first_in_flight}")
        if self.drag_first_observations < self.drag.min_observations:
            raise ValueError(
                f"drag_first_observations must be >= drag.min_observations ({self.drag.min_observations}),"
                f" got {self.drag_first_observations}"
            )
        ready = tuple(float(q) for q in np.asarray(self.ready_q_deg, dtype=float).ravel())
        if len(ready) != 6 or not within_limits(self.arm.geometry, np.deg2rad(ready)):
            raise ValueError(f"ready pose must be 6 joint angles (deg) in the arm's ranges, got {self.ready_q_deg}")
        object.__setattr__(self, "ready_q_deg", ready)

    @property
    def learn_drag(self) -> bool:
        return self.learning is Learning.ACROSS_THROWS


def catching_at(catch_at: CatchAt, intercept: InterceptConfig = InterceptConfig(), X_P: float = CATCH_PLANE_X_M):
    """``intercept`` for a cell that counts a catch ``catch_at``: at the plane, its region is that
    one plane, and it follows every estimate to the crossing (judged where the ball crosses, not
    held: nothing has to settle)."""
    if catch_at is CatchAt.REGION:
        return intercept
    if catch_at is CatchAt.PLANE:
        return replace(intercept, x_near_m=X_P, x_far_m=X_P, preferred_x_m=X_P, keep_within_m=0.0)
    raise ValueError(f"catch_at must be a CatchAt, got {catch_at!r}")


def pipeline_for(profile: Profile) -> PlannerConfig:
    """The profile's pipeline: the thesis's (regression, plane, no latency, its ready pose), or the
    real cell's catcher (drag fit under the prior on its thrower's throws, intercept anywhere in the
    region, its latency, ready pose and thrower's hold)."""
    if profile is Profile.THESIS:
        return PlannerConfig()
    if profile is Profile.REAL:
        return PlannerConfig(
            ready_q_deg=REAL_CELL_READY_Q_DEG,
            estimator=Estimator.DRAG,
            planner=Planner.INTERCEPT,
            drag=DragFitConfig(prior=throw_prior(REAL_CELL_THROWER, REAL_CELL_THROW_PRIOR_BROADEN)),
            latency_s=REAL_CELL_LATENCY_S,
            release_hold_s=REAL_CELL_RELEASE_HOLD_S,
        )
    raise ValueError(f"profile must be a Profile, got {profile!r}")
