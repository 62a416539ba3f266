"""Exposure blur: a frame integrates the scene over its exposure, as the average of sub-frame renders
of the moving parts at instants spread over it (the accumulation-buffer method; docs/cameras.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

__all__ = ["average_subframes", "smear_length_px", "subframe_count", "subframe_instants", "sweep_region"]


def subframe_instants(t_mid_s: float, exposure_s: float, count: int) -> np.ndarray:
    """The ``count`` instants (s) that sample an exposure of ``exposure_s`` centred on ``t_mid_s``:
    the middles of ``count`` equal slices, so a single sub-frame is the exposure's middle.

    Raises
    ------
    ValueError
        If ``count`` < 1 or ``exposure_s`` < 0.
    """
    if count < 1 or exposure_s < 0:
        raise ValueError(f"need count >= 1 and exposure_s >= 0, got count={count}, exposure_s={exposure_s}")
    return t_mid_s + exposure_s * ((np.arange(count) + 0.5) / count - 0.5)


def smear_length_px(uv_open: np.ndarray, uv_close: np.ndarray) -> float:
    """How far (px) an image point travels while the shutter is open: from where it is at the
    exposure's opening, ``uv_open``, to where it is at its closing, ``uv_close``. A ball's streak is
    this plus its diameter."""
    return float(np.linalg.norm(np.asarray(uv_close, dtype=float) - np.asarray(uv_open, dtype=float)))


def subframe_count(smear_px: float, max_step_px: float = 1.0, max_count: int = 8) -> int:
    """Sub-frames enough that consecutive ones are at most ``max_step_px`` apart over a smear of
    ``smear_px``, at most ``max_count`` (each costs a render of the moving parts' patch)."""
    if max_step_px <= 0 or max_count < 1:
        raise ValueError(f"need max_step_px > 0 and max_count >= 1, got {max_step_px}, {max_count}")
    return int(min(max(math.ceil(smear_px / max_step_px), 1), max_count))


def sweep_region(*regions) -> tuple[int, int, int, int] | None:
    """The smallest pixel box (u0, v0, u1, v1), half-open, holding every given box (a patch that holds
    the ball at each sub-frame: its boxes at the exposure's opening and closing); None boxes (out of
    view) are skipped, and None comes back when all are."""
    boxes = [r for r in regions if r is not None]
    if not boxes:
        return None
    u0, v0, u1, v1 = zip(*boxes, strict=True)
    return min(u0), min(v0), max(u1), max(v1)


def average_subframes(render_at: Callable[[float], np.ndarray], instants_s: np.ndarray) -> np.ndarray:
    """The exposure's image: the mean of ``render_at(t)`` over ``instants_s``, float32 in the
    render's units (relative irradiance), the shape of one render.

    Parameters
    ----------
    render_at : callable
        ``render_at(t_s)`` gives the image (or the moving parts' patch over the still background)
        at time ``t_s``; every call the same shape.
    instants_s : array-like, shape (N,)
        The sub-frames' instants (``subframe_instants``).

    Raises
    ------
    ValueError
        If there are no instants, or the renders differ in shape.
    """
    instants_s = np.asarray(instants_s, dtype=float).reshape(-1)
    if instants_s.size == 0:
        raise ValueError("need at least one sub-frame instant")
    total = np.asarray(render_at(float(instants_s[0])), dtype=np.float32).copy()
    for t_s in instants_s[1:]:
        sub = np.asarray(render_at(float(t_s)))
        if sub.shape != total.shape:
            raise ValueError(f"sub-frame at t={t_s} s has shape {sub.shape}, the first had {total.shape}")
        total += sub
    total *= np.float32(1.0 / instants_s.size)
    return total
