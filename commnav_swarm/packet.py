"""A packet between two communicating nodes — the unit the channel proxy samples, forwards or drops — and the
Outbox that carries a node's packets of one phase over the bus."""

from __future__ import annotations

from dataclasses import dataclass

from commnav_swarm.messages import Addressed, Message, Outbox


@dataclass(frozen=True, slots=True)
class Packet:
    """``msg`` sent by node ``src`` to node ``dst`` (``all`` for a robot beacon) as ``kind`` (see keys)."""

    src: str
    dst: str
    kind: str
    msg: Message


def outbox(step: int, sender: str, phase: str, packets: list[Packet]) -> Outbox:
    """The Outbox a node publishes on ``tx/<sender>`` for one phase (empty is a valid "nothing to send")."""
    return Outbox(
        step=step, sender=sender, phase=phase, packets=tuple(Addressed(peer=p.dst, msg=p.msg) for p in packets)
    )
