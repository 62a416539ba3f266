"""The planner's batched math gives each item bit for bit what the one-item form gives.

The drag catcher weighs its catch candidates all at once (``forward_many``,
``approach_poses_world``, ``meetings``, ``candidate_table``, ``choose_row``): its decisions are the
ones made candidate by candidate only if batching changes no bit, which these check over many
seeded samples and batch sizes.
"""

from dataclasses import fields

import numpy as np

from vision_controller.arm.grasp import approach_pose_world, approach_poses_world, meeting, meetings
from vision_controller.arm.kinematics import forward, forward_many
from vision_controller.arm.model import IRB2000
from vision_controller.arm.motion import CommandedMotion
from vision_controller.config import READY_Q_DEG
from vision_controller.estimation.drag_fit import DragEstimate
from vision_controller.planning.catch_choice import choose, choose_row, committed
from vision_controller.planning.interception import CatchCandidate, InterceptConfig, candidate_table, candidates
from world_server.cell.throws import EXTENDED_WINDOW, generate_throws, velocity


def test_forward_many_is_forward_for_each_pose():
    rng = np.random.default_rng(31)
    for n in (1, 2, 7, 171, 500):
        q = rng.uniform(-3.0, 3.0, (n, 6))
        assert np.array_equal(forward_many(IRB2000, q), np.array([forward(IRB2000, row) for row in q]))
        assert np.array_equal(forward_many(IRB2000, q)[: n // 2], forward_many(IRB2000, q[: n // 2]))


def test_approach_poses_are_approach_pose_for_each_catch():
    rng = np.random.default_rng(32)
    for n in (1, 3, 171, 400):
        p, v = rng.uniform(-4.0, 0.0, (n, 3)), rng.normal(0.0, 5.0, (n, 3))
        f, r = rng.choice([1.0, 0.75, 0.5, 0.0], n), rng.choice([0.0, 0.4, -1.2], n)
        y = rng.choice([0.0, np.deg2rad(10.0), -np.deg2rad(10.0)], n)
        single = np.array([approach_pose_world(p[i], v[i], f[i], r[i], y[i]) for i in range(n)])
        assert np.array_equal(approach_poses_world(p, v, f, r, y), single)


def test_meetings_are_meeting_for_each_pose():
    rng = np.random.default_rng(33)
    n = 300
    p, v = rng.uniform(-4.0, 0.0, (n, 3)), rng.normal(0.0, 5.0, (n, 3))
    T = approach_poses_world(
        p + rng.normal(0.0, 0.05, (n, 3)), v + rng.normal(0.0, 2.0, (n, 3)), [0.5] * n, [0.0] * n, [0.0] * n
    )
    batched = np.column_stack(meetings(T, p, v))
    assert np.array_equal(batched, np.array([meeting(T[i], p[i], v[i]) for i in range(n)]))
    assert np.any(np.isinf(batched[:, 0])) and np.any(np.isfinite(batched[:, 0]))  # both kinds of meeting


def _reference_choice(options, t_effect_s, previous, config):
    """The choice weighing the candidates one by one, as catch_choice's docstring states it."""

    def cost(c):
        angles = (c.heading_error_rad, c.tilt_error_rad)
        value = (
            config.weight_miss * c.miss_m
            + config.weight_angle_m_per_rad * sum(angles)
            + config.weight_angle_excess_m_per_rad * sum(max(0.0, a - config.angle_free_rad) for a in angles)
            + config.weight_late_m_per_s * max(0.0, -c.slack_s(t_effect_s, config.margin_s))
            + config.weight_sigma * c.sigma_lateral_m
            + config.weight_plane * abs(c.x_m - config.preferred_x_m)
        )
        if previous is not None:
            value += config.weight_previous * (
                abs(c.x_m - previous.x_m)
                + 0.1 * abs(c.tilt_fraction - previous.tilt_fraction)
                + 0.1 * abs(c.roll_rad - previous.roll_rad)
                + 0.1 * abs(c.yaw_offset_rad - previous.yaw_offset_rad)
            )
        return value

    reachable = [c for c in options if c.reachable]
    if committed(previous, t_effect_s, config):
        reachable = [c for c in reachable if c.pose_key == previous.pose_key]
    if not reachable:
        return None, False
    acceptable = [c for c in reachable if c.on_time and c.acceptable(config.angle_limit_rad)]
    if acceptable:
        return min(acceptable, key=cost), True
    best = min(reachable, key=cost)
    return best, best.on_time


def _same_candidate(a, b):
    """Every field the same, bit for bit (NaN joints where unreachable)."""
    return all(
        np.array_equal(np.asarray(getattr(a, f.name), float), np.asarray(getattr(b, f.name), float), equal_nan=True)
        and type(getattr(a, f.name)) is type(getattr(b, f.name))
        for f in fields(CatchCandidate)
    )


def test_the_table_and_its_choice_are_the_candidates_weighed_one_by_one():
    rng = np.random.default_rng(34)
    config = InterceptConfig()
    q_ready = np.deg2rad(READY_Q_DEG)
    checked = 0
    for throw in generate_throws(10, seed=35, window=EXTENDED_WINDOW):
        state = np.r_[throw.p0, velocity(throw), 0.014]
        estimate = DragEstimate(0.0, state, np.diag([1e-4] * 6 + [1e-6]), 0.2, np.ones(8, bool), 0.1)
        motion = CommandedMotion(q_ready)
        t_effect = float(rng.uniform(0.0, 0.3))
        flight = estimate.flight(t_effect + 1.0)
        table = candidate_table(estimate, flight, motion, t_effect, q_ready, config)
        options = candidates(estimate, flight, motion, t_effect, q_ready, config)
        assert len(options) == len(table) and all(_same_candidate(table.row(n), c) for n, c in enumerate(options))
        previous_ones = [None, *(options[int(i)] for i in rng.integers(0, max(len(options), 1), 2) if options)]
        for previous in previous_ones:
            for t in (t_effect, None if previous is None else previous.t_catch_s - 0.5 * config.commit_s):
                if t is None:
                    continue
                expected, on_time = _reference_choice(options, t, previous, config)
                row, row_on_time = choose_row(table, t, previous, config)
                got, got_on_time = choose(options, t, previous, config)
                assert (got is None) == (expected is None) == (row is None)
                assert on_time == got_on_time == row_on_time
                if expected is not None:
                    assert got is expected and _same_candidate(table.row(row), expected)
                checked += 1
    assert checked >= 20
