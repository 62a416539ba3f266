"""The controller benchmark's replay (benchmarks/controller.py) of a recorded real-camera run with
its calibration file makes the live controller's commands, frame pair for frame pair: each image is
searched at its own stamp (free-running shutters stamp the two cameras of a pair ~30 ms apart) and
each pair planned at the time the live controller answered it."""

from __future__ import annotations

import argparse

import pytest
from conftest import load_benchmark

import protocol
from harness import RunSettings
from harness.calibration import TRUTH_FILE
from harness.evaluation import evaluate
from vision_controller.__main__ import add_pipeline_arguments, pipeline_from_args
from vision_controller.config import Detector, Profile
from world_server.imaging.camera_model import CameraMode

pytestmark = pytest.mark.slow


def _load():
    return load_benchmark("controller", "controller_benchmark")


def test_a_replay_of_a_calibrated_real_camera_recording_makes_the_live_commands(tmp_path):
    bench = _load()
    recording = tmp_path / "run.mcap"
    settings = RunSettings(
        throws=2,
        seed=31,
        cameras=CameraMode.REAL,
        calibration="truth",
        detector=Detector.SCENE,
        log_dir=tmp_path,
        record=recording,
        report=None,
    )
    evaluate(settings)
    parser = argparse.ArgumentParser()
    add_pipeline_arguments(parser, profile=Profile.REAL)
    config = pipeline_from_args(parser.parse_args(["--detector", "scene"]))
    rig, throws = bench.recorded_throws(recording, tmp_path / TRUTH_FILE, config.arm.T_world_base)
    assert len(throws) == 2 and all(pair.command is not None for pair in throws[0])
    # What the replay has to get right: the cameras' stamps of a pair differ, and the calibration
    # moves each camera's exposure time off its stamp.
    assert rig.corrections and any(c.time_offset_s != 0.0 for c in rig.corrections.values())
    for pair in throws[0]:
        stamps = {protocol.decode(payload, expected=protocol.Image).t_s for payload in pair.images.values()}
        assert len(stamps) == 2
    result = bench.measure(rig, throws, 1, config, str(recording))
    assert result.recorded_commands_identical is True, result.mismatches
    assert result.commands_identical and result.centroids_identical
