"""Shared by the link-security tests (test_security_*.py): the test PKI and its password
dictionary, the skip when this Zenoh build has no TLS link, and sessions opened the way the
processes open theirs.

``pki`` and ``tls_available`` are module-scoped fixtures: a module that imports them makes its own
PKI, and ``tls_available`` (autouse there) skips that whole module when Zenoh has no TLS link.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from conftest import free_port

import protocol
from harness import net
from protocol import transport

__all__ = [
    "HIJACK_Q_DEG",
    "OBSERVER",
    "PASSWORDS",
    "WORLD",
    "command",
    "connected",
    "open_session",
    "pki",
    "sees",
    "tls_available",
    "tls_endpoint",
]

WORLD = "lab"
PASSWORDS = {
    "world": "world-secret",
    "controller": "controller-secret",
    "observer": "observer-secret",
    "intruder": "intruder-secret",
}
# Far from anything the catch needs, inside every joint range: a robot that obeyed it would miss.
HIJACK_Q_DEG = np.array([-120.0, -60.0, -40.0, 150.0, 90.0, -150.0])


def tls_endpoint(port: int, host: str = "127.0.0.1") -> str:
    return f"tls/{host}:{port}"


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    """A PKI with an intruder (signed by the same CA, no role) and a read-only observer, and the
    password dictionary that knows all of them."""
    directory = tmp_path_factory.mktemp("pki")
    paths = net.gen_certs(directory, extra=("intruder", "observer"))
    net.write_users_file(directory / "users.txt", PASSWORDS)
    return directory, paths


@pytest.fixture(scope="module", autouse=True)
def tls_available(pki):
    directory, _ = pki
    config = net.session_config(directory, "world", listen=[tls_endpoint(free_port())])
    try:
        zenoh.open(zenoh.Config.from_json5(json.dumps(config))).close()
    except zenoh.ZError as exc:
        if "tls" in str(exc).lower():
            pytest.skip(f"this zenoh build has no TLS link: {exc}")
        raise


OBSERVER = net.Principal("catchlab-observer", "observer")


def open_session(config: dict, tmp_path: Path) -> zenoh.Session:
    """A session from ``config`` loaded the way the processes load ``--zenoh-config``."""
    path = net.write_config(tmp_path / f"session-{time.monotonic_ns()}.json5", config)
    return zenoh.open(transport.zenoh_config(mode=None, config_file=path))


def sees(session: zenoh.Session, key: str, timeout_s: float = 0.5) -> bool:
    return any(r.ok is not None for r in session.liveliness().get(key, timeout=timeout_s))


def connected(session: zenoh.Session) -> bool:
    return bool(list(session.info.peers_zid()) or list(session.info.routers_zid()))


def command(throw_id: int, frame: int) -> bytes:
    return protocol.encode(protocol.JointCommand(throw_id=throw_id, frame=frame, q_deg=HIJACK_Q_DEG))
