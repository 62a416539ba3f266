"""The controller's replay of its own commands, against the robot controller it models; the latency."""

import numpy as np
import pytest

from vision_controller.arm.model import IRB2000, IRB2000_LIMITS
from vision_controller.arm.motion import CommandedMotion
from vision_controller.config import READY_Q_DEG
from vision_controller.estimation.loop_latency import LatencyEstimator
from world_server.robot.interpolator import JointInterpolator, JointLimits

Q_READY = np.deg2rad(READY_Q_DEG)
DT_S = 1.0 / 960.0
Q_LOW, Q_HIGH = np.array(IRB2000.q_min) + 0.2, np.array(IRB2000.q_max) - 0.2


def test_the_datasheet_is_the_robot_controllers():
    limits = JointLimits()
    assert limits.velocity_rad_s == pytest.approx(IRB2000_LIMITS.velocity_rad_s)
    assert limits.acceleration_rad_s2 == pytest.approx(IRB2000_LIMITS.acceleration_rad_s2)
    assert limits.jerk_rad_s3 == pytest.approx(IRB2000_LIMITS.jerk_rad_s3)


def test_the_replay_follows_the_robot_controller_through_a_stream_of_commands():
    rng = np.random.default_rng(5)
    for _ in range(5):
        model = CommandedMotion(Q_READY)
        robot = JointInterpolator(JointLimits(), DT_S, Q_READY)
        # A command every frame (32 steps), taking effect 58 steps later, some with an arrival time.
        effects = {}
        target = Q_READY.copy()
        for frame in range(20):
            target = np.clip(target + rng.normal(0.0, 0.03, 6), Q_LOW, Q_HIGH)
            step = 32 * frame + 58
            t_arrive = step * DT_S + rng.uniform(0.1, 0.4) if rng.random() < 0.7 else None
            effects[step] = (target.copy(), t_arrive)
        worst = 0.0
        for step in range(32 * 20 + 58 + 400):
            if step in effects:
                q, t_arrive = effects[step]
                robot.set_target(q, None if t_arrive is None else t_arrive - step * DT_S)
                model.command(step * DT_S, q, t_arrive_s=t_arrive)
            robot.step()
            worst = max(worst, float(np.max(np.abs(model.state_at((step + 1) * DT_S).q - robot.q_rad))))
        # The robot's motions last whole control cycles and start on one, the model's do not: each
        # re-plan starts from a state a cycle's motion apart, which stays within milliradians.
        assert worst < 1e-2, worst
        np.testing.assert_allclose(model.state_at(10.0).q, robot.q_rad, atol=1e-9)


def test_before_any_command_the_arm_rests_and_reach_reports_the_shortest_motion():
    model = CommandedMotion(Q_READY)
    state = model.state_at(0.3)
    np.testing.assert_array_equal(state.q, Q_READY)
    assert not np.any(state.qd) and not np.any(state.qdd)
    targets = np.vstack([Q_READY + 0.2, np.full(6, np.nan)])
    duration, q_at = model.reach(0.1, targets, np.array([10.0, 10.0]))
    assert np.isfinite(duration[0]) and duration[1] == np.inf
    np.testing.assert_allclose(q_at[0], targets[0], atol=1e-12)
    assert np.all(np.isnan(q_at[1]))
    arrival = model.command(0.1, targets[0])
    assert arrival == pytest.approx(0.1 + duration[0])
    assert model.arrival_s() == pytest.approx(arrival)


def test_a_command_taking_effect_earlier_supersedes_the_later_ones():
    model = CommandedMotion(Q_READY)
    model.command(0.2, Q_READY + 0.1)
    model.command(0.1, Q_READY - 0.1)  # the latency estimate dropped
    np.testing.assert_allclose(model.state_at(5.0).q, Q_READY - 0.1, atol=1e-12)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda m: m.reset(np.zeros(5)), "expected 6 finite joint angles"),
        (lambda m: m.command(0.1, np.full(6, np.nan)), "expected 6 finite joint angles"),
        (lambda m: m.reach(0.1, np.zeros((2, 5)), np.zeros(2)), r"expected q_targets \(n, 6\)"),
    ],
)
def test_bad_input_raises(call, match):
    with pytest.raises(ValueError, match=match):
        call(CommandedMotion(Q_READY))


def test_the_latency_estimate_starts_at_the_prior_and_converges_on_the_reports():
    rng = np.random.default_rng(6)
    estimator = LatencyEstimator(prior_s=0.02)
    assert estimator.value_s == 0.02 and estimator.samples == 0
    for frame in range(40):
        t_frame = frame / 30.0
        # Realtime-like: 60 ms, jittered, and now and then a report delayed by a slow delivery.
        delay = 0.060 + rng.normal(0.0, 0.002) + (0.05 if rng.random() < 0.1 else 0.0)
        assert estimator.add(t_frame, t_frame + delay)
    assert estimator.value_s == pytest.approx(0.060, abs=0.003)
    assert not estimator.add(1.0, 0.9)  # a command cannot act before its frame was captured
    assert not estimator.add(1.0, float("nan"))


