"""The real cell's catch from what the world reports: where the ball was at its first contact,
and how far the final prediction of the catch was off in place and time (docs/report.md)."""

from __future__ import annotations

import numpy as np

import protocol
from protocol.conventions import CAMERA_RATE_HZ
from world_server.cell.layout import GRAVITY_M_S2

from .rundata import ThrowRecord

__all__ = ["ball_at", "catch_prediction_error_m", "catch_time_error_s", "contact_world"]

_G_WORLD = np.array([0.0, 0.0, -GRAVITY_M_S2])
# How far past the last ground truth the free flight is carried: the world stops its frames at the
# first contact, so a prediction for a moment within a frame of it is still judged.
_CARRY_S = 1.0 / CAMERA_RATE_HZ


def ball_at(truth: list[protocol.GroundTruth], t_s: float) -> np.ndarray | None:
    """The ball centre (3,) at ``t_s``, carried forward from the last ground truth at or before it
    in free flight (velocity from the last two samples, exact for a ballistic arc; drag moves the
    ball by a fraction of a millimetre in a frame); None without ground truth."""
    before = [g for g in truth if g.t_s <= t_s] or truth[:1]
    if not before:
        return None
    last = before[-1]
    tau = max(0.0, t_s - last.t_s)
    if len(before) < 2 or last.t_s <= before[-2].t_s:
        return last.ball_world.copy()
    dt = last.t_s - before[-2].t_s
    velocity = (last.ball_world - before[-2].ball_world) / dt + 0.5 * _G_WORLD * dt
    return last.ball_world + velocity * tau + 0.5 * _G_WORLD * tau**2


def contact_world(record: ThrowRecord) -> np.ndarray | None:
    """The ball centre (3,) at its first contact with the robot; None without a contact or ground truth."""
    end = record.end
    if end is None or end.contact_t_s is None or end.contact_link is None:
        return None
    return ball_at(record.truth, end.contact_t_s)


def catch_prediction_error_m(record: ThrowRecord) -> float | None:
    """The final prediction's catch point against the true ball at the prediction's own catch time
    ``t_P``: how far the controller's last word on the catch was off (m).

    None without a prediction or ground truth, or when ``t_P`` lies more than a frame beyond the
    ground truth (the flight is not carried that far)."""
    last = record.final_prediction
    if last is None or last.t_P_s is None or not record.truth or last.t_P_s > record.truth[-1].t_s + _CARRY_S:
        return None
    ball = ball_at(record.truth, last.t_P_s)
    return None if ball is None else float(np.linalg.norm(last.grasp_world - ball))


def catch_time_error_s(record: ThrowRecord) -> float | None:
    """The final prediction's catch time minus the time of the ball's first contact with the robot (s);
    None without both."""
    last, end = record.final_prediction, record.end
    if last is None or last.t_P_s is None or end is None or end.contact_t_s is None:
        return None
    return float(last.t_P_s - end.contact_t_s)
