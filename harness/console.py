"""Everything the harness prints for a person: throw lines, the summary and sweep tables, the
inspection and replay texts, and the progress bar (tqdm, on stderr)."""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Sequence

from tqdm import tqdm

from .catch import catch_prediction_error_m, catch_time_error_s, contact_world
from .mcap.check import LISTED, flatten
from .mcap.inspection import Inspection
from .mcap.replay import ReplayResult
from .rundata import ThrowRecord

__all__ = [
    "Progress",
    "compare_tables",
    "format_inspection",
    "format_replay",
    "summary_table",
    "sweep_table",
    "throw_line",
]


def _mm(value: float | None) -> str:
    return "   -   " if value is None else f"{1e3 * value:7.1f}"


def _verdict(caught: bool | None) -> str:
    return "CAUGHT" if caught else "missed"


def throw_line(record: ThrowRecord) -> str:
    """One line per finished throw: the verdict and the figures that decide it in its cell."""
    end = record.end
    last = record.final_prediction
    counts = f"samples {last.samples if last is not None else 0:2d}  frames {end.frames:2d}"
    if end.caught_geometric is None:  # the thesis's lab: judged at its plane
        return (
            f"throw {record.throw_id:3d}  {_verdict(record.caught)}  miss {_mm(record.miss_m)} mm  "
            f"final prediction error {_mm(record.final_prediction_error_m)} mm  {counts}  ({end.reason})"
        )
    return (
        f"throw {record.throw_id:3d}  {_verdict(record.caught)}  {_contact(record)}  "
        f"catch prediction error {_mm(catch_prediction_error_m(record))} mm{_ms(catch_time_error_s(record))}  "
        f"{counts}  ({end.miss_reason or end.reason})"
    )


def _contact(record: ThrowRecord) -> str:
    """Where, when, how fast and on what the ball first touched the robot."""
    end, at = record.end, contact_world(record)
    if end.contact_link is None:
        return "no contact with the robot"
    where = "" if at is None else "at (" + ", ".join(f"{v:+.3f}" for v in at) + ") m "
    speed = "" if end.contact_speed_m_s is None else f" {end.contact_speed_m_s:.2f} m/s"
    return f"{where}t {end.contact_t_s:.3f} s{speed} on {end.contact_link}"


def _ms(error_s: float | None) -> str:
    return "" if error_s is None else f", time {1e3 * error_s:+.1f} ms"


class Progress:
    """A progress bar on stderr with the running catch rate; throw lines go to stdout above it."""

    def __init__(self, total: int, *, lines: bool = True):
        self.caught = 0
        self._lines = lines
        self._bar = tqdm(
            total=total,
            file=sys.stderr,
            bar_format="[{bar:30}] {n_fmt}/{total_fmt} throws{postfix}",
            ascii=".#",
            dynamic_ncols=False,
        )
        self._bar.set_postfix_str("caught 0", refresh=False)

    def update(self, record: ThrowRecord) -> None:
        if self._lines:
            self._bar.write(throw_line(record), file=sys.stdout)
        self.caught += record.caught
        rate = 100.0 * self.caught / (self._bar.n + 1)
        self._bar.set_postfix_str(f"caught {self.caught} ({rate:.1f}%)", refresh=False)
        self._bar.update(1)

    def close(self) -> None:
        self._bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_P95 = ("median", "p95", "max")


def _stat(summary: dict, key: str, part: str, scale: float = 1e3) -> str:
    value = (summary.get(key) or {}).get(part)
    return "-" if value is None else f"{scale * value:.2f}"


def _stats(summary: dict, key: str, parts: Sequence[str], scale: float = 1e3) -> str:
    return " / ".join(_stat(summary, key, p, scale) for p in parts)


