import numpy as np
import pytest

from world_server.cell.layout import CATCH_PLANE_X_M
from world_server.cell.throws import crossing, generate_throws, position
from world_server.lab import Lab
from world_server.robot import urdf as robot
from world_server.task.judge import find_crossing


@pytest.fixture(scope="module")
def lab():
    with Lab() as lab:
        yield lab


def test_ball_follows_eq_1_to_3_at_every_physics_step(lab):
    for throw in generate_throws(5, seed=11):
        lab.release(throw)
        for step in range(1, 150):
            lab.step()
            np.testing.assert_allclose(lab.ball_world(), position(throw, step * lab.dt_s), atol=1e-9)


def test_judged_crossing_matches_the_analytic_crossing_within_1mm(lab):
    for throw in generate_throws(20, seed=5):
        lab.release(throw)
        t, ball = 0.0, lab.ball_world()
        tcp = lab.T_world_tool()[:3, 3]
        for _ in range(400):
            lab.step()
            t_next, ball_next = t + lab.dt_s, lab.ball_world()
            c = find_crossing(t, t_next, ball, ball_next, tcp, tcp, CATCH_PLANE_X_M)
            if c is not None:
                break
            t, ball = t_next, ball_next
        t_P, p_P = crossing(throw)
        assert c is not None
        assert np.linalg.norm(c.ball_world - p_P) <= 1e-3
        assert c.t_s == pytest.approx(t_P, abs=1e-4)


def test_arm_is_driven_kinematically(lab):
    q = robot.READY_Q_RAD + np.deg2rad([10, -5, -3, 20, 10, -30])
    lab.set_joints(q)
    before = lab.T_world_tool()
    for _ in range(10):
        lab.step()
        lab.set_joints(q)
    np.testing.assert_allclose(lab.T_world_tool(), before, atol=1e-12)
    lab.set_joints(robot.READY_Q_RAD)
