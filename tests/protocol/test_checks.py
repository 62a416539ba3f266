"""Plausibility checks of valid messages: key ids, image size against calibration, frame timing,
throw ids, agreeing calibration replies."""

import contextlib

import numpy as np
import pytest

from protocol import CameraInfo, Image, ProtocolError, keys
from protocol.checks import (
    FRAME_SLACK,
    agreed_calibration,
    check_frame_elapsed,
    check_frame_time,
    check_image_size,
    check_key_ids,
    check_throw_id,
)
from protocol.conventions import CAMERA_RATE_HZ
from protocol.fields import Rejection

K = np.array([[456.0, 0.0, 160.0], [0.0, 485.0, 120.0], [0.0, 0.0, 1.0]])


def info(cam="cam2", world="lab", width=320, height=240, x=0.0):
    T = np.eye(4)
    T[0, 3] = x
    return CameraInfo(world, cam, width, height, K, T)


def image(cam="cam2", world="lab", height=240, width=320, throw_id=0, frame=0):
    return Image.from_pixels(
        np.zeros((height, width, 3), np.uint8),
        world_id=world,
        camera_id=cam,
        throw_id=throw_id,
        frame=frame,
        t_s=frame / CAMERA_RATE_HZ,
    )


@contextlib.contextmanager
def raises(kind, match):
    with pytest.raises(ProtocolError, match=match) as caught:
        yield caught
    assert caught.value.kind is kind


def test_key_ids_agree():
    check_key_ids(keys.camera_image("lab", "cam2"), image())
    check_key_ids(keys.camera_info("lab", "cam3"), info("cam3"))


@pytest.mark.parametrize(
    "key, message, match",
    [
        ("catch/lab/camera/cam3/image", image("cam2"), r"^Image.camera_id: 'cam2' disagrees with the key's 'cam3'$"),
        ("catch/other/camera/cam2/image", image(), r"^Image.world_id: 'lab' disagrees with the key's 'other'$"),
        ("catch/lab/camera/cam2/info", info(world="x" * 200), r"^CameraInfo.world_id: 'x{48}'\.\.\. \(200 chars\)"),
        ("catch/lab/robot/command", image(), r"^Image: not a camera image or info key"),
    ],
)
def test_key_ids_disagreeing(key, message, match):
    with raises(Rejection.KEY_MISMATCH, match):
        check_key_ids(key, message)


def test_image_size_matches_calibration():
    check_image_size(image(), info())
    with raises(Rejection.IMAGE_SIZE, r"^Image: 32x24 px, but cam2 is calibrated at 320x240$"):
        check_image_size(image(height=24, width=32), info())
    with raises(Rejection.IMAGE_SIZE, r"^Image: 240x320 px"):
        check_image_size(image(height=320, width=240), info())
    with raises(Rejection.KEY_MISMATCH, r"^Image: from 'lab'/'cam3', calibration is of 'lab'/'cam2'$"):
        check_image_size(image("cam3"), info("cam2"))


def test_frame_time_fits_the_camera_rate():
    for frame in range(0, 400):
        check_frame_time(frame, frame / CAMERA_RATE_HZ)
        check_frame_time(frame, frame / CAMERA_RATE_HZ + 0.49 / CAMERA_RATE_HZ)
    check_frame_time(10**9, 10**9 / CAMERA_RATE_HZ)  # consistent, though implausible: see elapsed
    for frame, t_s, match in [
        (-1, -1 / 30, r"^frame -1 is negative$"),
        (10, 0.0, r"^frame 10 at t_s = 0 s does not fit 30 Hz \(expected 0.333333 s\)$"),
        (0, 0.51 / 30, r"^frame 0 at t_s"),
        (10**9, 0.5, r"^frame 1000000000 at t_s = 0.5 s does not fit"),
        (3, float("nan"), r"^frame 3 at t_s = nan s"),
    ]:
        with raises(Rejection.FRAME_TIME, match):
            check_frame_time(frame, t_s)
    check_frame_time(3, 0.2, tolerance_s=0.1)
    check_frame_time(5, 0.5, rate_hz=10.0)


def test_frame_must_fit_the_elapsed_time():
    check_frame_elapsed(FRAME_SLACK, 0.0)
    check_frame_elapsed(30 + FRAME_SLACK, 1.0)
    check_frame_elapsed(0, -5.0)
    with raises(Rejection.FRAME_AHEAD, rf"^frame {FRAME_SLACK + 1} is ahead of the throw \(0.000 s elapsed"):
        check_frame_elapsed(FRAME_SLACK + 1, 0.0)
    with raises(Rejection.FRAME_AHEAD, r"^frame 1000000000 is ahead"):
        check_frame_elapsed(10**9, 3.0)
    with raises(Rejection.FRAME_AHEAD, r"allow frames up to 32\)$"):
        check_frame_elapsed(33, 1.0, slack_frames=2)


def test_throw_id_current_or_next():
    assert check_throw_id(7, None) is True
    assert check_throw_id(0, None) is True
    assert check_throw_id(3, 3) is False
    assert check_throw_id(4, 3) is True
    with raises(Rejection.STALE, r"^throw 2 is over \(the current throw is 3\)$"):
        check_throw_id(2, 3)
    with raises(Rejection.THROW_ID, r"^throw 5 is neither the current throw 3 nor the next$"):
        check_throw_id(5, 3)
    with raises(Rejection.THROW_ID, r"^throw 1000000000 is neither"):
        check_throw_id(10**9, 0)
    with raises(Rejection.THROW_ID, r"^throw -1 is negative$"):
        check_throw_id(-1, None)


def test_calibration_agreement_across_replies():
    a2, a3 = info("cam2"), info("cam3")
    assert agreed_calibration([a2, a3, info("cam2")]) == ({"cam2": a2, "cam3": a3}, [])
    moved = info("cam2", x=0.05)  # a plausible but moved pose from a second replier
    agreed, conflicts = agreed_calibration([a2, a3, moved])
    assert agreed == {"cam3": a3}
    assert conflicts == ["replies for 'cam2' disagree: ignoring them all"]
    assert agreed_calibration([]) == ({}, [])
