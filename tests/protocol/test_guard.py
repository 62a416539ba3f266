"""The processes' guards: a bounded inbox, a rate-limited log, rejection counts."""

import logging
import queue
import threading

import pytest

from protocol.fields import Rejection
from protocol.guard import Inbox, RateLimitedLog, Rejections

# --- Inbox ------------------------------------------------------------------------------------


def test_inbox_is_fifo_and_drops_the_oldest_when_full():
    inbox = Inbox(3)
    assert [inbox.put(i) for i in range(5)] == [True, True, True, False, False]
    assert len(inbox) == 3 and inbox.dropped() == {None: 2}
    assert [inbox.get_nowait() for _ in range(3)] == [2, 3, 4]
    with pytest.raises(queue.Empty):
        inbox.get_nowait()


def test_inbox_lanes_bound_each_kind_apart_and_keep_the_order_across_them():
    inbox = Inbox({"image": 2, "event": 2})
    inbox.put("start", "event")
    for i in range(100):
        inbox.put(f"img{i}", "image")
    inbox.put("end", "event")
    assert inbox.drain() == ["start", "img98", "img99", "end"]
    assert inbox.dropped() == {"image": 98}
    assert len(inbox) == 0
    with pytest.raises(ValueError, match=r"unknown lane 'truth'"):
        inbox.put("x", "truth")


@pytest.mark.parametrize("capacity", [0, -1, 2.5, True, {"a": 0}])
def test_inbox_rejects_bad_capacities(capacity):
    with pytest.raises(ValueError, match="must be an int >= 1"):
        Inbox(capacity)


def test_inbox_get_waits_for_a_put_from_another_thread():
    inbox = Inbox(1)
    started = threading.Event()

    def later():
        started.wait()
        inbox.put("late")

    thread = threading.Thread(target=later)
    thread.start()
    started.set()
    assert inbox.get(timeout=30.0) == "late"  # a generous bound, not a timing assertion
    thread.join()
    with pytest.raises(queue.Empty):
        inbox.get(timeout=0.01)


def test_inbox_under_concurrent_writers_never_exceeds_its_bound_and_counts_every_drop():
    inbox = Inbox({"a": 5, "b": 7})
    per_writer, writers = 2000, 4

    def write(lane):
        for i in range(per_writer):
            inbox.put(i, lane)
            assert len(inbox) <= 12

    threads = [threading.Thread(target=write, args=("ab"[k % 2],)) for k in range(writers)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    left = inbox.drain()
    assert len(left) == 12
    assert sum(inbox.dropped().values()) + len(left) == per_writer * writers


# --- RateLimitedLog ------------------------------------------------------------------------------


class FakeClock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def records(caplog):
    return [r.getMessage() for r in caplog.records]


def test_rate_limited_log_shows_the_first_lines_then_one_summary_per_interval(caplog):
    clock = FakeClock()
    log = RateLimitedLog(logging.getLogger("test.rl"), first=3, interval_s=10_000, clock=clock)
    with caplog.at_level(logging.WARNING, "test.rl"):
        for i in range(50_000):
            clock.now = i  # one warning per clock unit
            log("malformed", "bad payload %d", i)
        log.flush()
    assert records(caplog) == [
        "bad payload 0",
        "bad payload 1",
        "bad payload 2",
        "malformed: 10001 more not shown (10004 in all); last: bad payload 10003",
        "malformed: 10000 more not shown (20004 in all); last: bad payload 20003",
        "malformed: 10000 more not shown (30004 in all); last: bad payload 30003",
        "malformed: 10000 more not shown (40004 in all); last: bad payload 40003",
        "malformed: 9996 more not shown (50000 in all)",
    ]


def test_rate_limited_log_keeps_keys_apart_and_flush_is_quiet_when_nothing_is_held(caplog):
    log = RateLimitedLog(logging.getLogger("test.rl2"), first=1, interval_s=1.0, clock=FakeClock())
    with caplog.at_level(logging.WARNING, "test.rl2"):
        log("a", "a1")
        log("b", "b1")
        log.flush()
        log("a", "a2")
        log.flush()
        log.flush()
    assert records(caplog) == ["a1", "b1", "a: 1 more not shown (2 in all)"]


def test_rate_limited_log_with_first_zero_summarises_only(caplog):
    clock = FakeClock()
    log = RateLimitedLog(logging.getLogger("test.rl3"), first=0, interval_s=5.0, clock=clock)
    with caplog.at_level(logging.WARNING, "test.rl3"):
        for t in (0.0, 1.0, 6.0):
            clock.now = t
            log("k", "line at %s", t)
    assert records(caplog) == ["k: 3 more not shown (3 in all); last: line at 6.0"]


@pytest.mark.parametrize("first, interval_s", [(-1, 1.0), (1, 0.0), (1, float("nan"))])
def test_rate_limited_log_rejects_bad_settings(first, interval_s):
    with pytest.raises(ValueError, match="first must be >= 0 and interval_s > 0"):
        RateLimitedLog(logging.getLogger("x"), first=first, interval_s=interval_s)


# --- Rejections ------------------------------------------------------------------------------


def test_rejections_count_by_kind_and_log_rate_limited(caplog):
    clock = FakeClock()
    rejections = Rejections(RateLimitedLog(logging.getLogger("test.rej"), first=2, interval_s=60.0, clock=clock))
    with caplog.at_level(logging.WARNING, "test.rej"):
        for i in range(1000):
            rejections.reject(Rejection.MALFORMED, "rejected joint command: %s", i)
        rejections.reject(Rejection.FRAME_AHEAD, "frame %d", 10**9)
        rejections.reject("custom", "odd")
    assert rejections.counts() == {"malformed": 1000, "frame_ahead": 1, "custom": 1}
    assert rejections.total() == 1002
    assert records(caplog) == [
        "rejected joint command: 0",
        "rejected joint command: 1",
        "frame 1000000000",
        "odd",
    ]


def test_rejections_are_counted_exactly_from_many_threads():
    rejections = Rejections(RateLimitedLog(logging.getLogger("test.rej2"), first=0, interval_s=1e9))

    def reject():
        for _ in range(5000):
            rejections.reject(Rejection.STALE, "x")

    threads = [threading.Thread(target=reject) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert rejections.counts() == {"stale": 20_000}


def test_rejections_flush_writes_the_held_summaries(caplog):
    rejections = Rejections(RateLimitedLog(logging.getLogger("test.rej3"), first=1, interval_s=1e9, clock=FakeClock()))
    with caplog.at_level(logging.WARNING, "test.rej3"):
        for i in range(3):
            rejections.reject(Rejection.THROW_ID, "throw %d", i)
        rejections.flush()
    assert records(caplog) == ["throw 0", "rejected throw_id: 2 more not shown (3 in all)"]
