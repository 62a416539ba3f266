"""The real gripper's markers: coloured spheres on short stalks, by their drawing and as mounted
(docs/lab.md, "Gripper markers")."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "MARKERS",
    "MARKER_MOUNT_TOLERANCE_M",
    "MARKER_RADIUS_M",
    "Marker",
    "marker_mount_errors_m",
    "true_marker_positions_tool_m",
]

MARKER_RADIUS_M = 0.025
MARKER_MOUNT_TOLERANCE_M = 0.001  # a true mount is off the drawing by up to this per axis
_MOUNT_STREAM = 23  # the markers' mount errors, apart from the cell's other draws


@dataclass(frozen=True)
class Marker:
    """One marker: its ``name``, colour ``rgb`` (0..255) and centre ``position_tool_m`` in the tool
    (TCP) frame by the drawing (z the approach axis; in the catch pose x points down, y sideways)."""

    name: str
    rgb: tuple[int, int, int]
    position_tool_m: tuple[float, float, float]


# Saturated hues far from the ball's and the mug's green (120 deg) and the arm's ABB orange (27 deg):
# 349, 225, 300 and 268 deg. Above and below the gripper housing and outside each finger, 25 mm behind
# the palm face, so a caught ball (radius 30 mm at the TCP) and the fingers leave them in view.
MARKERS = (
    Marker("red", (255, 0, 48), (-0.085, 0.0, -0.055)),
    Marker("blue", (0, 64, 255), (0.085, 0.0, -0.055)),
    Marker("magenta", (255, 0, 255), (0.0, 0.12, -0.055)),
    Marker("violet", (120, 0, 255), (0.0, -0.12, -0.055)),
)


def marker_mount_errors_m(cell_seed: int) -> np.ndarray:
    """Each marker's true offset from its drawing's position, shape (N, 3), tool frame, m: uniform in
    +-``MARKER_MOUNT_TOLERANCE_M`` per axis, from a stream of the cell seed's own."""
    rng = np.random.default_rng([_MOUNT_STREAM, cell_seed])
    return rng.uniform(-MARKER_MOUNT_TOLERANCE_M, MARKER_MOUNT_TOLERANCE_M, (len(MARKERS), 3))


def true_marker_positions_tool_m(cell_seed: int) -> np.ndarray:
    """The markers' true centres in the tool frame, shape (N, 3), m: the drawing's plus the mount errors."""
    return np.array([m.position_tool_m for m in MARKERS]) + marker_mount_errors_m(cell_seed)
