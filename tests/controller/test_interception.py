"""Interception: the choice is reachable and on time, checked against brute force over candidates."""

import numpy as np
import pytest
from ruckig import InputParameter, Result, Ruckig, Trajectory
from scipy.optimize import brentq

from vision_controller.arm.grasp import approach_pose_world, meeting
from vision_controller.arm.ik_selection import select, within_limits
from vision_controller.arm.kinematics import forward, inverse
from vision_controller.arm.model import IRB2000, IRB2000_LIMITS, T_WORLD_BASE
from vision_controller.arm.motion import CommandedMotion
from vision_controller.config import READY_Q_DEG
from vision_controller.estimation.drag_fit import DragEstimate
from vision_controller.planning.catch_choice import choose
from vision_controller.planning.interception import InterceptConfig, candidate_table, still_meets
from world_server.cell.throws import EXTENDED_WINDOW, generate_throws, velocity

CONFIG = InterceptConfig()
Q_READY = np.deg2rad(READY_Q_DEG)


def _estimate(throw, k, sigma_m=0.01):
    """A throw known up to an isotropic 1 cm / 1 cm/s covariance."""
    state = np.r_[throw.p0, velocity(throw), k]
    return DragEstimate(0.0, state, np.diag([sigma_m**2] * 6 + [1e-6]), 0.2, np.ones(8, bool), 0.1)


def _shortest(state, q_target) -> float:
    """An independent ruckig plan from ``state`` (q, qd, qdd) to ``q_target`` at rest."""
    otg, inp, trajectory = Ruckig(6), InputParameter(6), Trajectory(6)
    inp.current_position, inp.current_velocity, inp.current_acceleration = (list(map(float, x)) for x in state)
    inp.target_position = list(map(float, q_target))
    inp.max_velocity = list(IRB2000_LIMITS.velocity_rad_s)
    inp.max_acceleration = list(IRB2000_LIMITS.acceleration_rad_s2)
    inp.max_jerk = list(IRB2000_LIMITS.jerk_rad_s3)
    inp.min_position, inp.max_position = list(IRB2000.q_min), list(IRB2000.q_max)
    assert otg.calculate(inp, trajectory) == Result.Working
    return trajectory.duration


def _candidates(estimate, flight, motion, t_effect_s, q_near, config=None):
    """The candidates of ``candidate_table`` as a list."""
    table = candidate_table(
        estimate, flight, motion=motion, t_effect_s=t_effect_s, q_near=q_near, config=config or CONFIG
    )
    return [table.row(n) for n in range(len(table))]


def _choose(estimate, flight, motion, t_effect_s, q_near, previous=None, config=None):
    """The candidate ``choose`` takes among those of ``candidate_table``, and whether it is on time."""
    config = config or CONFIG
    table = candidate_table(estimate, flight, motion=motion, t_effect_s=t_effect_s, q_near=q_near, config=config)
    row, on_time = choose(table, t_effect_s, previous=previous, config=config)
    return (None, False) if row is None else (table.row(row), on_time)


def _cases():
    rng = np.random.default_rng(7)
    throws = generate_throws(12, seed=21) + generate_throws(12, seed=21, window=EXTENDED_WINDOW)
    for i, throw in enumerate(throws):
        k = 0.014 * rng.uniform(0.85, 1.15)
        motion = CommandedMotion(Q_READY)
        if i % 2:  # the arm already under way toward a random pose near the ready one
            motion.command(0.05, Q_READY + rng.uniform(-0.1, 0.1, 6))
            t_effect = float(rng.uniform(0.06, 0.25))
        else:  # at rest in the ready pose
            t_effect = float(rng.uniform(0.0, 0.1))
        yield throw, k, motion, t_effect


