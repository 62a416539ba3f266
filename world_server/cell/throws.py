"""Throws in the thesis's parametrisation (eq. 1-3), seeded generation in a catch window, and the
throws file (docs/world.md, "Throws and catch windows")."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import numpy as np

from protocol.conventions import projection
from world_server.cell.layout import (
    BALL_RADIUS_M,
    CAMERA_IDS,
    CAMERA_K,
    CAMERA_RATE_HZ,
    CAMERA_SIZE,
    CATCH_PLANE_X_M,
    GRAVITY_M_S2,
    T_WORLD_CAMERA,
)

__all__ = [
    "EXTENDED_WINDOW",
    "STANDARD_WINDOW",
    "WINDOWS",
    "CatchWindow",
    "Throw",
    "Window",
    "crossing",
    "generate_throws",
    "load_throws",
    "position",
    "seen_whole",
    "velocity",
]


@dataclass(frozen=True)
class Throw:
    x0: float
    y0: float
    z0: float
    v0: float
    theta: float
    phi: float

    @property
    def p0(self) -> np.ndarray:
        return np.array([self.x0, self.y0, self.z0])

    def as_degrees_dict(self) -> dict[str, float]:
        """The ``--throws-file`` form of this throw."""
        return {
            "x0": self.x0,
            "y0": self.y0,
            "z0": self.z0,
            "v0": self.v0,
            "theta_deg": math.degrees(self.theta),
            "phi_deg": math.degrees(self.phi),
        }


def velocity(throw: Throw, t_s: float = 0.0, g: float = GRAVITY_M_S2) -> np.ndarray:
    """d/dt of eq. 1-3."""
    c = throw.v0 * math.cos(throw.theta)
    return np.array([-c * math.sin(throw.phi), -c * math.cos(throw.phi), throw.v0 * math.sin(throw.theta) - g * t_s])


def position(throw: Throw, t_s, g: float = GRAVITY_M_S2) -> np.ndarray:
    """Eq. 1-3: the ball centre at time(s) ``t_s`` after release, shape (..., 3)."""
    t = np.asarray(t_s, dtype=float)[..., None]
    v = velocity(throw, 0.0, g)
    return throw.p0 + v * t + np.array([0.0, 0.0, -0.5 * g]) * t**2


def crossing(throw: Throw, X_P: float = CATCH_PLANE_X_M, g: float = GRAVITY_M_S2):
    """Analytic (t_P, p_world) where the ball centre crosses X = X_P, or None if it never does."""
    vx = velocity(throw, 0.0, g)[0]
    if vx == 0.0:
        return None
    t_P = (X_P - throw.x0) / vx
    if t_P <= 0.0:
        return None
    return t_P, position(throw, t_P, g)


@dataclass(frozen=True)
class CatchWindow:
    """Throws whose ball crosses X = X_P inside a Y x Z rectangle after a given flight time.

    The release point is drawn within ``release_spread_m`` of ``release_m`` per axis, or, with
    ``release_in_ball``, within that distance. With ``visible_frames`` > 0 a throw is kept only if
    both cameras see the whole ball (``seen_whole``) in that many first frames.
    """

    y_m: tuple[float, float] = (-0.35, 0.15)
    z_m: tuple[float, float] = (0.6, 1.0)
    flight_s: tuple[float, float] = (0.5, 0.6)
    release_m: tuple[float, float, float] = (0.0, 0.0, 1.0)
    release_spread_m: float = 0.05
    X_P: float = CATCH_PLANE_X_M
    release_in_ball: bool = False
    visible_frames: int = 0


STANDARD_WINDOW = CatchWindow()
EXTENDED_WINDOW = CatchWindow(
    y_m=(-0.8, 0.3),
    z_m=(0.3, 1.4),
    flight_s=(0.45, 0.8),
    release_spread_m=0.1,
    release_in_ball=True,
    visible_frames=12,
)


class Window(Enum):
    """The catch windows by name (``--window``)."""

    STANDARD = "standard"
    EXTENDED = "extended"


WINDOWS = {Window.STANDARD: STANDARD_WINDOW, Window.EXTENDED: EXTENDED_WINDOW}

_PROJECTIONS = {cam: projection(CAMERA_K[cam], T_WORLD_CAMERA[cam]) for cam in CAMERA_IDS}


def seen_whole(throw: Throw, frames: int, margin_px: float = 2.0, g: float = GRAVITY_M_S2) -> bool:
    """Whether both cameras see the whole ball at the first ``frames`` frames of ``throw``.

    Parameters
    ----------
    throw : Throw
        The throw, flown by eq. 1-3 (drag moves the ball by millimetres that early).
    frames : int
        Frames 0 .. ``frames`` - 1, at the camera rate.
    margin_px : float
        How far inside the image border the ball's image must stay (pixels).
    g : float
        Gravity (m/s^2).

    Returns
    -------
    bool
        True when, in every one of those frames, each camera has the ball in front of it and the
        disc of its image (radius f r / (depth - r)) lies ``margin_px`` inside the image.
    """
    width, height = CAMERA_SIZE
    p = position(throw, np.arange(frames) / CAMERA_RATE_HZ, g)
    for cam, P in _PROJECTIONS.items():
        h = p @ P[:, :3].T + P[:, 3]
        depth = h[:, 2]  # K's last row is (0, 0, 1)
        if np.any(depth <= 2 * BALL_RADIUS_M):
            return False
        uv = h[:, :2] / depth[:, None]
        focal_px = max(CAMERA_K[cam][0, 0], CAMERA_K[cam][1, 1])
        r_px = focal_px * BALL_RADIUS_M / (depth - BALL_RADIUS_M) + margin_px
        inside = (uv[:, 0] - r_px >= -0.5) & (uv[:, 0] + r_px <= width - 0.5)
        inside &= (uv[:, 1] - r_px >= -0.5) & (uv[:, 1] + r_px <= height - 0.5)
        if not np.all(inside):
            return False
    return True


def generate_throws(n: int, seed: int, window: CatchWindow = STANDARD_WINDOW, g: float = GRAVITY_M_S2) -> list[Throw]:
    """``n`` seeded throws: draw the release point, the crossing point and the flight time
    uniformly in the window, then solve eq. 1-3 for v0, theta, phi (and draw again while the
    window's visibility rule rejects the throw)."""
    if n < 0:
        raise ValueError(f"throw count must be >= 0, got {n}")
    rng = np.random.default_rng(seed)
    throws = []
    draws = 0
    while len(throws) < n:
        draws += 1
        if draws > 1000 * max(n, 1):
            raise ValueError(f"the window yields too few throws the cameras see: {len(throws)} in {draws} draws")
        offset = rng.uniform(-window.release_spread_m, window.release_spread_m, 3)
        while window.release_in_ball and np.linalg.norm(offset) > window.release_spread_m:
            offset = rng.uniform(-window.release_spread_m, window.release_spread_m, 3)
        p0 = np.asarray(window.release_m) + offset
        y_c = rng.uniform(*window.y_m)
        z_c = rng.uniform(*window.z_m)
        t_c = rng.uniform(*window.flight_s)
        vx = (window.X_P - p0[0]) / t_c
        vy = (y_c - p0[1]) / t_c
        vz = (z_c - p0[2] + 0.5 * g * t_c**2) / t_c
        v0 = math.sqrt(vx * vx + vy * vy + vz * vz)
        throw = Throw(
            x0=float(p0[0]),
            y0=float(p0[1]),
            z0=float(p0[2]),
            v0=v0,
            theta=math.atan2(vz, math.hypot(vx, vy)),
            phi=math.atan2(-vx, -vy),
        )
        if window.visible_frames and not seen_whole(throw, window.visible_frames, g=g):
            continue
        throws.append(throw)
    return throws


_FILE_KEYS = ("x0", "y0", "z0", "v0", "theta_deg", "phi_deg")


# What a thrown ball can be (m, m/s, degrees): beyond these a throw is a typo, and its flight
# would not stay finite.
_FILE_BOUNDS = {"x0": 100.0, "y0": 100.0, "z0": 100.0, "v0": 100.0, "theta_deg": 360.0, "phi_deg": 360.0}


def load_throws(path: str | Path) -> list[Throw]:
    """Read a ``--throws-file``: a JSON list of {"x0", "y0", "z0", "v0", "theta_deg", "phi_deg"}."""
    path = Path(path)
    try:
        items = json.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"{path}: cannot read throws file: {exc.strerror}") from exc
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON: {exc}") from exc
    if not isinstance(items, list):
        raise ValueError(f"{path}: expected a JSON list of throws, got {type(items).__name__}")
    throws = []
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            raise ValueError(f"{path}: throw {i}: expected an object, got {type(item).__name__}")
        missing = [k for k in _FILE_KEYS if k not in item]
        if missing:
            raise ValueError(f"{path}: throw {i}: missing {', '.join(missing)}")
        unknown = sorted(set(item) - set(_FILE_KEYS))
        if unknown:
            raise ValueError(f"{path}: throw {i}: unknown keys {', '.join(unknown)}")
        values = {}
        for k in _FILE_KEYS:
            v = item[k]
            try:  # a 400-digit int is a number JSON allows and a float cannot hold
                number = float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan
            except OverflowError:
                number = math.nan
            if not math.isfinite(number):
                raise ValueError(f"{path}: throw {i}: {k} must be a finite number, got {str(v)[:40]}")
            if abs(number) > _FILE_BOUNDS[k]:
                raise ValueError(f"{path}: throw {i}: {k} must be within +-{_FILE_BOUNDS[k]:g}, got {number:g}")
            values[k] = number
        if values["v0"] <= 0:
            raise ValueError(f"{path}: throw {i}: v0 must be > 0, got {values['v0']}")
        throws.append(
            Throw(
                values["x0"],
                values["y0"],
                values["z0"],
                values["v0"],
                math.radians(values["theta_deg"]),
                math.radians(values["phi_deg"]),
            )
        )
    return throws
