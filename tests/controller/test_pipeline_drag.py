"""The catcher (estimator drag, planner intercept) through the pipeline, without Zenoh."""

import dataclasses
import re

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from protocol.conventions import DecisionStatus, project, projection
from vision_controller.arm.kinematics import forward
from vision_controller.arm.model import GRIPPER, IRB2000, T_WORLD_BASE
from vision_controller.arm.motion import CommandedMotion
from vision_controller.config import READY_Q_DEG, Estimator, Planner, PlannerConfig
from vision_controller.estimation.drag_fit import DragFitConfig
from vision_controller.estimation.regression import GRAVITY_M_S2
from vision_controller.estimation.throw_prior import throw_prior
from vision_controller.pipeline import CatchPlanner, StereoRig
from world_server.cell.layout import CAMERA_K, T_WORLD_CAMERA
from world_server.cell.throws import EXTENDED_WINDOW, generate_throws, position, velocity
from world_server.lab import Lab

P = {cam: projection(CAMERA_K[cam], T_WORLD_CAMERA[cam]) for cam in ("cam2", "cam3")}
RIG = StereoRig("cam2", "cam3", P["cam2"], P["cam3"])
CATCHER = PlannerConfig(estimator=Estimator.DRAG, planner=Planner.INTERCEPT, latency_s=0.06)


def _flight(throw, k):
    def f(_, y):
        v = y[3:]
        return np.r_[v, -k * np.linalg.norm(v) * v - [0.0, 0.0, GRAVITY_M_S2]]

    return solve_ivp(f, (0.0, 1.2), np.r_[throw.p0, velocity(throw)], rtol=1e-12, atol=1e-12, dense_output=True).sol


def _run(planner, flight, frames, latency_s=0.06, seen=lambda k, cam: True):
    decisions = []
    for k in range(frames):
        t = k / 30.0
        uv = {cam: project(Pc, flight(t)[:3]) for cam, Pc in P.items() if seen(k, cam)}
        decisions.append(planner.plan(t, uv, latency_s=latency_s))
    return decisions


def _assert_a_plan(decision, truth, within_m):
    """What either outcome of a planned frame pair must satisfy: its crossing lies on the true
    flight (``truth(t)[:3]``, the world position at t) within ``within_m``; PREDICTED says nothing
    more, TOO_LATE says how late the arm arrives (the command is a best effort)."""
    assert decision.status in (DecisionStatus.PREDICTED, DecisionStatus.TOO_LATE), decision.status
    crossing = decision.crossing
    miss_m = np.linalg.norm(np.asarray(crossing.point) - truth(crossing.t_P)[:3])
    assert miss_m < within_m, (decision.status, miss_m)
    if decision.status is DecisionStatus.PREDICTED:
        assert decision.detail == ""
    else:
        assert re.fullmatch(r"best effort: the arm arrives -?\d+ ms late", decision.detail), decision.detail


def test_the_catcher_moves_from_the_second_frame_pair_and_ends_on_the_ball_facing_it():
    rng = np.random.default_rng(1)
    for throw in generate_throws(6, seed=31):
        flight = _flight(throw, 0.014 * rng.uniform(0.85, 1.15))
        planner = CatchPlanner(RIG, CATCHER)
        decisions = _run(planner, flight, 14)
        assert decisions[0].status is DecisionStatus.COLLECTING_SAMPLES
        np.testing.assert_array_equal(decisions[0].q_deg, READY_Q_DEG)
        assert decisions[0].t_arrive_s is None and decisions[0].t_close_s is None
        for decision in decisions[1:]:
            _assert_a_plan(decision, flight, within_m=0.01)  # exact pixels: within 1 cm
        last = decisions[-1]
        t_catch = last.crossing.t_P
        # The commanded pose puts the TCP where the ball will be then (or, the command kept, close
        # enough), facing the incoming ball within the gripper's tolerance.
        T_world_tool = T_WORLD_BASE @ forward(IRB2000, np.deg2rad(last.q_deg))
        p_ball, v_ball = flight(t_catch)[:3], flight(t_catch)[3:]
        assert np.linalg.norm(T_world_tool[:3, 3] - p_ball) < CATCHER.intercept.keep_within_m + 2e-3
        angle = np.arccos(-T_world_tool[:3, 2] @ v_ball / np.linalg.norm(v_ball))
        assert angle < np.deg2rad(25.0)
        # Arrival asked for just before the ball, the fingers shut just after it lands.
        assert last.t_arrive_s == pytest.approx(t_catch - CATCHER.intercept.margin_s, abs=5e-3)
        assert last.t_close_s + GRIPPER.stroke_s == pytest.approx(t_catch + CATCHER.shut_after_s, abs=2e-3)
        assert last.latency_s == 0.06
        assert last.drag_k_per_m is not None and last.catch_sigma_m < 5e-3