def summary_table(summary: dict) -> str:
    """The report summary as a two-column table; in the real cell the catch's figures first and the
    plane's under a heading of their own (the thesis's geometric judge)."""
    plane = [
        ("miss [mm] median / p95 / max", _stats(summary, "miss_m", ("median", "p95", "max"))),
        (
            "final prediction error [mm] median / p95 / max",
            _stats(summary, "final_prediction_error_m", ("median", "p95", "max")),
        ),
        (
            "prediction error at sample 12 [mm] median / max",
            _stats(summary, "prediction_error_at_sample_12_m", ("median", "max")),
        ),
    ]
    rows = [
        ("throws", f"{summary['throws']}"),
        ("caught", f"{summary['caught']} ({100.0 * (summary['catch_rate'] or 0.0):.1f}%)"),
    ]
    real = summary.get("caught_geometric") is not None
    if real:
        rows += [
            ("misses by reason", json.dumps(summary.get("miss_reasons") or {})),
            ("contact speed [m/s] median / p95 / max", _stats(summary, "contact_speed_m_s", _P95, 1.0)),
            ("catch prediction error [mm] median / p95 / max", _stats(summary, "catch_prediction_error_m", _P95)),
            ("|catch time error| [ms] median / p95 / max", _stats(summary, "catch_time_error_abs_s", _P95)),
        ]
    else:
        rows += plane
    rows += [
        (
            "controller frame pair [ms] median / p99",
            _stats(summary, "controller_frame_pair_ms", ("median", "p99"), 1.0),
        ),
        ("wall time [s]", f"{summary['wall_s']:.1f}"),
        ("throws per minute", f"{summary['throws_per_minute']:.1f}" if summary.get("throws_per_minute") else "-"),
        ("rejected messages", json.dumps(summary.get("rejected") or {})),
    ]
    realtime = summary.get("realtime")
    if realtime is not None:
        rows += [
            ("realtime frames late (> 5 ms)", f"{realtime['frames_late']} of {realtime['frames']}"),
            ("realtime commands late", f"{realtime['commands_late']} of {realtime['commands']}"),
            (
                "frame to command [ms] median / p99 / max",
                _stats(summary["realtime"], "frame_to_command_ms", ("median", "p99", "max"), 1.0),
            ),
        ]
    judge = []
    if real:
        caught = f"{summary['caught_geometric']} ({100.0 * (summary['catch_rate_geometric'] or 0.0):.1f}%)"
        judge = [("caught (ball within 20 mm of the grasp point there)", caught), *plane]
    width = max(len(name) for name, _ in rows + judge)
    lines = [f"{name:<{width}}  {value}" for name, value in rows]
    if judge:
        lines += ["", "the thesis's geometric judge, at its plane X = -3 m (not where this cell catches):"]
        lines += [f"{name:<{width}}  {value}" for name, value in judge]
    return "\n".join(lines)


def sweep_table(kind: str, levels: Sequence[float], summaries: Sequence[dict]) -> str:
    """Catch rate, median miss and median final prediction error per noise level."""
    lines = [f"{kind:>18}  catch rate  median miss [mm]  final prediction error median [mm]"]
    for level, summary in zip(levels, summaries):
        lines.append(
            f"{level:18g}  {100.0 * (summary['catch_rate'] or 0.0):9.1f}%  {_stat(summary, 'miss_m', 'median'):>16}"
            f"  {_stat(summary, 'final_prediction_error_m', 'median'):>34}"
        )
    return "\n".join(lines)


def _percent(rate: float | None) -> str:
    return "-" if rate is None else f"{100.0 * rate:.1f} %"


def _misses(reasons: dict) -> str:
    return ", ".join(f"{n} {why}" for why, n in sorted(reasons.items())) or "-"


def compare_tables(result) -> str:
    """``catchlab compare``'s two Markdown tables: the catches per condition and pipeline, and the
    prediction error against the time left until the catch plane (``harness.compare``)."""
    pipelines = result.settings.pipelines
    # Real cameras whose truth the report judged: the rays' cameras' error over the catch region too.
    judged = any(c.figures.get("rig_error_rms_m") for c in result.cells)
    head = ["condition"]
    for p in pipelines:
        head += [f"{p.name}: caught", "geometric", "miss median / p95 [mm]", "misses"]
        head += ["rig error median [mm]"] if judged else []
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for condition in result.settings.conditions:
        row = [condition.label]
        for p in pipelines:
            f = result.cell(condition, p).figures
            miss = _stats(f, "miss_m", ("median", "p95"))
            row += [_percent(f["catch_rate"]), _percent(f["catch_rate_geometric"]), miss, _misses(f["miss_reasons"])]
            row += [_stats(f, "rig_error_rms_m", ("median",))] if judged else []
        lines.append("| " + " | ".join(row) + " |")
    bins = next(iter(result.cells)).figures["prediction_error_by_time_to_catch"]
    edges = [f"{b['from_s']:g}-{b['to_s']:g} s" if b["to_s"] is not None else f">= {b['from_s']:g} s" for b in bins]
    lines += ["", "| condition | pipeline | " + " | ".join(edges) + " |", "|" + " --- |" * (len(edges) + 2)]
    for cell in result.cells:
        errors = [
            "-" if b["median_m"] is None else f"{1e3 * b['median_m']:.1f} mm"
            for b in cell.figures["prediction_error_by_time_to_catch"]
        ]
        lines.append(f"| {cell.condition.label} | {cell.pipeline.name} | " + " | ".join(errors) + " |")
    return "\n".join(lines)


def _size(n: int) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} B"


