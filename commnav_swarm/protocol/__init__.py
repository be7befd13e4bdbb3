"""The wire protocol in one place: node names and phase names (:mod:`.names`), the key space (:mod:`.keyspace`) and
the packet kinds (:mod:`.packets`). Message types themselves are in :mod:`commnav_swarm.messages`; everything else —
decoding and envelope checks, subscriptions, access rules, history codes, the README's key table — derives from these
tables.

The tables are loaded on first use (PEP 562): :mod:`commnav_swarm.messages` reads the phase names of :mod:`.names`,
and the key space reads the message types, so importing this package must not import the key space at once."""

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
