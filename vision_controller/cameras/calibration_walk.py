"""The calibrating arm's walk through its plan, frame by frame: the joints to command, when the arm has
settled at a stop, the target's centroids gathered there, and the timing moves' frames and reports."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from vision_controller.arm.kinematics import forward
from vision_controller.arm.model import ArmModel
from vision_controller.cameras.calibration_plan import CalibrationPlan
from vision_controller.cameras.extrinsics import CameraModel, project_px

__all__ = ["StopRecord", "TimingRecord", "WalkSettings", "CalibrationWalk", "settled_since"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class WalkSettings:
    """When the arm counts as settled and how many frames a stop takes.

    ``frames_per_stop``: frames whose exposure is known to follow the arm's arrival, averaged per
    camera (a camera that found the target in fewer than ``min_seen`` of them did not see it
    there). Settled: the last ``still_reports`` reported joints, all reported after the stop was
    commanded, span at most ``still_deg`` per joint and lie within ``near_deg`` of the command. A
    frame's exposure lies at most ``max_delay_s`` before its stamp; its expected place in an image
    is the target at ``nominal_delay_s`` before the stamp. A stop the arm has not settled at within
    ``settle_timeout_s`` of its command is given up. ``delay_margin_s`` is added to a time offset the
    timing moves showed, for ``CalibrationWalk.know_delays``. Once those offsets and the robot's
    latency (command to first reported motion, from the timing moves) are known, the next stop is
    commanded with a stop's last-but-one frame: its last frame is exposed before the arm can move,
    and is dropped if it was not.
    """

    frames_per_stop: int = 2
    min_seen: int = 1
    still_reports: int = 4
    still_deg: float = 0.005
    near_deg: float = 1.0
    max_delay_s: float = 0.08
    nominal_delay_s: float = 0.04
    settle_timeout_s: float = 3.0
    delay_margin_s: float = 0.005

    def __post_init__(self) -> None:
        if not 1 <= self.min_seen <= self.frames_per_stop:
            raise ValueError(f"min_seen must be in 1..frames_per_stop ({self.frames_per_stop}), got {self.min_seen}")
        if self.still_reports < 2:
            raise ValueError(f"still_reports must be >= 2, got {self.still_reports}")
        for name in ("still_deg", "near_deg", "max_delay_s", "nominal_delay_s", "settle_timeout_s", "delay_margin_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")


@dataclass(frozen=True, eq=False)
class StopRecord:
    """What one stop gave: the tool pose by the reported joints, and each camera's centroids.

    Attributes
    ----------
    T_base_tool : ndarray, shape (4, 4)
        The controller's kinematics of the joints reported while the arm stood there (their mean).
    uv_frames : dict of str to ndarray, shape (n, 2)
        Per camera, the target's centroid in each frame it was found in (pixels, distorted image).
    min_seen : int
        How many frames a camera must have found the target in for the stop to count for it.
    """

    T_base_tool: np.ndarray
    uv_frames: dict[str, np.ndarray]
    min_seen: int

    def uv(self, cam: str) -> np.ndarray:
        """The mean centroid (2,) in camera ``cam``; NaN when it found the target too rarely."""
        frames = self.uv_frames.get(cam, np.zeros((0, 2)))
        return frames.mean(axis=0) if len(frames) >= self.min_seen else np.full(2, np.nan)


@dataclass(frozen=True, eq=False)
class TimingRecord:
    """The timing moves as recorded from their start on: the robot's reports and each camera's frames.

    Attributes
    ----------
    t_robot_s : ndarray, shape (J,)
        The reports' times, robot clock, strictly increasing.
    q_robot : ndarray, shape (J, 6)
        The reported joints (rad).
    t_stamp_s : dict of str to ndarray, shape (K,)
        Per camera, the frames' stamps.
    uv : dict of str to ndarray, shape (K, 2)
        Per camera, the target's centroid in each frame; NaN rows where it was not found.
    """

    t_robot_s: np.ndarray
    q_robot: np.ndarray
    t_stamp_s: dict[str, np.ndarray]
    uv: dict[str, np.ndarray]


def settled_since(t_s: np.ndarray, q_deg: np.ndarray, q_target_deg, settings: WalkSettings) -> float | None:
    """The time of the first of the last ``still_reports`` reports if the arm has settled at
    ``q_target_deg`` by them (``WalkSettings``), else None.

    Parameters
    ----------
    t_s : array-like, shape (N,)
        Times of the reports since the target was commanded, oldest first.
    q_deg : array-like, shape (N, 6)
        The reported joints, deg.
    q_target_deg : array-like, shape (6,)
    """
    n = settings.still_reports
    q_deg = np.asarray(q_deg, dtype=float)
    if len(q_deg) < n:
        return None
    window = q_deg[-n:]
    still = np.all(window.max(axis=0) - window.min(axis=0) <= settings.still_deg)
    near = np.all(np.abs(window.mean(axis=0) - np.asarray(q_target_deg, dtype=float)) <= settings.near_deg)
    return float(np.asarray(t_s, dtype=float)[-n]) if still and near else None


class CalibrationWalk:
    """The arm led through a plan: the timing moves, then the stops (each averaged once settled).

    Feed it every robot report (``add_state``) and every frame (``add_frame``) in the order they
    came; command ``target_q`` for each frame answered. Once ``timing_done``, ``know_delays`` may
    shorten the wait at the stops. ``done`` once the last stop is averaged; then ``stops`` and
    ``timing()`` hold what was gathered.

    Parameters
    ----------
    plan : CalibrationPlan
    arm : ArmModel
        The drawing's arm (its kinematics give the tool poses).
    cameras : mapping of camera id to CameraModel
        The nominal cameras (base frame): where to expect the target in each image.
    p_tool_target : array-like, shape (3,)
        The target on the tool, by its drawing (m).
    settings : WalkSettings
    """

    def __init__(
        self,
        plan: CalibrationPlan,
        *,
        arm: ArmModel,
        cameras: Mapping[str, CameraModel],
        p_tool_target,
        settings: WalkSettings = WalkSettings(),
    ) -> None:
        self.plan, self.arm, self.settings = plan, arm, settings
        self.cameras = dict(cameras)
        self.p_tool_target = np.asarray(p_tool_target, dtype=float)
        self._targets = np.concatenate([plan.q_moves, plan.q_stops]).reshape(-1, 6)
        if len(self._targets) == 0:
            raise ValueError("the plan has neither stops nor timing moves")
        self._target_deg = np.rad2deg(self._targets)
        self._moves = len(plan.q_moves)
        self.stops: list[StopRecord] = []
        self.given_up = 0  # stops the arm did not settle at in time
        self.led = 0  # stops left with their last frame still to come (the next commanded early)
        # Frames answered at the stops: arm moving (or settling), settled but perhaps exposed before, averaged.
        self.frames = {"moving": 0, "waiting": 0, "averaged": 0, "timing": 0}
        self._t: list[float] = []
        self._q_deg: list[np.ndarray] = []
        self._timing_reports = [0, 0]  # the timing moves' reports: from their start's arrival to the last end's
        self._delay_s: dict[str, float] | None = None  # each camera's stamp-to-exposure bound, once known
        # Command to first reported motion (beyond still_deg), the shortest the timing moves showed.
        self.latency_s: float | None = None
        self._motion_from: tuple[float, np.ndarray] | None = None  # (when commanded, joints then, deg)
        self._tail: dict | None = None  # a stop left early whose last frame is still to come
        self._timing_frames: dict[str, list[tuple[float, np.ndarray]]] = {cam: [] for cam in self.cameras}
        self._index = -1
        self._advance()

    # -- where it is ---------------------------------------------------------------------------

    @property
    def done(self) -> bool:
        return self._index >= len(self._targets) and self._tail is None

    @property
    def at_stop(self) -> bool:
        """Whether a stop (not a timing move) is being visited."""
        return self._moves <= self._index < len(self._targets)

    @property
    def timing_done(self) -> bool:
        """Whether the timing moves are over (``timing()`` holds them all)."""
        return self._index >= self._moves

    @property
    def progress(self) -> int:
        """Targets finished: timing moves, then stops."""
        return min(self._index, len(self._targets))

    @property
    def total(self) -> int:
        return len(self._targets)

    @property
    def target_q(self) -> np.ndarray:
        """The joints to command (rad): the current target, or the last one when done."""
        return self._targets[min(self._index, len(self._targets) - 1)].copy()

    def _advance(self) -> None:
        self._index += 1
        self._commanded_at = len(self._t)  # reports from here on follow the command
        self._settled_t: float | None = None
        self._uv: dict[str, list[np.ndarray]] = {cam: [] for cam in self.cameras}
        self._frames = 0
        if self._index == 1:  # at the timing moves' start: from here on they are recorded
            self._timing_reports[0] = len(self._t)
        if self._index == self._moves:
            self._timing_reports[1] = len(self._t)
        if 1 <= self._index < self._moves and self._t:
            self._motion_from = (self._t[-1], self._q_deg[-1])

    def know_delays(self, delay_s: Mapping[str, float]) -> None:
        """From now on a frame of camera ``cam`` was exposed at most ``delay_s[cam]`` before its
        stamp (its time offset as the timing moves showed it, with a margin): a stop's frames may
        start sooner than ``max_delay_s`` allows."""
        self._delay_s = {cam: float(d) for cam, d in delay_s.items()}

    # -- what comes in -------------------------------------------------------------------------

    def add_state(self, t_s: float, q_rad) -> None:
        """A robot report: its time (robot clock) and joints (rad, as reported)."""
        if self._t and t_s <= self._t[-1]:
            return  # a repeat or an older report: the record keeps strictly increasing times
        self._t.append(float(t_s))
        self._q_deg.append(np.rad2deg(np.asarray(q_rad, dtype=float)))
        if self._motion_from is not None and np.any(
            np.abs(self._q_deg[-1] - self._motion_from[1]) > self.settings.still_deg
        ):
            latency = t_s - self._motion_from[0]
            self.latency_s = latency if self.latency_s is None else min(self.latency_s, latency)
            self._motion_from = None
        if self.done or self._settled_t is not None or self._index >= len(self._targets):
            return
        n = self.settings.still_reports
        since = max(self._commanded_at, len(self._t) - n)
        self._settled_t = settled_since(
            self._t[since:], self._q_deg[since:], self._target_deg[self._index], self.settings
        )

    def expected_px(self, cam: str, t_stamp_s: float) -> np.ndarray | None:
        """Where camera ``cam`` should see the target in a frame stamped ``t_stamp_s``, by the
        nominal camera and the joints reported ``nominal_delay_s`` before; None before any report."""
        if not self._t:
            return None
        t = np.asarray(self._t[-64:])
        q = np.asarray(self._q_deg[-64:])
        at = t_stamp_s - self.settings.nominal_delay_s
        q_at = np.array([np.interp(at, t, q[:, j]) for j in range(6)])
        T = forward(self.arm.geometry, np.deg2rad(q_at))
        p_base = T[:3, :3] @ self.p_tool_target + T[:3, 3]
        uv = project_px(self.cameras[cam], p_base[None])[0]
        return uv if np.all(np.isfinite(uv)) else None

    def add_frame(self, seen: Mapping[str, tuple[float, np.ndarray | None]]) -> None:
        """One frame answered: per camera whose image came, its stamp and the target's centroid
        (None where not found). Moves on to the next target when this one is finished."""
        # A frame that closed the stop left before it counts there, not as the next stop's move.
        counted = self._tail is not None and self._close_tail(seen)
        if self.done or self._index >= len(self._targets):
            return
        if not self.at_stop:
            self.frames["timing"] += 1
            for cam, (t_stamp, uv) in seen.items():
                if self._index > 0:  # not on the way to the moves' start
                    self._timing_frames[cam].append((t_stamp, np.full(2, np.nan) if uv is None else np.asarray(uv)))
            if self._settled_t is not None:
                self._advance()
            return
        if self._settled_t is None:
            self.frames["moving"] += not counted
            since = self._t[max(self._commanded_at - 1, 0)] if self._t else None
            if since is not None and self._t[-1] - since > self.settings.settle_timeout_s:
                _log.warning("calibration stop %d given up: the arm did not settle there", self._index - self._moves)
                self.given_up += 1
                self._advance()
            return
        if not seen or min(t - self._delay(cam) for cam, (t, _) in seen.items()) < self._settled_t:
            self.frames["waiting"] += 1
            return  # exposed, perhaps, before the arm stood still
        for cam, (_, uv) in seen.items():
            if uv is not None:
                self._uv[cam].append(np.asarray(uv, dtype=float))
        self._frames += 1
        self.frames["averaged"] += 1
        if self._frames >= self.settings.frames_per_stop:
            self._finish_stop(self._uv, self._settled_t, len(self._t))
            self._advance()
        elif self._frames == self.settings.frames_per_stop - 1 and self._may_lead():
            # The next frame is exposed before the next command can move the arm: command it now.
            self._tail = {"uv": self._uv, "settled_t": self._settled_t, "t_command": self._t[-1]}
            self.led += 1
            self._advance()

    def _may_lead(self) -> bool:
        return self.latency_s is not None and self._delay_s is not None and set(self._delay_s) >= set(self.cameras)

    def _close_tail(self, seen: Mapping[str, tuple[float, np.ndarray | None]]) -> bool:
        """The frame after a stop was left: its images count for the stop where they were exposed
        (at the latest their stamp less the camera's offset) before the arm could move; whether they did."""
        tail, self._tail = self._tail, None
        moves_at = tail["t_command"] + self.latency_s
        margin = 2.0 * self.settings.delay_margin_s
        exposed_before = all(t - (self._delay_s[cam] - margin) < moves_at for cam, (t, _) in seen.items())
        if seen and exposed_before:
            for cam, (_, uv) in seen.items():
                if uv is not None:
                    tail["uv"][cam].append(np.asarray(uv, dtype=float))
            self.frames["averaged"] += 1
        self._finish_stop(tail["uv"], tail["settled_t"], int(np.searchsorted(self._t, tail["t_command"], side="right")))
        return bool(seen and exposed_before)

    def _delay(self, cam: str) -> float:
        known = None if self._delay_s is None else self._delay_s.get(cam)
        return self.settings.max_delay_s if known is None else known

    def _finish_stop(self, found: dict[str, list[np.ndarray]], settled_t: float, until: int) -> None:
        """Record a stop: its pose from the joints reported from ``settled_t`` to report ``until``."""
        settled = int(np.searchsorted(self._t, settled_t))
        q = np.deg2rad(np.mean(self._q_deg[settled : max(until, settled + 1)], axis=0))
        uv = {cam: np.array(frames).reshape(-1, 2) for cam, frames in found.items()}
        self.stops.append(StopRecord(forward(self.arm.geometry, q), uv, self.settings.min_seen))

    # -- what was gathered ---------------------------------------------------------------------

    def timing(self) -> TimingRecord:
        """The timing moves' reports and frames (so far, while they last)."""
        t_stamp, uv = {}, {}
        for cam, frames in self._timing_frames.items():
            t_stamp[cam] = np.array([t for t, _ in frames])
            uv[cam] = np.array([p for _, p in frames]).reshape(-1, 2)
        first, last = self._timing_reports
        last = last if self.timing_done else len(self._t)
        return TimingRecord(
            np.array(self._t[first:last]),
            np.deg2rad(np.array(self._q_deg[first:last]).reshape(-1, 6)),
            t_stamp,
            uv,
        )
