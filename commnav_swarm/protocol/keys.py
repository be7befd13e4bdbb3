"""Key expressions of one swarm, and the checks every node applies at its edge. All keys live under
``commnav/<swarm>/``; which type each key carries, who sends it and who reads it is the table in
:mod:`commnav_swarm.protocol.keyspace`, and the packet kinds are :mod:`commnav_swarm.protocol.packets`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

from commnav_swarm.errors import UsageError
from commnav_swarm.protocol import keyspace
from commnav_swarm.protocol.messages import (
    Inbox,
    LinkBatch,
    LocalEstimate,
    MapEstimate,
    Message,
    Outbox,
    RejectedMessage,
    RobotReport,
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
        return _expected_type(self.prefix, key)

    def accept(self, key: str, payload: bytes, robots: int) -> Message:
        """The message in ``payload`` if it is a valid message of ``key``'s one type whose envelope is consistent
        (:meth:`envelope_error`); otherwise raises RejectedMessage naming the reason. The one edge check of every
        node, the recorder and the live view."""
        expected = self.expected_type(key)
        if expected is None:
            raise RejectedMessage("unknown_key", f"no message type is defined for this key ({len(payload)} bytes)")
        msg = decode(payload, expected)
        problem = self.envelope_error(key, msg, robots)
        if problem is not None:
            raise RejectedMessage(*problem)
        return msg

    def envelope_error(self, key: str, msg: Message, robots: int) -> tuple[str, str] | None:
        """(reason, detail) if ``msg`` cannot have come from the node its key names, names a robot outside
        0..robots−1, carries a packet its author may not send (the direction and owner of its kind in the packet
        table), a link decision of an unknown kind, or an information matrix that is not positive definite; None if
        consistent. Every node and the recorder apply this check, to the message and to every packet it carries."""
        relative = self.relative(key)
        parts = relative.split("/")
        expected = keyspace.sender_of(relative)
        if expected is not None and msg.sender != expected:
            return "sender_mismatch", f"{type(msg).__name__} on {key} from {msg.sender!r}, expected {expected!r}"
        problem = _robots_in_range([parts[1]] if len(parts) == 2 else [], robots) or _robot_ids_in_range(msg, robots)
        if problem is not None:
            return problem
        if isinstance(msg, Outbox | Inbox):
            for packet in msg.packets:
                problem = self._packet_error(msg, packet.peer, packet.msg, parts, robots)
                if problem is not None:
                    return problem
        elif isinstance(msg, LinkBatch):
            unknown = sorted({d.kind for d in msg.decisions} - set(BY_KIND))
            if unknown:
                return "unknown_kind", f"link decisions of kind {unknown[0]!r}"
        elif isinstance(msg, RobotReport) and str(msg.robot) != msg.sender:
            return "sender_mismatch", f"report of robot {msg.robot} from {msg.sender!r}"
        elif isinstance(msg, MapEstimate):
            return _map_error(msg)
        return None

    @staticmethod
    def _packet_error(
        envelope: Outbox | Inbox, peer: str, inner: Message, parts: list[str], robots: int
    ) -> tuple[str, str] | None:
        outgoing = isinstance(envelope, Outbox)
        author, addressee = (envelope.sender, peer) if outgoing else (peer, parts[1])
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
        if isinstance(inner, LocalEstimate) and not _positive_definite(inner.Y):
            return "invalid", "an information matrix Y that is not symmetric positive definite"
        if isinstance(inner, MapEstimate) and _map_error(inner) is not None:
            return _map_error(inner)
        return _robots_in_range([peer], robots)

    def relative(self, key: str) -> str:
        """The part of ``key`` after ``commnav/<swarm>/``."""
        return key[len(self.prefix) + 1 :] if key.startswith(self.prefix + "/") else key


@lru_cache(maxsize=65536)
def _expected_type(prefix: str, key: str) -> type[Message] | None:
    if not key.startswith(prefix + "/"):
        return None
    spec = keyspace.spec_of(key[len(prefix) + 1 :])
    return spec.message if spec is not None else None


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


def _robot_ids_in_range(msg: Message, robots: int) -> tuple[str, str] | None:
    """The rejection of the first robot id a message names (its robot, its neighbours, the connected set, the
    roster) that is not one of ``robots``; None if every one is. The ids are integers (their types say so), so they are
    compared as they are."""
    robot = getattr(msg, "robot", None)
    ids = [] if robot is None else [robot]
    for name in ROBOT_FIELDS:
        ids.extend(getattr(msg, name, ()))
    return _first_unknown_robot(ids, robots)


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


def _robots_in_range(nodes: list[str], robots: int) -> tuple[str, str] | None:
    """The rejection of the first robot among node names (a key's or a packet's peer) that is not one of ``robots``."""
    return _first_unknown_robot([int(node) for node in nodes if node.isdigit()], robots)


def _first_unknown_robot(ids: list[int], robots: int) -> tuple[str, str] | None:
    """The one ``unknown_robot`` rejection: the first id that is not below ``robots``, or None."""
    unknown = next((j for j in ids if j >= robots), None)
    return None if unknown is None else ("unknown_robot", f"robot {unknown} is not one of the {robots} robots")
