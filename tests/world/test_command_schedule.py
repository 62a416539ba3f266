"""Loop latency: a command answering frame k changes nothing before t_k + L."""

import numpy as np
import pytest

from world_server.cell.profile import CellConfig, Profile
from world_server.cell.throws import generate_throws
from world_server.lab import Lab
from world_server.robot import urdf as robot
from world_server.robot.command_schedule import Command, CommandSchedule, latency_steps
from world_server.task.episode import Episode

TARGET = robot.READY_Q_RAD + np.deg2rad([10.0, -5.0, -5.0, 10.0, 10.0, 10.0])


def test_latency_steps_round_up_to_the_first_step_at_or_after_the_instant():
    assert latency_steps(0.0, 1 / 960) == 0
    assert latency_steps(0.060, 1 / 960) == 58  # 57.6 steps: the 58th starts at 60.4 ms
    assert latency_steps(0.060, 1 / 1000) == 60  # whole steps stay whole
    assert latency_steps(1 / 30, 1 / 240) == 8
    with pytest.raises(ValueError, match="latency must be a finite number >= 0"):
        latency_steps(-0.01, 1 / 960)
    with pytest.raises(ValueError, match="latency must be a finite number >= 0"):
        latency_steps(float("nan"), 1 / 960)


def test_schedule_applies_each_answer_at_its_effect_step_in_frame_order():
    schedule = CommandSchedule(steps_per_frame=32, delay_steps=58)
    for frame in (1, 0):  # arrival order does not matter
        assert schedule.add(Command(0, frame, TARGET), now_step=40) == frame * 32 + 58
    assert schedule.due(57) == []
    assert [c.frame for c in schedule.due(58)] == [0]
    assert schedule.due(89) == []
    assert [c.frame for c in schedule.due(90)] == [1]
    assert schedule.late == 0


def test_schedule_applies_a_late_command_at_once_and_counts_it():
    schedule = CommandSchedule(steps_per_frame=32, delay_steps=58)
    assert schedule.add(Command(0, 0, TARGET), now_step=70) == 70  # due at 58, arrived at 70
    assert schedule.late == 1
    assert [c.frame for c in schedule.due(70)] == [0]


def test_lockstep_waits_only_for_expected_answers_at_their_effect_step():
    schedule = CommandSchedule(steps_per_frame=32, delay_steps=58)
    schedule.expect(0)
    schedule.expect(1)
    assert schedule.missing_before(57) is None  # frame 1 may be rendered before answer 0 is in
    assert schedule.missing_before(58) == 0
    schedule.add(Command(0, 0, None), now_step=58)  # a rejected command still answers its frame
    assert schedule.missing_before(89) is None and schedule.missing_before(90) == 1
    schedule.give_up(1)
    assert schedule.missing_before(1000) is None and not schedule.is_expected(1)


def test_zero_latency_is_the_thesis_rule():
    schedule = CommandSchedule(steps_per_frame=8, delay_steps=latency_steps(0.0, 1 / 240))
    schedule.expect(3)
    assert schedule.missing_before(23) is None and schedule.missing_before(24) == 3


def _joints_per_step(cell, command_at_step=None, frame=2, steps=200):
    throw = generate_throws(1, seed=4)[0]
    with Lab(cell) as lab:
        episode = Episode(lab, cell, 0, throw)
        q = []
        for _ in range(steps):
            if episode.step_index == command_at_step:
                episode.submit(Command(0, frame, TARGET))
            episode.step()
            q.append(episode.q_rad)
        return np.array(q), episode.command_t_s


@pytest.mark.parametrize(
    "cell",
    [
        CellConfig.for_profile(Profile.REAL, gripper=False),
        CellConfig.for_profile(Profile.REAL, gripper=False, interpolator=False, latency_s=0.045),
        CellConfig.for_profile(Profile.REAL, latency_s=0.1),
    ],
    ids=["interpolator", "speed-clamp", "gripper"],
)
def test_a_command_answering_frame_k_changes_nothing_before_t_k_plus_L(cell):
    frame = 2
    sent_at = frame * cell.steps_per_frame  # as soon as frame k is out
    effect = sent_at + latency_steps(cell.latency_s, 1.0 / cell.rate_hz)
    idle, _ = _joints_per_step(cell)
    moved, command_t_s = _joints_per_step(cell, command_at_step=sent_at, frame=frame)
    np.testing.assert_array_equal(moved[:effect], idle[:effect])  # q after steps 0 .. effect-1
    assert np.any(moved[effect] != idle[effect])  # the step starting at t_k + L moves
    t_k = frame / 30.0
    assert command_t_s >= t_k + cell.latency_s - 1e-12
    assert command_t_s < t_k + cell.latency_s + 1.0 / cell.rate_hz
