"""The run settings of the world's cameras (``RunSettings.cameras`` and its real parts): their names
and their check, which refuses a part without real cameras and the values the world would refuse."""

from __future__ import annotations

from world_server.imaging.camera_model import CameraMode, check_camera_values

__all__ = ["CAMERA_PARTS", "check_camera_settings"]

# RunSettings' camera fields, the mode first: recorded in a report only with real cameras.
CAMERA_PARTS = (
    "cameras",
    "sensor",
    "blur",
    "distortion",
    "shutters",
    "cell_as_built",
    "distractors",
    "cell_seed",
    "exposure_ms",
)


def check_camera_settings(settings) -> None:
    """ValueError if a part of the real cameras is set without them, or a cell seed, an exposure or
    centroid noise the world refuses with them: checked before any process starts."""
    if settings.cameras is CameraMode.IDEAL:
        for name in CAMERA_PARTS[1:]:
            if getattr(settings, name) is not None:
                raise ValueError(f"{name}: a part of the real cameras, needs cameras real")
    else:
        check_camera_values(settings.cell_seed, settings.exposure_ms)
        if settings.centroid_noise_px:
            raise ValueError("centroid noise shifts an ideal camera's ball: with cameras real it is not used")
