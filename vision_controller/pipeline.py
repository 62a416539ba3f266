"""``CatchPlanner``: the controller's stages for one throw, frame pair by frame pair, without I/O
(detect, triangulate, identify, predict, plan, IK; ``docs/catcher.md``, the pipeline)."""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import numpy as np

from protocol.conventions import DecisionStatus
from vision_controller.arm.grasp import close_time
from vision_controller.arm.ik_selection import solve
from vision_controller.arm.kinematics import forward
from vision_controller.arm.model import GRIPPER, grasp_pose_world
from vision_controller.arm.motion import CommandedMotion
from vision_controller.cameras.rig import CameraCorrection
from vision_controller.cameras.triangulation import StereoPair
from vision_controller.config import Detector, Estimator, Learning, Planner, PlannerConfig, Servo
from vision_controller.estimation.drag_fit import DragEstimate, DragPrior, identify_with_drag
from vision_controller.estimation.flight import crossing_times
from vision_controller.estimation.prediction import Crossing, predict_crossing
from vision_controller.estimation.regression import ThrowEstimate, identify, identify_from_rays
from vision_controller.perception.scene import SceneDetector
from vision_controller.perception.tracking import BallTracker, Tracked
from vision_controller.planning.catch_choice import choose, committed
from vision_controller.planning.decision import Decision
from vision_controller.planning.interception import CandidateTable, CatchCandidate, candidate_table, still_meets
from vision_controller.servo.gripper_pose import solve_tool_pose
from vision_controller.servo.observer import GripperMarkerModel, MarkerObserver

__all__ = ["CatchPlanner", "Detected", "StereoRig", "timed"]


@contextmanager
def timed(timings: dict[str, float], stage: str) -> Iterator[None]:
    """Time the block as ``stage`` (s) in ``timings``, however it is left."""
    started = time.perf_counter()
    try:
        yield
    finally:
        timings[stage] = time.perf_counter() - started


def _same_cameras(a: StereoRig, b: StereoRig) -> bool:
    """Whether two rigs are the same calibrated cameras (a world back after a lost link, say)."""
    return (
        (a.camera_a, a.camera_b) == (b.camera_a, b.camera_b)
        and np.array_equal(a.P_a, b.P_a)
        and np.array_equal(a.P_b, b.P_b)
        and a.corrections.keys() == b.corrections.keys()
        and all(
            np.array_equal(c.K, b.corrections[cam].K)
            and np.array_equal(c.dist, b.corrections[cam].dist)
            and c.time_offset_s == b.corrections[cam].time_offset_s
            for cam, c in a.corrections.items()
        )
    )


@dataclass(frozen=True)
class Detected:
    """One camera's image searched: what the tracker found (raw image pixels), and the seconds it
    took; ``t_s`` when the image was exposed and ``uv`` the ball's centre undistorted (None: not
    found), as the camera's calibration corrects them (the stamp and the raw centre without one)."""

    tracked: Tracked
    seconds: float
    t_s: float
    uv: np.ndarray | None


@dataclass(frozen=True)
class StereoRig:
    """The two cameras the controller triangulates from, by camera id (``a`` and ``b`` of eq. 12).

    ``corrections``: by camera id, how a calibration file corrects that camera's detections before
    they meet its ``P`` (undistortion, exposure time); a camera without one is taken as it comes.
    """

    camera_a: str
    camera_b: str
    P_a: np.ndarray
    P_b: np.ndarray
    corrections: Mapping[str, CameraCorrection] = field(default_factory=dict)
    pair: StereoPair = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "pair", StereoPair(self.P_a, self.P_b))


