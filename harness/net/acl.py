"""Who may do what: identities (``Principal``) and Zenoh's ``access_control`` section, default deny
(docs/security.md, docs/harness.md#the-acl)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from protocol import keys

from .pki import CONTROLLER_CN, ROUTER_CN, WORLD_CN

__all__ = ["CONTROLLER", "ROUTER", "WORLD", "Principal", "access_control", "check_user"]


@dataclass(frozen=True)
class Principal:
    """Who a remote session is: its certificate's Common Name and, optionally, its user name.

    ``user`` only counts where the enforcing session checks passwords (has a dictionary file);
    there an ACL subject with both matches only a remote that shows both.
    """

    cn: str
    user: str | None = None

    def __post_init__(self) -> None:
        if not self.cn:
            raise ValueError("Principal.cn: empty")
        if self.user is not None:
            check_user(self.user, "Principal.user")


def check_user(user: object, what: str) -> str:
    """``user`` if it can stand in a ``user:password`` line, else ValueError naming ``what``."""
    if not isinstance(user, str) or not user or ":" in user or any(c.isspace() for c in user):
        raise ValueError(f"{what}: {user!r} is not a user name (non-empty, no ':' or whitespace)")
    return user


WORLD = Principal(WORLD_CN, "world")
CONTROLLER = Principal(CONTROLLER_CN, "controller")
ROUTER = Principal(ROUTER_CN, "router")

# Read rights, for every authenticated role in both directions: declaring interest carries no data.
_READ = ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"]
# What an enforcing session may hand to any authenticated role (egress): data that entered through
# the ingress checks below, or that the enforcing session produced itself.
_DELIVER = ["put", "reply", "declare_queryable", "liveliness_token"]


def _publish_rules(role: str, world_ids: Sequence[str]) -> list[tuple[str, list[str], list[str]]]:
    """(rule id, messages, key_exprs) that only ``role`` may send into an enforcing session."""
    if role == "world":
        data = [
            k
            for w in world_ids
            for k in (
                keys.camera_images(w),
                keys.camera_infos(w),
                keys.robot_state(w),
                keys.throw_event(w),
                keys.truth(w),
                keys.camera_truths(w),
                keys.true_calibrations(w),
                keys.warm_up(w),
            )
        ]
        return [
            ("world-puts", ["put"], data),
            ("world-answers", ["reply", "declare_queryable"], [keys.camera_infos(w) for w in world_ids]),
            ("world-token", ["liveliness_token"], [keys.liveliness(w, keys.ROLE_WORLD) for w in world_ids]),
        ]
    if role == "controller":
        return [
            (
                "controller-puts",
                ["put"],
                [k for w in world_ids for k in (keys.robot_command(w), keys.controller_trace(w))],
            ),
            ("controller-answers", ["reply", "declare_queryable"], [keys.controller_info(w) for w in world_ids]),
            ("controller-token", ["liveliness_token"], [keys.liveliness(w, keys.ROLE_CONTROLLER) for w in world_ids]),
        ]
    raise ValueError(f"role must be 'world' or 'controller', got {role!r}")


def _subject(sid: str, who: Principal, check_users: bool) -> dict:
    subject: dict = {"id": sid, "cert_common_names": [who.cn]}
    if check_users and who.user is not None:
        subject["usernames"] = [who.user]
    return subject


def access_control(
    roles: Mapping[str, Principal],
    *,
    observers: Sequence[Principal] = (),
    world_ids: Sequence[str] = ("lab",),
    check_users: bool = False,
) -> dict:
    """Zenoh's ``access_control`` section, default deny, for the session that enforces it.

    ``roles`` maps ``"world"`` and/or ``"controller"`` to the remote that plays it: that remote
    may publish (ingress) what its role publishes (``_publish_rules``); the roles and
    ``observers`` may read everything under ``catch/<world>/`` (declare subscribers and liveliness
    subscribers, query) and be handed (egress) data, replies, queryables and tokens there. Any
    other remote matches no subject and gets the default: nothing. With ``check_users`` a subject
    is the certificate's Common Name *and* the user name (when the principal has one).
    """
    world_ids = [keys.check_chunk(w, "world id") for w in world_ids]
    if not world_ids:
        raise ValueError("world_ids: expected at least one world id")
    if not roles:
        raise ValueError("roles: expected 'world' and/or 'controller'")
    everything = [keys.everything(w) for w in world_ids]
    subjects = [_subject(role, who, check_users) for role, who in roles.items()]
    subjects += [_subject(f"observer-{i}", who, check_users) for i, who in enumerate(observers)]
    rules = [
        {
            "id": "read",
            "permission": "allow",
            "flows": ["ingress", "egress"],
            "messages": list(_READ),
            "key_exprs": everything,
        },
        {
            "id": "deliver",
            "permission": "allow",
            "flows": ["egress"],
            "messages": list(_DELIVER),
            "key_exprs": everything,
        },
    ]
    policies = [{"id": "authenticated", "rules": ["read", "deliver"], "subjects": [s["id"] for s in subjects]}]
    for role in roles:
        published = _publish_rules(role, world_ids)
        rules += [
            {"id": rid, "permission": "allow", "flows": ["ingress"], "messages": messages, "key_exprs": key_exprs}
            for rid, messages, key_exprs in published
        ]
        policies.append({"id": f"{role}-publishes", "rules": [rid for rid, _, _ in published], "subjects": [role]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}
