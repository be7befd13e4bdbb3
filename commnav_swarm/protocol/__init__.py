"""The wire protocol in one place: node names and phase names (:mod:`.names`), the message types (:mod:`.messages`),
the node event kinds and their details (:mod:`.events`), the key space (:mod:`.keyspace`) and a swarm's keys with the
checks every node applies at its edge (:mod:`.keys`), and the packet kinds with the packet itself (:mod:`.packets`).
Everything else — decoding and envelope checks, subscriptions, access rules, history codes, the README's key table —
derives from these tables. The protocol imports only the models and :mod:`commnav_swarm.errors` (docs/design.md,
*Layers*).

The tables are re-exported here on first use (PEP 562), so importing :mod:`.names` alone (the command line does)
does not load every message type."""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "KEYS": "keyspace",
    "KeySpec": "keyspace",
    "Reader": "keyspace",
    "readme_table": "keyspace",
    "subscriptions": "keyspace",
    "KINDS": "packets",
    "PACKETS": "packets",
    "UPLINK_KINDS": "packets",
    "PacketKind": "packets",
    "kind_of": "packets",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
