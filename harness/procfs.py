"""What the machine and a run's processes did, read from Linux's /proc while a realtime run goes on
(docs/harness.md#procfs)."""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

__all__ = [
    "CPU_FIELDS",
    "MachineSample",
    "ProcSampler",
    "ProcessSample",
    "Sample",
    "parse_cpu_pressure",
    "parse_loadavg",
    "parse_pid_stat",
    "parse_proc_stat",
    "parse_status_switches",
]

log = logging.getLogger("harness.procfs")

# The first columns of /proc/stat's "cpu" line, in clock ticks (proc(5)); guest time is already
# counted in user.
CPU_FIELDS = ("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal")
_REDISCOVER_S = 0.5  # how often to look for a role's process while it has none


@dataclass(frozen=True)
class MachineSample:
    """The whole machine: ``cpu`` ticks per ``CPU_FIELDS`` summed over its ``cpus``, the runnable
    threads right now, the 1-minute load and the CPU pressure stall total (µs, None without PSI)."""

    cpu: dict[str, int]
    cpus: int
    procs_running: int
    load1: float
    cpu_some_us: int | None


@dataclass(frozen=True)
class ProcessSample:
    """One process: its main thread's context switches (the world simulates and publishes there),
    the whole process's page faults and CPU time (ticks), and its scheduling policy (0 normal,
    1 SCHED_FIFO, 2 SCHED_RR) and realtime priority."""

    pid: int
    voluntary_switches: int
    involuntary_switches: int
    minflt: int
    majflt: int
    cpu_ticks: int
    policy: int
    rt_priority: int


@dataclass(frozen=True)
class Sample:
    t_s: float  # time.monotonic() when read
    machine: MachineSample
    processes: dict[str, ProcessSample] = field(default_factory=dict)  # by role; a role absent: not running


def parse_proc_stat(text: str) -> tuple[dict[str, int], int, int]:
    """The ``cpu`` line's ticks per ``CPU_FIELDS``, the number of ``cpuN`` lines and
    ``procs_running`` of /proc/stat's text.

    Raises ValueError naming what is missing or malformed.
    """
    cpu, cpus, running = None, 0, None
    for line in text.splitlines():
        name, _, rest = line.partition(" ")
        if name == "cpu":
            values = rest.split()
            if len(values) < len(CPU_FIELDS):
                raise ValueError(f"/proc/stat: cpu line has {len(values)} fields, need {len(CPU_FIELDS)}: {line!r}")
            cpu = dict(zip(CPU_FIELDS, map(int, values)))
        elif name.startswith("cpu") and name[3:].isdigit():
            cpus += 1
        elif name == "procs_running":
            running = int(rest)
    if cpu is None or running is None or not cpus:
        missing = "cpu" if cpu is None else "cpuN" if not cpus else "procs_running"
        raise ValueError(f"/proc/stat: no {missing} line")
    return cpu, cpus, running


def parse_loadavg(text: str) -> float:
    """The 1-minute load average of /proc/loadavg's text."""
    try:
        return float(text.split()[0])
    except (IndexError, ValueError) as exc:
        raise ValueError(f"/proc/loadavg: expected 'load1 load5 load15 ...', got {text!r}") from exc


def parse_cpu_pressure(text: str) -> int:
    """The ``some`` stall total (µs) of /proc/pressure/cpu's text: how long at least one runnable
    thread waited for a CPU."""
    for line in text.splitlines():
        if line.startswith("some "):
            for item in line.split()[1:]:
                key, _, value = item.partition("=")
                if key == "total":
                    return int(value)
    raise ValueError(f"/proc/pressure/cpu: no 'some ... total=' line in {text!r}")


def parse_status_switches(text: str) -> tuple[int, int]:
    """``(voluntary, nonvoluntary)`` context switches of /proc/PID/status's text."""
    found = {}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key in ("voluntary_ctxt_switches", "nonvoluntary_ctxt_switches"):
            found[key] = int(value)
    if len(found) < 2:
        raise ValueError("/proc/PID/status: no voluntary_ctxt_switches and nonvoluntary_ctxt_switches lines")
    return found["voluntary_ctxt_switches"], found["nonvoluntary_ctxt_switches"]


