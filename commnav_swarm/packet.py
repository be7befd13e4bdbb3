"""A packet between two communicating nodes — the unit the channel proxy samples, forwards or drops — and the
Outbox that carries a node's packets of one phase over the bus."""

from __future__ import annotations

from dataclasses import dataclass

from commnav_swarm.messages import Addressed, Message, Outbox
from commnav_swarm.model.channel import BASE_NODE
from commnav_swarm.protocol.names import node_robot
from commnav_swarm.protocol.packets import kind_of


@dataclass(frozen=True, slots=True)
class Packet:
    """``msg`` sent by node ``src`` to node ``dst`` (``all`` for a robot beacon); its kind follows from the message
    type (:mod:`commnav_swarm.protocol.packets`)."""

    src: str
    dst: str
    msg: Message
    snr_db: float | None = None  # a delivered packet: the SNR its receiver measured [dB]

    @property
    def kind(self) -> str:
        return kind_of(self.msg)


def outbox(step: int, sender: str, phase: str, packets: list[Packet]) -> Outbox:
    """The Outbox a node publishes on ``tx/<sender>`` for one phase (empty is a valid "nothing to send")."""
    return Outbox(
        step=step, sender=sender, phase=phase, packets=tuple(Addressed(peer=p.dst, msg=p.msg) for p in packets)
    )


def node_code(node: str) -> int:
    """A node's id in link keys and link arrays: its robot index, or ``BASE_NODE`` for the base."""
    robot = node_robot(node)
    return BASE_NODE if robot is None else robot
