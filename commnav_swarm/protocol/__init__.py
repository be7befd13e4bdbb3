"""The wire protocol in one place: node names, the key space (:mod:`.keyspace`) and the packet kinds
(:mod:`.packets`). Message types themselves are in :mod:`commnav_swarm.messages`; everything else — decoding and
envelope checks, subscriptions, access rules, history codes, the README's key table — derives from these tables."""

from commnav_swarm.protocol.keyspace import KEYS, KeySpec, Reader, readme_table, subscriptions
from commnav_swarm.protocol.packets import KINDS, PACKETS, UPLINK_KINDS, PacketKind, kind_of

__all__ = [
    "KEYS",
    "KINDS",
    "PACKETS",
    "UPLINK_KINDS",
    "KeySpec",
    "PacketKind",
    "Reader",
    "kind_of",
    "readme_table",
    "subscriptions",
]
