"""Joint commands off the wire: decoded strictly, checked against the frame the world is at and the
arm's joint limits; each rejection counted and logged by kind (``protocol.guard.Rejections``)."""

from __future__ import annotations

import protocol
import world_server.robot.urdf as robot
from protocol.fields import Rejection
from protocol.guard import Rejections
from world_server.robot.servo import check_target

__all__ = ["accept_command"]


def accept_command(payload: bytes, current: tuple[int, int], rejections: Rejections) -> protocol.JointCommand | None:
    """The command in ``payload`` if the world may act on it, else None (the rejection counted).

    ``current`` is the (throw id, frame) being published: a command for a later one answers nothing
    that exists.
    """
    try:
        cmd = protocol.decode(payload, expected=protocol.JointCommand)
    except protocol.ProtocolError as exc:
        rejections.reject(exc.kind, "rejected joint command: %s", exc)
        return None
    if (cmd.throw_id, cmd.frame) > current:
        rejections.reject(
            Rejection.FRAME_AHEAD,
            "rejected joint command for throw %d frame %d: the world is at throw %d frame %d",
            cmd.throw_id,
            cmd.frame,
            *current,
        )
        return None
    reason = check_target(cmd.q_deg, robot.JOINT_LIMITS_RAD)
    if reason is not None:
        # Only a valid command answers a frame: a lockstep wait goes on for the real one.
        rejections.reject(
            Rejection.OUT_OF_RANGE,
            "rejected joint command for throw %d frame %d: %s",
            cmd.throw_id,
            cmd.frame,
            reason,
        )
        return None
    return cmd
