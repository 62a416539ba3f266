"""Evaluate the catcher: a run with its report and figures, and a noise sweep of such runs
(docs/harness.md#evaluation)."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .loopback import run_loopback
from .report import build_report, write_report
from .rundata import RunData, ThrowRecord
from .settings import RunSettings, SweepSettings
from .shards import run_threads

__all__ = ["Evaluation", "SweepResult", "evaluate", "run", "sweep"]


@dataclass(frozen=True)
class Evaluation:
    """A finished run and its report."""

    data: RunData
    report: dict

    @property
    def summary(self) -> dict:
        return self.report["summary"]


@dataclass(frozen=True)
class SweepResult:
    """The report summary of each level's run, in the order of ``settings.levels``, and the
    robustness plot if one was drawn."""

    settings: SweepSettings
    summaries: tuple[dict, ...]
    plot: Path | None


def run(settings: RunSettings, on_throw: Callable[[ThrowRecord], None] | None = None) -> RunData:
    """The run ``settings`` describe, on one pair, several, or Ray; ``on_throw`` after each throw."""
    if settings.ray is not None:
        from .cluster import run_on_ray  # Ray: the optional extra catchlab[cluster]

        return run_on_ray(settings, on_throw)
    if (settings.jobs or 1) > 1:
        return run_threads(settings, on_throw)
    return run_loopback(settings, on_throw)


def evaluate(settings: RunSettings, on_throw: Callable[[ThrowRecord], None] | None = None) -> Evaluation:
    """Run as ``settings`` say, build the report, and write it and the figures where they ask."""
    data = run(settings, on_throw)
    report = build_report(data)
    if settings.report is not None:
        write_report(report, settings.report)
    if settings.plots is not None:
        from .figures import draw_figures

        draw_figures(data, settings.plots)
    return Evaluation(data, report)


def sweep(
    settings: SweepSettings,
    on_level: Callable[[float], None] | None = None,
    on_throw: Callable[[ThrowRecord], None] | None = None,
) -> SweepResult:
    """One run per noise level (``on_level(level)`` before each); the summaries, and the sweep's
    report and robustness curves where ``settings`` ask for them.

    A failed level raises what ``run_loopback`` raises (the last ``on_level`` names the level).
    """
    summaries = []
    for level in settings.levels:
        if on_level is not None:
            on_level(level)
        summaries.append(evaluate(settings.level_run(level), on_throw).summary)
    plot = None
    if settings.plots is not None:
        from .figures import draw_sweep

        name = f"sweep_{settings.kind.value}.png"
        plot = draw_sweep(
            settings.kind.value, levels=list(settings.levels), rows=summaries, path=Path(settings.plots) / name
        )
    if settings.report is not None:
        document = {"kind": settings.kind.value, "levels": list(settings.levels), "summaries": summaries}
        Path(settings.report).write_text(json.dumps(document, indent=2))
    return SweepResult(settings, tuple(summaries), plot)
