"""Which camera model the world renders through: today's ideal pinholes, or real cameras with each
part (sensor, exposure blur, lens distortion, free-running shutters, the cell as built, the lab's
clutter) switchable on its own for studies (docs/cameras.md)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from world_server.cell.as_built import DEFAULT_CELL_SEED

__all__ = ["DEFAULT_EXPOSURE_S", "CameraMode", "CameraModelConfig", "ShutterMode", "Switch", "check_camera_values"]

# A short exposure keeps the smear near a pixel at 8 m/s (an assumption, docs/cameras.md).
DEFAULT_EXPOSURE_S = 0.002


class CameraMode(Enum):
    """The world's cameras: ideal pinholes told exactly to the controller, or real ones."""

    IDEAL = "ideal"
    REAL = "real"


class Switch(Enum):
    """A part of the camera model switched on or off (the command lines' ``on|off``)."""

    ON = "on"
    OFF = "off"


class ShutterMode(Enum):
    """When the real cameras expose: each on its own free-running clock, or both at every tick."""

    FREE = "free"
    SYNCED = "synced"


@dataclass(frozen=True)
class CameraModelConfig:
    """The camera model of a run; every part but ``mode`` matters only with ``CameraMode.REAL``.

    Parameters
    ----------
    mode : CameraMode
        IDEAL renders today's frames bit for bit; REAL renders through the parts below.
    sensor : bool
        The EMVA 1288 sensor (Bayer mosaic, shot and dark noise, 8-bit quantisation).
    blur : bool
        Exposure blur of the ball: the average of sub-frame renders over the exposure.
    distortion : bool
        The lens's Brown-Conrady distortion (from a wider ideal render).
    shutters : ShutterMode
        FREE: each camera's own phase, drift, transport delay and stamp jitter; SYNCED: both
        expose at the tick and are stamped with it.
    cell_as_built : bool
        The cameras and the robot base where the build put them (``cell_seed``), not the drawing's.
    distractors : bool
        The lab's clutter: textured floor and walls, a bench with a green object, the swinging cable.
    cell_seed : int
        Which build of the cell (also the clutter's textures); independent of the run's seed.
    exposure_s : float
        Each frame's exposure.
    """

    mode: CameraMode = CameraMode.IDEAL
    sensor: bool = True
    blur: bool = True
    distortion: bool = True
    shutters: ShutterMode = ShutterMode.FREE
    cell_as_built: bool = True
    distractors: bool = True
    cell_seed: int = DEFAULT_CELL_SEED
    exposure_s: float = DEFAULT_EXPOSURE_S

    def __post_init__(self) -> None:
        if not isinstance(self.mode, CameraMode):
            raise ValueError(f"mode must be a CameraMode, got {self.mode!r}")
        if not isinstance(self.shutters, ShutterMode):
            raise ValueError(f"shutters must be a ShutterMode, got {self.shutters!r}")
        if isinstance(self.cell_seed, bool) or not isinstance(self.cell_seed, int) or self.cell_seed < 0:
            raise ValueError(f"cell seed must be an integer >= 0, got {self.cell_seed!r}")
        if not (isinstance(self.exposure_s, (int, float)) and 0.0 < self.exposure_s <= 0.030):
            raise ValueError(f"exposure must be in (0, 30] ms (under a frame at 30 Hz), got {self.exposure_s!r} s")

    @property
    def real(self) -> bool:
        return self.mode is CameraMode.REAL


def check_camera_values(cell_seed: int | None, exposure_ms: float | None) -> None:
    """ValueError if a cell seed or an exposure (ms) given is one ``CameraModelConfig`` refuses (None:
    the default): a launcher's check before any process starts."""
    default = CameraModelConfig()
    CameraModelConfig(
        cell_seed=default.cell_seed if cell_seed is None else cell_seed,
        exposure_s=default.exposure_s if exposure_ms is None else 1e-3 * exposure_ms,
    )
