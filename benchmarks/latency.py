"""Frame latency from the world server to the controller, against a plain Zenoh round trip of
the same payload measured in the same run, over (1) a veth link between two network namespaces
and (2) a Zenoh router on loopback. Needs root and iproute2 for (1).

    sudo .venv/bin/python benchmarks/latency.py [--throws 8]

The frame latency is the controller's own measurement (world put -> controller callback, from the
send-time attachment on every image; both processes read the same host clock). The baseline is
half the median round trip of an equally large payload between two plain Zenoh sessions on the
same path.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from harness.net.netns import VethPair, veth_pair
from harness.processes import start, stop

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
IMAGE_BYTES = 230_500  # one encoded 320x240 rgb8 Image message


def _spawn(prefix: list[str], args: list[str], log: Path) -> subprocess.Popen:
    return start(args, log, prefix=prefix, cwd=REPO)


def _frame_latency(controller_log: Path) -> tuple[float, float]:
    m = re.search(r"frame latency world->controller median ([\d.]+) ms\s+p99 ([\d.]+) ms", controller_log.read_text())
    if not m:
        raise RuntimeError(f"no latency line in {controller_log}")
    return float(m.group(1)), float(m.group(2))


def _measure(world_prefix, controller_prefix, world_zenoh, controller_zenoh, echo_zenoh, ping_zenoh, throws, tmp):
    """One path: the real pair for ``throws`` throws, then the plain ping-pong on the same path."""
    world = _spawn(
        world_prefix,
        [
            "-m",
            "world_server",
            "--profile",
            "thesis",
            "--world",
            "bench",
            "--throws",
            str(throws),
            "--seed",
            "1",
            *world_zenoh,
        ],
        tmp / "world.log",
    )
    controller = _spawn(
        controller_prefix,
        ["-m", "vision_controller", "--profile", "thesis", "--world", "bench", *controller_zenoh],
        tmp / "controller.log",
    )
    try:
        if world.wait(600) != 0:
            raise RuntimeError((tmp / "world.log").read_text()[-2000:])
    finally:
        stop(world)
        stop(controller)
    frame = _frame_latency(tmp / "controller.log")
    echo = _spawn(world_prefix, [str(REPO / "benchmarks" / "pingpong.py"), "echo", *echo_zenoh], tmp / "echo.log")
    try:
        out = subprocess.run(
            [
                *controller_prefix,
                PY,
                str(REPO / "benchmarks" / "pingpong.py"),
                "ping",
                "--bytes",
                str(IMAGE_BYTES),
                *ping_zenoh,
            ],
            cwd=REPO,
            check=True,
            capture_output=True,
            text=True,
            timeout=600,
        ).stdout
    finally:
        stop(echo)
    return frame, json.loads(out.strip().splitlines()[-1])


def veth(throws: int) -> tuple:
    a, b = "10.231.9.1", "10.231.9.2"
    with veth_pair(a, b, tag="bench") as pair, tempfile.TemporaryDirectory() as tmp:
        return _measure(
            VethPair.prefix(pair.a),
            VethPair.prefix(pair.b),
            ["--listen", f"tcp/{a}:7447"],
            ["--connect", f"tcp/{a}:7447"],
            ["--listen", f"tcp/{a}:7449"],
            ["--connect", f"tcp/{a}:7449"],
            throws,
            Path(tmp),
        )


def router(throws: int) -> tuple:
    ep = "tcp/127.0.0.1:17471"
    with tempfile.TemporaryDirectory() as tmp:
        hub = _spawn([], ["-m", "harness", "router", "--listen", ep], Path(tmp) / "router.log")
        try:
            time.sleep(1.0)
            client = ["--mode", "client", "--connect", ep]
            return _measure([], [], client, client, client, client, throws, Path(tmp))
        finally:
            stop(hub)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--throws", type=int, default=8)
    args = parser.parse_args()
    print(f"{'path':<22} {'frame latency median':>21} {'p99':>8} {'plain one-way (RTT/2)':>22} {'ratio':>6}")
    for name, measure in (("veth, two namespaces", veth), ("router on loopback", router)):
        (median, p99), plain = measure(args.throws)
        print(
            f"{name:<22} {median:18.3f} ms {p99:5.2f} ms {plain['one_way_median_ms']:19.3f} ms "
            f"{median / plain['one_way_median_ms']:6.2f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
