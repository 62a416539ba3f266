"""The viewer's layout, saved with every recording: the 3-D cell large, the two cameras beside it,
the plots and logs below, on the ``run_time`` timeline."""

from __future__ import annotations

import rerun.blueprint as rrb

from protocol.conventions import CAMERA_IDS

from .cell import arm_entity
from .scene import TIMELINE_RUN

__all__ = ["blueprint"]


def blueprint() -> rrb.Blueprint:
    """The default layout of a catchlab recording."""
    cell = rrb.Spatial3DView(
        origin="world",
        name="cell",
        # The URDF's collision shapes repeat its visual ones.
        contents=["+ $origin/**", f"- {arm_entity()}/collision_geometries/**"],
        eye_controls=rrb.EyeControls3D(position=(0.3, -2.2, 1.45), look_target=(-3.0, 0.05, 0.8), eye_up=(0, 0, 1)),
    )
    cameras = rrb.Vertical(*(rrb.Spatial2DView(origin=f"world/{cam}", name=cam) for cam in CAMERA_IDS))
    plots = rrb.Horizontal(
        rrb.TimeSeriesView(origin="plots/prediction_error_mm", name="prediction error [mm] (at the crossing)"),
        rrb.TimeSeriesView(
            origin="plots/joint_angle",
            name="joint angle / limit",
            axis_y=rrb.ScalarAxis(range=(-1.1, 1.1)),
        ),
        rrb.TimeSeriesView(
            origin="plots/joint_speed",
            name="joint speed / max speed",
            axis_y=rrb.ScalarAxis(range=(-1.1, 1.1)),
        ),
        rrb.Tabs(
            rrb.TimeSeriesView(origin="plots/stage_ms", name="controller stages [ms]"),
            rrb.TimeSeriesView(origin="plots/rejected", name="rejected messages"),
            rrb.TimeSeriesView(origin="plots/gripper_closed", name="gripper closed"),
            rrb.TextLogView(origin="log", name="log"),
            active_tab="log",
        ),
    )
    return rrb.Blueprint(
        rrb.Vertical(rrb.Horizontal(cell, cameras, column_shares=[3, 1]), plots, row_shares=[3, 1.4]),
        rrb.TimePanel(timeline=TIMELINE_RUN, state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )
