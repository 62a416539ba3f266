"""The physical verdict on scripted contact sequences, without physics."""

import numpy as np
import pytest

from world_server.physics.contacts import Contact
from world_server.robot import urdf as robot
from world_server.task.judge import HOLD_S, FirstContact, GraspJudge, MissReason, between_fingers

DT = 1.0 / 960
CENTRE = np.zeros(3)  # ball centre at the TCP
OUTSIDE = np.array([0.0, 0.0, 0.12])  # in front of the finger tips
OPEN, CLOSED = robot.FINGER_OPEN_Y_M, robot.FINGER_CLOSED_Y_M
HELD = [Contact("finger_plus", 0.1), Contact("finger_minus", 0.1)]


def _feed(judge, steps, t0=0.0, contacts=(), p_tool=CENTRE, finger_y=OPEN, crossed=False, receding=False):
    """Feed ``steps`` identical steps; the first verdict and the time after the last step."""
    t = t0
    for _ in range(steps):
        t += DT
        verdict = judge.update(t, list(contacts), p_tool, finger_y, crossed, receding)
        if verdict is not None:
            return verdict, t
    return None, t


def test_between_fingers_is_the_box_the_paddles_enclose():
    assert between_fingers(CENTRE, OPEN)
    assert between_fingers([0.039, 0.03, 0.069], OPEN)
    assert not between_fingers([0.041, 0.0, 0.0], OPEN)  # beyond the paddles' width
    assert not between_fingers([0.0, 0.0, 0.071], OPEN)  # in front of the tips
    assert not between_fingers([0.0, 0.0, -0.031], OPEN)  # behind the palm face
    assert not between_fingers([0.0, 0.03, 0.0], 0.03)  # at a finger's inner face


def test_held_for_the_whole_second_is_caught_exactly_then():
    judge = GraspJudge()
    first, t = _feed(judge, 1, contacts=[Contact("palm", 6.0)])
    assert first is None and judge.first_contact == FirstContact("palm", pytest.approx(DT), 6.0)
    verdict, t_end = _feed(judge, 2000, t0=t, contacts=HELD, finger_y=0.03)
    assert verdict.caught and verdict.miss_reason is None
    assert t_end == pytest.approx(DT + HOLD_S, abs=DT)
    assert verdict.first_contact.link == "palm"


def test_a_caught_ball_must_touch_only_the_gripper():
    judge = GraspJudge()
    _, t = _feed(judge, 1, contacts=[Contact("palm", 6.0)])
    verdict, _ = _feed(judge, 10, t0=t, contacts=[*HELD, Contact("link_5", 0.0)], finger_y=0.03)
    assert not verdict.caught and verdict.miss_reason is MissReason.DROPPED


def test_gripped_then_lost_is_dropped_and_never_gripped_is_passed():
    judge = GraspJudge()
    _, t = _feed(judge, 100, contacts=HELD, finger_y=0.03)
    verdict, _ = _feed(judge, 2000, t0=t, p_tool=[0.1, 0.0, 0.0])  # out, touching nothing
    assert verdict.miss_reason is MissReason.DROPPED
    judge = GraspJudge()
    _, t = _feed(judge, 1, contacts=[Contact("palm", 6.0)])
    verdict, _ = _feed(judge, 100, t0=t, contacts=[Contact("ground", 2.0)], p_tool=[0.5, 0, 0])
    assert verdict.miss_reason is MissReason.PASSED  # in and out before the fingers closed


@pytest.mark.parametrize("finger_y, reason", [(CLOSED, MissReason.BOUNCED_OUT), (0.045, MissReason.HIT_FINGER)])
def test_a_finger_struck_from_outside_is_timing_when_closed_and_placement_when_open(finger_y, reason):
    judge = GraspJudge()
    _, t = _feed(judge, 1, contacts=[Contact("finger_plus", 6.0)], p_tool=OUTSIDE, finger_y=finger_y)
    verdict, _ = _feed(judge, 200, t0=t, contacts=[Contact("ground", 3.0)], p_tool=[0.3, 0, 0.3])
    assert not verdict.caught and verdict.miss_reason is reason
    assert verdict.first_contact.link == "finger_plus"


@pytest.mark.parametrize("receding, reason", [(False, MissReason.HIT_ARM), (True, MissReason.PASSED)])
def test_the_arm_first_is_hit_arm_on_the_way_in_and_passed_once_gone_by(receding, reason):
    judge = GraspJudge()
    verdict, _ = _feed(judge, 1, contacts=[Contact("link_4", 6.0)], receding=receding)
    assert not verdict.caught and verdict.miss_reason is reason


def test_no_contact_ground_before_the_plane_is_ground_after_it_passed():
    assert _feed(GraspJudge(), 1, contacts=[Contact("ground", 5.0)])[0].miss_reason is MissReason.GROUND
    verdict, _ = _feed(GraspJudge(), 1, contacts=[Contact("ground", 5.0)], crossed=True)
    assert verdict.miss_reason is MissReason.PASSED and verdict.first_contact is None


def test_timeout():
    judge = GraspJudge()
    assert judge.timeout(crossed_plane=False).miss_reason is MissReason.TIMEOUT
    assert judge.timeout(crossed_plane=True).miss_reason is MissReason.PASSED
    _feed(judge, 1, contacts=[Contact("palm", 6.0)])
    assert judge.timeout(crossed_plane=True).miss_reason is MissReason.TIMEOUT


def test_first_contact_is_the_fastest_robot_contact_of_the_first_step():
    judge = GraspJudge()
    _feed(judge, 1, contacts=[Contact("ground", 9.0), Contact("palm", 5.0), Contact("finger_minus", 5.5)])
    assert judge.first_contact.link == "finger_minus" and judge.first_contact.speed_m_s == 5.5
