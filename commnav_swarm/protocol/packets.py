"""What robots and the base send each other through the channel proxy: one entry per packet kind, and the
:class:`Packet` itself (the unit the proxy samples, forwards or drops) with the Outbox that carries a node's packets.

Each kind has its message type, its direction and the field that names its robot. Everything else derives from this
table: the kind written in every link decision (``LinkDecision.kind``), the history's kind codes (the order below;
hashed, so append new kinds at the end), the uplink test of the connected set, and the envelope checks that reject
a packet going the wrong way or naming the wrong robot (:meth:`.keys.Keys.envelope_error`).

Adding a packet kind: its message type in :mod:`.messages` (and in ``PacketMessage`` there), and one entry here; a
type in one place but not the other stops the import with an error naming it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

from commnav_swarm.model.channel import BASE_NODE
from commnav_swarm.protocol.messages import (
    Addressed,
    Beacon,
    Control,
    LocalEstimate,
    MapEstimate,
    Measurement,
    Message,
    Outbox,
    PacketMessage,
)
from commnav_swarm.protocol.names import node_robot

Direction = Literal["uplink", "downlink", "broadcast"]
"""uplink: a robot to the base; downlink: the base to a robot; broadcast: a robot to every other robot (``all``)."""


@dataclass(frozen=True, slots=True)
class PacketKind:
    """One kind of packet."""

    kind: str  # short name in link decisions and logs
    message: type[Message]
    direction: Direction
    owner: Literal["author", "addressee"]  # whose robot id the packet's ``robot`` field must be
    description: str


PACKETS: tuple[PacketKind, ...] = (
    PacketKind("meas", Measurement, "uplink", "author", "centralized: a robot's raw measurement for the base"),
    PacketKind("info", LocalEstimate, "uplink", "author", "decentralized: a robot's local posterior for the base"),
    PacketKind("ctrl", Control, "downlink", "addressee", "centralized: the base's control for one robot"),
    PacketKind("beacon", Beacon, "broadcast", "author", "decentralized: a robot's position for its neighbours"),
    PacketKind("map", MapEstimate, "downlink", "addressee", "learned knowledge: the base's map for one robot"),
)

KINDS: tuple[str, ...] = tuple(p.kind for p in PACKETS)
"""Kind names in code order (the history stores a decision's kind as its index here)."""
UPLINK_KINDS: tuple[str, ...] = tuple(p.kind for p in PACKETS if p.direction == "uplink")
"""Kinds whose delivery puts a robot in the base's connected set N_b[k]."""
BY_TYPE: dict[type[Message], PacketKind] = {p.message: p for p in PACKETS}
BY_KIND: dict[str, PacketKind] = {p.kind: p for p in PACKETS}


def kind_of(msg: Message) -> str:
    """The kind of a packet message; KeyError for a type that is not a packet (callers check first)."""
    return BY_TYPE[type(msg)].kind


def _check_table() -> None:
    declared = set(get_args(PacketMessage))
    listed = set(BY_TYPE)
    if declared != listed or len(KINDS) != len(set(KINDS)):
        missing = sorted(t.__name__ for t in declared ^ listed)
        raise TypeError(f"packet table and messages.PacketMessage disagree about {missing} (or a kind repeats)")


_check_table()


@dataclass(slots=True)
class Packet:
    """``msg`` sent by node ``src`` to node ``dst`` (``all`` for a robot beacon); its kind follows from the message
    type (the table above).

    A value: nothing writes to a Packet once made. Not frozen because a frozen dataclass costs three to four times
    as much to build, and the proxy builds one per packet and link every phase (N² beacons a step, decentralized)."""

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
