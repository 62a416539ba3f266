"""The realtime soak's diagnostics: the /proc parsers on sample text, the sampler on a
made-up /proc, the late frames dated by the world's ledger, the intervals and their contrast around
the late frames, the hiccup sleeper, and the soak's printout of it all. No wall-clock asserts."""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest
from conftest import load_benchmark

from harness import hiccups
from harness.procfs import (
    MachineSample,
    ProcessSample,
    ProcSampler,
    Sample,
    parse_cpu_pressure,
    parse_loadavg,
    parse_pid_stat,
    parse_proc_stat,
    parse_status_switches,
)
from harness.stalls import METRICS, command_windows, contrast, frame_windows, intervals, window_sums
from world_server.node.run_stats import RunStats
from world_server.node.timing import LATE_FRAME_S, RealtimeLedger

PROC_STAT = """\
cpu  2396950 22576 188113 1514215 3152 0 6440 3457 0 0
cpu0 1109214 11359 88623 852163 774 0 2909 1681 0 0
cpu1 1287736 11217 99489 662052 2378 0 3530 1775 0 0
intr 19423440 0 0 0
ctxt 123456789
btime 1765600000
processes 26197
procs_running 3
procs_blocked 0
"""
STATUS = """\
Name:\tpython
State:\tS (sleeping)
Threads:\t17
voluntary_ctxt_switches:\t4021
nonvoluntary_ctxt_switches:\t77
"""
PRESSURE = (
    "some avg10=32.70 avg60=40.44 avg300=30.17 total=8182883848\nfull avg10=0.00 avg60=0.00 avg300=0.00 total=0\n"
)


def pid_stat(pid=31822, comm="python", ppid=31820, minflt=96, majflt=2, utime=30, stime=4, rt_priority=0, policy=0):
    """A /proc/PID/stat line (proc(5)) with the given fields and made-up others."""
    fields = [str(pid), f"({comm})", "S", str(ppid)] + ["0"] * 48
    for n, value in ((10, minflt), (12, majflt), (14, utime), (15, stime), (40, rt_priority), (41, policy)):
        fields[n - 1] = str(value)
    return " ".join(fields) + "\n"


def test_proc_stat_gives_the_summed_cpu_ticks_the_cpus_and_the_runnable_threads():
    cpu, cpus, running = parse_proc_stat(PROC_STAT)
    assert cpu == {
        "user": 2396950,
        "nice": 22576,
        "system": 188113,
        "idle": 1514215,
        "iowait": 3152,
        "irq": 0,
        "softirq": 6440,
        "steal": 3457,
    }
    assert (cpus, running) == (2, 3)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("procs_running 1\ncpu0 1 2 3 4 5 6 7 8\n", "no cpu line"),
        ("cpu  1 2 3 4 5 6 7 8\nprocs_running 1\n", "no cpuN line"),
        ("cpu  1 2 3 4 5 6 7 8\ncpu0 1 2 3 4 5 6 7 8\n", "no procs_running line"),
        ("cpu  1 2 3\ncpu0 1 2 3\nprocs_running 1\n", "cpu line has 3 fields, need 8"),
    ],
)
def test_proc_stat_without_what_it_needs_is_refused(text, message):
    with pytest.raises(ValueError, match=message):
        parse_proc_stat(text)


def test_the_small_files_parse_and_refuse_what_is_not_theirs():
    assert parse_loadavg("2.84 1.85 1.64 6/178 30856\n") == 2.84
    assert parse_cpu_pressure(PRESSURE) == 8182883848
    assert parse_status_switches(STATUS) == (4021, 77)
    with pytest.raises(ValueError, match="/proc/loadavg: expected"):
        parse_loadavg("")
    with pytest.raises(ValueError, match="no 'some ... total='"):
        parse_cpu_pressure("full avg10=0.00 total=0\n")
    with pytest.raises(ValueError, match="no voluntary_ctxt_switches"):
        parse_status_switches("Name:\tpython\nvoluntary_ctxt_switches:\t3\n")


@pytest.mark.parametrize("comm", ["python", "a b", "x) (y", "))"])
def test_pid_stat_counts_its_fields_from_the_last_parenthesis(comm):
    text = pid_stat(comm=comm, ppid=7, minflt=1234, majflt=5, utime=300, stime=45, rt_priority=50, policy=1)
    assert parse_pid_stat(text) == {
        "ppid": 7,
        "minflt": 1234,
        "majflt": 5,
        "cpu_ticks": 345,
        "rt_priority": 50,
        "policy": 1,
    }


