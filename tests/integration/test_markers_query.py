"""A real-cell world process serves its gripper's markers (``GripperMarkers``) on a query, as drawn;
a thesis-lab world, which has none, does not answer."""

from __future__ import annotations

import numpy as np
import pytest
import zenoh
from conftest import endpoint, free_port, start_module, stop_process, wait_until, zenoh_config

import protocol
from protocol import keys
from world_server.node.publishing import gripper_markers

pytestmark = pytest.mark.slow  # starts the real processes


@pytest.mark.parametrize("profile", ["real", "thesis"])
def test_a_world_serves_its_gripper_markers_on_a_query(process_log, profile):
    port, world_id = free_port(), f"markers{profile}"
    ep = endpoint(port)
    world = start_module(
        "world_server", "--profile", profile, "--world", world_id, "--throws", "1", "--listen", ep,
        log_path=process_log("world"),
    )  # fmt: skip
    try:
        with zenoh.open(zenoh_config(connect=[ep])) as session:
            token = keys.liveliness(world_id, keys.ROLE_WORLD)
            assert wait_until(lambda: any(r.ok is not None for r in session.liveliness().get(token, timeout=0.5)), 60)
            replies = [r for r in session.get(keys.gripper_markers(world_id), timeout=5.0) if r.ok is not None]
            if profile == "thesis":
                assert replies == []
                return
            (reply,) = replies
            assert str(reply.ok.key_expr) == keys.gripper_markers(world_id)
            markers = protocol.decode(reply.ok.payload.to_bytes(), expected=protocol.GripperMarkers)
            drawn = gripper_markers(world_id)
            assert markers.world_id == world_id and markers.names == drawn.names == ("red", "blue", "magenta", "violet")
            np.testing.assert_array_equal(markers.positions_tool_m, drawn.positions_tool_m)
            np.testing.assert_array_equal(markers.colors_rgb, drawn.colors_rgb)
            assert markers.radius_m == drawn.radius_m == 0.025
    finally:
        assert stop_process(world) == 0