def parse_pid_stat(text: str) -> dict[str, int]:
    """``ppid``, ``minflt``, ``majflt``, ``cpu_ticks`` (utime + stime), ``rt_priority`` and
    ``policy`` of /proc/PID/stat's text (proc(5) fields 4, 10, 12, 14 + 15, 40, 41).

    The command name (field 2) is in parentheses and may hold spaces and parentheses itself: the
    fields are counted from the last ``)``.
    """
    head, sep, tail = text.rpartition(")")
    fields = tail.split()
    if not sep or not head or len(fields) < 39:
        raise ValueError(f"/proc/PID/stat: expected 'pid (comm) state ...' with 41+ fields, got {text[:80]!r}")
    # fields[0] is field 3 (state): field n is fields[n - 3].
    value = lambda n: int(fields[n - 3])
    return {
        "ppid": value(4),
        "minflt": value(10),
        "majflt": value(12),
        "cpu_ticks": value(14) + value(15),
        "rt_priority": value(40),
        "policy": value(41),
    }


def _read(path: str) -> str:
    with open(path) as f:
        return f.read()


def _module_of(process_dir: str) -> str | None:
    """The module a ``python -m module`` process runs, None for another command (or one still in
    its ``chrt`` prefix, before the exec)."""
    try:
        argv = Path(process_dir, "cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    for flag, module in zip(argv, argv[1:]):
        if flag == b"-m":
            return module.decode(errors="replace")
    return None


class ProcSampler:
    """Samples the machine and the children of this process that run ``roles``' modules (role name
    to module, e.g. ``{"world": "world_server"}``) every ``interval_s`` on a thread, from
    ``start()`` (or entering the ``with`` block) to ``stop()``. A role's process is found again when
    it ends and another starts (a soak runs several worlds one after the other).
    """

    def __init__(self, roles: Mapping[str, str], interval_s: float = 0.1, proc: str = "/proc") -> None:
        if not interval_s > 0:
            raise ValueError(f"interval_s must be positive, got {interval_s}")
        self.roles, self.interval_s, self._proc = dict(roles), interval_s, proc
        self.samples: list[Sample] = []
        self.clock_ticks_per_s = os.sysconf("SC_CLK_TCK")
        self._pids: dict[str, int] = {}
        self._looked_s = -float("inf")
        self._has_psi = os.path.exists(f"{proc}/pressure/cpu")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="proc-sampler", daemon=True)

    def start(self) -> ProcSampler:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()

    def __enter__(self) -> ProcSampler:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def as_dicts(self) -> list[dict]:
        """The samples as plain JSON values."""
        return [asdict(s) for s in self.samples]

    def _loop(self) -> None:
        next_s = time.monotonic()
        while not self._stop.is_set():
            try:
                self.samples.append(self.sample())
            except (OSError, ValueError) as exc:  # /proc unreadable: say once, stop sampling
                log.warning("stopped sampling /proc: %s", exc)
                return
            # On a fixed grid, so a slow read does not shift the samples after it.
            next_s += self.interval_s
            self._stop.wait(max(0.0, next_s - time.monotonic()))

    def sample(self) -> Sample:
        """One sample, now."""
        t_s = time.monotonic()
        cpu, cpus, running = parse_proc_stat(_read(f"{self._proc}/stat"))
        some_us = parse_cpu_pressure(_read(f"{self._proc}/pressure/cpu")) if self._has_psi else None
        machine = MachineSample(cpu, cpus, running, parse_loadavg(_read(f"{self._proc}/loadavg")), some_us)
        processes = {}
        for role, pid in self._find().items():
            try:
                voluntary, involuntary = parse_status_switches(_read(f"{self._proc}/{pid}/status"))
                stat = parse_pid_stat(_read(f"{self._proc}/{pid}/stat"))
            except (OSError, ValueError):  # it ended between the look and the read
                self._pids.pop(role, None)
                continue
            del stat["ppid"]
            processes[role] = ProcessSample(pid, voluntary, involuntary, **stat)
        return Sample(t_s, machine, processes)

    def _find(self) -> dict[str, int]:
        """The live pid of each role, looking for missing ones at most every ``_REDISCOVER_S``."""
        for role, pid in list(self._pids.items()):
            if not os.path.exists(f"{self._proc}/{pid}"):
                del self._pids[role]
        now = time.monotonic()
        if len(self._pids) < len(self.roles) and now - self._looked_s > _REDISCOVER_S:
            self._looked_s, me = now, os.getpid()
            wanted = {module: role for role, module in self.roles.items() if role not in self._pids}
            for entry in os.scandir(self._proc):
                if not entry.name.isdigit():
                    continue
                try:
                    if parse_pid_stat(_read(f"{entry.path}/stat"))["ppid"] != me:
                        continue
                except (OSError, ValueError):
                    continue
                role = wanted.get(_module_of(entry.path))
                if role is not None:
                    self._pids[role] = int(entry.name)
        return dict(self._pids)
