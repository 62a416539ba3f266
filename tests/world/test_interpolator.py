"""The robot controller's interpolator: limits, synchronisation, arrival times."""

import numpy as np
import pytest
from ruckig import RuckigError, Synchronization

from world_server.robot import urdf as robot
from world_server.robot.interpolator import JointInterpolator, JointLimits

DT = 1.0 / 960
LIMITS = JointLimits()
V = np.array(LIMITS.velocity_rad_s)
A = np.array(LIMITS.acceleration_rad_s2)
J = np.array(LIMITS.jerk_rad_s3)
RANGE = robot.JOINT_LIMITS_RAD


def _random_target(rng, around, spread_deg=40.0):
    q = around + np.deg2rad(rng.uniform(-spread_deg, spread_deg, 6))
    return np.clip(q, RANGE[:, 0] + 0.05, RANGE[:, 1] - 0.05)


def test_limits_match_the_contract():
    np.testing.assert_allclose(np.rad2deg(V), [150, 150, 150, 360, 360, 450])
    np.testing.assert_allclose(A, [12, 12, 12, 30, 30, 40])
    np.testing.assert_allclose(J, 10 * A)


def test_never_exceeds_a_limit_over_random_retargeting():
    rng = np.random.default_rng(11)
    ip = JointInterpolator(LIMITS, DT, robot.READY_Q_RAD)
    q, qdd = ip.q_rad, ip.qdd_rad_s2
    worst = np.zeros(3)
    for n in range(6000):  # 6.25 s, a new target every 10..150 ms, often mid-motion
        if n % int(rng.integers(10, 150)) == 0:
            duration = rng.choice([None, rng.uniform(0.05, 0.6)])
            ip.set_target(_random_target(rng, robot.READY_Q_RAD), duration)
        ip.step()
        q_next, qd_next, qdd_next = ip.q_rad, ip.qd_rad_s, ip.qdd_rad_s2
        # velocity and acceleration as sampled, and as the motion between samples shows them
        worst = np.maximum(worst, [np.max(np.abs(qd_next) / V), np.max(np.abs(qdd_next) / A), 0.0])
        worst[2] = max(worst[2], np.max(np.abs(qdd_next - qdd) / DT / J))
        assert np.all(np.abs(q_next - q) <= V * DT * (1 + 1e-9) + 1e-12)
        assert np.all((q_next >= RANGE[:, 0]) & (q_next <= RANGE[:, 1]))
        q, qdd = q_next, qdd_next
    assert np.all(worst <= 1 + 1e-6), worst
    assert worst[0] > 0.9 and worst[1] > 0.9  # the test drove the arm to its limits


def test_joints_are_time_synchronised():
    ip = JointInterpolator(LIMITS, DT, robot.READY_Q_RAD)
    target = robot.READY_Q_RAD + np.deg2rad([30.0, 2.0, -10.0, 60.0, 5.0, 1.0])
    ip.set_target(target)
    arrived = np.full(6, -1)
    for n in range(2000):
        ip.step()
        close = np.abs(ip.q_rad - target) < 1e-9
        arrived[(arrived < 0) & close] = n
    assert np.all(arrived >= 0) and arrived.max() - arrived.min() <= 1, arrived


@pytest.mark.parametrize("duration_s", [0.45, 0.6, 1.0])
def test_arrives_exactly_when_asked_if_feasible(duration_s):
    ip = JointInterpolator(LIMITS, DT, robot.READY_Q_RAD)
    target = robot.READY_Q_RAD + np.deg2rad([15.0, -5.0, -3.0, 20.0, -10.0, 30.0])
    assert ip.set_target(target, duration_s) is None
    assert ip.on_time is True and ip.duration_s == pytest.approx(duration_s)
    steps = round(duration_s / DT)
    for _ in range(steps - 1):
        ip.step()
    assert np.max(np.abs(ip.qd_rad_s)) > 1e-6  # still moving one step early
    ip.step()
    np.testing.assert_allclose(ip.q_rad, target, atol=1e-12)
    np.testing.assert_allclose(ip.qd_rad_s, 0.0, atol=1e-12)


def test_too_early_an_arrival_goes_as_fast_as_it_can_and_says_so():
    ip = JointInterpolator(LIMITS, DT, robot.READY_Q_RAD)
    target = robot.READY_Q_RAD + np.deg2rad([30.0, 0, 0, 0, 0, 0])
    ip.set_target(target)
    fastest = ip.duration_s
    ip.reset(robot.READY_Q_RAD)
    ip.set_target(target, 0.5 * fastest)
    assert ip.on_time is False and ip.duration_s == pytest.approx(fastest)
    ip.set_target(target, -0.1)  # asked for a time already past
    assert ip.on_time is False
    ip.set_target(target)
    assert ip.on_time is None  # no time asked


