"""What a calibration-task world serves on query: its ``CalibrationTask`` and each camera's board views
(docs/protocol.md, "The calibration task")."""

from __future__ import annotations

import contextlib
import logging

import cv2
import zenoh

import protocol
from protocol import keys
from world_server.cell.layout import BALL_RADIUS_M
from world_server.imaging.board import BOARD_DICTIONARY, BOARD_MARKER_M, BOARD_SQUARE_M, BOARD_SQUARES
from world_server.imaging.board_views import BoardViews
from world_server.real_cameras import RealCameras
from world_server.task.calibration import (
    BOARD_VIEWS,
    ENCODER_RESOLUTION_DEG,
    ROBOT_STATE_HZ,
    TARGET_TOOL_M,
)

__all__ = ["CalibrationOffer", "calibration_task"]

log = logging.getLogger("world_server")

_DICTIONARY_NAMES = {getattr(cv2.aruco, n): n for n in dir(cv2.aruco) if n.startswith("DICT_")}


def calibration_task(world_id: str) -> protocol.CalibrationTask:
    """The offer of this world's calibration task: the board of ``imaging.board``, the held ball."""
    return protocol.CalibrationTask(
        world_id=world_id,
        board_views=BOARD_VIEWS,
        board_squares_x=BOARD_SQUARES[0],
        board_squares_y=BOARD_SQUARES[1],
        board_square_m=BOARD_SQUARE_M,
        board_marker_m=BOARD_MARKER_M,
        board_dictionary=_DICTIONARY_NAMES[BOARD_DICTIONARY],
        target_tool_m=TARGET_TOOL_M.copy(),
        target_radius_m=BALL_RADIUS_M,
        robot_state_hz=ROBOT_STATE_HZ,
        encoder_resolution_deg=ENCODER_RESOLUTION_DEG,
    )


class CalibrationOffer:
    """The task's queryable and the board views' queryable on one session, undeclared by ``close``.

    Parameters
    ----------
    session : zenoh.Session
    world_id : str
    cameras : RealCameras
        The true cameras the board is seen through.
    seed : int
        The run's seed (the views' sensor noise).
    """

    def __init__(self, session: zenoh.Session, *, world_id: str, cameras: RealCameras, seed: int) -> None:
        self.session, self.world_id = session, world_id
        config = cameras.config
        self.views = BoardViews(
            K={cam: c.K for cam, c in cameras.true_cameras.items()},
            dist_coeffs=cameras.dist_coeffs,
            views=BOARD_VIEWS,
            cell_seed=config.cell_seed,
            seed=seed,
            sensor=config.sensor,
            exposure_s=config.exposure_s,
        )
        self.task = calibration_task(world_id)
        self._task_payload = protocol.encode(self.task)
        self.served = 0
        with contextlib.ExitStack() as handles:
            handles.enter_context(session.declare_queryable(keys.calibration_task(world_id), self._on_task))
            handles.enter_context(session.declare_queryable(keys.board_views(world_id), self._on_view))
            self._handles = handles.pop_all()

    def __enter__(self) -> CalibrationOffer:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def put_task(self) -> None:
        """Put the offer once (a peer that joins later queries it)."""
        self.session.put(keys.calibration_task(self.world_id), self._task_payload)

    def _on_task(self, query: zenoh.Query) -> None:
        query.reply(keys.calibration_task(self.world_id), self._task_payload)

    def _on_view(self, query: zenoh.Query) -> None:
        key = str(query.key_expr)
        try:
            world, cam, view = keys.parse_board_view(key)
        except ValueError:
            query.reply_err(f"ask for one board view, catch/{self.world_id}/calibration/board/<cam>/<view>".encode())
            return
        why = self.views.check(cam, view)
        if why is not None:
            query.reply_err(why.encode())
            return
        pixels = self.views.image(cam, view)
        image = protocol.Image.from_pixels(pixels, world_id=world, camera_id=cam, throw_id=-1, frame=view, t_s=0.0)
        query.reply(key, protocol.encode(image))
        self.served += 1
        log.debug("board view %s/%d served", cam, view)

    def close(self) -> None:
        """Undeclare both queryables."""
        self._handles.close()
