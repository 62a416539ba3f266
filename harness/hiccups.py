"""A sleeper that notices when it is not run on time, a hiccup meter (``python -m harness.hiccups``;
docs/harness.md#hiccups)."""

from __future__ import annotations

import argparse
import json
import signal
import threading
import time
from pathlib import Path

__all__ = ["SLEEP_S", "hiccups", "main"]

SLEEP_S = 0.001


def hiccups(stop: threading.Event, threshold_s: float, sleep_s: float = SLEEP_S) -> list[dict]:
    """Sleep ``sleep_s`` at a time until ``stop`` is set; every wake-up later than ``threshold_s``."""
    found = []
    while not stop.is_set():
        asked = time.monotonic() + sleep_s
        time.sleep(sleep_s)
        woke = time.monotonic()
        if woke - asked > threshold_s:
            found.append({"t_s": woke, "late_s": woke - asked})
    return found


def main(out: Path, threshold_s: float) -> int:
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    out.write_text(json.dumps(hiccups(stop, threshold_s)) + "\n")
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, metavar="FILE")
    parser.add_argument("--threshold-ms", type=float, default=2.0)
    args = parser.parse_args()
    raise SystemExit(main(args.out, 1e-3 * args.threshold_ms))
