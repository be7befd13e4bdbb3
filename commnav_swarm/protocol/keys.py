"""Key expressions of one swarm, and the checks every node applies at its edge. All keys live under
``commnav/<swarm>/``; which type each key carries, who sends it and who reads it is the table in
:mod:`commnav_swarm.protocol.keyspace`, and the packet kinds are :mod:`commnav_swarm.protocol.packets`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

from commnav_swarm.errors import UsageError
from commnav_swarm.protocol import keyspace
from commnav_swarm.protocol.messages import (
    Estimate,
    Inbox,
    LinkBatch,
    LocalEstimate,
    MapEstimate,
    Message,
    NodeEvent,
    Outbox,
    RejectedMessage,
    Relay,
    RobotReport,
    Tick,
    decode,
)
from commnav_swarm.protocol.names import (  # re-exported: the rest of the package names nodes through this module
    BASE,
    BROADCAST,
    CHANNEL,
    DEFAULT_SWARM,
    RECORDER,
    ROOT,
    SUPERVISOR,
    WORLD,
    node_robot,
    robot_node,
    swarm_name_error,
)
from commnav_swarm.protocol.packets import BY_KIND, BY_TYPE

__all__ = [
    "BASE",
    "BROADCAST",
    "CHANNEL",
    "RECORDER",
    "ROOT",
    "SUPERVISOR",
    "WORLD",
    "Keys",
    "node_robot",
    "robot_node",
]


@dataclass(frozen=True)
class Keys:
    """Key expressions of one swarm (several swarms can share a router under different names)."""

    swarm: str = DEFAULT_SWARM
    prefix: str = field(init=False)

    def __post_init__(self) -> None:
        problem = swarm_name_error(self.swarm)
        if problem is not None:
            raise UsageError(f"--swarm {problem}")
        object.__setattr__(self, "prefix", f"{ROOT}/{self.swarm}")

    @property
    def everything(self) -> str:
        return f"{self.prefix}/**"

    @property
    def tick(self) -> str:
        return f"{self.prefix}/tick"

    @property
    def estimate(self) -> str:
        return f"{self.prefix}/estimate"

    @property
    def map(self) -> str:
        return f"{self.prefix}/map"

    def tx(self, src: str) -> str:
        return f"{self.prefix}/tx/{src}"

    def rx(self, dst: str) -> str:
        return f"{self.prefix}/rx/{dst}"

    @property
    def tx_all(self) -> str:
        return f"{self.prefix}/tx/*"

    @property
    def links(self) -> str:
        return f"{self.prefix}/links"

    def report(self, robot: int) -> str:
        return f"{self.prefix}/report/{robot_node(robot)}"

    @property
    def reports(self) -> str:
        return f"{self.prefix}/report/*"

    def claim(self, token: str) -> str:
        return f"{self.prefix}/claim/{token}"

    @property
    def claim_all(self) -> str:
        return f"{self.prefix}/claim/*"

    def event(self, node: str) -> str:
        return f"{self.prefix}/event/{node}"

    def alive(self, node: str) -> str:
        return f"{self.prefix}/alive/{node}"

    @property
    def alive_all(self) -> str:
        return f"{self.prefix}/alive/*"

    @property
    def supervisor(self) -> str:
        """The liveliness token of the ``commnav up`` that runs this swarm."""
        return f"{self.prefix}/supervisor"

    def expected_type(self, key: str) -> type[Message] | None:
        """The one message type a key carries, or None for a key outside the scheme."""
        return key_facts(self.prefix, key).message

    def accept(self, key: str, payload: bytes, robots: int) -> Message:
        """The message in ``payload`` if it is a valid message of ``key``'s one type whose envelope is consistent
        (:meth:`envelope_error`); otherwise raises RejectedMessage naming the reason. The one edge check of every
        node, the recorder and the live view."""
        facts = key_facts(self.prefix, key)
        if facts.message is None:
            raise RejectedMessage("unknown_key", f"no message type is defined for this key ({len(payload)} bytes)")
        msg = decode(payload, facts.message)
        problem = _envelope_error(facts, key, msg, robots)
        if problem is not None:
            raise RejectedMessage(*problem)
        return msg

    def envelope_error(self, key: str, msg: Message, robots: int) -> tuple[str, str] | None:
        """(reason, detail) if ``msg`` cannot have come from the node its key names, names a robot outside
        0..robots−1, carries a packet its author may not send (the direction and owner of its kind in the packet
        table), a link decision of an unknown kind, or an information matrix that is not positive definite; None if
        consistent. Every node and the recorder apply this check, to the message and to every packet it carries."""
        return _envelope_error(key_facts(self.prefix, key), key, msg, robots)

    def relative(self, key: str) -> str:
        """The part of ``key`` after ``commnav/<swarm>/``."""
        return key_facts(self.prefix, key).relative


@dataclass(frozen=True, slots=True)
class KeyFacts:
    """What the edge check needs to know of one concrete key, worked out once per key (:func:`key_facts`): the
    check of a message then costs a few comparisons besides the ones its type's fields need."""

    relative: str  # the key below ``commnav/<swarm>/``
    head: str  # its family (``tick``, ``tx``, ...)
    message: type[Message] | None  # the one type it carries (None: outside the scheme, or no messages)
    sender: str | None  # the node every message on it must come from (None: any)
    chunk: str | None  # the variable chunk (``3`` of ``rx/3``), None for a fixed key
    key_robot: int | None  # the robot id the variable chunk names, if it names one


