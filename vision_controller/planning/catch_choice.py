"""Which catch candidate to command (``interception`` lists them): the cost, and the choice.

The choice takes the cheapest candidate on time whose angles the gripper takes
(``angle_limit_rad``); when there is none, the cheapest reachable one. The cost is (in metres,
each term weighted by its config weight) the predicted miss (0 on time), the angle errors (cheap
within ``angle_free_rad``, dear beyond), the lateness, the ball's lateral uncertainty there
(1 sigma, across the approach axis), the distance from the preferred plane and from the previous
frame's choice, so the target moves smoothly from frame to frame.

The costs of a frame's candidates are taken all at once on their table (``choose_row``), each
term and sum in the order a candidate's own would take them, so the choice is the one weighing
them one by one makes.
"""

from __future__ import annotations

import numpy as np

from vision_controller.planning.interception import CandidateTable, CatchCandidate, InterceptConfig

__all__ = ["choose", "choose_row", "committed"]


def committed(previous: CatchCandidate | None, t_effect_s: float, config: InterceptConfig) -> bool:
    """Whether a command taking effect at ``t_effect_s`` is within ``commit_s`` of the catch of
    ``previous`` (the last choice): the arm is committed to its plane and tilt."""
    return previous is not None and previous.t_catch_s - t_effect_s < config.commit_s


def _positive(x: np.ndarray) -> np.ndarray:
    """Python's ``max(0.0, x)`` elementwise: x where it is above 0, else 0.0."""
    return np.where(x > 0.0, x, 0.0)


def _costs(table: CandidateTable, t_effect_s: float, previous: CatchCandidate | None, config: InterceptConfig):
    """Each row's cost (metres), as one candidate's would be summed (Python's ``sum`` starts at 0)."""
    heading, tilt = table.heading_error_rad, table.tilt_error_rad
    slack_s = table.t_catch_s - (t_effect_s + table.duration_s + config.margin_s)
    free = config.angle_free_rad
    value = (
        config.weight_miss * table.miss_m
        + config.weight_angle_m_per_rad * ((0.0 + heading) + tilt)
        + config.weight_angle_excess_m_per_rad * ((0.0 + _positive(heading - free)) + _positive(tilt - free))
        + config.weight_late_m_per_s * _positive(-slack_s)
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


def choose_row(
    table: CandidateTable,
    t_effect_s: float,
    previous: CatchCandidate | None = None,
    config: InterceptConfig = InterceptConfig(),
) -> tuple[int | None, bool]:
    """``choose`` on a table: the row to command, and whether it is on time.

    Parameters
    ----------
    table : CandidateTable
    t_effect_s, previous, config
        As ``choose``'s.

    Returns
    -------
    (row, on_time)
        The row of the candidate ``choose`` takes (the first of the cheapest), ``(None, False)``
        when it takes none.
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
    weighed = costs[rows].tolist()
    best = int(rows[min(range(len(rows)), key=weighed.__getitem__)])  # min(): the first of the cheapest
    return best, bool(np.any(acceptable) or table.on_time[best])


def choose(
    options: list[CatchCandidate],
    t_effect_s: float,
    previous: CatchCandidate | None = None,
    config: InterceptConfig = InterceptConfig(),
) -> tuple[CatchCandidate | None, bool]:
    """The candidate to command, and whether it is on time.

    Parameters
    ----------
    options : list of CatchCandidate
    t_effect_s : float
        When the command takes effect, s.
    previous : CatchCandidate, optional
        Last frame's choice. Within ``commit_s`` of its catch only candidates of its plane and
        tilt are considered (the arm is committed: switching now would swing it away), otherwise
        the cost favours staying near it.
    config : InterceptConfig

    Returns
    -------
    (candidate, on_time)
        The cheapest acceptable candidate on time and True; else the cheapest reachable one and
        whether it is on time; ``(None, False)`` when none is reachable (or, committed, none of
        the committed plane).
    """
    row, on_time = choose_row(CandidateTable.of(options), t_effect_s, previous, config)
    return (None, False) if row is None else (options[row], on_time)
