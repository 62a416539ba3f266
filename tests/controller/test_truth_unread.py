"""The controller never reads ground truth: of every key the world publishes, its intake takes only
images, throw events and robot states, and its calibration query reaches camera infos only."""

import contextlib

import numpy as np
import zenoh

import protocol
from protocol import keys
from protocol.guard import RateLimitedLog, Rejections
from vision_controller.node.intake import Intake

W = "lab"
TRUTH_KEYS = [keys.truth(W), keys.camera_truth(W, "cam2"), keys.true_calibration(W, "cam3")]


class _Session:
    """Enough of a zenoh.Session for the intake to declare its subscriptions on."""

    def __init__(self):
        self.subscribed = []

    def declare_subscriber(self, key, callback, **_):
        self.subscribed.append(key)
        return contextlib.nullcontext()

    def liveliness(self):
        return self


class _Sample:
    def __init__(self, key: str, message: protocol.Message):
        self.key_expr = zenoh.KeyExpr(key)
        self.payload = zenoh.ZBytes(protocol.encode(message))
        self.attachment = None


def _intake() -> Intake:
    return Intake(_Session(), W, Rejections(RateLimitedLog(None)), lambda image: None, robot_states=True)


def test_no_truth_key_is_a_kind_the_controller_reads():
    intake = _intake()
    for key in TRUTH_KEYS:
        assert intake._kind(zenoh.KeyExpr(key)) is None, key
    assert intake._kind(zenoh.KeyExpr(keys.camera_image(W, "cam2"))) is protocol.Image


def test_camera_truth_that_arrives_is_dropped_unread():
    intake = _intake()
    truth = protocol.CameraTruth(
        world_id=W, camera_id="cam2", throw_id=0, frame=3, t_exposure_s=0.09, in_view=True, uv=np.array([1.0, 2.0])
    )
    intake._on_sample(_Sample(keys.camera_truth(W, "cam2"), truth))
    assert intake._inbox.drain() == []


def test_the_calibration_query_reaches_camera_infos_only():
    infos = zenoh.KeyExpr(keys.camera_infos(W))
    for key in TRUTH_KEYS + [keys.true_calibrations(W), keys.camera_truths(W)]:
        assert not infos.intersects(zenoh.KeyExpr(key)), key
