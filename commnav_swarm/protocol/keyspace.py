"""The key space of a swarm: one entry per key family, with its message type, who publishes it, who reads it.

Everything about keys derives from :data:`KEYS`: which type a key carries and which node must have sent it (the edge
checks of :class:`commnav_swarm.protocol.keys.Keys`), each node's subscriptions (:func:`subscriptions`), the security
profile's per-identity rules (:mod:`commnav_swarm.launch.security`), and the key table of the README
(:func:`readme_table`; a test fails when the README and this table disagree).

A pattern's last chunk may be a variable in angle brackets. For ``tx/<src>``, ``report/<robot>``, ``event/<node>`` and
``alive/<node>`` it names the publishing node (``sender=None``); ``rx/<dst>`` is published by the channel proxy and
names its receiver. A reader is a role and which keys of the family it reads: ``*`` all of them, ``self`` the one
naming the reader, or one fixed node (``event/world``).

The recorder subscribes to the families it reads like any node; the per-robot families (outboxes, inboxes, reports)
reach it relayed instead (``relayed_by``): the node that reads or publishes all of them anyway (the proxy, the world)
hands the recorder every sample of the step, byte for byte, in one ``log/<node>`` message, which saves the swarm
about three deliveries per robot and step.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

from commnav_swarm.protocol.messages import (
    Estimate,
    Inbox,
    LinkBatch,
    MapEstimate,
    Message,
    NodeEvent,
    Outbox,
    Relay,
    RobotReport,
    Tick,
)
from commnav_swarm.protocol.names import BASE, CHANNEL, RECORDER, ROBOT, SUPERVISOR, WORLD

NODE_ROLES = (WORLD, CHANNEL, BASE, ROBOT, RECORDER)
"""Roles that run as nodes of the swarm (every one publishes events and holds a liveliness token)."""


@dataclass(frozen=True, slots=True)
class Reader:
    role: str
    which: str = "*"  # "*", "self", or a fixed node name


@dataclass(frozen=True, slots=True)
class KeySpec:
    """One key family."""

    pattern: str
    transport: Literal["put", "query", "token"]
    message: type[Message] | None  # None for claim queries and liveliness tokens
    publishers: tuple[str, ...]  # roles
    readers: tuple[Reader, ...]
    sender: str | None = None  # the node that sends every key of the family, or None: the variable chunk names it
    relayed_by: str | None = None  # the role that relays this family to the recorder (in ``log/<node>``)
    note: str = ""  # what the README says instead of the message type (queries, tokens)
    publisher_note: str = ""  # what the README says about the publishers, where the roles alone would not say it

    @property
    def head(self) -> str:
        return self.pattern.split("/", 1)[0]

    @property
    def variable(self) -> bool:
        return "/" in self.pattern


def _readers(*roles: str, which: str = "*") -> tuple[Reader, ...]:
    return tuple(Reader(r, which) for r in roles)


KEYS: tuple[KeySpec, ...] = (
    KeySpec("tick", "put", Tick, (WORLD,), _readers(ROBOT, CHANNEL, BASE, RECORDER, SUPERVISOR), sender=WORLD),
    KeySpec("tx/<src>", "put", Outbox, (ROBOT, BASE), _readers(CHANNEL), relayed_by=CHANNEL),
    KeySpec(
        "rx/<dst>",
        "put",
        Inbox,
        (CHANNEL,),
        _readers(BASE, ROBOT, which="self"),
        sender=CHANNEL,
        relayed_by=CHANNEL,
    ),
    KeySpec("links", "put", LinkBatch, (CHANNEL,), _readers(RECORDER, SUPERVISOR), sender=CHANNEL),
    KeySpec("estimate", "put", Estimate, (BASE,), _readers(RECORDER, SUPERVISOR), sender=BASE),
    KeySpec("map", "put", MapEstimate, (BASE,), _readers(RECORDER), sender=BASE),
    KeySpec("report/<robot>", "put", RobotReport, (ROBOT,), _readers(WORLD, SUPERVISOR), relayed_by=WORLD),
    KeySpec(
        "event/<node>",
        "put",
        NodeEvent,
        NODE_ROLES,
        (*_readers(RECORDER, SUPERVISOR), *_readers(ROBOT, CHANNEL, BASE, which=WORLD)),
    ),
    KeySpec("log/<node>", "put", Relay, (CHANNEL, WORLD), _readers(RECORDER)),
    KeySpec(
        "claim/<token>",
        "query",
        None,
        (ROBOT,),
        _readers(WORLD),
        note='query → `{"robot": j}`',
        publisher_note="robots started without `--id`",
    ),
    KeySpec(
        "alive/<node>",
        "token",
        None,
        NODE_ROLES,
        _readers(WORLD, CHANNEL, RECORDER, SUPERVISOR),
        note="liveliness token",
    ),
    KeySpec(
        "supervisor",
        "token",
        None,
        (SUPERVISOR,),
        _readers(SUPERVISOR),
        note="liveliness token (while it or any `alive/*` is up, `up --connect` refuses this swarm name)",
        publisher_note="`commnav up`",
    ),
)

_BY_HEAD: dict[tuple[str, bool], KeySpec] = {(k.head, k.variable): k for k in KEYS}


@lru_cache(maxsize=4096)
def spec_of(relative_key: str) -> KeySpec | None:
    """The family of a key relative to ``commnav/<swarm>/`` (``tick``, ``tx/3``), or None outside the scheme (cached:
    nodes ask it for every input they file)."""
    parts = relative_key.split("/")
    if len(parts) > 2 or not all(parts):
        return None
    return _BY_HEAD.get((parts[0], len(parts) == 2))


def sender_of(relative_key: str) -> str | None:
    """The node a message on this key must come from (None for keys without messages or outside the scheme)."""
    spec = spec_of(relative_key)
    if spec is None or spec.message is None:
        return None
    return spec.sender if spec.sender is not None else relative_key.split("/", 1)[1]


def _instance(spec: KeySpec, which: str, name: str) -> str:
    if not spec.variable:
        return spec.pattern
    chunk = {"*": "*", "self": name}.get(which, which)
    return f"{spec.head}/{chunk}"


def reading(pattern: str, role: str, name: str) -> str:
    """The key (relative pattern) through which a node of ``role`` named ``name`` reads the family ``pattern``
    (``tx/<src>`` → ``tx/*`` for the proxy; ``rx/<dst>`` → ``rx/3`` for robot 3)."""
    spec = next(s for s in KEYS if s.pattern == pattern)
    reader = next(r for r in spec.readers if r.role == role)
    return _instance(spec, reader.which, name)


def subscriptions(role: str, name: str) -> list[str]:
    """The message keys (relative patterns) a node of ``role`` named ``name`` subscribes to."""
    return [
        _instance(spec, reader.which, name)
        for spec in KEYS
        if spec.transport == "put"
        for reader in spec.readers
        if reader.role == role
    ]


@lru_cache(maxsize=16)
def relayed_by(role: str) -> tuple[str, ...]:
    """The key families (heads: ``tx``, ``rx``, ``report``) a node of ``role`` relays to the recorder."""
    return tuple(spec.head for spec in KEYS if spec.relayed_by == role)


def publications(role: str, name: str) -> list[str]:
    """The message keys (relative patterns) a node of ``role`` named ``name`` may put."""
    out = []
    for spec in KEYS:
        if spec.transport == "put" and role in spec.publishers:
            out.append(_instance(spec, "*" if spec.sender is not None else "self", name))
    return out


def token_watchers() -> tuple[str, ...]:
    """Roles that watch the liveliness tokens of the swarm."""
    return tuple(r.role for spec in KEYS if spec.transport == "token" for r in spec.readers)


def query_servers() -> dict[str, str]:
    """Query key family (relative pattern with ``*``) → the role that answers it."""
    return {f"{spec.head}/*": r.role for spec in KEYS if spec.transport == "query" for r in spec.readers}


def _role_list(roles: tuple[str, ...]) -> str:
    if set(roles) >= set(NODE_ROLES):
        return "every node"
    return ", ".join("robots" if r == ROBOT else r for r in roles)


def readme_table() -> str:
    """The README's key table (markdown), generated from :data:`KEYS`."""
    rows = ["| key | message type | publisher | subscribers |", "|---|---|---|---|"]
    for spec in KEYS:
        kind = spec.note or spec.message.__name__  # type: ignore[union-attr]
        groups: dict[str, list[str]] = {}
        for r in spec.readers:
            groups.setdefault(r.which, []).append(r.role)
        readers = []
        for which, roles in groups.items():
            text = _role_list(tuple(roles))
            if which == "self":
                text = f"the node `<{spec.pattern.split('<', 1)[1]}` ({text})"
            elif which != "*":
                text = f"{text} (`{spec.head}/{which}`)"
            readers.append(text)
        if spec.relayed_by is not None:
            readers.append(f"recorder (relayed by {spec.relayed_by} in `log/{spec.relayed_by}`)")
        publishers = spec.publisher_note or _role_list(spec.publishers)
        rows.append(f"| `{spec.pattern}` | {kind} | {publishers} | {'; '.join(readers)} |")
    return "\n".join(rows)
