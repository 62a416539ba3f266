"""Link security with the real processes on loopback TLS ports: strangers without valid
credentials cannot reach the world; the secured world and controller catch, peer to peer and
through a router; authenticated intruders cannot move the robot, unless the world's ACL is off."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from conftest import free_port, start_module, stop_process, wait_until
from security_helpers import OBSERVER, PASSWORDS, WORLD, command, connected, open_session, sees, tls_endpoint
from security_helpers import pki as pki  # fixtures: pytest finds them in this module's namespace
from security_helpers import tls_available as tls_available  # autouse: without TLS, this module skips

import protocol
from harness import net
from protocol import keys, transport

pytestmark = pytest.mark.slow  # every test here starts the real processes

SEED, THROWS = 5, 3


def world_file(pki, tmp_path: Path, ep: str, *, acl: bool = True, name: str = "world.json5") -> Path:
    directory, _ = pki
    return net.write_config(
        tmp_path / name,
        net.world_config(
            directory, listen=[ep], dictionary_file=directory / "users.txt", observers=[OBSERVER], acl=acl
        ),
    )


def controller_file(pki, tmp_path: Path, ep: str) -> Path:
    directory, _ = pki
    return net.write_config(
        tmp_path / "controller.json5",
        net.controller_config(directory, connect=[ep], user="controller", password=PASSWORDS["controller"]),
    )


# -- the real processes ----------------------------------------------------------------------------


def test_a_session_without_credentials_cannot_connect_to_the_world(pki, tmp_path, process_log):
    directory, _ = pki
    ep = tls_endpoint(free_port())
    world_token = keys.liveliness(WORLD, keys.ROLE_WORLD)
    forged = net.gen_certs(tmp_path / "forged")  # the same Common Names, another CA
    no_cert = net.controller_config(directory, connect=[ep], user="controller", password=PASSWORDS["controller"])
    for k in ("listen_certificate", "listen_private_key", "connect_certificate", "connect_private_key"):
        del no_cert["transport"]["link"]["tls"][k]
    no_cert["transport"]["link"]["tls"]["enable_mtls"] = False  # a plain TLS client: trusts the CA, shows nothing
    strangers = {
        "no client certificate": no_cert,
        "wrong password": net.controller_config(directory, connect=[ep], user="controller", password="guess"),
        "no password": net.controller_config(directory, connect=[ep]),
        "certificate of another CA": net.controller_config(
            forged["ca"].parent, connect=[ep], user="controller", password=PASSWORDS["controller"]
        ),
    }
    world = start_module(
        "world_server",
        "--profile",
        "thesis",
        "--world",
        WORLD,
        "--throws",
        "1",
        "--zenoh-config",
        str(world_file(pki, tmp_path, ep)),
        log_path=process_log("world"),
    )
    sessions = []
    try:
        legit = open_session(
            net.controller_config(directory, connect=[ep], user="controller", password=PASSWORDS["controller"]),
            tmp_path,
        )
        sessions.append(legit)
        plain = zenoh.open(transport.zenoh_config(connect=[ep.replace("tls/", "tcp/")]))
        sessions.append(plain)
        opened = {label: open_session(config, tmp_path) for label, config in strangers.items()}
        sessions += opened.values()
        opened["plain tcp"] = plain
        tokens = [s.liveliness().declare_token(keys.liveliness(WORLD, keys.ROLE_CONTROLLER)) for s in opened.values()]
        assert wait_until(lambda: sees(legit, world_token), 60), "the world never came up"
        time.sleep(2.0)  # every stranger has retried its link by now (peers retry from 1 s)
        for label, session in opened.items():
            assert not connected(session), label
            assert not sees(session, world_token), label
        assert connected(legit) and sees(legit, world_token)
        for token in tokens:
            token.undeclare()
    finally:
        for s in reversed(sessions):
            s.close()
        code = stop_process(world)
    log = process_log("world").read_text()
    assert code == 0, log[-2000:]
    assert "waiting for a controller" in log and "controller present" not in log, log[-2000:]


def secured_run(pki, tmp_path, process_log, tag, *, attack=False, world_acl=True):
    """World and controller over TLS (mTLS, passwords, ACL) catching the seeded throws, watched by
    the read-only observer. With ``attack`` the observer (which sees every robot state) answers each
    one at once with a hijacking command for its very frame, and the intruder declares a controller
    token and floods hijacking commands for every (throw, frame). Returns (end events, robot states
    by (throw, frame), world log)."""
    directory, _ = pki
    ep = tls_endpoint(free_port())
    run_dir = tmp_path / tag
    run_dir.mkdir()
    world = start_module(
        "world_server",
        "--profile",
        "thesis",
        "--world",
        WORLD,
        "--throws",
        str(THROWS),
        "--seed",
        str(SEED),
        "--zenoh-config",
        str(world_file(pki, run_dir, ep, acl=world_acl)),
        log_path=process_log(f"{tag}-world"),
    )
    controller, sessions, stop = None, [], threading.Event()
    ends, states = [], {}
    try:
        observer = open_session(
            net.session_config(directory, "observer", connect=[ep], user="observer", password=PASSWORDS["observer"]),
            run_dir,
        )
        sessions.append(observer)
        hijack: list[tuple[int, int]] = []

        def on_state(sample):
            state = protocol.decode(sample.payload.to_bytes(), expected=protocol.RobotState)
            states[(state.throw_id, state.frame)] = state
            if attack:
                hijack.append((state.throw_id, state.frame))

        def on_event(sample):
            event = protocol.decode(sample.payload.to_bytes(), expected=protocol.ThrowEvent)
            if event.event == "end":
                ends.append(event)

        observer.declare_subscriber(keys.robot_state(WORLD), on_state)
        observer.declare_subscriber(keys.throw_event(WORLD), on_event)
        assert wait_until(lambda: sees(observer, keys.liveliness(WORLD, keys.ROLE_WORLD)), 60), "no world"
        floods, sent = [], {"blind": 0, "targeted": 0}
        if attack:
            intruder = open_session(
                net.session_config(
                    directory, "intruder", connect=[ep], user="intruder", password=PASSWORDS["intruder"]
                ),
                run_dir,
            )
            sessions.append(intruder)
            assert wait_until(lambda: connected(intruder), 5), "the intruder is not even authenticated"
            # Kept in a list: a dropped token is undeclared.
            tokens = [
                s.liveliness().declare_token(keys.liveliness(WORLD, keys.ROLE_CONTROLLER)) for s in (intruder, observer)
            ]

            def flood_blind():
                while not stop.is_set():
                    for throw_id in range(THROWS):
                        for frame in range(25):
                            intruder.put(keys.robot_command(WORLD), command(throw_id, frame))
                            sent["blind"] += 1
                    stop.wait(0.01)

            def flood_targeted():
                while not stop.is_set():
                    while hijack:
                        observer.put(keys.robot_command(WORLD), command(*hijack.pop(0)))
                        sent["targeted"] += 1
                    stop.wait(0.001)

            floods = [threading.Thread(target=f, daemon=True) for f in (flood_blind, flood_targeted)]
            for f in floods:
                f.start()
            if world_acl:
                time.sleep(1.5)  # the world would start throwing now if it took either token for a controller
                assert not states, "the world started throwing for an intruder's liveliness token"
        controller = start_module(
            "vision_controller",
            "--profile",
            "thesis",
            "--world",
            WORLD,
            "--zenoh-config",
            str(controller_file(pki, run_dir, ep)),
            log_path=process_log(f"{tag}-controller"),
        )
        world.wait(60)
        stop.set()
        for f in floods:
            f.join(5)
        assert wait_until(lambda: len(ends) == THROWS, 5)
        if attack:  # the attack did happen: a hijacking command for every frame the observer saw
            assert sent["targeted"] >= len(states) > 0 and sent["blind"] > 1000, sent
        for token in tokens if attack else ():
            token.undeclare()
    finally:
        stop.set()
        for s in reversed(sessions):
            s.close()
        codes = [stop_process(p) for p in (world, controller) if p is not None]
    log = process_log(f"{tag}-world").read_text()
    assert codes == [0, 0], (codes, log[-2000:])
    return sorted(ends, key=lambda e: e.throw_id), states, log


@pytest.fixture(scope="module")
def reference_run(pki, tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("reference")
    return secured_run(pki, tmp_path, lambda name: tmp_path / f"{name}.log", "reference")


def test_the_secured_pair_catches_throws_over_tls(reference_run):
    ends, states, log = reference_run
    assert [e.throw_id for e in ends] == list(range(THROWS))
    assert all(e.caught for e in ends), [(e.throw_id, e.reason, e.miss_m) for e in ends]
    assert f"done: {THROWS}/{THROWS} throws caught; commands rejected 0, timed out 0" in log, log[-2000:]
    assert len(states) == sum(e.frames for e in ends)  # the observer saw every frame


def test_an_authenticated_intruder_cannot_move_the_robot(pki, tmp_path, process_log, reference_run):
    ends, states, log = secured_run(pki, tmp_path, process_log, "attacked", attack=True)
    assert f"done: {THROWS}/{THROWS} throws caught; commands rejected 0, timed out 0" in log, log[-2000:]
    # Lockstep is deterministic: the robot moved exactly as in the run without the intruders.
    ref_ends, ref_states, _ = reference_run
    assert ends == ref_ends
    assert states.keys() == ref_states.keys()
    for key, state in states.items():
        assert np.array_equal(state.q_deg, ref_states[key].q_deg), key


def test_without_the_acl_the_same_attack_moves_the_robot(pki, tmp_path, process_log, reference_run):
    """The attack above is real: with authentication alone the intruders' commands are executed."""
    ends, states, _ = secured_run(pki, tmp_path, process_log, "open", attack=True, world_acl=False)
    ref_ends, ref_states, _ = reference_run
    assert sum(e.caught for e in ends) < THROWS, [(e.throw_id, e.miss_m) for e in ends]
    moved = max(np.max(np.abs(s.q_deg - ref_states[k].q_deg)) for k, s in states.items() if k in ref_states)
    assert moved > 10.0


