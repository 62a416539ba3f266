"""The gripper: scripted grasps in the lab itself, and contacts that do not tunnel.

The arm stands at its ready pose; each ball is launched so that its free path reaches the grasp
point along -z_tool (the approach axis) at ``T_ARRIVE``, with the real profile's drag. "Perfect"
timing starts closing so that the fingers reach the ball just as it lands on the palm.
"""

import math

import numpy as np
import pytest

from world_server.cell.layout import BALL_RADIUS_M
from world_server.cell.profile import CellConfig, Profile
from world_server.cell.throws import Throw, Window
from world_server.lab import Lab
from world_server.physics.drag import draw_drag_k, rk4_step
from world_server.robot import urdf as robot
from world_server.robot.command_schedule import Command
from world_server.task.episode import Episode
from world_server.task.judge import MissReason

CELL = CellConfig.for_profile(Profile.REAL, window=Window.STANDARD)  # the arm waits in the ready pose
T_ARRIVE = 0.25
FINGER_SPEED = robot.FINGER_STROKE_M / robot.GRIPPER_STROKE_S
PERFECT_CLOSE = T_ARRIVE - (robot.FINGER_OPEN_Y_M - BALL_RADIUS_M) / FINGER_SPEED


@pytest.fixture(scope="module")
def lab():
    with Lab(CELL) as lab:
        yield lab


def _throw_from_state(p_world, v_world) -> Throw:
    vx, vy, vz = v_world
    return Throw(*map(float, p_world), float(np.linalg.norm(v_world)), math.atan2(vz, math.hypot(vx, vy)),
                 math.atan2(-vx, -vy))  # fmt: skip


def _arriving(lab, offset_tool=(0.0, 0.0, 0.0), speed=6.0, k=0.0, direction_tool=(0.0, 0.0, -1.0)):
    """The throw whose free path passes ``offset_tool`` (tool frame, from the ready pose's TCP) at
    ``T_ARRIVE`` moving at ``speed`` along ``direction_tool``."""
    lab.set_joints(robot.READY_Q_RAD)
    T = lab.T_world_tool()
    p = T[:3, 3] + T[:3, :3] @ np.asarray(offset_tool)
    v = speed * (T[:3, :3] @ np.asarray(direction_tool))
    for _ in range(round(T_ARRIVE / lab.dt_s)):
        p, v = rk4_step(p, v, k, -lab.dt_s)
    return _throw_from_state(p, v)


def _scripted(lab, t_close_s, offset_tool=(0.0, 0.0, 0.0), direction_tool=(0.0, 0.0, -1.0)):
    seed, throw_id = 3, 0
    throw = _arriving(lab, offset_tool, k=draw_drag_k(seed, throw_id), direction_tool=direction_tool)
    episode = Episode(lab, CELL, throw_id, throw, seed=seed)
    episode.submit(Command(throw_id, 0, robot.READY_Q_RAD.copy(), None, t_close_s))
    while episode.step() is None:
        pass
    return episode.result


def test_perfect_placement_and_timing_catches_and_holds_the_ball(lab):
    result = _scripted(lab, PERFECT_CLOSE)
    assert result.caught and result.grasp.miss_reason is None
    assert result.caught_geometric and result.crossing.miss_m < 1e-3
    first = result.grasp.first_contact
    assert first.link in robot.GRIPPER_LINKS
    assert first.t_s == pytest.approx(T_ARRIVE, abs=0.003)
    assert first.speed_m_s == pytest.approx(6.0, abs=0.1)
    T = lab.T_world_tool()
    p_tool = T[:3, :3].T @ (lab.ball_world() - T[:3, 3])
    assert np.linalg.norm(p_tool) < 0.005  # resting at the TCP, 1 s later
    assert {c.link for c in lab.touching} == set(robot.FINGER_LINKS)
    assert lab.gripper_closed() == pytest.approx(
        (robot.FINGER_OPEN_Y_M - BALL_RADIUS_M) / robot.FINGER_STROKE_M, abs=0.02
    )


def test_closing_50_ms_early_bounces_the_ball_off_the_closed_fingers(lab):
    result = _scripted(lab, PERFECT_CLOSE - 0.050)
    assert not result.caught and result.grasp.miss_reason is MissReason.BOUNCED_OUT
    assert result.grasp.first_contact.link in robot.FINGER_LINKS
    assert result.caught_geometric  # the thesis would have called it a catch


