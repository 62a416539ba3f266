"""The Rerun view's scene logging messages without Zenoh: verdicts, the fingers of both grippers,
and a drag trace drawn from the throw's first observation.

Every test runs with HOME and the XDG directories in a temporary folder (view_helpers.quiet_home).
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rerun")

from view_helpers import _chunks, _column, _transforms  # noqa: E402
from view_helpers import quiet_home as quiet_home  # noqa: E402 (autouse: every test here runs in its own quiet HOME)

import protocol  # noqa: E402
from harness.view.cell import ARM_FRAME_PREFIX  # noqa: E402
from harness.view.output import close_recording, open_recording  # noqa: E402
from harness.view.scene import Scene  # noqa: E402
from harness.view.settings import Display, ViewOutput  # noqa: E402
from world_server.cell.throws import generate_throws, position, velocity  # noqa: E402
from world_server.robot import urdf as robot  # noqa: E402


def test_the_scene_logs_messages_without_zenoh_and_passes_over_commands(tmp_path):
    rec = open_recording(ViewOutput(display=Display.NONE, save_path=tmp_path / "s.rrd"), name="unit")
    scene = Scene(rec)
    scene.log_cell()
    params = dict(x0=0.0, y0=0.0, z0=1.0, v0=6.0, theta=0.3, phi=1.6)
    scene.log(protocol.ThrowEvent(throw_id=4, event="start", t_s=0.0, **params))
    scene.log(protocol.JointCommand(throw_id=4, frame=0, q_deg=robot.READY_Q_DEG))
    scene.log(protocol.ThrowEvent(throw_id=4, event="end", t_s=0.5, reason="ground", caught=False, frames=3, **params))
    close_recording(rec)
    assert scene.counts == {"ThrowEvent": 2} and scene.skipped == 1
    verdicts = [texts[0] for _, texts in _column(tmp_path / "s.rrd", "/log/verdict", "TextLog:text")]
    assert verdicts == ["throw 4: missed (ground)"]


def _state(**optional) -> protocol.RobotState:
    return protocol.RobotState(
        throw_id=0, frame=0, t_s=0.0, q_deg=robot.READY_Q_DEG, T_world_tool=np.eye(4), **optional
    )


@pytest.mark.parametrize("closed, y_m", [(0.0, robot.FINGER_OPEN_Y_M), (1.0, robot.FINGER_CLOSED_Y_M)])
def test_the_real_cells_fingers_move_between_their_datasheet_positions(tmp_path, closed, y_m):
    path = tmp_path / "g.rrd"
    rec = open_recording(ViewOutput(display=Display.NONE, save_path=path), name="gripper")
    scene = Scene(rec)
    scene.log_cell()
    scene.log(_state(gripper_closed=closed))
    close_recording(rec)
    fingers = {}
    for chunk in _chunks(path):
        if chunk.entity_path == "/world/arm/joints":
            fingers.update(_transforms(chunk.to_record_batch()))
    for link, side in zip(robot.FINGER_LINKS, (1.0, -1.0)):
        parent, T = fingers[ARM_FRAME_PREFIX + link]
        assert parent == ARM_FRAME_PREFIX + robot.GRIPPER_LINK
        # The finger frame sits on its inner face, at the TCP along tool0 z.
        np.testing.assert_allclose(T[:3, 3], [0.0, side * y_m, robot.TOOL_LENGTH_M], atol=1e-6)


def test_the_thesis_gripper_has_no_moving_fingers(tmp_path):
    path = tmp_path / "t.rrd"
    rec = open_recording(ViewOutput(display=Display.NONE, save_path=path), name="thesis gripper")
    scene = Scene(rec)
    scene.log_cell()
    scene.log(_state())
    close_recording(rec)
    moving = {
        child
        for chunk in _chunks(path)
        if chunk.entity_path == "/world/arm/joints"
        for child in _transforms(chunk.to_record_batch())
    }
    assert moving == {ARM_FRAME_PREFIX + f"link_{j}" for j in range(1, 7)}


def test_a_drag_trace_is_drawn_from_the_throws_first_observation(tmp_path):
    from vision_controller.estimation.flight import integrate

    throw, k, dt = generate_throws(1, seed=15)[0], 0.014, 1.0 / 30.0
    first = 2  # the controller found the ball from frame 2 on
    p0, v0 = position(throw, first * dt), velocity(throw, first * dt)
    estimate = [*p0, np.linalg.norm(v0), np.arctan2(v0[2], np.hypot(v0[0], v0[1])), np.arctan2(-v0[0], -v0[1])]
    path = tmp_path / "drag.rrd"
    rec = open_recording(ViewOutput(display=Display.NONE, save_path=path), name="drag")
    scene = Scene(rec)
    scene.log_cell()
    for frame in range(7):
        seen = frame >= first
        scene.log(
            protocol.ControllerTrace(
                throw_id=0,
                frame=frame,
                t_s=frame * dt,
                samples=max(0, frame - first + 1),
                status="predicted" if frame == 6 else "collecting samples",
                stage_ms=np.zeros(6),
                uv_cam2=np.array([100.0, 100.0]) if seen else None,
                estimate=np.array(estimate) if frame == 6 else None,
                drag_k_per_m=k if frame == 6 else None,
            )
        )
    close_recording(rec)
    (_, strips), *_ = reversed(_column(path, "/world/throw/path_ahead", "LineStrips3D:strips"))
    expected = integrate([*p0, *v0, k], first * dt, 6 * dt, step_s=1e-3).at([6 * dt])[0][0]
    np.testing.assert_allclose(strips[0][0], expected, atol=1e-5)  # float32 on the wire
