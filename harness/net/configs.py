"""Zenoh configs for secured links (TLS with mutual authentication, user-password, the ACL) for the
world, the controller, a hub router and observers (docs/security.md, docs/harness.md#secured-configs)."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

from .acl import CONTROLLER, WORLD, Principal, access_control, check_user
from .pki import CA_FILE, cert_file, key_file, write_private

__all__ = [
    "controller_config",
    "router_config",
    "session_config",
    "world_config",
    "write_config",
    "write_users_file",
]


def _endpoints(what: str, endpoints: Sequence[str]) -> list[str]:
    endpoints = list(endpoints)
    for ep in endpoints:
        if not isinstance(ep, str) or not ep.startswith("tls/"):
            raise ValueError(f"{what}: only tls/<host>:<port> endpoints are secured, got {ep!r}")
    return endpoints


def _tls(certs_dir: Path, name: str, verify_name_on_connect: bool) -> dict:
    certs_dir = Path(certs_dir)
    cert, key = certs_dir / cert_file(name), certs_dir / key_file(name)
    for path in (certs_dir / CA_FILE, cert, key):
        if not path.is_file():
            raise ValueError(f"missing {path} (make the PKI with gen_certs / `catchlab gen-certs DIR`)")
    return {
        "root_ca_certificate": str(certs_dir / CA_FILE),
        "listen_certificate": str(cert),
        "listen_private_key": str(key),
        "connect_certificate": str(cert),
        "connect_private_key": str(key),
        "enable_mtls": True,
        "verify_name_on_connect": verify_name_on_connect,
        "close_link_on_expiration": True,
    }


def _usrpwd(user: str | None, password: str | None, dictionary_file: Path | str | None) -> dict:
    if (user is None) != (password is None):
        raise ValueError("user and password go together: give both or neither")
    usrpwd: dict = {}
    if user is not None:
        check_user(user, "user")
        if not password:
            raise ValueError("password: empty")
        usrpwd.update(user=user, password=password)
    if dictionary_file is not None:
        path = Path(dictionary_file)
        if not path.is_file():
            raise ValueError(f"dictionary_file: no file {path} (write it with write_users_file)")
        usrpwd["dictionary_file"] = str(path)
    return usrpwd


def session_config(
    certs_dir: Path,
    name: str,
    *,
    mode: str = "peer",
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    user: str | None = None,
    password: str | None = None,
    dictionary_file: Path | str | None = None,
    access_control: Mapping | None = None,
    verify_name_on_connect: bool = True,
) -> dict:
    """A Zenoh config for identity ``name`` of the PKI in ``certs_dir`` (``<name>.pem``,
    ``<name>-key.pem``, ``ca.pem``): TLS with mutual authentication on both the listening and the
    connecting side, only ``tls/`` endpoints, ``user``/``password`` to show, ``dictionary_file`` to
    check the others' against, and ``access_control`` as given (none by default). E.g. a read-only
    recorder: ``session_config(certs, "observer", connect=[...], user=..., password=...)``.
    Paths are written as given: relative ones are relative to where the process runs.
    ValueError for a missing file or a non-TLS endpoint.
    """
    if mode not in ("peer", "client", "router"):
        raise ValueError(f"mode must be peer, client or router, got {mode!r}")
    config: dict = {
        "mode": mode,
        # Always explicit: Zenoh's default listener (a peer's tcp/[::]:0) is not TLS, and with only
        # TLS allowed it would stop the session from opening.
        "listen": {"endpoints": _endpoints("listen", listen)},
        "connect": {"endpoints": _endpoints("connect", connect)},
        "transport": {
            "link": {"protocols": ["tls"], "tls": _tls(certs_dir, name, verify_name_on_connect)},
        },
    }
    usrpwd = _usrpwd(user, password, dictionary_file)
    if usrpwd:
        config["transport"]["auth"] = {"usrpwd": usrpwd}
    if access_control is not None:
        config["access_control"] = dict(access_control)
    return config


def _with_acl(
    certs_dir: Path,
    name: str,
    roles: Mapping[str, Principal] | None,
    *,
    observers: Sequence[Principal] = (),
    world_ids: Sequence[str],
    dictionary_file: Path | str | None,
    **session,
) -> dict:
    """``session_config`` for ``name`` with the default-deny ACL granting ``roles`` (None: no ACL);
    subjects include user names where this session checks passwords (``dictionary_file``)."""
    acl_section = (
        None
        if roles is None
        else access_control(roles, observers=observers, world_ids=world_ids, check_users=dictionary_file is not None)
    )
    return session_config(certs_dir, name, dictionary_file=dictionary_file, access_control=acl_section, **session)


def world_config(
    certs_dir: Path,
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    world_ids: Sequence[str] = ("lab",),
    mode: str = "peer",
    user: str | None = None,
    password: str | None = None,
    dictionary_file: Path | str | None = None,
    controller: Principal = CONTROLLER,
    observers: Sequence[Principal] = (),
    acl: bool = True,
    verify_name_on_connect: bool = True,
) -> dict:
    """The world server's Zenoh config: TLS with mutual authentication as ``world`` (``world.pem``),
    only ``tls/`` endpoints, and a default-deny ACL in which only ``controller`` may publish joint
    commands (and traces) and declare the controller's liveliness token, ``observers`` may only read,
    and every other remote gets nothing.

    Peer to peer, the world listens and checks passwords: pass ``dictionary_file`` (see
    ``write_users_file``); then the controller subject also needs ``controller.user``. Through a
    router, connect to it with ``user``/``password`` and pass ``controller=ROUTER``: the world then
    trusts the router, which enforces its own ACL (``router_config``). ``acl=False`` leaves the ACL
    out (authentication only).
    """
    return _with_acl(
        certs_dir,
        "world",
        {"controller": controller} if acl else None,
        observers=observers,
        world_ids=world_ids,
        mode=mode,
        listen=listen,
        connect=connect,
        user=user,
        password=password,
        dictionary_file=dictionary_file,
        verify_name_on_connect=verify_name_on_connect,
    )


def controller_config(
    certs_dir: Path,
    *,
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    world_ids: Sequence[str] = ("lab",),
    mode: str = "peer",
    user: str | None = None,
    password: str | None = None,
    dictionary_file: Path | str | None = None,
    world: Principal = WORLD,
    acl: bool = True,
    verify_name_on_connect: bool = True,
) -> dict:
    """The vision controller's Zenoh config: TLS with mutual authentication as ``controller``
    (``controller.pem``), only ``tls/`` endpoints, ``user``/``password`` for the world's (or the
    router's) password check, and a default-deny ACL in which only ``world`` (by default its
    certificate's Common Name) may publish images, camera info, robot state, throw events and ground
    truth, answer camera-info queries and declare the world's liveliness token.

    Through a router pass ``world=ROUTER``: the router enforces who publishes what.
    """
    return _with_acl(
        certs_dir,
        "controller",
        {"world": world} if acl else None,
        world_ids=world_ids,
        mode=mode,
        listen=listen,
        connect=connect,
        user=user,
        password=password,
        dictionary_file=dictionary_file,
        verify_name_on_connect=verify_name_on_connect,
    )


def router_config(
    certs_dir: Path,
    *,
    listen: Sequence[str],
    connect: Sequence[str] = (),
    world_ids: Sequence[str] = ("lab",),
    dictionary_file: Path | str | None = None,
    world: Principal = WORLD,
    controller: Principal = CONTROLLER,
    observers: Sequence[Principal] = (),
    verify_name_on_connect: bool = True,
) -> dict:
    """A hub router's Zenoh config (``python -m harness router --zenoh-config FILE``): TLS with
    mutual authentication as ``router`` (``router.pem``), passwords checked against
    ``dictionary_file`` if given, and the default-deny ACL with both roles: only ``world`` publishes
    the world's data, only ``controller`` the joint commands, ``observers`` only read."""
    return _with_acl(
        certs_dir,
        "router",
        {"world": world, "controller": controller},
        observers=observers,
        world_ids=world_ids,
        mode="router",
        listen=listen,
        connect=connect,
        dictionary_file=dictionary_file,
        verify_name_on_connect=verify_name_on_connect,
    )


def write_users_file(path: Path, users: Mapping[str, str]) -> Path:
    """Write Zenoh's usrpwd dictionary (one ``user:password`` line each), mode 0600; ``path``."""
    if not users:
        raise ValueError("users: expected at least one user")
    lines = []
    for user, password in users.items():
        check_user(user, "users")
        if not password or "\n" in password:
            raise ValueError(f"password of {user!r}: empty or multi-line")
        lines.append(f"{user}:{password}\n")
    path = Path(path)
    write_private(path, "".join(lines).encode())
    return path


def write_config(path: Path, config: Mapping) -> Path:
    """Write ``config`` as JSON (which is JSON5) for ``--zenoh-config``, mode 0600 (it may hold a
    password); ``path``."""
    path = Path(path)
    write_private(path, (json.dumps(config, indent=2) + "\n").encode())
    return path