class CatchPlanner:
    """Per-throw state: the samples so far and the last command."""

    def __init__(self, rig: StereoRig, config: PlannerConfig = PlannerConfig()):
        self.config = config
        self.servo: MarkerObserver | None = None  # servo CLOSED, once the gripper's markers are known
        self.servo_offsets = 0  # how many last-frame commands the gripper-to-ball offset moved
        self.rig = rig
        self._T_base_world = config.arm.T_base_world
        self.timings: dict[str, float] = {}
        # The drag prior outlives throws: each finished throw teaches it the cell's k.
        self.drag_prior = DragPrior(config.drag, config.drag_spread_per_m)
        self._drag: DragEstimate | None = None
        # The scene detector's backgrounds outlive throws too: the room stays while throws come.
        self._scene = (
            SceneDetector(config.tracking, config.threshold, config.scene)
            if config.detector is Detector.SCENE
            else None
        )
        self.reset()

    def reset(self) -> None:
        """Start a throw afresh; what the last one's estimate said about the drag, and what the
        markers said about the cameras, stay learnt (unless the learning is per throw)."""
        if self.servo is not None and self.config.learning is Learning.PER_THROW:
            self.set_markers(self.servo.markers)  # each throw's cameras learnt from its own images only
        elif self.servo is not None:
            self.servo.new_throw()
        if self._drag is not None and self.config.learn_drag:
            self.drag_prior.add(self._drag, self._drag_config)
        self._drag_config = self.drag_prior.config() if self.config.learn_drag else self.config.drag
        self._t: list[float] = []
        self._p: list[np.ndarray] = []
        self._observations: list[tuple[float, np.ndarray, np.ndarray]] = []  # (t_s, P, uv)
        self._q_deg = np.array(self.config.ready_q_deg, dtype=float)
        self._crossing: Crossing | None = None
        self._drag: DragEstimate | None = None
        self._motion = CommandedMotion(np.deg2rad(self._q_deg), self.config.arm)
        self._choice: CatchCandidate | None = None
        self._t_arrive_s: float | None = None
        self._t_close_s: float | None = None
        self._t_effect_s = 0.0
        self._effect_s: dict[float, float] = {}  # capture time -> when that frame's command acts
        self._latency_s: float | None = None
        if self._scene is None:
            self._tracker = BallTracker(self.config.tracking, self.config.threshold)
        else:
            self._scene.reset()
            self._tracker = self._scene

    @property
    def samples(self) -> int:
        return len(self._t)

    @property
    def rig(self) -> StereoRig:
        """The rig the ball is seen through: the calibrated one, with servo CLOSED each camera as
        corrected when this throw's first observation came."""
        return self._rig

    @rig.setter
    def rig(self, rig: StereoRig) -> None:
        same = hasattr(self, "_calibrated_rig") and _same_cameras(rig, self._calibrated_rig)
        self._rig = self._calibrated_rig = rig
        if self.servo is not None and not same:  # other cameras: what was learnt of the old ones does not hold
            self.set_markers(self.servo.markers)

    def set_markers(self, markers: GripperMarkerModel) -> None:
        """The gripper's markers by their drawing: with servo CLOSED they are looked for from now on."""
        if self.config.servo is not Servo.CLOSED:
            return
        rig = self._calibrated_rig
        self.servo = MarkerObserver(
            markers,
            self.config.arm,
            {rig.camera_a: rig.P_a, rig.camera_b: rig.P_b},
            dict(rig.corrections),
            self.config.servo_loop,
        )

    def _servo_rig(self) -> StereoRig:
        """The calibrated rig with each camera as corrected so far (their corrections noted)."""
        rig = self._calibrated_rig
        cams = (rig.camera_a, rig.camera_b)
        self._rig_xi = {cam: self.servo.applied(cam).xi[:6].copy() for cam in cams}
        self._rig_lens = {cam: c.lens for cam in cams if (c := self.servo.applied(cam)).learns_lens}
        self._rig_offset_s = {
            cam: offset.offset_s for cam in cams if (offset := self.servo.time_offset(cam)) is not None
        }
        a, b = (self.servo.corrected(cam) for cam in cams)
        corrections = dict(rig.corrections)  # the lenses and time offsets as the servo knows them
        for cam in cams:
            if (learnt := self.servo.camera_correction(cam)) is not None:
                corrections[cam] = learnt
        return StereoRig(rig.camera_a, rig.camera_b, a, b, corrections)

    def step(self, t_s: float, pixels: dict[str, np.ndarray | None], *, latency_s: float | None = None) -> Decision:
        """Take one frame pair (camera id -> (h, w, 3) uint8 RGB or None if lost) captured at ``t_s``.

        ``latency_s``: the loop latency measured so far (None: the configured prior); only the
        INTERCEPT planner uses it.
        """
        found = {}
        for cam in (self.rig.camera_a, self.rig.camera_b):
            image = pixels.get(cam)
            if image is not None:
                found[cam] = self.detect(cam, t_s, image)
        return self.step_found(t_s, found, latency_s=latency_s)

    def detect(
        self,
        camera_id: str,
        t_s: float,
        pixels: np.ndarray,
        *,
        joints: tuple[np.ndarray, np.ndarray | None] | None = None,
    ) -> Detected:
        """One camera's image of the frame pair captured at ``t_s``, searched as it comes (a
        camera's images in the order of their frames): ``step_found`` takes the pair's.

        ``joints``: the arm's joints (rad) and their speeds (rad/s, or None) when the image was
        taken, as the robot reported them; with servo CLOSED the gripper's markers are looked for.
        """
        timings: dict[str, float] = {}
        with timed(timings, "segmentation"):
            tracked = self._tracker.detect(camera_id, t_s, pixels)
            if self.servo is not None and joints is not None:
                self.servo.observe(camera_id, pixels, q_rad=joints[0], qd_rad_s=joints[1])
        uv = None if tracked.detection is None else tracked.detection.uv
        correction = self.rig.corrections.get(camera_id)
        if correction is None:
            return Detected(tracked, timings["segmentation"], float(t_s), uv)
        return Detected(
            tracked,
            timings["segmentation"],
            correction.exposure_time_s(t_s),
            None if uv is None else correction.undistort(uv),
        )

    def step_found(self, t_s: float, found: dict[str, Detected], *, latency_s: float | None = None) -> Decision:
        """``step`` from the pair's images already searched by ``detect`` (camera id -> what it
        found): each camera's observation at its own exposure time, a triangulated sample at ``t_s``."""
        cameras = [cam for cam in (self.rig.camera_a, self.rig.camera_b) if cam in found]
        timings = {"segmentation": sum(found[cam].seconds for cam in cameras)}
        with timed(timings, "frame_pair"):
            uv = {cam: found[cam].tracked.detection.uv for cam in cameras if found[cam].tracked.detection is not None}
            seen = {cam: (found[cam].t_s, found[cam].uv) for cam in uv}
            window = {cam: found[cam].tracked.windowed for cam in cameras}
            decision = replace(self._plan(t_s, uv, timings, latency_s, seen=seen), window=window)
        timings["frame_pair"] += timings["segmentation"]
        self.timings = timings
        return decision

    def not_carried_out(self, t_s: float) -> None:
        """The robot never carried out the command answering the frame captured at ``t_s`` (the
        robot's state says which commands it follows): the replay of the arm's motion drops it."""
        t_effect_s = self._effect_s.get(float(t_s))
        if t_effect_s is not None:
            self._motion.drop(t_effect_s)

    def plan(self, t_s: float, uv: dict[str, np.ndarray], *, latency_s: float | None = None) -> Decision:
        """``step`` from centroids already found: camera id -> (2,) pixel, for the cameras that saw
        the ball in the frame pair captured at ``t_s`` (a replay of traces, a test)."""
        timings: dict[str, float] = {}
        with timed(timings, "frame_pair"):
            decision = self._plan(t_s, {cam: np.asarray(c, dtype=float) for cam, c in uv.items()}, timings, latency_s)
        self.timings = timings
        return decision

    def _plan(
        self, t_s: float, uv: dict, timings: dict, latency_s: float | None = None, *, seen: dict | None = None
    ) -> Decision:
        """``uv``: the centroids in the images (the decision's); ``seen``: camera id -> (exposure
        time, centroid undistorted) for the math, by default ``(t_s, uv)``."""
        cfg = self.config
        if self.servo is not None and not self._observations:
            # Before the ball's first ray the rig may follow the corrections; after, the throw keeps it.
            self._rig = self._servo_rig()
        rig = self.rig
        if seen is None:
            seen = {cam: (t_s, c) for cam, c in uv.items()}
        for cam, P in ((rig.camera_a, rig.P_a), (rig.camera_b, rig.P_b)):
            if cam not in seen:
                continue
            t_cam, uv_cam = seen[cam]
            if t_cam >= 0.0:
                self._observations.append((float(t_cam), P, uv_cam))
            elif t_cam >= -cfg.release_hold_s:
                # Exposed before the release (t = 0): the ball still in the hand, which holds it
                # at the release point: the flight's start, seen before the cameras' delay lets
                # the controller see the flight itself.
                self._observations.append((0.0, P, uv_cam))
        p_world = None
        if rig.camera_a in seen and rig.camera_b in seen:
            with timed(timings, "triangulation"):
                p_world = rig.pair.triangulate(seen[rig.camera_a][1], seen[rig.camera_b][1])
            if p_world is not None:
                self._t.append(float(t_s))
                self._p.append(p_world)
        if cfg.estimator is Estimator.DRAG:
            self._latency_s = cfg.latency_s if latency_s is None else float(latency_s)
            self._t_effect_s = float(t_s) + self._latency_s
            self._effect_s[float(t_s)] = self._t_effect_s
            return self._plan_drag(t_s, uv, p_world, timings)
        if cfg.estimator is Estimator.THESIS:
            if not uv.keys() >= {rig.camera_a, rig.camera_b}:
                return self._keep(DecisionStatus.SAMPLE_LOST, uv)
            if p_world is None:
                return self._keep(DecisionStatus.TRIANGULATION_DEGENERATE, uv)
            if self.samples < cfg.first_prediction_sample:
                return self._keep(DecisionStatus.COLLECTING_SAMPLES, uv, p_world)
        else:
            if not uv:
                return self._keep(DecisionStatus.SAMPLE_LOST, uv)
            if len(self._observations) < 2 * cfg.first_prediction_sample:
                return self._keep(DecisionStatus.COLLECTING_SAMPLES, uv, p_world)

        with timed(timings, "identification"):
            if cfg.estimator is Estimator.THESIS:
                estimate = identify(np.array(self._t), np.array(self._p))
            else:
                t, P, uvs = zip(*self._observations)
                estimate = identify_from_rays(np.array(t), np.array(P), np.array(uvs))
        if estimate is None:
            return self._keep(DecisionStatus.IDENTIFICATION_DEGENERATE, uv, p_world)
        with timed(timings, "prediction"):
            crossing = predict_crossing(estimate, X_P=cfg.X_P)
        if crossing is None or crossing.t_P <= t_s:
            return self._keep(DecisionStatus.NO_CROSSING_AHEAD, uv, p_world, estimate)

        return self._command_plane(crossing, uv, p_world, estimate, timings)

    def _command_plane(
        self, crossing: Crossing, uv: dict, p_world, estimate: ThrowEstimate, timings: dict, **extra
    ) -> Decision:
        """Thesis 6.3: the grasp point at the crossing, gripper along world +x, IK nearest the last command."""
        cfg = self.config
        with timed(timings, "ik"):
            T_base_tool = self._T_base_world @ grasp_pose_world(crossing.point)
            result = solve(cfg.arm, T_base_tool, np.deg2rad(self._q_deg))
        if not result.ok:
            detail = f"grasp point {np.round(crossing.point, 3).tolist()}: {result.reason}"
            return self._keep(DecisionStatus.UNREACHABLE, uv, p_world, estimate, detail)
        self._q_deg = np.rad2deg(result.q)
        self._crossing = crossing
        return Decision(
            self._q_deg.copy(), self.samples, DecisionStatus.PREDICTED, crossing, estimate, p_world, uv, **extra
        )

    def _plan_drag(self, t_s: float, uv: dict, p_world, timings: dict) -> Decision:
        cfg = self.config
        if not uv:
            return self._keep(DecisionStatus.SAMPLE_LOST, uv, p_world)
        # The release point alone (the thrower's hold) says nothing of the velocity: two
        # observations of the flight at least, or the fit is singular; a prior on the throws
        # holds what fewer leave open.
        in_flight = sum(1 for t_obs, _, _ in self._observations if t_obs > 0.0)
        if self._drag_config.prior is None:
            ready = len(self._observations) >= cfg.drag_first_observations and in_flight >= 2
        else:
            ready = (
                len(self._observations) >= self._drag_config.prior_min_observations
                and in_flight >= cfg.prior_first_in_flight
            )
        if not ready:
            return self._keep(DecisionStatus.COLLECTING_SAMPLES, uv, p_world)
        with timed(timings, "identification"):
            t, P, uvs = zip(*self._observations)
            drag = identify_with_drag(
                np.array(t), np.array(P), np.array(uvs), previous=self._drag, config=self._drag_config
            )
        if drag is None:
            return self._keep(DecisionStatus.IDENTIFICATION_DEGENERATE, uv, p_world)
        self._drag = drag
        estimate = drag.as_throw_estimate()
        with timed(timings, "prediction"):
            flight = drag.flight(self._t_effect_s + cfg.horizon_s, cfg.drag.step_s)
            t_P = float(crossing_times(flight, [cfg.X_P])[0]) if cfg.planner is Planner.PLANE else None
        if t_P is not None:
            if not np.isfinite(t_P) or t_P <= t_s:
                return self._keep(DecisionStatus.NO_CROSSING_AHEAD, uv, p_world, estimate)
            point = flight.at([t_P])[0][0]
            crossing = Crossing(t_P=t_P, X_P=float(cfg.X_P), Y_P=float(point[1]), Z_P=float(point[2]))
            return self._command_plane(crossing, uv, p_world, estimate, timings, drag_k_per_m=drag.k_per_m)
        with timed(timings, "ik"):
            kept = None if self._choice is None else self._still_meets(drag, flight)
            if kept is None:
                # Committed, the choice can only fall on the last one's pose: no other is weighed.
                is_committed = committed(self._choice, self._t_effect_s, cfg.intercept)
                options, choice, on_time = self._choose(drag, flight, self._choice.pose_key if is_committed else None)
        if kept is not None:
            return self._command_intercept(kept, kept.on_time, uv, p_world, estimate, new_target=False)
        if choice is None:
            previous = self._choice
            if is_committed:
                detail = f"committed to the catch at t = {previous.t_catch_s:.3f} s"
                return self._keep(DecisionStatus.NO_CROSSING_AHEAD, uv, p_world, estimate, detail)
            if not options:
                return self._keep(DecisionStatus.NO_CROSSING_AHEAD, uv, p_world, estimate, "no crossing of the region")
            detail = f"none of {len(options)} catch candidates reachable"
            return self._keep(DecisionStatus.UNREACHABLE, uv, p_world, estimate, detail)
        if self._choice is None and choice.sigma_lateral_m > cfg.first_command_sigma_m:
            # The arm waits at its ready pose until a catch is known well enough to move for.
            detail = f"first catch 1-sigma {1e3 * choice.sigma_lateral_m:.0f} mm"
            return self._keep(DecisionStatus.COLLECTING_SAMPLES, uv, p_world, estimate, detail)
        return self._command_intercept(choice, on_time, uv, p_world, estimate, new_target=True)

    def _still_meets(self, drag: DragEstimate, flight) -> CatchCandidate | None:
        """The last choice, if keeping its command still catches on the newest estimate."""
        cfg = self.config
        return still_meets(
            self._choice,
            drag,
            flight,
            motion=self._motion,
            t_effect_s=self._t_effect_s,
            arm=cfg.arm,
            config=cfg.intercept,
        )

    def _choose(self, drag: DragEstimate, flight, pose_key) -> tuple[CandidateTable, CatchCandidate | None, bool]:
        """This frame's candidates (only those of ``pose_key`` if given), the one to command, and
        whether it is on time."""
        cfg = self.config
        options = candidate_table(
            drag,
            flight,
            motion=self._motion,
            t_effect_s=self._t_effect_s,
            q_near=np.deg2rad(self._q_deg),
            arm=cfg.arm,
            config=cfg.intercept,
            pose_key=pose_key,
        )
        row, on_time = choose(options, self._t_effect_s, previous=self._choice, config=cfg.intercept)
        return options, None if row is None else options.row(row), on_time

    def _command_intercept(
        self, choice: CatchCandidate, on_time: bool, uv: dict, p_world, estimate: ThrowEstimate, new_target: bool
    ) -> Decision:
        """Command ``choice``: its joints (with an arrival time when ``new_target``, else the last
        command's target and arrival kept), the grasp timed from its catch time."""
        cfg = self.config
        self._choice = choice
        self._crossing = Crossing(choice.t_catch_s, *(float(c) for c in choice.p_world))
        if new_target:
            q = choice.q
            if not on_time and cfg.intercept.pass_through > 0.0:
                # Late, the arm is sent past the catch, to be nearer it when the ball comes than
                # stopping there would have it.
                through = self._motion.passing_target(self._t_effect_s, choice.q, choice.t_catch_s)
                if through is not None:
                    q = choice.q + cfg.intercept.pass_through * (through - choice.q)
            self._q_deg = np.rad2deg(q)
            self._t_arrive_s = choice.t_catch_s - cfg.intercept.margin_s
        elif self.servo is not None and (self._t_close_s is None or self._t_effect_s < self._t_close_s):
            self._servo_offset()
        self._t_close_s = close_time(
            choice.t_catch_s,
            self._t_effect_s,
            previous_s=self._t_close_s,
            shut_after_s=cfg.shut_after_s,
            gripper=GRIPPER,
        )
        self._motion.command(self._t_effect_s, np.deg2rad(self._q_deg), t_arrive_s=self._t_arrive_s)
        slack_s = choice.slack_s(self._t_effect_s, cfg.intercept.margin_s)
        detail = "" if on_time else f"best effort: the arm arrives {-1e3 * slack_s:.0f} ms late"
        return Decision(
            self._q_deg.copy(),
            self.samples,
            DecisionStatus.PREDICTED if on_time else DecisionStatus.TOO_LATE,
            self._crossing,
            estimate,
            p_world,
            uv,
            detail,
            **self._intercept_fields(),
        )

    def _intercept_fields(self) -> dict:
        """The Decision fields of the drag estimator, the intercept planner and the servo loop, as
        last decided."""
        if self.config.estimator is not Estimator.DRAG:
            return {}
        fields = {"drag_k_per_m": None if self._drag is None else self._drag.k_per_m}
        if self.servo is not None:
            fields["servo_correction"] = self._applied_correction()
            if self._rig is not self._calibrated_rig:
                fields.update(servo_lens=dict(self._rig_lens), servo_time_offset_s=dict(self._rig_offset_s))
        if self.config.planner is Planner.INTERCEPT:
            fields.update(
                t_arrive_s=self._t_arrive_s,
                t_close_s=self._t_close_s,
                catch_sigma_m=None if self._choice is None else self._choice.sigma_lateral_m,
                latency_s=self._latency_s,
            )
        return fields

    def _servo_offset(self) -> None:
        """The last frames, the arm still at its target: where both cameras see the gripper against
        where the kinematics put it, in the frame the ball was seen in; a lateral offset between
        ``offset_min_m`` and ``offset_max_m`` is commanded away (the ball and the gripper measured
        together, what is common to both cancels)."""
        cfg, rig, servo = self.config, self._rig, self.servo
        views = [servo.still_view(cam) for cam in (rig.camera_a, rig.camera_b)]
        if any(v is None for v in views) or not np.allclose(views[0][2], views[1][2], atol=1e-4):
            return
        q = views[0][2]
        if not np.allclose(q, np.deg2rad(self._q_deg), atol=np.deg2rad(0.05)):
            return  # not at the commanded target (or it moved already)
        T_fk = cfg.arm.T_world_base @ forward(cfg.arm.geometry, q)
        pose = solve_tool_pose(
            projections=[rig.P_a, rig.P_b],
            uv=[v[0] for v in views],
            sigma_px=[v[1] for v in views],
            positions_tool_m=servo.markers.positions_tool_m,
            T_world_tool_guess=T_fk,
        )
        if pose is None:
            return
        z = T_fk[:3, 2]  # the approach axis: an offset along it only moves the ball along the paddles
        e = pose.T_world_tool[:3, 3] - T_fk[:3, 3]
        lateral = e - (e @ z) * z
        P_lateral = np.eye(3) - np.outer(z, z)
        sigma_m = float(np.sqrt(np.trace(P_lateral @ pose.covariance[3:, 3:] @ P_lateral)))
        size = float(np.linalg.norm(lateral))
        if not max(servo.config.offset_min_m, 2.0 * sigma_m) <= size <= servo.config.offset_max_m:
            return
        T_target = T_fk.copy()
        T_target[:3, 3] -= lateral
        result = solve(cfg.arm, self._T_base_world @ T_target, q)
        if result.ok:
            self._q_deg = np.rad2deg(result.q)
            self.servo_offsets += 1

    def _applied_correction(self) -> dict:
        """Camera id -> the correction (6,) the rig in use carries (none: zeros)."""
        rig = self._rig
        if rig is self._calibrated_rig:
            return {cam: np.zeros(6) for cam in (rig.camera_a, rig.camera_b)}
        return dict(self._rig_xi)

    def _keep(
        self,
        status: DecisionStatus,
        uv: dict,
        p_world=None,
        estimate: ThrowEstimate | None = None,
        detail: str = "",
    ) -> Decision:
        """The last command again (the ready pose before any prediction), with the reason."""
        if self._t_arrive_s is not None:  # the robot controller re-plans it from where the arm is
            self._motion.command(self._t_effect_s, np.deg2rad(self._q_deg), t_arrive_s=self._t_arrive_s)
        return Decision(
            self._q_deg.copy(),
            self.samples,
            status,
            self._crossing,
            estimate,
            p_world,
            uv,
            detail,
            **self._intercept_fields(),
        )