def test_the_secured_pair_catches_through_a_router(pki, tmp_path, process_log):
    """The hub of docs/security.md: router, world and controller as processes, clients over TLS."""
    directory, _ = pki
    ep = tls_endpoint(free_port(), "localhost")
    files = {
        "router": net.router_config(directory, listen=[ep], dictionary_file=directory / "users.txt"),
        "world": net.world_config(
            directory,
            mode="client",
            connect=[ep],
            user="world",
            password=PASSWORDS["world"],
            controller=net.ROUTER,
        ),
        "controller": net.controller_config(
            directory,
            mode="client",
            connect=[ep],
            user="controller",
            password=PASSWORDS["controller"],
            world=net.ROUTER,
        ),
    }
    paths = {name: str(net.write_config(tmp_path / f"{name}-hub.json5", c)) for name, c in files.items()}
    router = start_module("harness", "router", "--zenoh-config", paths["router"], log_path=process_log("router"))
    procs = []
    try:
        assert wait_until(lambda: "listening on" in process_log("router").read_text(), 30), "no router"
        procs.append(
            start_module(
                "world_server",
                "--profile",
                "thesis",
                "--world",
                WORLD,
                "--throws",
                "2",
                "--seed",
                str(SEED),
                "--zenoh-config",
                paths["world"],
                log_path=process_log("world"),
            )
        )
        procs.append(
            start_module(
                "vision_controller",
                "--profile",
                "thesis",
                "--world",
                WORLD,
                "--zenoh-config",
                paths["controller"],
                log_path=process_log("controller"),
            )
        )
        assert procs[0].wait(60) == 0
    finally:
        codes = [stop_process(p) for p in (*procs, router)]
    log = process_log("world").read_text()
    assert codes == [0, 0, 0] and "done: 2/2 throws caught; commands rejected 0" in log, (codes, log[-2000:])