def test_lockstep_reports_give_the_latency_exactly():
    estimator = LatencyEstimator(prior_s=0.0)
    steps = 58  # 60 ms rounded up to whole 1/960 s physics steps
    for frame in range(3):
        estimator.add(frame * 32 * DT_S, (frame * 32 + steps) * DT_S)
    assert estimator.value_s == pytest.approx(steps * DT_S, abs=1e-12)


@pytest.mark.parametrize(("prior", "window"), [(-0.01, 30), (float("inf"), 30), (0.06, 0)])
def test_bad_latency_settings_raise(prior, window):
    with pytest.raises(ValueError, match="prior_s must be|window must be"):
        LatencyEstimator(prior, window)


def test_a_command_the_robot_passed_over_is_dropped_and_the_later_ones_planned_again():
    rng = np.random.default_rng(7)
    targets = [np.clip(Q_READY + rng.normal(0.0, 0.1, 6), Q_LOW, Q_HIGH) for _ in range(3)]
    model = CommandedMotion(Q_READY)
    for t, q in zip((0.1, 0.2, 0.3), targets):
        model.command(t, q, t_arrive_s=t + 0.4)
    assert model.drop(0.2) and not model.drop(0.25)
    reference = CommandedMotion(Q_READY)
    reference.command(0.1, targets[0], t_arrive_s=0.5)
    reference.command(0.3, targets[2], t_arrive_s=0.7)
    for t in np.linspace(0.0, 1.0, 41):
        np.testing.assert_allclose(model.state_at(t).q, reference.state_at(t).q, atol=1e-12)


def test_a_late_arm_is_sent_past_its_catch_and_passes_it_then():
    rng = np.random.default_rng(23)
    there = 0
    for _ in range(40):
        model = CommandedMotion(Q_READY)
        model.command(0.0, np.clip(Q_READY + rng.normal(0.0, 0.1, 6), Q_LOW, Q_HIGH))
        q_catch = np.clip(Q_READY + rng.normal(0.0, 0.15, 6), Q_LOW, Q_HIGH)
        t_effect = 0.1
        duration, _ = model.reach(t_effect, q_catch[None], np.array([t_effect]))
        t_catch = t_effect + rng.uniform(0.75, 0.95) * duration[0]  # too late to be at rest there
        _, q_short = model.reach(t_effect, q_catch[None], np.array([t_catch]))
        target = model.passing_target(t_effect, q_catch, t_catch)
        assert np.all((target >= IRB2000.q_min) & (target <= IRB2000.q_max))
        model.command(t_effect, target)
        passed = model.state_at(t_catch)
        miss_rad, short_rad = np.max(np.abs(passed.q - q_catch)), np.max(np.abs(q_short[0] - q_catch))
        # Sent to the catch itself the arm would still be short of it then; sent past, it is
        # never farther, and where the fastest motion gets there, there, on its way on.
        assert miss_rad <= short_rad
        if miss_rad <= 2e-3:
            assert np.linalg.norm(passed.qd) > 0.0
            there += 1
    assert there >= 36, there


def test_an_arm_that_cannot_get_there_in_time_is_sent_as_near_as_it_gets():
    model = CommandedMotion(Q_READY)
    q_catch = np.clip(Q_READY + 0.5, Q_LOW, Q_HIGH)  # a 0.52 s motion, the catch at 0.3 s
    _, q_short = model.reach(0.0, q_catch[None], np.array([0.3]))
    target = model.passing_target(0.0, q_catch, 0.3)
    model.command(0.0, target)
    miss_rad, short_rad = np.max(np.abs(model.state_at(0.3).q - q_catch)), np.max(np.abs(q_short[0] - q_catch))
    assert 2e-3 < miss_rad < 0.7 * short_rad


def test_an_arm_on_time_is_sent_to_its_catch_itself():
    model = CommandedMotion(Q_READY)
    q_catch = Q_READY + 0.1
    np.testing.assert_array_equal(model.passing_target(0.1, q_catch, 5.0), q_catch)


def test_passing_target_rejects_bad_requests():
    model = CommandedMotion(Q_READY)
    with pytest.raises(ValueError, match="6 finite joint angles"):
        model.passing_target(0.1, np.full(6, np.nan), 0.5)
    with pytest.raises(ValueError, match="must be after t_effect_s"):
        model.passing_target(0.5, Q_READY, 0.5)