@pytest.mark.parametrize("case", list(_cases()), ids=lambda c: f"t_effect={c[3]:.3f}")
def test_the_choice_is_reachable_and_on_time_whenever_brute_force_finds_such_a_point(case):
    throw, k, motion, t_effect = case
    estimate = _estimate(throw, k)
    flight = estimate.flight(t_effect + 1.0)
    q_near = motion.state_at(t_effect).q
    options = _candidates(estimate, flight, motion, t_effect, q_near)
    chosen, on_time = _choose(estimate, flight, motion, t_effect, q_near)

    # Brute force, independently: the crossing by root finding on the flight, IK by the every-branch
    # closed form and the selection, the shortest motion by a fresh ruckig plan from the arm's state.
    state = motion.state_at(t_effect)
    brute_on_time = []
    for x in CONFIG.planes_x_m:
        g = lambda t, x=x: flight.at([t])[0][0, 0] - x
        if not g(flight.t_s[0]) > 0 > g(flight.t_end_s):
            continue
        t_catch = brentq(g, flight.t_s[0], flight.t_end_s, xtol=1e-12)
        p, v, _, _ = flight.at([t_catch])
        if t_catch <= t_effect or p[0, 2] < CONFIG.z_min_m:
            continue
        for tilt in CONFIG.tilt_fractions:
            for roll in CONFIG.rolls_rad:
                for yaw in CONFIG.yaw_offsets_rad:
                    T_world_tool = approach_pose_world(
                        p[0], v[0], tilt_fraction=tilt, roll_rad=roll, yaw_offset_rad=yaw
                    )
                    T_base_tool = np.linalg.inv(T_WORLD_BASE) @ T_world_tool
                    result = select(IRB2000, inverse(IRB2000, T_base_tool), q_near)
                    if not result.ok:
                        continue
                    arrival = t_effect + _shortest((state.q, state.qd, state.qdd), result.q) + CONFIG.margin_s
                    incoming = -T_world_tool[:3, :3].T @ v[0]
                    angles = np.abs(np.arctan2(incoming[:2], incoming[2]))
                    if arrival <= t_catch:
                        brute_on_time.append((x, tilt, roll, yaw, bool(np.all(angles <= CONFIG.angle_limit_rad))))

    listed_on_time = {c.pose_key for c in options if c.on_time}
    assert listed_on_time == {tuple(map(float, key[:4])) for key in brute_on_time}
    if chosen is None:
        assert not any(c.reachable for c in options)
        return
    # Reachable: inside the joint ranges, and the forward kinematics put the TCP on the catch pose.
    assert within_limits(IRB2000, chosen.q)
    np.testing.assert_allclose(T_WORLD_BASE @ forward(IRB2000, chosen.q), chosen.T_world_tool, atol=1e-9)
    np.testing.assert_allclose(chosen.T_world_tool[:3, 3], flight.at([chosen.t_catch_s])[0][0], atol=1e-9)
    # Never too late when some candidate the gripper takes is on time; and on time means so by the
    # independent plan.
    if any(key[4] for key in brute_on_time):
        assert on_time and chosen.acceptable(CONFIG.angle_limit_rad)
    assert on_time == chosen.on_time
    if on_time:
        assert chosen.pose_key in listed_on_time
        assert t_effect + _shortest((state.q, state.qd, state.qdd), chosen.q) + CONFIG.margin_s <= chosen.t_catch_s


def test_committed_close_to_the_catch_it_stays_on_its_plane():
    throw = generate_throws(1, seed=22)[0]
    estimate = _estimate(throw, 0.014)
    motion = CommandedMotion(Q_READY)
    flight = estimate.flight(1.2)
    first, _ = _choose(estimate, flight, motion, 0.1, Q_READY)
    late_t = first.t_catch_s - 0.5 * CONFIG.commit_s
    again, _ = _choose(estimate, flight, motion, late_t, Q_READY, first)
    assert again is not None and again.pose_key == first.pose_key
    past_t = first.t_catch_s + 0.01
    assert _choose(estimate, flight, motion, past_t, Q_READY, first) == (None, False)


def test_meeting_measures_the_miss_and_the_angles_in_the_tool_frame():
    p, v = np.array([-3.0, -0.1, 0.8]), np.array([-5.0, 0.0, -2.0])
    T = approach_pose_world(p, v)
    assert meeting(T, p, v) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    shifted = T.copy()
    shifted[:3, 3] += 0.02 * T[:3, 1]  # 2 cm along y_tool
    assert meeting(shifted, p, v)[0] == pytest.approx(0.02, abs=1e-12)
    level = approach_pose_world(p, v, tilt_fraction=0.0)
    miss, heading, tilt = meeting(level, p, v)
    assert heading == pytest.approx(0.0, abs=1e-12) and tilt == pytest.approx(np.arctan2(2.0, 5.0), abs=1e-12)
    assert meeting(T, p, -v) == (np.inf, np.pi, np.pi)  # a ball going away


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"x_near_m": -2.0, "x_far_m": -3.0}, "must not be above x_far_m"),
        ({"x_step_m": 0.0}, "x_step_m must be > 0"),
        ({"tilt_fractions": (1.5,)}, r"tilt_fractions must be in \[0, 1\]"),
        ({"margin_s": -0.1}, "must be >= 0"),
    ],
)
def test_bad_settings_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        InterceptConfig(**kwargs)


def test_the_last_command_is_kept_while_it_still_meets_the_ball():
    throw = generate_throws(1, seed=23)[0]
    estimate = _estimate(throw, 0.014)
    flight = estimate.flight(1.2)
    motion = CommandedMotion(Q_READY)
    first, _ = _choose(estimate, flight, motion, 0.1, Q_READY)
    motion.command(0.1, first.q, t_arrive_s=first.t_catch_s - CONFIG.margin_s)
    # The same estimate: kept, meeting the ball where the arm will be.
    kept = still_meets(first, estimate, flight, motion=motion, t_effect_s=0.2, config=CONFIG)
    assert kept is not None and kept.pose_key == first.pose_key
    assert kept.on_time and kept.miss_m < 1e-6  # the arm, on its way in time, meets the ball exactly
    # Estimates a few millimetres apart keep it; centimetres apart do not.
    for shift_m, keeps in ((0.004, True), (0.05, False)):
        moved = _estimate(throw, 0.014)
        moved.state[1] += shift_m
        kept = still_meets(first, moved, moved.flight(1.2), motion=motion, t_effect_s=0.2, config=CONFIG)
        assert (kept is not None) == keeps
