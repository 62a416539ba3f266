"""The controller's per-throw pipeline on rendered frames, without Zenoh."""

import numpy as np
import pytest

from protocol.conventions import STAGES, DecisionStatus, projection
from vision_controller.arm.kinematics import forward
from vision_controller.arm.model import IRB2000, T_WORLD_BASE, grasp_pose_world
from vision_controller.config import READY_Q_DEG, PlannerConfig
from vision_controller.pipeline import CatchPlanner, StereoRig
from world_server.cell.throws import crossing, generate_throws, position
from world_server.lab import Lab
from world_server.robot import urdf as robot


@pytest.fixture(scope="module")
def lab():
    with Lab() as lab:
        yield lab


@pytest.fixture
def planner(lab):
    c2, c3 = lab.cameras["cam2"], lab.cameras["cam3"]
    return CatchPlanner(
        StereoRig("cam2", "cam3", projection(c2.K, c2.T_world_camera), projection(c3.K, c3.T_world_camera))
    )


def _frames(lab, throw, n):
    for k in range(n):
        t = k / 30.0
        lab.place_ball(position(throw, t))
        yield t, {cam: lab.render(cam) for cam in ("cam2", "cam3")}


def test_controller_ready_pose_is_the_worlds():
    np.testing.assert_array_equal(READY_Q_DEG, robot.READY_Q_DEG)


def test_ready_pose_until_the_sixth_sample_then_a_reachable_grasp(lab, planner):
    throw = generate_throws(1, seed=4)[0]
    t_P, p_P = crossing(throw)
    decisions = [planner.step(t, images) for t, images in _frames(lab, throw, 12)]
    for d in decisions[:5]:
        np.testing.assert_array_equal(d.q_deg, READY_Q_DEG)
        assert d.crossing is None and d.status is DecisionStatus.COLLECTING_SAMPLES
    assert [d.samples for d in decisions] == list(range(1, 13))
    last = decisions[-1]
    assert last.status is DecisionStatus.PREDICTED and last.samples == 12
    assert np.linalg.norm(last.crossing.point - p_P) < 5e-3
    assert last.crossing.t_P == pytest.approx(t_P, abs=2e-3)
    # The command puts the grasp point on the prediction, oriented as in thesis 6.3.
    T_world_tool = T_WORLD_BASE @ forward(IRB2000, np.deg2rad(last.q_deg))
    np.testing.assert_allclose(T_world_tool, grasp_pose_world(last.crossing.point), atol=1e-9)
    assert set(planner.timings) == set(STAGES)


def test_lost_samples_keep_the_last_command(lab, planner):
    throw = generate_throws(1, seed=5)[0]
    decisions = [planner.step(t, images) for t, images in _frames(lab, throw, 8)]
    lost = planner.step(8 / 30.0, {"cam2": None, "cam3": None})
    assert lost.status is DecisionStatus.SAMPLE_LOST and lost.samples == decisions[-1].samples
    np.testing.assert_array_equal(lost.q_deg, decisions[-1].q_deg)
    one_eye = planner.step(9 / 30.0, {"cam2": np.zeros((240, 320, 3), np.uint8), "cam3": None})
    assert one_eye.status is DecisionStatus.SAMPLE_LOST and one_eye.uv == {}


def test_unreachable_grasp_keeps_the_last_command_and_says_why(lab):
    # A catch plane 2.5 m in front of the robot: every prediction is out of the arm's reach.
    c2, c3 = lab.cameras["cam2"], lab.cameras["cam3"]
    rig = StereoRig("cam2", "cam3", projection(c2.K, c2.T_world_camera), projection(c3.K, c3.T_world_camera))
    planner = CatchPlanner(rig, PlannerConfig(X_P=-1.5))
    throw = generate_throws(1, seed=4)[0]
    decisions = [planner.step(t, images) for t, images in _frames(lab, throw, 8)]
    judged = [d for d in decisions if d.samples >= 6 and d.status is not DecisionStatus.SAMPLE_LOST]
    assert judged
    for d in judged:
        assert d.status is DecisionStatus.UNREACHABLE, d.status
        assert d.crossing is None
        np.testing.assert_array_equal(d.q_deg, READY_Q_DEG)


def test_reset_starts_afresh(lab, planner):
    throw = generate_throws(1, seed=6)[0]
    for t, images in _frames(lab, throw, 8):
        planner.step(t, images)
    planner.reset()
    assert planner.samples == 0
    t, images = next(_frames(lab, throw, 1))
    d = planner.step(t, images)
    assert d.samples == 1 and d.crossing is None
    np.testing.assert_array_equal(d.q_deg, READY_Q_DEG)