def test_a_real_pid_stat_parses():
    with open("/proc/self/stat") as f:
        assert parse_pid_stat(f.read())["ppid"] == os.getppid()


def test_a_short_pid_stat_is_refused():
    with pytest.raises(ValueError, match=r"expected 'pid \(comm\) state ...' with 41\+ fields"):
        parse_pid_stat("12 (python) S 1 2 3\n")


def _fake_proc(root, children):
    """A /proc with the machine's files and ``children`` (pid to (argv, ppid))."""
    (root / "pressure").mkdir(parents=True)
    (root / "stat").write_text(PROC_STAT)
    (root / "loadavg").write_text("1.50 1.20 1.00 2/100 999\n")
    (root / "pressure" / "cpu").write_text(PRESSURE)
    for pid, (argv, ppid) in children.items():
        (root / str(pid)).mkdir()
        (root / str(pid) / "cmdline").write_bytes(b"\0".join(a.encode() for a in argv) + b"\0")
        (root / str(pid) / "stat").write_text(pid_stat(pid=pid, ppid=ppid, minflt=pid, rt_priority=20, policy=1))
        (root / str(pid) / "status").write_text(STATUS)


def test_the_sampler_finds_this_process_s_children_by_module_and_reads_them(tmp_path):
    me = os.getpid()
    _fake_proc(
        tmp_path,
        {
            101: (["/venv/bin/python", "-m", "world_server", "--world", "w"], me),
            102: (["/venv/bin/python", "-m", "vision_controller"], me),
            103: (["/venv/bin/python", "-m", "world_server"], me + 1),  # not our child
            104: (["chrt", "-f", "20", "/venv/bin/python", "-m", "world_server"], me),  # not yet exec'd
        },
    )
    sampler = ProcSampler({"world": "world_server", "controller": "vision_controller"}, proc=str(tmp_path))
    sample = sampler.sample()
    assert sample.machine.cpus == 2 and sample.machine.procs_running == 3 and sample.machine.load1 == 1.5
    assert sample.machine.cpu_some_us == 8182883848
    assert sample.processes == {
        "world": ProcessSample(101, 4021, 77, minflt=101, majflt=2, cpu_ticks=34, policy=1, rt_priority=20),
        "controller": ProcessSample(102, 4021, 77, minflt=102, majflt=2, cpu_ticks=34, policy=1, rt_priority=20),
    }
    (tmp_path / "101" / "status").unlink()  # the world ended between two looks
    assert set(sampler.sample().processes) == {"controller"}
    with pytest.raises(ValueError, match="interval_s must be positive"):
        ProcSampler({}, interval_s=0.0)


def _samples(rng, n, period_s=0.1, cpus=2, ticks_per_s=100):
    """Seeded made-up samples: ticks that account for each interval's time but for ``lost`` ones,
    a world and a controller that run throughout."""
    t, cpu, some_us = (
        1000.0,
        dict.fromkeys(("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal"), 0),
        0,
    )
    world = ProcessSample(11, 0, 0, 0, 0, 0, 1, 20)
    controller = ProcessSample(12, 0, 0, 0, 0, 0, 1, 20)
    out, truth = [], []
    for i in range(n):
        if i:
            dt = period_s * rng.uniform(0.9, 1.1)
            t += dt
            total = round(dt * cpus * ticks_per_s)
            steal, iowait, lost = (int(x) for x in rng.integers(0, 3, size=3))
            user = int(rng.integers(0, total - steal - iowait - lost + 1))
            cpu = dict(cpu)
            cpu["steal"] += steal
            cpu["iowait"] += iowait
            cpu["user"] += user
            cpu["idle"] += total - steal - iowait - lost - user
            some_us += int(rng.integers(0, 50_000))
            w = dict(
                invol=int(rng.integers(0, 4)), minflt=int(rng.integers(0, 9000)), cpu=int(rng.integers(0, user + 1))
            )
            world = ProcessSample(
                11,
                world.voluntary_switches + 3,
                world.involuntary_switches + w["invol"],
                world.minflt + w["minflt"],
                world.majflt,
                world.cpu_ticks + w["cpu"],
                1,
                20,
            )
            controller = ProcessSample(12, controller.voluntary_switches + 1, 0, 0, 0, controller.cpu_ticks, 1, 20)
            truth.append(dict(steal=steal, iowait=iowait, lost=lost, user=user, dt=dt, **w))
        machine = MachineSample(cpu, cpus, int(rng.integers(1, 8)), 1.0, some_us)
        out.append(Sample(t, machine, {"world": world, "controller": controller}))
    return out, truth


