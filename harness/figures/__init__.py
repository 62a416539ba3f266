"""The thesis's result figures (chapter 7, figs. 11-19), the arm's joint motion and the run-level
plots (docs/report.md#figures); importing them selects no matplotlib backend."""

from __future__ import annotations

import logging
from pathlib import Path

from ..report import build_report
from ..rundata import RunData
from .canvas import project_world
from .run import draw_miss_histogram, draw_sweep
from .throw import draw_throw_figures

__all__ = ["draw_figures", "draw_sweep", "project_world"]

log = logging.getLogger("harness.figures")


def draw_figures(data: RunData, out_dir: Path, throw_id: int | None = None) -> list[Path]:
    """Draw the thesis's figures 11-19 and the joint-motion figure for one throw (default: the
    first finished one) and the run's miss histogram as PNGs in ``out_dir``; returns the paths
    written.

    fig12 needs a kept camera image of that throw and is skipped (logged) without one.
    """
    if throw_id is not None and throw_id not in data.throws:
        raise ValueError(f"throw_id {throw_id} is not in the run (throws {sorted(data.throws)})")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    if throw_id is None:
        finished = data.finished
        throw_id = finished[0].throw_id if finished else min(data.throws, default=None)
    if throw_id is None:
        log.info("the run has no throw: only the run-level figures are drawn")
    else:
        written += draw_throw_figures(data, data.throws[throw_id], report=build_report(data), out_dir=out_dir)
    draw_miss_histogram(data, out_dir / "miss_histogram.png", written)
    return written
