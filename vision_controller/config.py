"""The vision controller's settings: the process's (which world, how long to wait for its
calibration, which estimator and planner, the loop latency it assumes) and the per-frame
pipeline's (``PlannerConfig``, with the ``Estimator`` and ``Planner`` choices and the ready pose)."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace

import numpy as np

from protocol import keys
from vision_controller.arm.ik_selection import FRONT_NOFLIP, IKBranch, within_limits
from vision_controller.arm.model import IRB2000, IRB2000_LIMITS, T_WORLD_BASE, ArmGeometry, ArmLimits
from vision_controller.estimation.drag_fit import DragFitConfig
from vision_controller.estimation.prediction import CATCH_PLANE_X_M
from vision_controller.perception.color import GreenThreshold
from vision_controller.perception.tracking import TrackerConfig
from vision_controller.planning.interception import InterceptConfig

__all__ = ["READY_Q_DEG", "CatchAt", "ControllerConfig", "Estimator", "Learning", "Planner", "PlannerConfig"]

# The ready pose the controller commands before its first prediction: the front/no-flip IK
# solution for the window centre (-3, -0.1, 0.8), as the world documents it.
READY_Q_DEG = np.array([14.70, 3.65, 57.98, -11.67, -62.13, 5.52])
READY_Q_DEG.setflags(write=False)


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


class Learning(enum.Enum):
    """What the controller carries from one throw to the next (the drag-aware catcher learns)."""

    ACROSS_THROWS = "across-throws"  # the drag prior finished throws taught, the measured loop latency
    # Nothing: every throw starts from the priors alone, so its result does not depend on the
    # throws before it (and a run split into shards gives the single run's results).
    PER_THROW = "per-throw"


@dataclass(frozen=True)
class PlannerConfig:
    geometry: ArmGeometry = IRB2000
    T_world_base: np.ndarray = field(default_factory=lambda: T_WORLD_BASE.copy())
    ready_q_deg: np.ndarray = field(default_factory=lambda: READY_Q_DEG.copy())
    X_P: float = CATCH_PLANE_X_M
    first_prediction_sample: int = 6  # thesis 6.2: samples 1..6 give the first prediction
    ik_branch: IKBranch = FRONT_NOFLIP
    threshold: GreenThreshold = GreenThreshold()
    # Where to look for the ball in each image; None searches every image whole (same centroids).
    tracking: TrackerConfig | None = TrackerConfig()
    # RAYS starts predicting from as many observations as ``first_prediction_sample`` two-camera
    # samples would give.
    estimator: Estimator = Estimator.THESIS
    planner: Planner = Planner.PLANE
    # DRAG starts on a rough estimate from two frame pairs, so the arm is moving early.
    drag_first_observations: int = 4
    drag: DragFitConfig = DragFitConfig()
    # Learn the cell's k over the throws (DragPrior), the throw-to-throw spread of k (1/m) assumed.
    learn_drag: bool = True
    drag_spread_per_m: float = 0.0015
    intercept: InterceptConfig = InterceptConfig()
    limits: ArmLimits = IRB2000_LIMITS
    latency_s: float = 0.0  # the loop latency assumed until measured (the step's latency_s)
    # The fingers are shut this long after the ball reaches the palm. The real cell's gripper, at
    # rest, holds a ball whose fingers shut 0 to 100 ms after it lands on the palm; an arm still
    # moving lets the ball roll off the palm sooner, so early in that range.
    shut_after_s: float = 0.02
    horizon_s: float = 1.0  # how far ahead of a command's effect the flight is predicted

    def __post_init__(self) -> None:
        if not isinstance(self.estimator, Estimator):
            raise ValueError(f"estimator must be an Estimator, got {self.estimator!r}")
        if not isinstance(self.planner, Planner):
            raise ValueError(f"planner must be a Planner, got {self.planner!r}")
        if self.planner is Planner.INTERCEPT and self.estimator is not Estimator.DRAG:
            raise ValueError(
                f"planner {self.planner.value} needs estimator {Estimator.DRAG.value} (it plans with the"
                f" estimate's covariance), got estimator {self.estimator.value}"
            )
        if not (np.isfinite(self.latency_s) and 0.0 <= self.latency_s <= 1.0):
            raise ValueError(f"latency_s must be in [0, 1] s, got {self.latency_s}")
        if self.drag_first_observations < self.drag.min_observations:
            raise ValueError(
                f"drag_first_observations must be >= drag.min_observations ({self.drag.min_observations}),"
                f" got {self.drag_first_observations}"
            )


@dataclass(frozen=True)
class ControllerConfig:
    world_id: str = "lab"
    calibration_timeout_s: float = 30.0
    estimator: Estimator = Estimator.THESIS
    planner: Planner = Planner.PLANE
    latency_s: float = 0.0  # the loop latency assumed until the robot's reports measure it
    state_wait_s: float = 0.25  # intercept: how long a frame pair may wait for its robot state
    learning: Learning = Learning.ACROSS_THROWS
    catch_at: CatchAt = CatchAt.REGION
    # Where the cell's arm waits for a throw (deg), as the cell's set-up says: the pose commanded
    # before the first estimate and the one every motion plan of a throw starts from.
    ready_q_deg: tuple[float, ...] = tuple(READY_Q_DEG.tolist())

    def __post_init__(self) -> None:
        keys.check_chunk(self.world_id, "world id")
        if not (np.isfinite(self.calibration_timeout_s) and self.calibration_timeout_s > 0):
            raise ValueError(f"calibration timeout must be a finite number of s > 0, got {self.calibration_timeout_s}")
        if not isinstance(self.estimator, Estimator):
            raise ValueError(f"estimator must be an Estimator, got {self.estimator!r}")
        if not isinstance(self.planner, Planner):
            raise ValueError(f"planner must be a Planner, got {self.planner!r}")
        if not (np.isfinite(self.latency_s) and 0.0 <= self.latency_s <= 1.0):
            raise ValueError(f"latency must be in [0, 1000] ms, got {1e3 * self.latency_s:g} ms")
        if not isinstance(self.catch_at, CatchAt):
            raise ValueError(f"catch_at must be a CatchAt, got {self.catch_at!r}")
        if not isinstance(self.learning, Learning):
            raise ValueError(f"learning must be a Learning, got {self.learning!r}")
        if not self.state_wait_s >= 0:
            raise ValueError(f"state_wait_s must be >= 0, got {self.state_wait_s}")
        q_rad = np.deg2rad(np.asarray(self.ready_q_deg, dtype=float))
        if q_rad.shape != (6,) or not within_limits(IRB2000, q_rad):
            raise ValueError(f"ready pose must be 6 joint angles (deg) in the arm's ranges, got {self.ready_q_deg}")

    def planner_config(self) -> PlannerConfig:
        """The pipeline's settings these options select (raises ValueError on a bad combination)."""
        intercept = InterceptConfig()
        if self.catch_at is CatchAt.PLANE:
            x_m = PlannerConfig.X_P
            # Judged where the ball crosses, not held: follow every estimate, no settling.
            intercept = replace(intercept, x_near_m=x_m, x_far_m=x_m, preferred_x_m=x_m, keep_within_m=0.0)
        return PlannerConfig(
            ready_q_deg=np.array(self.ready_q_deg, dtype=float),
            estimator=self.estimator,
            planner=self.planner,
            latency_s=self.latency_s,
            learn_drag=self.learning is Learning.ACROSS_THROWS,
            intercept=intercept,
        )
