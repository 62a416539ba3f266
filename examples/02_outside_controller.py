"""A controller of its own over Zenoh, built on ``protocol`` alone: it declares the controller's
liveliness token (the world throws once one is there), answers every frame pair with one target
pose, and follows the robot's state until the throws end. Start a world first:

    .venv/bin/world-server --throws 1 &
    .venv/bin/python examples/02_outside_controller.py --connect tcp/127.0.0.1:7447
"""

import argparse
import threading

import numpy as np
import zenoh

import protocol
from protocol import keys, transport

TARGET_Q_DEG = np.array([0.0, 30.0, 30.0, 0.0, -60.0, 0.0])  # a pose within every joint's limits


def main(config: zenoh.Config, *, world: str, throws: int) -> None:
    lock, ended, last = threading.Lock(), threading.Semaphore(0), {}
    seen: dict[tuple[int, int], set[str]] = {}  # (throw, frame) -> cameras whose image came
    with zenoh.open(config) as session, session.declare_publisher(keys.robot_command(world)) as commands:

        def on_image(sample: zenoh.Sample) -> None:
            image = protocol.decode(sample.payload.to_bytes(), expected=protocol.Image)
            with lock:  # answer each pair once, when both cameras' frames are in
                cams = seen.setdefault((image.throw_id, image.frame), set())
                cams.add(image.camera_id)
                if len(cams) < 2:
                    return
            command = protocol.JointCommand(throw_id=image.throw_id, frame=image.frame, q_deg=TARGET_Q_DEG)
            commands.put(protocol.encode(command))

        def on_event(sample: zenoh.Sample) -> None:
            event = protocol.decode(sample.payload.to_bytes(), expected=protocol.ThrowEvent)
            if event.event == "end":
                print(f"throw {event.throw_id} ended: {event.reason}, {event.frames} frames")
                ended.release()

        def on_state(sample: zenoh.Sample) -> None:
            last["state"] = protocol.decode(sample.payload.to_bytes(), expected=protocol.RobotState)

        with (
            session.declare_subscriber(keys.camera_images(world), on_image),
            session.declare_subscriber(keys.robot_state(world), on_state),
            session.declare_subscriber(keys.throw_event(world), on_event),
            session.liveliness().declare_token(keys.liveliness(world, keys.ROLE_CONTROLLER)),
        ):
            if not all(ended.acquire(timeout=120.0) for _ in range(throws)):
                raise SystemExit("the world's throws did not end within 120 s each")
    state = last["state"]
    print(f"robot at frame {state.frame}: q = {np.round(state.q_deg, 2).tolist()} deg")
    print(f"largest joint error to the target {np.abs(state.q_deg - TARGET_Q_DEG).max():.3f} deg")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="answer every frame pair with one target pose")
    parser.add_argument("--connect", default=transport.DEFAULT_ENDPOINT, help="the world's endpoint")
    parser.add_argument("--world", default="lab", help="world id (default: lab)")
    parser.add_argument("--throws", type=int, default=1, help="throws the world serves (default: 1)")
    args = parser.parse_args()
    main(transport.zenoh_config(connect=[args.connect]), world=args.world, throws=args.throws)
