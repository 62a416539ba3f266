"""Command-line options to a ``zenoh.Config`` for both processes (precedence and the listening rule in
docs/protocol.md, "Transport"), signals, liveliness and the camera-info queryable."""

from __future__ import annotations

import argparse
import json
import signal
import threading
from collections.abc import Sequence
from pathlib import Path

import zenoh

from protocol import keys
from protocol.codec import encode
from protocol.messages import CameraInfo

__all__ = [
    "CLIENT_CONNECT_TIMEOUT_MS",
    "DEFAULT_ENDPOINT",
    "LINK_LEASE_MS",
    "LOG_LEVELS",
    "MODES",
    "OneLineErrorParser",
    "add_zenoh_arguments",
    "config_from_args",
    "is_alive",
    "serve_camera_infos",
    "stop_on_signals",
    "zenoh_config",
]

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
# A peer that vanishes without closing its link (a cut cable) is declared gone, and its liveliness
# tokens with it, after this lease; Zenoh's default of 10 s is too slow to stop a robot.
LINK_LEASE_MS = 1000
# A client started beside its router (a hub brought up by one script) may be a moment ahead of it;
# Zenoh's default for a client is one attempt, then exit.
CLIENT_CONNECT_TIMEOUT_MS = 15_000
MODES = ("peer", "client", "router")
LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")  # --log-level, matched case-insensitively


class OneLineErrorParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line, ``<prog>: <what is wrong>``, and exit 2
    (argparse's own print the whole usage first, which for these command lines is a screenful)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message}\n")


def _listing(endpoints: list[str] | None, fallback: str) -> str:
    return ", ".join(endpoints) if endpoints else fallback


def add_zenoh_arguments(
    parser: argparse.ArgumentParser,
    *,
    default_listen: list[str] | None = None,
    default_connect: list[str] | None = None,
) -> None:
    """Add ``--mode``, ``--connect``, ``--listen`` and ``--zenoh-config`` to ``parser``.

    The defaults are kept aside rather than as argparse defaults, because ``action="append"``
    would add the user's endpoints to them instead of replacing them.
    """
    group = parser.add_argument_group("zenoh")
    group.add_argument("--mode", choices=MODES, help="Zenoh session mode (default: the config file's, else peer)")
    group.add_argument(
        "--connect",
        action="append",
        metavar="EP",
        help=f"endpoint to connect to, repeatable (default: {_listing(default_connect, 'none')})",
    )
    group.add_argument(
        "--listen",
        action="append",
        metavar="EP",
        help=f"endpoint to listen on, repeatable (default: {_listing(default_listen, 'zenoh default')})",
    )
    group.add_argument("--zenoh-config", metavar="FILE", help="Zenoh JSON5 config file; the options above override it")
    parser.set_defaults(
        zenoh_default_listen=list(default_listen or ()), zenoh_default_connect=list(default_connect or ())
    )


def _insert(config: zenoh.Config, key: str, value: object) -> None:
    try:
        config.insert_json5(key, json.dumps(value))
    except zenoh.ZError as e:
        raise ValueError(f"invalid zenoh setting {key} = {value!r}: {e}") from None


def _unset(config: zenoh.Config, key: str) -> bool:
    """Whether ``key`` still has Zenoh's default, i.e. the config file left it alone."""
    return config.get_json(key) == zenoh.Config().get_json(key)


def zenoh_config(
    *,
    mode: str | None = "peer",
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    config_file: str | Path | None = None,
) -> zenoh.Config:
    """A Zenoh config: ``config_file`` (or an empty config) with the given settings on top.

    ``mode=None`` and an empty ``connect`` keep the file's (or Zenoh's) setting. The session listens
    only on the ``listen`` endpoints, else the file's, else on none: Zenoh's own default (a peer
    listens on every interface) is never used. Multicast scouting is turned off unless the file
    sets it. ValueError for a missing or unparsable file or an invalid mode or endpoint.
    """
    config = _config(mode=mode, connect=connect, listen=listen, config_file=config_file)
    _listen_only_where_asked(config)
    return config


def _listen_only_where_asked(config: zenoh.Config) -> None:
    if _unset(config, "listen/endpoints"):
        _insert(config, "listen/endpoints", [])


def _config(
    *, mode: str | None, connect: Sequence[str], listen: Sequence[str], config_file: str | Path | None
) -> zenoh.Config:
    if config_file is None:
        config = zenoh.Config()
    else:
        try:
            config = zenoh.Config.from_file(str(config_file))
        except zenoh.ZError as e:
            raise ValueError(f"cannot read zenoh config {config_file}: {e}") from None
    if _unset(config, "scouting/multicast/enabled"):
        _insert(config, "scouting/multicast/enabled", False)
    if _unset(config, "transport/link/tx/lease"):
        _insert(config, "transport/link/tx/lease", LINK_LEASE_MS)
    if _unset(config, "connect/timeout_ms"):
        _insert(config, "connect/timeout_ms", {"router": -1, "peer": -1, "client": CLIENT_CONNECT_TIMEOUT_MS})
    if mode is not None:
        if mode not in MODES:
            raise ValueError(f"zenoh mode must be one of {', '.join(MODES)}, got {mode!r}")
        _insert(config, "mode", mode)
    if connect:
        _insert(config, "connect/endpoints", list(connect))
    if listen:
        _insert(config, "listen/endpoints", list(listen))
    return config


def config_from_args(args: argparse.Namespace) -> zenoh.Config:
    """The Zenoh config from options added by ``add_zenoh_arguments``, with the caller's defaults.

    As with ``zenoh_config``, the session listens only where the options, the file or the caller's
    default say (the controller's default: nowhere)."""
    config = _config(
        mode=args.mode,
        connect=args.connect or (),
        listen=args.listen or (),
        config_file=args.zenoh_config,
    )
    # The caller's default endpoints stand in only for a session whose endpoints nobody chose:
    # a world told to connect to a router must not also grab the default listening port.
    chosen = any(
        given is not None or not _unset(config, key)
        for key, given in (("connect/endpoints", args.connect), ("listen/endpoints", args.listen))
    )
    if not chosen:
        if args.zenoh_default_connect:
            _insert(config, "connect/endpoints", args.zenoh_default_connect)
        if args.zenoh_default_listen and json.loads(config.get_json("mode")) != "client":
            _insert(config, "listen/endpoints", args.zenoh_default_listen)
    _listen_only_where_asked(config)
    return config


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM, for a process's main loop to watch (main thread only)."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


def is_alive(session: zenoh.Session, world: str, role: str, *, timeout_s: float = 0.5) -> bool:
    """Whether a process of ``role`` in ``world`` holds its liveliness token now."""
    key = keys.liveliness(world, role)
    return any(reply.ok is not None for reply in session.liveliness().get(key, timeout=timeout_s))


def serve_camera_infos(session: zenoh.Session, world: str, infos: dict[str, CameraInfo]) -> zenoh.Queryable:
    """Answer ``camera/*/info`` queries of ``world`` with ``infos`` (camera id -> CameraInfo).

    The returned queryable is undeclared on leaving its ``with`` block (or by ``undeclare``).
    """
    payloads = {keys.camera_info(world, cam): encode(info) for cam, info in infos.items()}

    def answer(query: zenoh.Query) -> None:
        for key, payload in payloads.items():
            if query.key_expr.intersects(zenoh.KeyExpr(key)):
                query.reply(key, payload)

    return session.declare_queryable(keys.camera_infos(world), answer)
