"""A packet between two communicating nodes: the unit the channel proxy samples, forwards or drops."""

from __future__ import annotations

from dataclasses import dataclass

from commnav_swarm.messages import Message


@dataclass(frozen=True, slots=True)
class Packet:
    """``msg`` sent by node ``src`` to node ``dst`` (``all`` for a robot beacon) as ``kind`` (see keys)."""

    src: str
    dst: str
    kind: str
    msg: Message
