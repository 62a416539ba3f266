"""Catch judging: the thesis's geometric verdict at the catch plane, and the real cell's physical one
with the gripper (docs/world.md, "Catch judging")."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

import world_server.robot.urdf as robot
from world_server.cell.layout import BALL_RADIUS_M
from world_server.physics.contacts import GROUND, Contact

__all__ = [
    "HOLD_S",
    "FirstContact",
    "GraspJudge",
    "GraspVerdict",
    "MissReason",
    "PlaneCrossing",
    "between_fingers",
    "find_crossing",
]

HOLD_S = 1.0  # the ball must still be held this long after it first touches the gripper
_GAP_TOLERANCE_M = 0.001  # a gap within 2 mm of the ball's diameter counts as closed to it


@dataclass(frozen=True)
class PlaneCrossing:
    """The ball centre ``ball_world`` and the grasp point ``tcp_world`` (m) when the ball crossed
    the catch plane at ``t_s``."""

    t_s: float
    ball_world: np.ndarray
    tcp_world: np.ndarray

    @property
    def miss_m(self) -> float:
        return float(np.linalg.norm(self.ball_world - self.tcp_world))


def find_crossing(
    t0_s: float,
    t1_s: float,
    ball0_world: np.ndarray,
    ball1_world: np.ndarray,
    tcp0_world: np.ndarray,
    tcp1_world: np.ndarray,
    X_P: float,
) -> PlaneCrossing | None:
    """The crossing of X = X_P (travelling toward -x) within one physics step, both the ball and
    the grasp point interpolated linearly to that instant; None if the step does not cross."""
    x0, x1 = ball0_world[0], ball1_world[0]
    if not (x0 > X_P >= x1):
        return None
    s = (x0 - X_P) / (x0 - x1)
    return PlaneCrossing(
        t_s=t0_s + s * (t1_s - t0_s),
        ball_world=ball0_world + s * (ball1_world - ball0_world),
        tcp_world=tcp0_world + s * (tcp1_world - tcp0_world),
    )


class MissReason(Enum):
    """Why a throw was not caught (physical verdict); the value goes on the wire."""

    # Never gripped and not deflected by a finger: it went by the gripper (touching nothing, or the
    # arm only once past the grasp point), or into it and out again before the fingers closed on it
    # (a late close, or none).
    PASSED = "passed"
    # It struck a finger from outside while the fingers had (all but) closed: no ball could have got
    # between them any more (an early close).
    BOUNCED_OUT = "bounced_out"
    # It struck a finger from outside while the gap between them was still wide enough for the ball
    # (off the gap's centre: placement).
    HIT_FINGER = "hit_finger"
    HIT_ARM = "hit_arm"  # touched the arm outside the gripper on its way in (the arm was in the way)
    DROPPED = "dropped"  # was gripped (between the fingers, touching both), then lost
    GROUND = "ground"  # touched the ground before reaching the robot or the catch plane
    TIMEOUT = "timeout"  # still undecided when the throw's time ran out


def between_fingers(p_tool: np.ndarray, finger_y_m: float) -> bool:
    """Whether a ball centre ``p_tool`` (tool frame, m) is in the space the fingers enclose.

    Parameters
    ----------
    p_tool : array-like, shape (3,)
        Ball centre in the tool frame (z the approach axis).
    finger_y_m : float
        Distance of each finger's inner face from the tool's z axis now (m).

    Returns
    -------
    bool
        Within the paddles' width along x, between the palm face and the finger tips along z,
        and inside the inner faces along y.
    """
    x, y, z = (float(v) for v in p_tool)
    return (
        abs(x) <= 0.5 * robot.FINGER_WIDTH_M
        and robot.PALM_FACE_Z_M <= z <= robot.FINGER_TIP_Z_M
        and abs(y) < finger_y_m
    )


@dataclass(frozen=True)
class FirstContact:
    """The ball's first contact with the robot: link name, simulated time (s), relative speed (m/s)."""

    link: str
    t_s: float
    speed_m_s: float