@lru_cache(maxsize=65536)
def key_facts(prefix: str, key: str) -> KeyFacts:
    """The facts of ``key`` in the swarm under ``prefix`` (cached: a swarm has a few keys per node)."""
    inside = key.startswith(prefix + "/")
    relative = key[len(prefix) + 1 :] if inside else key
    parts = relative.split("/")
    chunk = parts[1] if len(parts) == 2 else None
    spec = keyspace.spec_of(relative)
    return KeyFacts(
        relative=relative,
        head=parts[0],
        message=spec.message if spec is not None and inside else None,
        sender=keyspace.sender_of(relative),
        chunk=chunk,
        key_robot=int(chunk) if chunk is not None and chunk.isdigit() else None,
    )


Problem = tuple[str, str] | None


def _envelope_error(facts: KeyFacts, key: str, msg: Message, robots: int) -> Problem:
    """:meth:`Keys.envelope_error` with the key's facts at hand; the checks of the message's own fields are its
    type's entry of :data:`_FIELD_CHECKS` (a type without robot ids or packets has none)."""
    expected = facts.sender
    if expected is not None and msg.sender != expected:
        return "sender_mismatch", f"{type(msg).__name__} on {key} from {msg.sender!r}, expected {expected!r}"
    if facts.key_robot is not None and facts.key_robot >= robots:
        return _first_unknown_robot([facts.key_robot], robots)
    check = _FIELD_CHECKS.get(type(msg), _robot_ids_in_range)
    return None if check is None else check(facts, msg, robots)


def _packets_error(facts: KeyFacts, box: Outbox | Inbox, robots: int) -> Problem:
    """The first packet of an Outbox or Inbox that is not consistent with its envelope (:func:`_packet_error`)."""
    if not box.packets:
        return None
    outgoing = type(box) is Outbox
    for packet in box.packets:
        problem = _packet_error(box, outgoing, packet.peer, packet.msg, facts.chunk, robots)
        if problem is not None:
            return problem
    return None


def _packet_error(
    envelope: Outbox | Inbox, outgoing: bool, peer: str, inner: Message, chunk: str | None, robots: int
) -> Problem:
    author, addressee = (envelope.sender, peer) if outgoing else (peer, chunk or "")
    if inner.step != envelope.step:
        return "step_mismatch", f"a step-{inner.step} packet in a step-{envelope.step} {type(envelope).__name__}"
    if inner.sender != author:
        return "sender_mismatch", f"a packet from {inner.sender!r} in the {type(envelope).__name__} of {author}"
    spec = BY_TYPE.get(type(inner))
    if spec is None:
        return "unknown_kind", f"a {type(inner).__name__} is not a packet kind"
    if not _direction_ok(spec.direction, author, addressee, outgoing):
        return "wrong_direction", f"a {spec.kind} packet from {author} to {addressee}"
    owner = author if spec.owner == "author" else addressee
    if str(getattr(inner, "robot", owner)) != owner:
        return "sender_mismatch", f"robot {getattr(inner, 'robot', '?')} in a {spec.kind} packet of {owner}"
    if type(inner) is LocalEstimate and not _positive_definite(inner.Y):
        return "invalid", "an information matrix Y that is not symmetric positive definite"
    if type(inner) is MapEstimate:
        problem = _map_error(inner)
        if problem is not None:
            return problem
    if peer.isdigit() and int(peer) >= robots:
        return _first_unknown_robot([int(peer)], robots)
    return None


