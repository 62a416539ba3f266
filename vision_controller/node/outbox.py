"""The controller's outbox: each frame pair's joint command and trace, published, and its log line."""

from __future__ import annotations

import logging
from contextlib import ExitStack

import zenoh

import protocol
from protocol import keys
from protocol.conventions import DecisionStatus
from protocol.guard import Rejections
from vision_controller.node.trace import trace_message
from vision_controller.planning.decision import Decision

__all__ = ["Outbox"]

log = logging.getLogger("vision_controller")


class Outbox:
    """The publishers of world ``world_id``'s joint commands and controller traces; a context
    manager: they are undeclared when it is left."""

    def __init__(self, session: zenoh.Session, world_id: str, rejections: Rejections):
        self.rejections = rejections
        with ExitStack() as stack:  # both undeclared again if one fails
            self._publisher, self._trace_publisher = (
                stack.enter_context(session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK))
                for key in (keys.robot_command(world_id), keys.controller_trace(world_id))
            )
            self._publishers = stack.pop_all()

    def __enter__(self) -> Outbox:
        return self

    def __exit__(self, *exc) -> None:
        self._publishers.close()

    def publish(self, throw_id: int, frame: int, t_s: float, decision: Decision, timings: dict[str, float]) -> None:
        """The command ``decision`` gives for frame ``frame`` (captured at ``t_s``), then its trace
        with the stage ``timings`` and the messages rejected so far."""
        crossing = decision.crossing
        command = protocol.JointCommand(
            throw_id=throw_id,
            frame=frame,
            q_deg=decision.q_deg,
            grasp_world=None if crossing is None else crossing.point,
            t_P_s=None if crossing is None else crossing.t_P,
            samples=decision.samples,
            t_arrive_s=decision.t_arrive_s,
            t_close_s=decision.t_close_s,
        )
        self._publisher.put(protocol.encode(command))
        self._trace_publisher.put(
            protocol.encode(
                trace_message(throw_id, frame, t_s, decision, timings=timings, rejected=self.rejections.total())
            )
        )
        if decision.status in (DecisionStatus.PREDICTED, DecisionStatus.TOO_LATE):
            log.debug("throw %d frame %d: grasp %s after %d samples", throw_id, frame, crossing.point, decision.samples)
        elif decision.status not in (DecisionStatus.COLLECTING_SAMPLES, DecisionStatus.SAMPLE_LOST):
            log.info(
                "throw %d frame %d: kept the last command: %s %s",
                throw_id,
                frame,
                decision.status.value,
                decision.detail,
            )