@pytest.mark.parametrize("seed", range(5))
def test_intervals_are_the_samples_differences(seed):
    samples, truth = _samples(np.random.default_rng(seed), 40)
    rows = intervals(samples, ticks_per_s=100)
    assert len(rows) == len(truth) == 39
    for row, want, after in zip(rows, truth, samples[1:]):
        assert row["steal_ms"] == 10 * want["steal"] and row["iowait_ms"] == 10 * want["iowait"]
        assert row["busy_ms"] == 10 * want["user"]
        # The ticks were rounded from the interval's time: lost within half a tick of the truth.
        assert abs(row["lost_ms"] - 10 * want["lost"]) <= 5 + 1e-9
        assert row["world_involuntary_switches"] == want["invol"] and row["world_minflt"] == want["minflt"]
        assert row["world_voluntary_switches"] == 3 and row["controller_voluntary_switches"] == 1
        assert row["others_cpu_ms"] == pytest.approx(10 * (want["user"] - want["cpu"]))
        assert row["procs_running"] == after.machine.procs_running
        assert row["probe_stall_ms"] is None
        assert set(METRICS) <= set(row)


def test_a_process_that_changed_between_two_samples_has_no_interval_metrics():
    samples, _ = _samples(np.random.default_rng(1), 3)
    replaced = ProcessSample(99, 0, 0, 0, 0, 0, 0, 0)
    samples[2] = Sample(samples[2].t_s, samples[2].machine, {"world": replaced})
    rows = intervals(samples, ticks_per_s=100)
    assert rows[0]["world_cpu_ms"] is not None
    assert rows[1]["world_cpu_ms"] is None and rows[1]["controller_minflt"] is None
    assert rows[1]["others_cpu_ms"] == rows[1]["busy_ms"]


def test_windows_cover_the_time_an_overrun_was_held_back():
    assert frame_windows([{"started_s": 10.0, "lag_s": 0.05}], 0.03) == [pytest.approx((9.92, 10.0))]
    assert command_windows([{"taken_s": 10.0, "ticks_late": 1}], 0.03) == [pytest.approx((9.94, 10.0))]


def test_the_late_intervals_are_those_a_window_overlaps_and_the_contrast_tells_them_apart():
    samples, _ = _samples(np.random.default_rng(7), 30)
    hiccup = {"t_s": samples[10].t_s - 0.001, "late_s": 0.004}
    rows = intervals(samples, ticks_per_s=100, hiccups=[hiccup])
    assert rows[9]["probe_stall_ms"] == pytest.approx(4.0)
    assert sum(row["probe_stall_ms"] for row in rows) == pytest.approx(4.0)
    # A window inside interval 9 (between samples 9 and 10), one across 19 and 20, one outside.
    windows = [
        (samples[9].t_s + 0.01, samples[9].t_s + 0.02),
        (samples[20].t_s - 0.01, samples[20].t_s + 0.01),
        (samples[-1].t_s + 1, samples[-1].t_s + 2),
    ]
    sums = window_sums(rows, windows)
    assert sums[0]["intervals"] == 1 and sums[0]["steal_ms"] == rows[9]["steal_ms"]
    assert sums[1]["intervals"] == 2
    assert sums[1]["world_minflt"] == rows[19]["world_minflt"] + rows[20]["world_minflt"]
    assert sums[1]["procs_running"] == max(rows[19]["procs_running"], rows[20]["procs_running"])
    assert sums[2] is None
    table = contrast(rows, windows)
    late = [rows[i] for i in (9, 19, 20)]
    on_time = [row for i, row in enumerate(rows) if i not in (9, 19, 20)]
    assert table["intervals"] == {"late": 3, "on_time": len(rows) - 3}
    for chosen, label in ((late, "late"), (on_time, "on_time")):
        seconds = sum(row["t1_s"] - row["t0_s"] for row in chosen)
        assert table["steal_ms"][label]["per_s"] == pytest.approx(sum(row["steal_ms"] for row in chosen) / seconds)
        share = sum(row["world_minflt"] > 0 for row in chosen) / len(chosen)
        assert table["world_minflt"][label]["share_nonzero"] == pytest.approx(share)
        mean = np.mean([row["procs_running"] for row in chosen])
        assert table["procs_running"][label]["mean"] == pytest.approx(mean)
    assert contrast(rows, [])["steal_ms"]["late"] is None


