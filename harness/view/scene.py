"""From protocol messages to Rerun log calls, the one code path behind every view of a run;
timelines and entities in docs/harness.md#the-scene and docs/view.md."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import rerun as rr

import protocol
from protocol.conventions import STAGES, DecisionStatus, project, projection
from world_server.cell.layout import BALL_RADIUS_M
from world_server.robot import urdf as robot

from .cell import RERUN_PIXEL_OFFSET, finger_joint_value, log_arm, log_camera, log_cell
from .trajectory import path_ahead

__all__ = ["THROW_GAP_S", "TIMELINE_FRAME", "TIMELINE_RUN", "TIMELINE_SIM", "Scene"]

TIMELINE_RUN = "run_time"
TIMELINE_SIM = "sim_time"
TIMELINE_FRAME = "frame"
THROW_GAP_S = 0.5

# Colours (RGB). The ball is green in the simulation too; the rest only has to be told apart.
_BALL = (40, 200, 60)
_TRUTH = (120, 230, 130)
_TRIANGULATED = (255, 150, 0)
_PATH = (0, 180, 255)
_GRASP = (230, 60, 200)
_TCP = (255, 220, 0)
_CAUGHT = (40, 220, 60)
_MISSED = (235, 50, 50)
_LIMIT = (235, 50, 50)


@dataclass
class _Throw:
    """What the scene keeps of one throw while it lasts."""

    throw_id: int
    offset_s: float  # run_time of this throw's release
    last_t_s: float = 0.0
    truth: list[np.ndarray] = field(default_factory=list)
    tcp: list[np.ndarray] = field(default_factory=list)
    triangulated: list[np.ndarray] = field(default_factory=list)
    grasps: list[tuple[int, float, np.ndarray]] = field(default_factory=list)  # (frame, t_s, grasp_world)
    last_state: tuple[float, np.ndarray] | None = None  # (t_s, q_deg) for speeds by difference
    status: str | None = None
    crossing_world: np.ndarray | None = None  # the true crossing, once the throw has ended
    first_seen_s: float | None = None  # when the controller first found the ball in an image


class Scene:
    """Logs a run's messages into ``recording`` (a ``rerun.RecordingStream``).

    Call ``log_cell()`` once, then ``log(message)`` for every message in arrival order.
    ``counts`` tallies the messages logged, by type name; ``skipped`` those the scene draws
    nothing for (joint commands: the controller's traces show the same prediction, and more).
    """

    def __init__(self, recording: rr.RecordingStream):
        self.rec = recording
        self.counts: dict[str, int] = {}
        self.skipped = 0
        self._throws: dict[int, _Throw] = {}
        self._run_end_s: float | None = None
        self._projections: dict[str, np.ndarray] = {}
        self._arm_joints: list[rr.urdf.UrdfJoint] = []
        self._finger_joints: list[rr.urdf.UrdfJoint] = []

    # -- the static cell ---------------------------------------------------------------------------

    def log_cell(self) -> None:
        """The parts of the cell no message carries (``cell.log_cell``), and the plots' styles."""
        log_cell(self.rec)
        self._log_plot_styles()

    def _log_plot_styles(self) -> None:
        rec = self.rec
        for j, name in enumerate(robot.JOINT_NAMES):
            limit = np.rad2deg(robot.JOINT_LIMITS_RAD[j, 1])
            speed = np.rad2deg(robot.JOINT_SPEED_RAD_S[j])
            rec.log(f"plots/joint_angle/{name}", rr.SeriesLines(names=f"{name} (limit ±{limit:.0f}°)"), static=True)
            rec.log(f"plots/joint_speed/{name}", rr.SeriesLines(names=f"{name} (max {speed:.0f}°/s)"), static=True)
        for plot in ("joint_angle", "joint_speed"):
            for side in ("upper", "lower"):
                rec.log(
                    f"plots/{plot}/limit_{side}", rr.SeriesLines(colors=_LIMIT, widths=1.5, names="limit"), static=True
                )
        for stage in STAGES:
            rec.log(f"plots/stage_ms/{stage}", rr.SeriesLines(names=stage), static=True)

    # -- messages ----------------------------------------------------------------------------------

    def log(self, message: protocol.Message) -> None:
        """Log one message (any protocol message; see ``skipped``)."""
        handler = self._HANDLERS.get(type(message))
        if handler is None:
            self.skipped += 1
            return
        name = type(message).__name__
        self.counts[name] = self.counts.get(name, 0) + 1
        handler(self, message)

    def _throw(self, throw_id: int) -> _Throw:
        throw = self._throws.get(throw_id)
        if throw is None:
            offset = 0.0 if self._run_end_s is None else self._run_end_s + THROW_GAP_S
            throw = self._throws[throw_id] = _Throw(throw_id, offset)
            # Only the current throw's state is needed: a late message of an earlier one finds
            # its own entry, but nothing older than that is kept.
            for old in sorted(self._throws)[:-2]:
                del self._throws[old]
        return throw

    def _at(self, throw_id: int, t_s: float, frame: int) -> _Throw:
        throw = self._throw(throw_id)
        throw.last_t_s = max(throw.last_t_s, t_s)
        run_s = throw.offset_s + t_s
        self._run_end_s = run_s if self._run_end_s is None else max(self._run_end_s, run_s)
        self.rec.set_time(TIMELINE_RUN, duration=run_s)
        self.rec.set_time(TIMELINE_SIM, duration=t_s)
        self.rec.set_time(TIMELINE_FRAME, sequence=frame)
        return throw

    def _camera_info(self, info: protocol.CameraInfo) -> None:
        self._projections[info.camera_id] = projection(info.K, info.T_world_camera)
        log_camera(self.rec, info)

    def _image(self, image: protocol.Image) -> None:
        self._at(image.throw_id, image.t_s, image.frame)
        self.rec.log(f"world/{image.camera_id}/image", rr.Image(image.pixels()))

    def _truth(self, truth: protocol.GroundTruth) -> None:
        throw = self._at(truth.throw_id, truth.t_s, truth.frame)
        throw.truth.append(np.array(truth.ball_world))
        self.rec.log("world/throw/ball", rr.Points3D([truth.ball_world], radii=BALL_RADIUS_M, colors=_BALL))
        self.rec.log("world/throw/truth_track", rr.LineStrips3D([throw.truth], radii=0.004, colors=_TRUTH))
        for cam, P in self._projections.items():
            uv = project(P, truth.ball_world) + RERUN_PIXEL_OFFSET
            self.rec.log(
                f"world/{cam}/image/true_ball",
                rr.Boxes2D(centers=[uv], half_sizes=[[6.0, 6.0]], colors=_TRUTH, labels="true ball", show_labels=False),
            )

    def _robot_state(self, state: protocol.RobotState) -> None:
        throw = self._at(state.throw_id, state.t_s, state.frame)
        rec = self.rec
        if not self._arm_joints:
            self._arm_joints, self._finger_joints = log_arm(rec, real_gripper=state.gripper_closed is not None)
        q_rad = np.deg2rad(state.q_deg)
        for joint, value in zip(self._arm_joints, q_rad):
            rec.log("world/arm/joints", joint.compute_transform(float(value), clamp=False))
        if state.gripper_closed is not None:
            for joint in self._finger_joints:
                rec.log("world/arm/joints", joint.compute_transform(finger_joint_value(joint, state.gripper_closed)))
            rec.log("plots/gripper_closed", rr.Scalars(state.gripper_closed))
        throw.tcp.append(np.array(state.T_world_tool[:3, 3]))
        rec.log("world/throw/tcp_track", rr.LineStrips3D([throw.tcp], radii=0.004, colors=_TCP))

        limits = robot.JOINT_LIMITS_RAD
        angle = np.where(q_rad >= 0, q_rad / limits[:, 1], -q_rad / limits[:, 0])
        if state.qd_deg_s is not None:
            qd_deg_s = np.asarray(state.qd_deg_s)
        elif throw.last_state is not None and state.t_s > throw.last_state[0]:
            qd_deg_s = (state.q_deg - throw.last_state[1]) / (state.t_s - throw.last_state[0])
        else:
            qd_deg_s = None
        throw.last_state = (state.t_s, np.array(state.q_deg))
        for j, name in enumerate(robot.JOINT_NAMES):
            rec.log(f"plots/joint_angle/{name}", rr.Scalars(angle[j]))
            if qd_deg_s is not None:
                rec.log(f"plots/joint_speed/{name}", rr.Scalars(np.deg2rad(qd_deg_s[j]) / robot.JOINT_SPEED_RAD_S[j]))
        for plot in ("joint_angle", "joint_speed"):
            rec.log(f"plots/{plot}/limit_upper", rr.Scalars(1.0))
            rec.log(f"plots/{plot}/limit_lower", rr.Scalars(-1.0))
        if state.commands_rejected is not None:
            rec.log("plots/rejected/joint_commands", rr.Scalars(state.commands_rejected))
        if state.commands_timed_out is not None:
            rec.log("plots/rejected/command_timeouts", rr.Scalars(state.commands_timed_out))

    def _trace(self, trace: protocol.ControllerTrace) -> None:
        throw = self._at(trace.throw_id, trace.t_s, trace.frame)
        rec = self.rec
        for cam, uv in (("cam2", trace.uv_cam2), ("cam3", trace.uv_cam3)):
            entity = f"world/{cam}/image/detected"
            if uv is None:
                rec.log(entity, rr.Clear(recursive=False))
            else:
                rec.log(
                    entity,
                    rr.Points2D(
                        [uv + RERUN_PIXEL_OFFSET],
                        radii=2.5,
                        colors=_TRIANGULATED,
                        labels="detected",
                        show_labels=False,
                    ),
                )
        if trace.p_world is not None:
            throw.triangulated.append(np.array(trace.p_world))
            rec.log("world/throw/triangulated", rr.Points3D(throw.triangulated, radii=0.012, colors=_TRIANGULATED))
        if throw.first_seen_s is None and (trace.uv_cam2 is not None or trace.uv_cam3 is not None):
            throw.first_seen_s = trace.t_s
        if trace.estimate is not None:
            # The drag estimator states the throw at its first observation, the thesis's at release.
            drag = trace.drag_k_per_m is not None
            t0_s = throw.first_seen_s if drag and throw.first_seen_s is not None else 0.0
            path = path_ahead(trace.estimate, trace.t_s, t_to_s=trace.t_P_s, t0_s=t0_s, drag_k_per_m=trace.drag_k_per_m)
            rec.log("world/throw/path_ahead", rr.LineStrips3D([path], radii=0.006, colors=_PATH))
        else:
            rec.log("world/throw/path_ahead", rr.Clear(recursive=False))
        if trace.grasp_world is not None:
            throw.grasps.append((trace.frame, trace.t_s, np.array(trace.grasp_world)))
            if throw.crossing_world is not None:
                # The answer to the last frame pair may come after the throw's end.
                error_mm = 1e3 * np.linalg.norm(trace.grasp_world - throw.crossing_world)
                rec.log(f"plots/prediction_error_mm/throw_{throw.throw_id}", rr.Scalars(error_mm))
            points = [g for _, _, g in throw.grasps]
            rec.log(
                "world/throw/grasp_points",
                rr.Points3D(points, radii=[0.008] * (len(points) - 1) + [0.02], colors=_GRASP),
            )
            if trace.catch_sigma_m is not None:
                rec.log(
                    "world/throw/grasp_sigma",
                    rr.Ellipsoids3D(
                        centers=[trace.grasp_world], radii=[trace.catch_sigma_m], colors=_GRASP, line_radii=0.002
                    ),
                )
        for stage, ms in zip(STAGES, trace.stage_ms):
            rec.log(f"plots/stage_ms/{stage}", rr.Scalars(ms))
        if trace.messages_rejected is not None:
            rec.log("plots/rejected/controller_inputs", rr.Scalars(trace.messages_rejected))
        if trace.status != throw.status:
            throw.status = trace.status
            text = f"throw {trace.throw_id} frame {trace.frame}: {trace.status}"
            if trace.detail:
                text += f" ({trace.detail})"
            level = rr.TextLogLevel.INFO if DecisionStatus(trace.status).is_prediction else rr.TextLogLevel.DEBUG
            rec.log("log/controller", rr.TextLog(text, level=level))

    def _event(self, event: protocol.ThrowEvent) -> None:
        if event.event == "start":
            self._start(event)
        else:
            self._end(event)

    def _start(self, event: protocol.ThrowEvent) -> None:
        self._at(event.throw_id, 0.0, 0)
        self.rec.log("world/throw", rr.Clear(recursive=True))
        for cam in self._projections:
            self.rec.log(f"world/{cam}/image", rr.Clear(recursive=True))
        self.rec.log(
            "log/throw",
            rr.TextLog(
                f"throw {event.throw_id} released at ({event.x0:.2f}, {event.y0:.2f}, {event.z0:.2f}) m, "
                f"v0 {event.v0:.2f} m/s, theta {np.rad2deg(event.theta):.1f}°, phi {np.rad2deg(event.phi):.1f}°",
                level=rr.TextLogLevel.INFO,
            ),
        )

    def _end(self, event: protocol.ThrowEvent) -> None:
        throw = self._throw(event.throw_id)
        t_s = max(event.t_s, throw.last_t_s)
        self._at(event.throw_id, t_s, event.frames)
        rec = self.rec
        colour = _CAUGHT if event.caught else _MISSED
        if event.crossing_world is not None and event.tcp_world is not None:
            rec.log(
                "world/throw/crossing",
                rr.Points3D(
                    [event.crossing_world, event.tcp_world],
                    radii=[BALL_RADIUS_M, 0.012],
                    colors=[colour, _TCP],
                    labels=["true crossing", "grasp point"],
                ),
                rr.LineStrips3D([[event.crossing_world, event.tcp_world]], radii=0.003, colors=colour),
            )
        verdict = "CAUGHT" if event.caught else "missed"
        reason = event.miss_reason or event.reason
        text = f"throw {event.throw_id}: {verdict} ({reason})"
        if event.miss_m is not None:
            text += f", miss {1e3 * event.miss_m:.1f} mm"
        if event.contact_link is not None:
            text += f", first contact: {event.contact_link}"
        rec.log("log/verdict", rr.TextLog(text, level=rr.TextLogLevel.INFO if event.caught else rr.TextLogLevel.WARN))
        if event.crossing_world is not None:
            throw.crossing_world = np.array(event.crossing_world)
            self._prediction_errors(throw)

    def _prediction_errors(self, throw: _Throw) -> None:
        """Known only once the ball has crossed: the series of the throw so far at once."""
        entity = f"plots/prediction_error_mm/throw_{throw.throw_id}"
        name = f"throw {throw.throw_id}"
        self.rec.log(entity, rr.SeriesLines(names=name), rr.SeriesPoints(names=name, marker_sizes=2.0), static=True)
        if not throw.grasps:
            return
        crossing_world = throw.crossing_world
        frames = np.array([f for f, _, _ in throw.grasps])
        t_s = np.array([t for _, t, _ in throw.grasps])
        error_mm = np.array([1e3 * np.linalg.norm(g - crossing_world) for _, _, g in throw.grasps])
        self.rec.send_columns(
            entity,
            indexes=[
                rr.TimeColumn(TIMELINE_RUN, duration=throw.offset_s + t_s),
                rr.TimeColumn(TIMELINE_SIM, duration=t_s),
                rr.TimeColumn(TIMELINE_FRAME, sequence=frames),
            ],
            columns=rr.Scalars.columns(scalars=error_mm),
        )

    _HANDLERS = {
        protocol.CameraInfo: _camera_info,
        protocol.Image: _image,
        protocol.GroundTruth: _truth,
        protocol.RobotState: _robot_state,
        protocol.ControllerTrace: _trace,
        protocol.ThrowEvent: _event,
    }
