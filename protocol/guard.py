"""Between the network and a process's work: a bounded inbox, a rate-limited log and rejection counts
by kind, so no peer can make the process grow, flood its log or go uncounted (thread-safe)."""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Hashable, Mapping
from typing import Generic, TypeVar

from protocol.fields import Rejection

__all__ = ["Inbox", "RateLimitedLog", "Rejections"]

T = TypeVar("T")


class Inbox(Generic[T]):
    """A FIFO of bounded size that never blocks its writers: a full lane drops its oldest item.

    ``capacity`` is one bound for everything, or a bound per lane (``{"image": 8, "event": 16}``):
    items of a lane only ever push out older items of the same lane, so a flood of one kind cannot
    evict another. The order of ``get`` is the order of ``put`` across lanes.
    """

    def __init__(self, capacity: int | Mapping[Hashable, int]):
        capacities = dict(capacity) if isinstance(capacity, Mapping) else {None: capacity}
        for lane, n in capacities.items():
            if isinstance(n, bool) or not isinstance(n, int) or n < 1:
                raise ValueError(f"capacity of lane {lane!r} must be an int >= 1, got {n!r}")
        self._capacity = capacities
        self._items: deque[tuple[Hashable, T]] = deque()
        self._sizes: Counter = Counter()
        self._dropped: Counter = Counter()
        self._ready = threading.Condition()

    def put(self, item: T, lane: Hashable = None) -> bool:
        """Queue ``item`` in ``lane``; False if that pushed out the lane's oldest item."""
        if lane not in self._capacity:
            raise ValueError(f"unknown lane {lane!r} (lanes: {', '.join(map(repr, self._capacity))})")
        with self._ready:
            full = self._sizes[lane] >= self._capacity[lane]
            if full:
                self._remove_oldest(lane)
                self._dropped[lane] += 1
            self._items.append((lane, item))
            self._sizes[lane] += 1
            self._ready.notify()
        return not full

    def _remove_oldest(self, lane: Hashable) -> None:
        for i, (item_lane, _) in enumerate(self._items):
            if item_lane == lane:
                del self._items[i]
                self._sizes[lane] -= 1
                return

    def get(self, timeout: float | None = None) -> T:
        """The oldest item, waiting up to ``timeout`` seconds (forever if None); ``queue.Empty``
        when none came, as ``queue.Queue.get`` does."""
        with self._ready:
            if not self._ready.wait_for(lambda: self._items, timeout):
                raise queue.Empty
            lane, item = self._items.popleft()
            self._sizes[lane] -= 1
            return item

    def get_nowait(self) -> T:
        return self.get(timeout=0.0)

    def drain(self) -> list[T]:
        """Everything queued, oldest first, leaving the inbox empty."""
        with self._ready:
            items = [item for _, item in self._items]
            self._items.clear()
            self._sizes.clear()
            return items

    def __len__(self) -> int:
        with self._ready:
            return len(self._items)

    def dropped(self) -> dict[Hashable, int]:
        """Items pushed out so far, per lane (lanes that dropped nothing are left out)."""
        with self._ready:
            return {lane: n for lane, n in self._dropped.items() if n}


class RateLimitedLog:
    """Log lines grouped by a key: the first ``first`` of each key in full, then at most one summary
    line per ``interval_s`` with how many were held back. ``flush`` writes what is still held back.
    """

    def __init__(
        self,
        logger: logging.Logger,
        *,
        first: int = 10,
        interval_s: float = 10.0,
        level: int = logging.WARNING,
        clock: Callable[[], float] = time.monotonic,
    ):
        if first < 0 or not interval_s > 0:
            raise ValueError(f"first must be >= 0 and interval_s > 0, got {first}, {interval_s}")
        self._logger, self._first, self._interval_s, self._level, self._clock = logger, first, interval_s, level, clock
        self._lock = threading.Lock()
        self._seen: Counter = Counter()
        self._held: Counter = Counter()
        self._last_summary: dict[Hashable, float] = {}

    def __call__(self, key: Hashable, msg: str, *args: object) -> None:
        with self._lock:
            self._seen[key] += 1
            if self._seen[key] <= self._first:
                self._logger.log(self._level, msg, *args)
                return
            self._held[key] += 1
            now = self._clock()
            if now - self._last_summary.setdefault(key, now) >= self._interval_s:
                self._summarise(key, "; last: " + msg, *args)

    def _summarise(self, key: Hashable, last: str = "", *args: object) -> None:
        held, seen = self._held[key], self._seen[key]
        self._logger.log(self._level, "%s: %d more not shown (%d in all)" + last, key, held, seen, *args)
        self._held[key] = 0
        self._last_summary[key] = self._clock()

    def flush(self) -> None:
        """One summary line per key with lines held back since its last summary."""
        with self._lock:
            for key in [k for k, n in self._held.items() if n]:
                self._summarise(key)


class Rejections:
    """Counts of rejected messages by kind, each also logged through a ``RateLimitedLog``."""

    def __init__(self, log: RateLimitedLog):
        self._log = log
        self._lock = threading.Lock()
        self._counts: Counter = Counter()

    def reject(self, kind: Rejection | str, msg: str, *args: object) -> None:
        """Count one rejection of ``kind`` and log ``msg % args`` (rate-limited per kind)."""
        kind = str(kind)
        with self._lock:
            self._counts[kind] += 1
        self._log(f"rejected {kind}", msg, *args)

    def counts(self) -> dict[str, int]:
        """Rejections so far by kind (a copy)."""
        with self._lock:
            return dict(self._counts)

    def total(self) -> int:
        with self._lock:
            return sum(self._counts.values())

    def flush(self) -> None:
        """Write the summaries of warnings still held back (at the end of a run)."""
        self._log.flush()
