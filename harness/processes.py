"""Child processes for the harness, the tests and the benchmarks: a free loopback port, ``python -m
module`` started with its log (behind a prefix such as ``chrt -f N`` or ``ip netns exec NS``), its
log's tail, and a stop that escalates to SIGKILL."""

from __future__ import annotations

import argparse
import contextlib
import contextvars
import os
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path

__all__ = [
    "LOOPBACK",
    "RunFailed",
    "check_prefix",
    "check_priority_option",
    "fifo_prefix",
    "free_port",
    "loopback_endpoint",
    "prefixed",
    "start",
    "start_module",
    "stop",
    "tail",
]

LOOPBACK = "127.0.0.1"


class RunFailed(RuntimeError):
    """The run itself failed: a process died, or stopped answering."""


# The prefix of the innermost ``prefixed`` block in this context (a ContextVar, so each thread
# and task sees its own blocks only).
_PREFIX: contextvars.ContextVar[tuple[str, ...]] = contextvars.ContextVar("prefix", default=())


def free_port(host: str = LOOPBACK) -> int:
    """A TCP port nobody listens on right now (the OS picks it; another process may take it later)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def loopback_endpoint(port: int | None = None) -> str:
    """The Zenoh endpoint ``tcp/127.0.0.1:<port>``, on a free port unless one is given."""
    return f"tcp/{LOOPBACK}:{free_port() if port is None else port}"


def start(
    args: Sequence[str], log_path: Path, *, prefix: Sequence[str] = (), cwd: Path | None = None
) -> subprocess.Popen:
    """Start ``[*prefix, python, *args]`` (in ``cwd``, default this process's), stdout and stderr
    into ``log_path``, behind the ``prefixed`` one first when inside such a block. The output is
    unbuffered so a log read while the process runs is up to date.
    """
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    with open(log_path, "wb") as out:  # the child keeps its own copy of the descriptor
        return subprocess.Popen(
            [*_PREFIX.get(), *prefix, sys.executable, *args], cwd=cwd, stdout=out, stderr=subprocess.STDOUT, env=env
        )


@contextlib.contextmanager
def prefixed(prefix: Sequence[str]) -> Iterator[None]:
    """Inside the block every process ``start`` starts in this thread (or in a thread run in a copy
    of its context, ``contextvars.copy_context``) runs behind ``prefix``, before the call's own: for
    a benchmark whose processes a run starts deep inside the harness. Blocks nest.
    """
    token = _PREFIX.set((*_PREFIX.get(), *prefix))
    try:
        yield
    finally:
        _PREFIX.reset(token)


def fifo_prefix(priority: int) -> tuple[str, ...]:
    """The prefix that runs a command under SCHED_FIFO at ``priority``: ``chrt -f N``. The policy
    is inherited, so every thread the command starts (Zenoh's too) runs realtime.

    Raises ValueError for a priority outside this system's SCHED_FIFO range (Linux: 1..99).
    """
    low, high = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
    if isinstance(priority, bool) or not isinstance(priority, int) or not low <= priority <= high:
        raise ValueError(f"SCHED_FIFO priority must be an integer in {low}..{high}, got {priority!r}")
    return ("chrt", "-f", str(priority))


def check_priority_option(parser: argparse.ArgumentParser, priority: int | None) -> None:
    """A script's ``--priority N`` (None: not given), checked before anything starts: a value out of
    range is the parser's error; a machine that will not run ``chrt -f N`` exits 2, saying why."""
    if priority is None:
        return
    try:
        check_prefix(fifo_prefix(priority))
    except ValueError as exc:
        parser.error(f"--priority: {exc}")
    except RuntimeError as exc:
        parser.exit(2, f"{parser.prog}: --priority {priority}: {exc}\n")


def check_prefix(prefix: Sequence[str]) -> None:
    """Run this Python behind ``prefix`` once, doing nothing, to learn early that it works.

    Raises RuntimeError with the prefix's own complaint (``chrt: failed to set pid 0's policy:
    Operation not permitted`` without CAP_SYS_NICE or with no realtime budget in the cgroup), or
    saying the prefix's program is not installed.
    """
    command = [*prefix, sys.executable, "-c", "pass"]
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=30)
    except FileNotFoundError as exc:
        raise RuntimeError(f"cannot run {' '.join(prefix)}: {prefix[0]} is not installed") from exc
    if done.returncode != 0:
        complaint = (done.stderr or done.stdout).strip() or f"exit code {done.returncode}"
        raise RuntimeError(f"cannot run processes behind {' '.join(prefix)}: {complaint}")


def start_module(
    module: str, *args: str, log_path: Path, prefix: Sequence[str] = (), cwd: Path | None = None
) -> subprocess.Popen:
    """Start ``python -m module args`` as its own OS process; see ``start``."""
    return start(["-m", module, *args], log_path, prefix=prefix, cwd=cwd)


def stop(proc: subprocess.Popen, timeout_s: float = 15.0, sig: int = signal.SIGTERM) -> int:
    """Send ``sig`` (if it still runs) and wait up to ``timeout_s``, then SIGKILL; its exit code
    (negative: the signal that ended it, -9 when it had to be killed)."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def tail(path: Path, lines: int = 15) -> str:
    """The last ``lines`` lines of a log, empty if it cannot be read."""
    try:
        return "\n".join(Path(path).read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return ""
