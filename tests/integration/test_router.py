"""A hub: two worlds and their controllers, all clients of one `catchlab router`."""

from __future__ import annotations

import pytest
import zenoh
from conftest import endpoint, free_port, start_module, stop_process, zenoh_config

from protocol import keys

pytestmark = pytest.mark.slow  # every test here starts the real processes


def test_two_worlds_through_one_router_stay_apart(process_log):
    ep = endpoint(free_port())
    router = start_module("harness", "router", "--listen", ep, log_path=process_log("router"))
    procs = []
    try:
        with zenoh.open(zenoh_config(connect=[ep])) as session:
            seen = {w: [] for w in ("hubA", "hubB")}
            subs = [
                session.declare_subscriber(keys.everything(w), lambda s, w=w: seen[w].append(str(s.key_expr)))
                for w in seen
            ]
            for w in seen:
                procs.append(
                    start_module(
                        "world_server",
                        "--profile",
                        "thesis",
                        "--world",
                        w,
                        "--throws",
                        "2",
                        "--seed",
                        "3",
                        "--mode",
                        "client",
                        "--connect",
                        ep,
                        log_path=process_log(f"{w}-world"),
                    )
                )
                procs.append(
                    start_module(
                        "vision_controller",
                        "--profile",
                        "thesis",
                        "--world",
                        w,
                        "--mode",
                        "client",
                        "--connect",
                        ep,
                        log_path=process_log(f"{w}-controller"),
                    )
                )
            for world in procs[0::2]:
                assert world.wait(120) == 0
            for sub in subs:
                sub.undeclare()
        for w, key_list in seen.items():
            assert key_list and all(k.startswith(f"catch/{w}/") for k in key_list)
            assert any(k == keys.robot_command(w) for k in key_list)
        for w in seen:
            text = (process_log(f"{w}-world")).read_text()
            assert "done: 2/2 throws caught" in text, text[-2000:]
    finally:
        for proc in [*procs, router]:
            stop_process(proc)
