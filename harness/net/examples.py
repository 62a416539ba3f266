"""The example configs of docs/security.md as files under docs/examples/, kept equal to the builders'
output by a test (docs/harness.md#secured-configs says how to write them again)."""

from __future__ import annotations

import contextlib
import tempfile
from pathlib import Path

from .acl import ROUTER
from .configs import controller_config, router_config, world_config, write_config, write_users_file
from .pki import gen_certs

__all__ = ["CERTS", "USERS", "example_configs", "write_examples"]

# Where the examples expect their files, relative to the directory the process runs in.
CERTS = Path("certs")
USERS = "users.txt"
_PASSWORDS = {"controller": "controller-secret", "world": "world-secret"}


def example_configs() -> dict[str, dict]:
    """The examples by file name: peer to peer (world listens, controller connects) and through a
    hub router. Run where ``certs/`` holds a PKI and ``users.txt`` exists (the builders check)."""
    return {
        "world.json5": world_config(CERTS, listen=["tls/0.0.0.0:7447"], dictionary_file=USERS),
        "controller.json5": controller_config(
            CERTS, connect=["tls/world-host:7447"], user="controller", password=_PASSWORDS["controller"]
        ),
        "router.json5": router_config(CERTS, listen=["tls/0.0.0.0:7447"], dictionary_file=USERS),
        "world-hub.json5": world_config(
            CERTS,
            mode="client",
            connect=["tls/router-host:7447"],
            user="world",
            password=_PASSWORDS["world"],
            controller=ROUTER,
        ),
        "controller-hub.json5": controller_config(
            CERTS,
            mode="client",
            connect=["tls/router-host:7447"],
            user="controller",
            password=_PASSWORDS["controller"],
            world=ROUTER,
        ),
    }


def write_examples(directory: str | Path) -> list[Path]:
    """Write every example config, and the password dictionary they assume, into ``directory``."""
    directory = Path(directory).resolve()
    directory.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as scratch, contextlib.chdir(scratch):
        gen_certs(CERTS)
        write_users_file(Path(USERS), _PASSWORDS)
        configs = example_configs()
    written = [write_config(directory / name, config) for name, config in configs.items()]
    return [*written, write_users_file(directory / USERS, _PASSWORDS)]
