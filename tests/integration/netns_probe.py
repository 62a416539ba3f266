"""Run inside the world's network namespace by test_two_hosts: logs robot states and throw events
as JSON lines with wall-clock receive times, until SIGINT/SIGTERM."""

from __future__ import annotations

import json
import sys
import threading
import time

import zenoh

import protocol
from protocol import keys, transport


def main(endpoint: str, world: str, out_path: str) -> int:
    stop = transport.stop_on_signals()
    lock = threading.Lock()
    with open(out_path, "w") as out, zenoh.open(transport.zenoh_config(connect=[endpoint])) as session:

        def write(record: dict) -> None:
            with lock:
                out.write(json.dumps(record) + "\n")
                out.flush()

        def on_state(sample: zenoh.Sample) -> None:
            state = protocol.decode(sample.payload.to_bytes(), expected=protocol.RobotState)
            write(
                {
                    "wall": time.time(),
                    "kind": "state",
                    "throw": state.throw_id,
                    "frame": state.frame,
                    "q_deg": state.q_deg.tolist(),
                }
            )

        def on_event(sample: zenoh.Sample) -> None:
            event = protocol.decode(sample.payload.to_bytes(), expected=protocol.ThrowEvent)
            write(
                {
                    "wall": time.time(),
                    "kind": event.event,
                    "throw": event.throw_id,
                    "reason": event.reason,
                    "caught": event.caught,
                }
            )

        subs = [
            session.declare_subscriber(keys.robot_state(world), on_state),
            session.declare_subscriber(keys.throw_event(world), on_event),
        ]
        write({"wall": time.time(), "kind": "probe_ready"})
        stop.wait()
        for sub in subs:
            sub.undeclare()
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:4]))