def test_the_catch_is_reached_in_the_replayed_motion_when_the_planner_says_on_time():
    throw = generate_throws(1, seed=32)[0]
    flight = _flight(throw, 0.014)
    planner = CatchPlanner(RIG, CATCHER)
    decisions = _run(planner, flight, 14)
    # The motion the robot controller makes of these commands, each taking effect 60 ms late.
    robot = CommandedMotion(np.deg2rad(READY_Q_DEG))
    for k, d in enumerate(decisions):
        robot.command(k / 30.0 + 0.06, np.deg2rad(d.q_deg), t_arrive_s=d.t_arrive_s)
    last = decisions[-1]
    T_world_tool = T_WORLD_BASE @ forward(IRB2000, robot.state_at(last.crossing.t_P).q)
    miss = np.linalg.norm(T_world_tool[:3, 3] - flight(last.crossing.t_P)[:3])
    if last.status is DecisionStatus.PREDICTED:
        assert miss < 5e-3
    else:
        assert last.status is DecisionStatus.TOO_LATE and "late" in last.detail


def test_lost_frames_keep_the_last_command_with_its_timing():
    throw = generate_throws(1, seed=33)[0]
    flight = _flight(throw, 0.014)
    planner = CatchPlanner(RIG, CATCHER)
    decisions = _run(planner, flight, 8)
    lost = planner.plan(8 / 30.0, {}, latency_s=0.06)
    assert lost.status is DecisionStatus.SAMPLE_LOST
    np.testing.assert_array_equal(lost.q_deg, decisions[-1].q_deg)
    assert (lost.t_arrive_s, lost.t_close_s) == (decisions[-1].t_arrive_s, decisions[-1].t_close_s)


def test_one_camera_frames_keep_it_predicting():
    throw = generate_throws(1, seed=34)[0]
    planner = CatchPlanner(RIG, CATCHER)
    flight = _flight(throw, 0.014)
    decisions = _run(planner, flight, 12, seen=lambda k, cam: k < 3 or cam == ("cam2", "cam3")[k % 2])
    for decision in decisions[3:]:
        _assert_a_plan(decision, flight, within_m=0.01)


def test_a_ball_held_before_the_release_is_the_flight_s_start_within_the_hold():
    # Cameras whose images come a frame late see the ball in the hand first: with the thrower's
    # hold, those images are the release point at t = 0, so one frame pair of the flight plans.
    throw = generate_throws(1, seed=37)[0]
    flight = _flight(throw, 0.014)
    held = {cam: project(Pc, throw.p0) for cam, Pc in P.items()}
    in_flight = {cam: project(Pc, flight(0.5 / 30.0)[:3]) for cam, Pc in P.items()}
    for hold_s, before_s, plans in ((0.1, 0.5 / 30.0, True), (0.0, 0.5 / 30.0, False), (0.01, 0.5 / 30.0, False)):
        planner = CatchPlanner(RIG, dataclasses.replace(CATCHER, release_hold_s=hold_s))
        for _ in range(2):  # the release point alone: still collecting, not a singular fit
            first = planner.plan(-before_s, held, latency_s=0.06)
            assert first.status is DecisionStatus.COLLECTING_SAMPLES
        decision = planner.plan(0.5 / 30.0, in_flight, latency_s=0.06)
        if plans:
            _assert_a_plan(decision, flight, within_m=0.05)
        else:
            assert decision.status is DecisionStatus.COLLECTING_SAMPLES


def test_with_the_throw_prior_one_ray_of_the_flight_after_the_held_release_plans():
    # Delayed cameras: the release point from the images exposed in the hand, then one camera's
    # first ray of the flight. Without the prior that is too few; with it, a first command.
    throw = generate_throws(1, seed=38, window=EXTENDED_WINDOW)[0]
    flight = _flight(throw, 0.014)
    held = {cam: (-0.01, project(Pc, throw.p0)) for cam, Pc in P.items()}
    first_ray = {"cam2": (0.02, project(P["cam2"], flight(0.02)[:3]))}
    with_prior = dataclasses.replace(CATCHER, release_hold_s=0.1, drag=DragFitConfig(prior=throw_prior()))
    for config, plans in (
        (dataclasses.replace(with_prior, drag=DragFitConfig()), False),
        (with_prior, True),
        (dataclasses.replace(with_prior, prior_first_in_flight=2), False),
        (dataclasses.replace(with_prior, first_command_sigma_m=0.001), False),
    ):
        planner = CatchPlanner(RIG, config)
        assert planner._plan(0.0, {}, {}, 0.06, seen=held).status is DecisionStatus.SAMPLE_LOST
        decision = planner._plan(0.04, {"cam2": first_ray["cam2"][1]}, {}, 0.06, seen=first_ray)
        if plans:
            # One ray leaves the speed along its line of sight to the prior (this throw's vx is
            # 1.5 m/s beyond the prior's mean): a rough catch, corrected as rays come.
            _assert_a_plan(decision, flight, within_m=1.0)
            assert decision.drag_k_per_m is not None
        else:
            assert decision.status is DecisionStatus.COLLECTING_SAMPLES
            np.testing.assert_array_equal(decision.q_deg, np.asarray(config.ready_q_deg))
    # The gate holds the first command, not the fit: the fit goes on, and a catch known well enough moves the arm.
    held = _run(CatchPlanner(RIG, dataclasses.replace(with_prior, first_command_sigma_m=1e-4)), flight, 8)
    assert all(d.status is DecisionStatus.COLLECTING_SAMPLES and "1-sigma" in d.detail for d in held[1:])
    _assert_a_plan(
        _run(CatchPlanner(RIG, dataclasses.replace(with_prior, first_command_sigma_m=0.05)), flight, 8)[-1],
        flight,
        0.05,
    )


