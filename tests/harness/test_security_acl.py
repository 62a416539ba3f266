"""Link security, session by session: under the world's access-control list only the controller
reaches the command key; a read-only observer and an intruder (a certificate from the same CA, a
valid password) do not, peer to peer and through a router; without the ACL the intruder does."""

from __future__ import annotations

import time

import pytest
from conftest import free_port, wait_until
from security_helpers import OBSERVER, PASSWORDS, WORLD, command, connected, open_session, sees, tls_endpoint
from security_helpers import pki as pki  # fixtures: pytest finds them in this module's namespace
from security_helpers import tls_available as tls_available  # autouse: without TLS, this module skips

from harness import net
from protocol import keys

# -- the ACL, session by session -------------------------------------------------------------------


@pytest.mark.parametrize("hub", [False, True], ids=["peer-to-peer", "through-a-router"])
def test_only_the_controller_reaches_the_command_key(pki, tmp_path, hub):
    """A stand-in world (same config as the process) and four remotes: the controller's commands
    and token arrive; a read-only observer sees the world but cannot command it; an intruder with a
    certificate from the same CA and a valid password gets nothing, both ways. Without the ACL the
    intruder's commands do arrive: the ACL is what stops them."""
    directory, _ = pki
    users = directory / "users.txt"
    ep = tls_endpoint(free_port(), "localhost")
    sessions = []

    def remote(name, user, **kw):
        if hub:
            kw.setdefault("mode", "client")
        s = open_session(
            net.session_config(directory, name, connect=[ep], user=user, password=PASSWORDS[user], **kw), tmp_path
        )
        sessions.append(s)
        return s

    def start_world(acl):
        if hub:
            router = open_session(
                net.router_config(directory, listen=[ep], dictionary_file=users, observers=[OBSERVER]), tmp_path
            )
            world = open_session(
                net.world_config(
                    directory,
                    mode="client",
                    connect=[ep],
                    user="world",
                    password=PASSWORDS["world"],
                    controller=net.ROUTER,
                    acl=acl,
                ),
                tmp_path,
            )
            return [router, world], world
        world = open_session(
            net.world_config(directory, listen=[ep], dictionary_file=users, observers=[OBSERVER], acl=acl),
            tmp_path,
        )
        return [world], world

    arrived = {"commands": [], "tokens": []}

    def serve(world):
        """What the world server declares; kept, since a dropped token is undeclared."""
        return [
            world.declare_subscriber(keys.robot_command(WORLD), lambda s: arrived["commands"].append(s.payload)),
            world.liveliness().declare_subscriber(
                keys.liveliness(WORLD, keys.ROLE_CONTROLLER), lambda s: arrived["tokens"].append(s.kind), history=True
            ),
            world.liveliness().declare_token(keys.liveliness(WORLD, keys.ROLE_WORLD)),
        ]

    opened, world = start_world(acl=True)
    sessions += opened
    declared = []
    try:
        declared += serve(world)

        def attempt(session):
            arrived["commands"].clear(), arrived["tokens"].clear()
            assert wait_until(lambda: connected(session), 5), "not even authenticated"
            time.sleep(0.2)
            token = session.liveliness().declare_token(keys.liveliness(WORLD, keys.ROLE_CONTROLLER))
            for frame in range(10):
                session.put(keys.robot_command(WORLD), command(0, frame))
                time.sleep(0.01)
            time.sleep(0.3)
            token.undeclare()
            return len(arrived["commands"]), len(arrived["tokens"]), sees(session, keys.liveliness(WORLD, "world"))

        controller_kw = {} if hub else {"access_control": net.access_control({"world": net.WORLD})}
        assert attempt(remote("controller", "controller", **controller_kw)) == (10, 1, True)
        assert attempt(remote("observer", "observer")) == (0, 0, True)
        assert attempt(remote("intruder", "intruder")) == (0, 0, False)
        assert attempt(remote("intruder", "controller")) == (0, 0, False)  # a stolen password is not enough
        assert attempt(remote("controller", "intruder")) == (0, 0, False)  # nor is a stolen certificate
        for s in reversed(sessions):
            s.close()
        sessions.clear()

        opened, world = start_world(acl=False)
        sessions += opened
        declared += serve(world)
        if hub:  # the router's ACL still stands between them
            assert attempt(remote("intruder", "intruder")) == (0, 0, False)
        else:
            assert attempt(remote("intruder", "intruder")) == (10, 1, True)
    finally:
        for s in reversed(sessions):
            s.close()
