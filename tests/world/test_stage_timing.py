"""``StageTimes.timed``: a block's duration by the given clock, added to its stage, also on failure."""

import pytest

from world_server.node.timing import StageTimes


def test_a_timed_block_adds_its_duration_by_the_clock_given():
    readings = iter([1.0, 1.25, 3.0, 3.5])
    times = StageTimes(clock=lambda: next(readings))
    with times.timed("physics"):
        pass
    with pytest.raises(KeyError, match="the block failed"), times.timed("physics"):
        raise KeyError("the block failed")
    assert times.seconds == {"physics": 0.75, "render": 0.0, "publish": 0.0, "wait": 0.0}


def test_an_unknown_stage_is_refused():
    times = StageTimes(clock=lambda: 0.0)
    with pytest.raises(ValueError, match="stage must be one of physics, render, publish, wait, got 'thinking'"):
        with times.timed("thinking"):
            pass
