"""Which catch candidate to command: the cost of each row of a frame's candidate table, and the
choice (``docs/catcher.md``, interception)."""

from __future__ import annotations

import numpy as np

from vision_controller.planning.interception import CandidateTable, CatchCandidate, InterceptConfig

__all__ = ["choose", "committed"]


def committed(previous: CatchCandidate | None, t_effect_s: float, config: InterceptConfig) -> bool:
    """Whether a command taking effect at ``t_effect_s`` is within ``commit_s`` of the catch of
    ``previous`` (the last choice): the arm is committed to its plane and tilt."""
    return previous is not None and previous.t_catch_s - t_effect_s < config.commit_s


def _costs(table: CandidateTable, t_effect_s: float, previous: CatchCandidate | None, config: InterceptConfig):
    """Each row's cost, in metres: each term of the module's cost weighted by its config weight."""
    heading, tilt = table.heading_error_rad, table.tilt_error_rad
    slack_s = table.t_catch_s - (t_effect_s + table.duration_s + config.margin_s)
    free = config.angle_free_rad
    value = (
        config.weight_miss * table.miss_m
        + config.weight_angle_m_per_rad * (heading + tilt)
        + config.weight_angle_excess_m_per_rad * (np.maximum(heading - free, 0.0) + np.maximum(tilt - free, 0.0))
        + config.weight_late_m_per_s * np.maximum(-slack_s, 0.0)
        + config.weight_sigma * table.sigma_lateral_m
        + config.weight_plane * np.abs(table.x_m - config.preferred_x_m)
    )
    if previous is not None:
        value += config.weight_previous * (
            np.abs(table.x_m - previous.x_m)
            + 0.1 * np.abs(table.tilt_fraction - previous.tilt_fraction)
            + 0.1 * np.abs(table.roll_rad - previous.roll_rad)
            + 0.1 * np.abs(table.yaw_offset_rad - previous.yaw_offset_rad)
        )
    return value


def choose(
    table: CandidateTable,
    t_effect_s: float,
    *,
    previous: CatchCandidate | None = None,
    config: InterceptConfig = InterceptConfig(),
) -> tuple[int | None, bool]:
    """The row of the candidate to command, and whether it is on time.

    The cheapest candidate on time whose angles the gripper takes (``angle_limit_rad``); when
    there is none, the cheapest reachable one. The cost (metres) sums the predicted miss (0 on
    time), the angle errors (cheap within ``angle_free_rad``, dear beyond), the lateness, the
    ball's 1-sigma lateral uncertainty there, and the distances from the preferred plane and from
    the previous choice, so the target moves smoothly from frame to frame.

    Parameters
    ----------
    table : CandidateTable
        The frame's candidates (``candidate_table``).
    t_effect_s : float
        When the command takes effect, s.
    previous : CatchCandidate, optional
        Last frame's choice. Within ``commit_s`` of its catch only candidates of its plane and
        tilt are considered (the arm is committed: switching now would swing it away), otherwise
        the cost favours staying near it.
    config : InterceptConfig

    Returns
    -------
    (row, on_time)
        The row of the first of the cheapest candidates, and whether it is on time;
        ``(None, False)`` when none is reachable (or, committed, none of the committed pose).
    """
    reachable = np.isfinite(table.duration_s) & np.all(np.isfinite(table.q), axis=1)
    if committed(previous, t_effect_s, config):
        reachable &= (
            (table.x_m == previous.x_m)
            & (table.tilt_fraction == previous.tilt_fraction)
            & (table.roll_rad == previous.roll_rad)
            & (table.yaw_offset_rad == previous.yaw_offset_rad)
        )
    if not np.any(reachable):
        return None, False
    with np.errstate(invalid="ignore"):  # the unreachable rows' infinities, never weighed
        costs = _costs(table, t_effect_s, previous, config)
    limit = config.angle_limit_rad
    acceptable = reachable & table.on_time & (table.heading_error_rad <= limit) & (table.tilt_error_rad <= limit)
    rows = np.flatnonzero(acceptable if np.any(acceptable) else reachable)
    best = int(rows[np.argmin(costs[rows])])  # argmin: the first of the cheapest
    return best, bool(np.any(acceptable) or table.on_time[best])
