"""What a run leaves behind, message by message, filled live or from a recording: the input of
reports and figures."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

import protocol
from vision_controller.cameras.calibration_file import CellCalibration

__all__ = ["KEEP_IMAGE_FRAME", "RunData", "ThrowRecord"]

# Raw frames kept for the figures: this frame index of the first throw (about mid-flight). The
# others are dropped on arrival, so a long run or recording does not have to fit in memory.
KEEP_IMAGE_FRAME = 8
# Messages of a throw that may come before its start event: how many, of how many throws ahead.
_EARLY_MESSAGES = 64
_EARLY_THROWS = 2


@dataclass
class ThrowRecord:
    """Every message of one throw, in arrival order."""

    throw_id: int
    start: protocol.ThrowEvent
    end: protocol.ThrowEvent | None = None
    commands: list[protocol.JointCommand] = field(default_factory=list)
    traces: list[protocol.ControllerTrace] = field(default_factory=list)
    truth: list[protocol.GroundTruth] = field(default_factory=list)
    camera_truth: list[protocol.CameraTruth] = field(default_factory=list)  # real cameras: each frame's truth
    states: list[protocol.RobotState] = field(default_factory=list)  # one per frame: joints, TCP, gripper
    # With a disturbance on: each camera's truth from the throw's start on (a knocked camera moved).
    true_cameras: dict[str, protocol.TrueCalibration] = field(default_factory=dict)
    # A few raw frames kept for figures (frame index -> camera id -> Image).
    images: dict[int, dict[str, protocol.Image]] = field(default_factory=dict)
    # How often a lockstep world started the throw again (its controller lost or silent mid-throw).
    restarts: int = 0

    def keep_one_per_frame(self) -> None:
        """A throw served again has each frame's messages from both attempts, frame for frame the
        same (lockstep), and some of the second may have overtaken its start event: one of each,
        the last to come, in frame order, as an uninterrupted throw has them."""
        for name in ("commands", "traces", "truth", "states"):
            setattr(self, name, sorted({m.frame: m for m in getattr(self, name)}.values(), key=lambda m: m.frame))
        by_frame = {(m.frame, m.camera_id): m for m in self.camera_truth}
        self.camera_truth = [by_frame[key] for key in sorted(by_frame)]

    @property
    def caught(self) -> bool:
        return bool(self.end is not None and self.end.caught)

    @property
    def miss_m(self) -> float | None:
        return None if self.end is None else self.end.miss_m

    @property
    def final_prediction(self) -> protocol.JointCommand | None:
        predicted = [c for c in self.commands if c.grasp_world is not None]
        return predicted[-1] if predicted else None

    @property
    def final_prediction_error_m(self) -> float | None:
        last = self.final_prediction
        if last is None or self.end is None or self.end.crossing_world is None:
            return None
        return float(np.linalg.norm(last.grasp_world - self.end.crossing_world))


@dataclass
class RunData:
    """A whole run: camera calibration, throws by id, and counters."""

    cameras: dict[str, protocol.CameraInfo] = field(default_factory=dict)
    true_cameras: dict[str, protocol.TrueCalibration] = field(default_factory=dict)  # real cameras, as built
    throws: dict[int, ThrowRecord] = field(default_factory=dict)
    # Running totals reported by the processes: "joint_commands" the world rejected,
    # "command_timeouts" (lockstep frames whose command came late) and "controller_inputs" the
    # controller dropped as invalid.
    rejected: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0
    settings: dict = field(default_factory=dict)  # how the run was made (throws, seed, clock, noise)
    # The calibration file the controller caught with (None: the world's nominal camera info, or unknown).
    calibration: CellCalibration | None = None
    first_throw: int | None = None  # the throw of the first throw event filed: its images are kept
    # The world's own account of its time (world_server.node.server.WorldServer.run_stats), when it
    # wrote one: per-stage seconds, frame-to-command latencies, realtime overruns.
    world_stats: dict | None = None
    # Messages of a throw whose start event has not come yet (the harness hears the world on
    # several subscriptions, whose callbacks may overtake each other): filed when it comes.
    _early: dict[int, list[protocol.Message]] = field(default_factory=dict, repr=False)

    def add(self, message: protocol.Message) -> ThrowRecord | None:
        """File one decoded message; returns the throw's record when this message ended it.

        Images are kept only for frame ``KEEP_IMAGE_FRAME`` of the first throw.
        """
        if isinstance(message, protocol.ThrowEvent) and self.first_throw is None:
            self.first_throw = message.throw_id
        if isinstance(message, protocol.Image) and (message.throw_id, message.frame) != (
            self.first_throw,
            KEEP_IMAGE_FRAME,
        ):
            return None
        if isinstance(message, protocol.CameraInfo):
            self.cameras[message.camera_id] = message
            return None
        if isinstance(message, protocol.TrueCalibration) and message.throw_id is None:
            self.true_cameras[message.camera_id] = message
            return None
        if isinstance(message, protocol.ThrowEvent):
            if message.event == "start":
                if (record := self.throws.get(message.throw_id)) is not None and record.end is None:
                    record.restarts += 1  # served again from its release: its messages are kept
                    return None
                self.throws[message.throw_id] = ThrowRecord(message.throw_id, message)
                ended = None
                for early in self._early.pop(message.throw_id, []):
                    ended = self.add(early) or ended
                return ended
            record = self.throws.get(message.throw_id)
            if record is None:
                return self._keep_early(message)
            record.end = message
            if record.restarts:
                record.keep_one_per_frame()
            return record
        if isinstance(message, protocol.RobotState):
            self.rejected["joint_commands"] = message.commands_rejected or 0
            self.rejected["command_timeouts"] = message.commands_timed_out or 0
        if isinstance(message, protocol.ControllerTrace) and message.messages_rejected is not None:
            self.rejected["controller_inputs"] = message.messages_rejected
        record = self.throws.get(getattr(message, "throw_id", None))
        if record is None:
            return self._keep_early(message)
        if isinstance(message, protocol.JointCommand):
            record.commands.append(message)
        elif isinstance(message, protocol.ControllerTrace):
            record.traces.append(message)
        elif isinstance(message, protocol.GroundTruth):
            record.truth.append(message)
        elif isinstance(message, protocol.CameraTruth):
            record.camera_truth.append(message)
        elif isinstance(message, protocol.RobotState):
            record.states.append(message)
        elif isinstance(message, protocol.TrueCalibration):
            record.true_cameras[message.camera_id] = message
        elif isinstance(message, protocol.Image):
            record.images.setdefault(message.frame, {})[message.camera_id] = message
        return None

    def _keep_early(self, message: protocol.Message) -> None:
        """Hold a message of a throw not started yet (a throw's few messages at most, of the
        throws right after the latest one), to be filed when its start comes."""
        throw_id = getattr(message, "throw_id", None)
        if throw_id is None:
            return None
        if self.throws:
            latest = max(self.throws)
            if not latest < throw_id <= latest + _EARLY_THROWS:
                return None  # a throw long over, or implausibly far ahead
        elif throw_id not in self._early and len(self._early) >= _EARLY_THROWS:
            return None  # before any start (a shard's first throw may have any id): a few throws
        held = self._early.setdefault(throw_id, [])
        if len(held) < _EARLY_MESSAGES:
            held.append(message)
        return None

    @property
    def finished(self) -> list[ThrowRecord]:
        return [r for _, r in sorted(self.throws.items()) if r.end is not None]