def test_drag_with_the_plane_planner_catches_at_the_thesis_plane():
    throw = generate_throws(1, seed=35)[0]
    flight = _flight(throw, 0.014)
    planner = CatchPlanner(RIG, dataclasses.replace(CATCHER, planner=Planner.PLANE))
    last = _run(planner, flight, 14)[-1]
    assert last.status is DecisionStatus.PREDICTED and last.crossing.X_P == -3.0
    assert last.t_arrive_s is None and last.t_close_s is None and last.drag_k_per_m is not None
    t = last.crossing.t_P
    np.testing.assert_allclose(flight(t)[0], -3.0, atol=1e-6)
    np.testing.assert_allclose(last.crossing.point, flight(t)[:3], atol=2e-3)


def test_on_rendered_frames_it_runs_every_stage():
    throw = generate_throws(1, seed=36)[0]
    with Lab() as lab:
        c2, c3 = lab.cameras["cam2"], lab.cameras["cam3"]
        rig = StereoRig("cam2", "cam3", projection(c2.K, c2.T_world_camera), projection(c3.K, c3.T_world_camera))
        planner = CatchPlanner(rig, CATCHER)
        for k in range(10):
            lab.place_ball(position(throw, k / 30.0))
            decision = planner.step(k / 30.0, {cam: lab.render(cam) for cam in ("cam2", "cam3")})
    _assert_a_plan(decision, lambda t: position(throw, t), within_m=0.05)  # a vacuum throw, detected in renders
    assert decision.latency_s == CATCHER.latency_s  # no measurement given: the prior
    assert decision.drag_k_per_m < 0.014  # a vacuum throw pulls k below the prior
    assert set(planner.timings) >= {"segmentation", "identification", "prediction", "ik", "frame_pair"}


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"planner": Planner.INTERCEPT}, "planner intercept needs estimator drag"),
        ({"planner": "intercept"}, "planner must be one of Planner"),
        ({"estimator": Estimator.DRAG, "latency_s": -0.01}, r"latency must be in \[0, 1000\] ms"),
        ({"estimator": Estimator.DRAG, "drag_first_observations": 3}, "drag_first_observations must be >="),
        ({"release_hold_s": -0.001}, r"release hold must be in \[0, 1000\] ms"),
        ({"prior_first_in_flight": -1}, "prior_first_in_flight must be >= 0"),
        ({"first_command_sigma_m": 0.0}, "first_command_sigma_m must be > 0"),
    ],
)
def test_bad_settings_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PlannerConfig(**kwargs)


def _replayed_miss_m(decisions, flight) -> float:
    """Where the robot controller's motion under ``decisions`` has the TCP when the ball reaches the
    last decision's catch, against the ball then."""
    robot = CommandedMotion(np.deg2rad(READY_Q_DEG))
    for k, d in enumerate(decisions):
        robot.command(k / 30.0 + 0.06, np.deg2rad(d.q_deg), t_arrive_s=d.t_arrive_s)
    t_catch = decisions[-1].crossing.t_P
    T_world_tool = T_WORLD_BASE @ forward(IRB2000, robot.state_at(t_catch).q)
    return float(np.linalg.norm(T_world_tool[:3, 3] - flight(t_catch)[:3]))


def test_a_late_arm_sent_past_its_catch_is_nearer_the_ball_when_it_comes():
    late = 0
    for throw in generate_throws(8, seed=31):
        flight = _flight(throw, 0.014)
        misses = {}
        for fraction in (0.0, 1.0):
            config = dataclasses.replace(
                CATCHER, intercept=dataclasses.replace(CATCHER.intercept, pass_through=fraction)
            )
            decisions = _run(CatchPlanner(RIG, config), flight, 14)
            misses[fraction] = _replayed_miss_m(decisions, flight)
        if misses[0.0] > 2e-3:  # too late to be at rest there
            late += 1
            # Stopping at the catch, the arm is still short of it; passing it, it is there.
            assert misses[1.0] < 0.5 * misses[0.0], misses
        else:
            assert misses[1.0] == misses[0.0]
    assert late >= 2, late
