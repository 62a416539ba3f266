"""Run-level plots: the miss histogram of a run and the robustness curves of a noise sweep."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.ticker import MaxNLocator

from world_server.cell.layout import CATCH_RADIUS_M

from ..rundata import RunData
from .canvas import figure, legend, note, save

__all__ = ["draw_miss_histogram", "draw_sweep"]

SWEEP_LABELS = {
    "centroid_noise_px": "centroid noise σ (px)",
    "pixel_noise": "pixel noise σ (0..255 intensity units)",
}


def draw_miss_histogram(data: RunData, path: Path, written: list[Path]) -> None:
    """Miss distance over the run's finished throws, caught vs missed, with the catch radius."""
    fig, axes = figure(1, 1, (8, 4.6))
    ax = axes[0][0]
    finished = [r for r in data.finished if r.miss_m is not None]
    without = len(data.finished) - len(finished)
    radius_mm = 1e3 * CATCH_RADIUS_M
    # Misses past 5 catch radii (a throw the arm never reached) go to the last bin, so one
    # wild throw does not squash every other bar against zero.
    top_mm = 5 * radius_mm
    if finished:
        misses_mm = np.array([1e3 * r.miss_m for r in finished])
        upper_mm = max(1.25 * radius_mm, min(float(misses_mm.max()) * 1.05, top_mm))
        bins = np.linspace(0.0, upper_mm, 31)
        clipped = np.minimum(misses_mm, bins[-1] - 1e-9)
        caught = np.array([r.caught for r in finished])
        ax.hist(
            [clipped[caught], clipped[~caught]],
            bins=bins,
            stacked=True,
            color=["tab:green", "tab:red"],
            label=[f"caught ({caught.sum()})", f"missed ({(~caught).sum()})"],
        )
        over = int((misses_mm >= bins[-1]).sum())
        if over:
            ax.annotate(
                f"{over} ≥ {bins[-1]:.0f} mm",
                (bins[-1], 0),
                xytext=(-4, 20),
                textcoords="offset points",
                ha="right",
                fontsize=8,
            )
        title = f"Miss distance over {len(finished)} throws (median {np.median(misses_mm):.2f} mm)"
        if without:
            title += f"; {without} ended without one"
    else:
        note(ax, "no finished throw with a miss distance")
        title = "Miss distance"
    ax.axvline(radius_mm, color="k", ls="--", lw=1.2, label=f"catch radius {radius_mm:g} mm")
    ax.set_xlabel("miss: |ball centre − grasp point| at the crossing (mm)")
    ax.set_ylabel("throws")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title(title)
    ax.grid(alpha=0.3)
    legend(ax)
    save(fig, path, written)


def draw_sweep(kind: str, *, levels: list[float], rows: list[dict], path: Path) -> Path:
    """Robustness curves of a noise sweep: catch rate (%) and miss (mm) vs noise level.

    ``rows`` are report summaries (``report["summary"]``), one per level, in the order of ``levels``.
    """
    if len(levels) != len(rows):
        raise ValueError(f"expected one summary per level, got {len(levels)} levels and {len(rows)} summaries")
    label = SWEEP_LABELS.get(kind, kind)
    fig, axes = figure(1, 2, (11, 4.4))
    rate_ax, miss_ax = axes[0]

    def series(values: list[float | None]) -> tuple[list[float], list[float]]:
        kept = [(x, v) for x, v in zip(levels, values) if v is not None]
        return [x for x, _ in kept], [v for _, v in kept]

    rates = series([None if r.get("catch_rate") is None else 100.0 * r["catch_rate"] for r in rows])
    medians = series(
        [None if (r.get("miss_m") or {}).get("median") is None else 1e3 * r["miss_m"]["median"] for r in rows]
    )
    p95s = series([None if (r.get("miss_m") or {}).get("p95") is None else 1e3 * r["miss_m"]["p95"] for r in rows])
    if rates[0]:
        rate_ax.plot(*rates, "o-", color="tab:green")
    else:
        note(rate_ax, "no level has a catch rate")
    rate_ax.set_ylim(-2, 102)
    rate_ax.set_xlabel(label)
    rate_ax.set_ylabel("catch rate (%)")
    rate_ax.set_title("Catch rate")
    rate_ax.grid(alpha=0.3)
    if medians[0] or p95s[0]:
        miss_ax.plot(*medians, "o-", color="tab:blue", label="median")
        miss_ax.plot(*p95s, "^--", color="tab:purple", label="95th percentile")
    else:
        note(miss_ax, "no level has a miss distance")
    miss_ax.axhline(1e3 * CATCH_RADIUS_M, color="k", ls=":", lw=1, label=f"catch radius {1e3 * CATCH_RADIUS_M:g} mm")
    miss_ax.set_ylim(bottom=0)
    miss_ax.set_xlabel(label)
    miss_ax.set_ylabel("miss distance (mm)")
    miss_ax.set_title("Miss distance at the catch plane")
    miss_ax.grid(alpha=0.3)
    legend(miss_ax)
    throws = sorted({r.get("throws") for r in rows if r.get("throws") is not None})
    per_level = f"{throws[0]} throws per level" if len(throws) == 1 else "throws per level vary"
    fig.suptitle(f"Robustness to {label} ({per_level}; thesis 7.6)")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    save(fig, path, written)
    return path
