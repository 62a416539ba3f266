"""The canvas every figure is drawn on (matplotlib's Agg, no pyplot state), and the small helpers
they share (docs/harness.md#figures)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

import protocol
from protocol.conventions import projection

from ..rundata import RunData

__all__ = [
    "DEFAULT_SIZE",
    "DPI",
    "MEASURED",
    "TRUE",
    "figure",
    "image_axes",
    "image_size",
    "legend",
    "noise_text",
    "note",
    "project_world",
    "save",
]

DPI = 120
DEFAULT_SIZE = (320, 240)  # thesis 3.2, used only when a camera's calibration is missing
TRUE, MEASURED = "tab:blue", "tab:red"  # the thesis's colours: blue simulated, red measured


def project_world(camera: protocol.CameraInfo, p_world: np.ndarray) -> np.ndarray:
    """Pixel coordinates (N, 2) of world points (N, 3) in ``camera``; rows of points at or behind
    the camera are dropped (there is no pixel for them)."""
    p_world = np.asarray(p_world, dtype=float)
    if p_world.ndim != 2 or p_world.shape[1] != 3:
        raise ValueError(f"expected world points of shape (N, 3), got {p_world.shape}")
    P = projection(camera.K, camera.T_world_camera)
    uvw = np.hstack([p_world, np.ones((len(p_world), 1))]) @ P.T
    in_front = uvw[:, 2] > 1e-9
    return uvw[in_front, :2] / uvw[in_front, 2:]


def figure(nrows: int, ncols: int, size: tuple[float, float]):
    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def save(fig: Figure, path: Path, written: list[Path]) -> None:
    fig.savefig(path, dpi=DPI)
    written.append(path)


def note(ax, text: str) -> None:
    """A grey notice in the middle of an axes that has nothing (or too little) to show."""
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", color="0.4", fontsize=10, wrap=True)


def legend(ax, **kwargs) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**{"fontsize": 8, **kwargs})


def noise_text(settings: dict) -> str:
    noise = {k: v for k, v in settings.items() if "noise" in k or k == "drop_frames"}
    if not noise:
        return "noise settings not recorded"
    text = ", ".join(f"{k} = {v}" for k, v in sorted(noise.items()))
    return f"no noise ({text})" if not any(noise.values()) else text


def image_size(data: RunData, cam: str) -> tuple[int, int]:
    info = data.cameras.get(cam)
    return DEFAULT_SIZE if info is None else (info.width, info.height)


def image_axes(ax, width: int, height: int) -> None:
    ax.add_patch(Rectangle((0, 0), width, height, fill=False, color="0.5", lw=0.8))
    ax.set_xlim(0, width)
    ax.set_ylim(height, 0)  # row 0 at the top, as in the image
    ax.set_aspect("equal")
    ax.set_xlabel("u (px, column)")
    ax.set_ylabel("v (px, row)")
    ax.grid(alpha=0.3)