def _direction_ok(direction: str, author: str, addressee: str, outgoing: bool) -> bool:
    """Does a packet from ``author`` to ``addressee`` go the way its kind goes? (An Inbox's addressee is the node
    the inbox is for; a fanned-out beacon arrives addressed to one robot.)"""
    from_base = author == BASE
    if direction == "downlink":
        return from_base and addressee.isdigit()
    if from_base:
        return False
    if direction == "uplink":
        return addressee == BASE
    return addressee == BROADCAST if outgoing else addressee.isdigit()


ROBOT_FIELDS = ("neighbours", "connected", "robots")
"""The fields of a message that hold robot ids, besides ``robot``."""


def _robot_ids_in_range(_facts: KeyFacts, msg: Message, robots: int) -> Problem:
    """The rejection of the first robot id a message names (its robot, its neighbours, the connected set, the
    roster) that is not one of ``robots``; None if every one is. The ids are integers (their types say so), so they are
    compared as they are."""
    robot = getattr(msg, "robot", None)
    ids = [] if robot is None else [robot]
    for name in ROBOT_FIELDS:
        ids.extend(getattr(msg, name, ()))
    return _first_unknown_robot(ids, robots)


def _in_range(ids: tuple[int, ...], robots: int) -> bool:
    """Are all of ``ids`` robots of the swarm? (One C-level ``max``: the ids are validated non-negative ints.)"""
    return not ids or max(ids) < robots


def _tick_error(facts: KeyFacts, msg: Tick, robots: int) -> Problem:
    """The roster in range, and the target of the next step there: the robots sense step k+1 from tick k (a tick
    without it comes from a world of an earlier version; recordings of one still read, they are not checked)."""
    if msg.next_target_m is None:
        return "invalid", f"tick {msg.step} carries no next_target_m (a world of an earlier version)"
    return None if _in_range(msg.robots, robots) else _robot_ids_in_range(facts, msg, robots)


def _estimate_error(facts: KeyFacts, msg: Estimate, robots: int) -> Problem:
    return None if _in_range(msg.connected, robots) else _robot_ids_in_range(facts, msg, robots)


def _report_error(facts: KeyFacts, msg: RobotReport, robots: int) -> Problem:
    if msg.robot >= robots or not _in_range(msg.neighbours, robots):
        return _robot_ids_in_range(facts, msg, robots)
    if str(msg.robot) != msg.sender:
        return "sender_mismatch", f"report of robot {msg.robot} from {msg.sender!r}"
    return None


def _links_error(_facts: KeyFacts, msg: LinkBatch, _robots: int) -> Problem:
    unknown = sorted({d.kind for d in msg.decisions} - set(BY_KIND))
    return ("unknown_kind", f"link decisions of kind {unknown[0]!r}") if unknown else None


def _map_message_error(facts: KeyFacts, msg: MapEstimate, robots: int) -> Problem:
    if msg.robot is not None and msg.robot >= robots:
        return _robot_ids_in_range(facts, msg, robots)
    return _map_error(msg)


_FIELD_CHECKS: dict[type[Message], Callable[[KeyFacts, Any, int], Problem] | None] = {
    Tick: _tick_error,
    Outbox: lambda facts, msg, robots: _packets_error(facts, msg, robots),
    Inbox: lambda facts, msg, robots: _packets_error(facts, msg, robots),
    LinkBatch: _links_error,
    Estimate: _estimate_error,
    MapEstimate: _map_message_error,
    RobotReport: _report_error,
    NodeEvent: None,
    Relay: None,
}
"""The checks of each top-level message type's own fields (robot ids, packets, link kinds, map columns); a type
that names no robot and carries no packet has None, and a type not listed gets the generic robot-id check."""


def _map_error(msg: MapEstimate) -> tuple[str, str] | None:
    """A map message whose sample columns differ in length cannot be predicted from."""
    lengths = {len(msg.samples_m), len(msg.residual_db), len(msg.counts)}
    if len(lengths) > 1:
        return (
            "invalid",
            f"a map with {len(msg.samples_m)} samples, {len(msg.residual_db)} residuals, {len(msg.counts)} counts",
        )
    return None


def _positive_definite(Y: tuple[tuple[float, float], tuple[float, float]]) -> bool:
    (a, b), (c, d) = Y
    return b == c and a > 0.0 and a * d - b * c > 1e-12 * max(a * d, 1e-300)


def _first_unknown_robot(ids: list[int], robots: int) -> tuple[str, str] | None:
    """The one ``unknown_robot`` rejection: the first id that is not below ``robots``, or None."""
    unknown = next((j for j in ids if j >= robots), None)
    return None if unknown is None else ("unknown_robot", f"robot {unknown} is not one of the {robots} robots")