@dataclass(frozen=True)
class GraspVerdict:
    caught: bool
    miss_reason: MissReason | None
    first_contact: FirstContact | None


class GraspJudge:
    """The physical verdict of one throw, fed each physics step with what the ball touched.

    Parameters
    ----------
    hold_s : float
        How long after the first touch of the gripper the ball must still be held.
    """

    def __init__(self, hold_s: float = HOLD_S) -> None:
        self.hold_s = hold_s
        self.first_contact: FirstContact | None = None
        self._first_from_outside = False  # first robot contact on a finger, ball not between them
        self._first_gap_closed = False  # ... when the gap had closed below the ball's size
        self._first_on_arm = False  # first robot contact outside the gripper ...
        self._first_receding = False  # ... once the ball was going away from the grasp point
        self._gripper_t_s: float | None = None
        self._ground = False
        self._arm = False
        self._held = False

    @property
    def touched_anything(self) -> bool:
        return self.first_contact is not None or self._ground

    def update(
        self,
        t_s: float,
        contacts: list[Contact],
        p_tool: np.ndarray,
        finger_y_m: float,
        crossed_plane: bool,
        receding: bool,
    ) -> GraspVerdict | None:
        """Take one step's contacts; the verdict once it is decided, else None.

        Parameters
        ----------
        t_s : float
            Simulated time at the end of the step (s since release).
        contacts : list of Contact
            What the ball touched in the step.
        p_tool : array-like, shape (3,)
            The ball centre in the tool frame now (m).
        finger_y_m : float
            Each finger's inner face's distance from the tool z axis now (m).
        crossed_plane : bool
            Whether the ball's contact-free path has crossed the catch plane by now.
        receding : bool
            Whether the ball's contact-free path is going away from the grasp point (it has passed
            its nearest approach).
        """
        links = {c.link for c in contacts}
        between = between_fingers(p_tool, finger_y_m)
        robot_contacts = [c for c in contacts if c.link != GROUND]
        if self.first_contact is None and robot_contacts:
            first = max(robot_contacts, key=lambda c: c.speed_m_s)
            self.first_contact = FirstContact(first.link, t_s, first.speed_m_s)
            self._first_from_outside = first.link in robot.FINGER_LINKS and not between
            self._first_gap_closed = finger_y_m < BALL_RADIUS_M + _GAP_TOLERANCE_M
            self._first_on_arm = first.link not in robot.GRIPPER_LINKS
            self._first_receding = receding
        self._ground |= GROUND in links
        self._arm |= any(link not in robot.GRIPPER_LINKS for link in links - {GROUND})
        if self._gripper_t_s is None and links & set(robot.GRIPPER_LINKS):
            self._gripper_t_s = t_s
        if between and set(robot.FINGER_LINKS) <= links:
            self._held = True

        if self.first_contact is None:
            if self._ground:
                return self._miss(MissReason.PASSED if crossed_plane else MissReason.GROUND)
            return None
        if self._first_on_arm:
            return self._miss(MissReason.PASSED if self._first_receding else MissReason.HIT_ARM)
        if self._arm or self._ground:
            return self._miss(self._failed_grasp())
        if self._gripper_t_s is not None and t_s >= self._gripper_t_s + self.hold_s - 1e-9:
            if between and links and links <= set(robot.GRIPPER_LINKS):
                return GraspVerdict(True, None, self.first_contact)
            return self._miss(self._failed_grasp())
        return None

    def timeout(self, crossed_plane: bool) -> GraspVerdict:
        """The verdict when the throw's time runs out before a decision."""
        if self.first_contact is None:
            return self._miss(MissReason.PASSED if crossed_plane else MissReason.TIMEOUT)
        return self._miss(MissReason.TIMEOUT)

    def _failed_grasp(self) -> MissReason:
        if self._held:
            return MissReason.DROPPED
        if self._first_from_outside:
            return MissReason.BOUNCED_OUT if self._first_gap_closed else MissReason.HIT_FINGER
        return MissReason.PASSED

    def _miss(self, reason: MissReason) -> GraspVerdict:
        return GraspVerdict(False, reason, self.first_contact)