def _utc(ns: int) -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(ns / 1e9)) + f".{ns // 1_000_000 % 1000:03d} UTC"


def format_inspection(inspection: Inspection) -> str:
    """What ``catchlab inspect`` prints: size, completeness, spans, channels, throws."""
    i, end = inspection, inspection.end
    lines = [f"{i.path}: {_size(i.file_bytes)} ({i.file_bytes} bytes)"]
    if end.truncated:
        last = "no message" if i.last_log_ns is None else f"last message received {_utc(i.last_log_ns)}"
        lines.append(f"TRUNCATED: {end.reason}; intact up to byte {end.at_byte} of {end.file_bytes} ({last})")
    else:
        lines.append("complete (summary and footer present)")
    if i.log_start_ns is not None:
        lines.append(
            f"{i.messages} messages on {len(i.channels)} channels, received {_utc(i.log_start_ns)} to "
            f"{_utc(i.log_end_ns)} ({(i.log_end_ns - i.log_start_ns) / 1e9:.3f} s)"
        )
    else:
        lines.append("no messages")
    if i.sim_start_s is not None:
        lines.append(f"simulated time (t_s, publish time): {i.sim_start_s:.3f} to {i.sim_end_s:.3f} s")
    if i.channels:
        width = max(len(c.topic) for c in i.channels)
        lines.append("")
        lines.append(f"{'channel':<{width}}  {'schema':<24} {'messages':>8}  {'payload':>9}")
        for c in i.channels:
            lines.append(f"{c.topic:<{width}}  {c.schema_name:<24} {c.messages:>8}  {_size(c.payload_bytes):>9}")
    if i.throws:
        ended = [t for t in i.throws if t.reason is not None]
        lines.append("")
        caught = sum(bool(t.caught) for t in ended)
        lines.append(f"throws: {len(i.throws)} started, {len(ended)} ended, {caught} caught")
        for t in i.throws:
            if t.reason is None:
                lines.append(f"  throw {t.throw_id:3d}  (its end is not in the recording)")
                continue
            if t.real_cell:
                touched = "no contact" if t.contact_link is None else f"first contact on {t.contact_link}"
                why = ", ".join(x for x in (t.reason, t.miss_reason) if x)
                lines.append(
                    f"  throw {t.throw_id:3d}  {_verdict(t.caught)}  {touched}  plane miss {_mm(t.miss_m)} mm  "
                    f"{t.frames:3d} frames  ({why})"
                )
                continue
            lines.append(
                f"  throw {t.throw_id:3d}  {_verdict(t.caught)}  miss {_mm(t.miss_m)} mm  {t.frames:3d} frames  "
                f"({t.reason})"
            )
    if i.controller_settings is not None:
        shown = ", ".join(f"{k} {v}" for k, v in flatten(i.controller_settings).items())
        lines += ["", f"controller settings: {shown}"]
    for role, args in (i.options or {}).items():
        lines.append(f"{role} started with: {' '.join(args)}")
    return "\n".join(lines)


def format_replay(result: ReplayResult) -> str:
    """What ``catchlab replay`` prints: what was published, how fast, and the check's findings."""
    rate = result.frames / result.wall_s if result.wall_s > 0 else 0.0
    lines = [
        f"published {result.published} messages, {result.frames} frames in {result.wall_s:.1f} s ({rate:.1f} frames/s)"
    ]
    if result.end is not None and result.end.truncated:
        lines.append(f"recording truncated: {result.end.reason}; replayed up to byte {result.end.at_byte}")
    if result.interrupted:
        lines.append("interrupted before the end of the recording")
    if result.settings_differences:
        lines.append("the live controller's settings differ from the recorded controller's:")
        lines += [f"  {line}" for line in result.settings_differences]
        if result.recorded_options is not None:
            lines.append("  the recorded controller was started with: " + " ".join(result.recorded_options))
    elif result.settings_unchecked is not None:
        lines.append(f"controller settings not compared: {result.settings_unchecked}")
    if result.checked:
        lines.append(
            f"check: {result.commands_compared} commands compared, {result.mismatch_count} mismatches, "
            f"{len(result.missing)} missing, {len(result.unrecorded)} live commands with none recorded"
        )
        lines += [f"  mismatch {m}" for m in result.mismatches]
        if result.mismatch_count > len(result.mismatches):
            lines.append(f"  ... and {result.mismatch_count - len(result.mismatches)} more")
        if result.missing:
            shown = ", ".join(f"throw {t} frame {f}" for t, f in result.missing[:LISTED])
            lines.append(f"  missing (never answered): {shown}" + (" ..." if len(result.missing) > LISTED else ""))
    return "\n".join(lines)