def test_replanning_continues_from_the_current_velocity_and_acceleration():
    ip = JointInterpolator(LIMITS, DT, robot.READY_Q_RAD)
    ip.set_target(robot.READY_Q_RAD + np.deg2rad([40.0, 0, 0, 0, 0, 0]))
    for _ in range(150):
        ip.step()
    qd, qdd = ip.qd_rad_s, ip.qdd_rad_s2
    assert qd[0] > 0.5
    ip.set_target(robot.READY_Q_RAD)  # reverse
    ip.step()
    assert abs(ip.qd_rad_s[0] - qd[0]) <= A[0] * DT * 1.0001 + 1e-12
    assert abs(ip.qdd_rad_s2[0] - qdd[0]) <= J[0] * DT * 1.0001


def test_hold_brakes_to_a_stop_within_the_limits():
    ip = JointInterpolator(LIMITS, DT, robot.READY_Q_RAD)
    ip.set_target(robot.READY_Q_RAD + np.deg2rad([60.0, 20, -20, 90, 60, 120]))
    for _ in range(200):
        ip.step()
    ip.hold()
    qdd = ip.qdd_rad_s2
    for _ in range(1000):
        ip.step()
        assert np.all(np.abs(ip.qdd_rad_s2 - qdd) <= J * DT * 1.0001)
        qdd = ip.qdd_rad_s2
    np.testing.assert_allclose(ip.qd_rad_s, 0.0, atol=1e-9)


@pytest.mark.parametrize("bad", [np.r_[robot.READY_Q_RAD[:5], np.nan], np.r_[0, 0, 1.2, 0, 0, 0], np.zeros(5)])
def test_a_target_outside_the_joint_range_is_a_programmer_error(bad):
    ip = JointInterpolator(LIMITS, DT, robot.READY_Q_RAD)
    with pytest.raises(ValueError, match="inside the joint range"):
        ip.set_target(bad)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"acceleration_rad_s2": (1, 1, 1, 1, 1)}, "acceleration_rad_s2 must be 6 finite values > 0"),
        ({"jerk_rad_s3": (1, 1, 1, 1, 1, -1)}, "jerk_rad_s3 must be 6"),
        ({"velocity_rad_s": (1, 1, 1, 1, 1, float("nan"))}, "velocity_rad_s must be 6"),
    ],
)
def test_bad_limits_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        JointLimits(**kwargs)


def test_an_arrival_between_control_cycles_is_met_at_the_next_cycle():
    ip = JointInterpolator(LIMITS, DT, robot.READY_Q_RAD)
    target = robot.READY_Q_RAD + np.deg2rad([5.0, 0, 0, 0, 0, 0])
    ip.set_target(target, 300.4 * DT)  # the fastest motion takes 275 cycles
    assert ip.on_time is True and ip.duration_s == pytest.approx(301 * DT)


class _FailingPlanner:
    """ruckig that raises on its first ``failures`` plans, as 0.19 does on a few moving states."""

    def __init__(self, otg, failures):
        self.otg, self.failures = otg, failures

    def calculate(self, inp, trajectory):
        if self.failures:
            self.failures -= 1
            raise RuckigError("[ruckig] error in step 2 in dof: 1 for t sync")
        return self.otg.calculate(inp, trajectory)

    def update(self, inp, out):
        return self.otg.update(inp, out)


@pytest.mark.parametrize("failures", [1, 2])
def test_a_failed_synchronisation_falls_back_and_the_motion_still_arrives(failures):
    ip = JointInterpolator(LIMITS, DT, robot.READY_Q_RAD)
    ip._otg = _FailingPlanner(ip._otg, failures)
    target = robot.READY_Q_RAD + np.deg2rad([10.0, -4.0, -2.0, 5.0, 8.0, -6.0])
    ip.set_target(target)
    assert ip.degraded == 1
    qdd = ip.qdd_rad_s2
    for _ in range(round(ip.duration_s / DT) + 2):
        ip.step()  # re-plans from the plan that worked, without raising
        assert np.all(np.abs(ip.qd_rad_s) <= V * (1 + 1e-9)) and np.all(np.abs(ip.qdd_rad_s2 - qdd) <= J * DT * 1.0001)
        qdd = ip.qdd_rad_s2
    np.testing.assert_allclose(ip.q_rad, target, atol=1e-9)
    ip.set_target(robot.READY_Q_RAD)  # the next plan is time-synchronised again
    assert ip._input.synchronization == Synchronization.Time and ip.degraded == 1