def test_the_ledger_dates_its_overruns_by_the_clock_it_is_given_and_counts_as_before():
    readings = iter([5.0, 6.0, 7.0])
    ledger = RealtimeLedger(clock=lambda: next(readings))
    for lag_s in (0.0, LATE_FRAME_S, 0.02, 0.004, 0.09):
        ledger.frame_started(lag_s)
    # In steps, 32 a frame: on time at its deadline step, late by 2 ticks (a started one whole).
    assert [ledger.command_taken(step, 128, 32) for step in (128, 161)] == [False, True]
    assert ledger.as_dict() == {
        "frames": 5,
        "frames_late": 2,
        "max_frame_lag_s": 0.09,
        "commands": 2,
        "commands_late": 1,
    }
    assert ledger.overruns_as_dict() == {
        "frames": [{"started_s": 5.0, "lag_s": 0.02}, {"started_s": 6.0, "lag_s": 0.09}],
        "commands": [{"taken_s": 7.0, "ticks_late": 2}],
    }
    undated = RealtimeLedger()
    undated.frame_started(0.5)
    assert undated.frames_late == 1 and undated.overruns_as_dict() == {"frames": [], "commands": []}


def test_the_world_s_stats_carry_the_dated_overruns_in_realtime_only():
    stats = RunStats()
    stats.realtime.frame_started(0.05)
    realtime = stats.as_dict(1, 1.0, True, {"hits": 0, "misses": 0})
    assert realtime["realtime"]["frames_late"] == 1
    assert [f["lag_s"] for f in realtime["overruns"]["frames"]] == [0.05]
    assert stats.as_dict(1, 1.0, False, {"hits": 0, "misses": 0})["overruns"] is None


def test_the_sleeper_keeps_the_late_wake_ups_only(monkeypatch):
    now = [0.0]
    extra_s = iter([0.0, 0.003, 0.0001, 0.010])
    stop = threading.Event()

    def sleep(s):
        extra = next(extra_s, None)
        now[0] += s + (extra or 0.0)
        if extra == 0.010:  # the last one
            stop.set()

    monkeypatch.setattr(hiccups.time, "monotonic", lambda: now[0])
    monkeypatch.setattr(hiccups.time, "sleep", sleep)
    found = hiccups.hiccups(stop, threshold_s=0.002)
    assert [h["late_s"] for h in found] == pytest.approx([0.003, 0.010])
    assert [h["t_s"] for h in found] == pytest.approx([0.005, 0.0171])


def _soak_module():
    return load_benchmark("soak")


def test_the_soak_prints_its_diagnosis_of_made_up_samples():
    soak = _soak_module()
    samples, _ = _samples(np.random.default_rng(3), 50)

    class Sampled:
        clock_ticks_per_s = 100

    Sampled.samples = samples
    overruns = {
        "frames": [{"started_s": samples[20].t_s, "lag_s": 0.06}, {"started_s": samples[-1].t_s + 5, "lag_s": 0.01}],
        "commands": [{"taken_s": samples[30].t_s, "ticks_late": 1}],
    }
    diagnosis = soak._diagnosis(Sampled, overruns, [{"t_s": samples[20].t_s, "late_s": 0.03}])
    diagnosis["probe"] = {"priority": 99, "threshold_ms": 2.0, "hiccups": 1, "over_5_ms": 1, "worst_ms": 30.0}
    assert diagnosis["scheduling"] == {"world": [(1, 20)], "controller": [(1, 20)]}
    assert diagnosis["late_frames"]["intervals"]["late"] >= 1 and overruns["frames"][1]["window"] is None
    result = {
        "profile": "thesis",
        "minutes_on_the_clock": 0.1,
        "throws": 3,
        "caught": 2,
        "frames": 90,
        "frames_late": 2,
        "max_frame_lag_ms": 60.0,
        "commands": 80,
        "commands_late": 1,
        "frame_to_command_ms": {"median": 2.0, "max": None},
        "frame_to_command_histogram_ms": [{"from": 0, "to": None, "count": 80}],
        "load_average_before": (1.0, 1.0, 1.0),
        "load_average": (1.2, 1.0, 1.0),
        "cores": 2,
        "diagnosis": diagnosis,
        "overruns": overruns,
    }
    text = soak.report(result)
    assert "scheduling seen: world SCHED_FIFO 20, controller SCHED_FIFO 20" in text
    assert "sleeper (SCHED_FIFO 99): 1 wake-ups > 2 ms late, 1 > 5 ms, worst 30.0 ms" in text
    assert "lag 60 ms over" in text and "lag 10 ms: not sampled" in text
    assert "FIFO-99 sleeper held back: " in text
