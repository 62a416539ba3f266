"""The catch choice on a frame's candidate table is the one weighing its candidates one by one,
as ``choose``'s docstring states the cost, within rounding."""

import numpy as np

from vision_controller.arm.motion import CommandedMotion
from vision_controller.config import READY_Q_DEG
from vision_controller.estimation.drag_fit import DragEstimate
from vision_controller.planning.catch_choice import choose, committed
from vision_controller.planning.interception import InterceptConfig, candidate_table
from world_server.cell.throws import EXTENDED_WINDOW, generate_throws, velocity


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
        return None, False, []
    acceptable = [c for c in reachable if c.on_time and c.acceptable(config.angle_limit_rad)]
    pool = acceptable or reachable
    costs = [cost(c) for c in pool]
    best = pool[int(np.argmin(costs))]
    return best, bool(acceptable) or best.on_time, sorted(costs)


def test_the_table_choice_is_the_candidates_weighed_one_by_one():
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
        table = candidate_table(estimate, flight, motion=motion, t_effect_s=t_effect, q_near=q_ready, config=config)
        options = [table.row(n) for n in range(len(table))]
        previous_ones = [None, *(options[int(i)] for i in rng.integers(0, max(len(options), 1), 2) if options)]
        for previous in previous_ones:
            for t in (t_effect, None if previous is None else previous.t_catch_s - 0.5 * config.commit_s):
                if t is None:
                    continue
                expected, on_time, costs = _reference_choice(options, t, previous, config)
                row, row_on_time = choose(table, t, previous=previous, config=config)
                assert (row is None) == (expected is None)
                assert row_on_time == on_time
                if expected is not None:
                    # The same candidate, unless another costs the same within rounding.
                    tie = len(costs) > 1 and costs[1] - costs[0] < 1e-12
                    assert options[row].pose_key == expected.pose_key or tie
                checked += 1
    assert checked >= 20