def test_closing_late_lets_the_ball_pass_through(lab):
    result = _scripted(lab, PERFECT_CLOSE + 0.100)
    assert not result.caught and result.grasp.miss_reason is MissReason.PASSED
    assert result.grasp.first_contact.link == robot.PALM_LINK


def test_25_mm_off_hits_a_finger(lab):
    result = _scripted(lab, PERFECT_CLOSE, offset_tool=(0.0, 0.025, 0.0))
    assert not result.caught and result.grasp.miss_reason is MissReason.HIT_FINGER
    assert result.grasp.first_contact.link == "finger_plus"
    assert not result.caught_geometric  # 25 mm > 20 mm


def test_a_ball_beside_the_gripper_passes_even_if_it_then_hits_the_robot_behind(lab):
    result = _scripted(lab, PERFECT_CLOSE, offset_tool=(0.0, 0.25, 0.0))
    assert not result.caught and result.grasp.miss_reason is MissReason.PASSED
    assert result.reason == "crossed" and not result.caught_geometric
    first = result.grasp.first_contact  # the turret, 1 m on: after it had gone by
    assert first.link not in robot.GRIPPER_LINKS and first.t_s > T_ARRIVE + 0.1


def test_a_ball_into_the_wrist_from_the_side_hits_the_arm(lab):
    result = _scripted(lab, PERFECT_CLOSE, offset_tool=(0.0, 0.0, -0.4), direction_tool=(0.0, -1.0, 0.0))
    assert not result.caught and result.grasp.miss_reason is MissReason.HIT_ARM
    assert result.grasp.first_contact.link not in robot.GRIPPER_LINKS
    assert result.grasp.first_contact.t_s < T_ARRIVE


@pytest.mark.parametrize("speed", [7.0, 14.0])
def test_a_fast_ball_into_a_closed_finger_does_not_tunnel(lab, speed):
    lab.set_joints(robot.READY_Q_RAD)
    lab.place_ball([0.0, 0.0, 1.0])
    lab.close_gripper()
    for _ in range(round(0.1 / lab.dt_s)):
        lab.step()
    assert lab.gripper_closed() == pytest.approx(1.0, abs=1e-4)
    outer_face_y = robot.FINGER_CLOSED_Y_M + robot.FINGER_THICKNESS_M
    T = lab.T_world_tool()
    start_tool = np.array([0.0, outer_face_y + BALL_RADIUS_M + 0.2, 0.02])
    lab.release(_throw_from_state(T[:3, 3] + T[:3, :3] @ start_tool, -speed * T[:3, 1]))
    lowest_y, touched = np.inf, set()
    for _ in range(round(0.1 / lab.dt_s)):
        lab.step()
        lowest_y = min(lowest_y, (T[:3, :3].T @ (lab.ball_world() - T[:3, 3]))[1])
        touched |= {c.link for c in lab.touching}
    assert "finger_plus" in touched
    assert lowest_y >= outer_face_y + BALL_RADIUS_M - 0.002  # at most 2 mm into the finger
    assert (T[:3, :3].T @ lab.ball_velocity())[1] > 0  # and back the way it came
    lab.open_gripper()


def test_a_moving_finger_knocks_the_ball_away_at_its_own_speed(lab):
    """Joint 1 swings the open gripper sideways (+y_tool) into a ball hanging beside finger_plus."""
    q = robot.READY_Q_RAD.copy()
    lab.set_joints(q)
    T0 = lab.T_world_tool()
    outer_face_y = robot.FINGER_OPEN_Y_M + robot.FINGER_THICKNESS_M
    lab.place_ball(T0[:3, 3] + T0[:3, :3] @ np.array([0.0, outer_face_y + BALL_RADIUS_M + 0.005, 0.02]))
    qd = np.array([1.0, 0, 0, 0, 0, 0])  # rad/s
    v_finger = None
    for _ in range(60):
        q_next = q + qd * lab.dt_s
        tcp = lab.T_world_tool()[:3, 3]
        lab.drive_joints(q, qd)
        lab.step()
        lab.set_joints(q_next, qd)
        v_finger = (lab.T_world_tool()[:3, 3] - tcp) / lab.dt_s
        q = q_next
    along = T0[:3, 1]  # y_tool at the start; the finger swings along it
    assert v_finger @ along > 0.9  # ~1 m/s sideways
    ball_along = lab.ball_velocity() @ along
    # restitution 0.1: the ball leaves at (1 + e) times the surface speed, not at a penetration kick
    assert 1.0 * (v_finger @ along) <= ball_along <= 1.3 * (v_finger @ along)
    lab.set_joints(robot.READY_Q_RAD)
