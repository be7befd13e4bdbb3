"""The key-expression scheme, in one place. All keys live under ``commnav/<swarm>/``.

| key (under commnav/<swarm>/)  | message        | publisher     | subscribers                  |
|-------------------------------|----------------|---------------|------------------------------|
| tick                          | Tick           | world         | robots, channel, base, recorder |
| tx/<src>                      | Outbox         | robots, base  | channel                      |
| rx/<dst>                      | Inbox          | channel       | the node <dst>, recorder     |
| links                         | LinkBatch      | channel       | recorder                     |
| estimate                      | Estimate       | base          | recorder, supervisor         |
| report/<robot>                | RobotReport    | robot         | world, recorder              |
| event/<node>                  | NodeEvent      | any node      | recorder, supervisor         |
| claim/<token>                 | query → robot id (JSON) | robot without --id | world (queryable)  |
| alive/<node>                  | liveliness token | every node  | world, channel, recorder     |

Nodes: ``world``, ``channel``, ``base``, ``recorder`` and robots named by their index (``0``, ``1``, ...). A packet's
kind follows from its message type: ``meas`` (Measurement), ``info`` (LocalEstimate), ``ctrl`` (Control), ``beacon``
(Beacon, addressed to ``all``: the proxy fans it out to every other live robot, one decision per link).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

from commnav_swarm.messages import (
    KIND_OF,
    Control,
    Estimate,
    Inbox,
    LinkBatch,
    LocalEstimate,
    Message,
    NodeEvent,
    Outbox,
    RejectedMessage,
    RobotReport,
    Tick,
    decode,
)

ROOT = "commnav"
BASE = "base"
WORLD = "world"
CHANNEL = "channel"
RECORDER = "recorder"
BROADCAST = "all"


def robot_node(robot: int) -> str:
    """Node name of robot ``robot`` (its index as text)."""
    return str(robot)


def node_robot(node: str) -> int | None:
    """The robot index of a node name, or None for world/channel/base/recorder."""
    return int(node) if node.isdigit() else None


@dataclass(frozen=True)
class Keys:
    """Key expressions of one swarm (several swarms can share a router under different names)."""

    swarm: str = "default"
    prefix: str = field(init=False)

    def __post_init__(self) -> None:
        if not self.swarm or any(c in self.swarm for c in "/*?#$ "):
            raise ValueError(f"swarm name {self.swarm!r} must be one non-empty key chunk without wildcards")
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
        0..robots−1, carries a packet its author may not send (meas/info go to the base, beacons to all robots,
        controls come from the base), or an information matrix that is not positive definite; None if consistent.
        Every node and the recorder apply this check, to the message and to every packet it carries."""
        parts = self.relative(key).split("/")
        expected = _sender_of(parts)
        if expected is not None and msg.sender != expected:
            return "sender_mismatch", f"{type(msg).__name__} on {key} from {msg.sender!r}, expected {expected!r}"
        named = [parts[1]] if parts[0] in ("tx", "rx", "report", "event") and len(parts) == 2 else []
        problem = _robots_in_range([*named, *_robot_fields(msg)], robots)
        if problem is not None:
            return problem
        if isinstance(msg, Outbox | Inbox):
            for packet in msg.packets:
                problem = self._packet_error(msg, packet.peer, packet.msg, parts, robots)
                if problem is not None:
                    return problem
        elif isinstance(msg, RobotReport) and str(msg.robot) != msg.sender:
            return "sender_mismatch", f"report of robot {msg.robot} from {msg.sender!r}"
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
        kind = KIND_OF[type(inner)]
        allowed = {"meas": (False, BASE), "info": (False, BASE), "beacon": (False, BROADCAST), "ctrl": (True, None)}
        from_base, to = allowed[kind]
        if (
            (author == BASE) != from_base
            or (to is not None and outgoing and addressee != to)
            or (to == BASE and not outgoing and addressee != BASE)
        ):
            return "wrong_direction", f"a {kind} packet from {author} to {addressee}"
        owner = addressee if isinstance(inner, Control) else author
        if str(inner.robot) != owner:
            return "sender_mismatch", f"robot {inner.robot} in a {kind} packet of {owner}"
        if isinstance(inner, LocalEstimate) and not _positive_definite(inner.Y):
            return "invalid", "an information matrix Y that is not symmetric positive definite"
        return _robots_in_range([peer], robots)

    def relative(self, key: str) -> str:
        """The part of ``key`` after ``commnav/<swarm>/``."""
        return key[len(self.prefix) + 1 :] if key.startswith(self.prefix + "/") else key


_SINGLE: dict[str, type[Message]] = {"tick": Tick, "estimate": Estimate, "links": LinkBatch}
_BY_FIRST: dict[tuple[str, int], type[Message]] = {
    ("tx", 2): Outbox,
    ("rx", 2): Inbox,
    ("report", 2): RobotReport,
    ("event", 2): NodeEvent,
}


@lru_cache(maxsize=65536)
def _expected_type(prefix: str, key: str) -> type[Message] | None:
    if not key.startswith(prefix + "/"):
        return None
    parts = key[len(prefix) + 1 :].split("/")
    if len(parts) == 1:
        return _SINGLE.get(parts[0])
    return _BY_FIRST.get((parts[0], len(parts)))


def _sender_of(parts: list[str]) -> str | None:
    """The node a key says published it."""
    head = parts[0]
    if head == "tick":
        return WORLD
    if head == "estimate":
        return BASE
    if head in ("links", "rx"):
        return CHANNEL
    if head in ("tx", "report", "event") and len(parts) == 2:
        return parts[1]
    return None


def _robot_fields(msg: Message) -> list[str]:
    """Every robot id a message names (its robot, its neighbours, the connected set, the roster)."""
    ids = [getattr(msg, "robot", None)]
    for name in ("neighbours", "connected", "robots"):
        ids.extend(getattr(msg, name, ()))
    return [str(j) for j in ids if j is not None]


def _positive_definite(Y: tuple[tuple[float, float], tuple[float, float]]) -> bool:
    (a, b), (c, d) = Y
    return b == c and a > 0.0 and a * d - b * c > 1e-12 * max(a * d, 1e-300)


def _robots_in_range(nodes: list[str], robots: int) -> tuple[str, str] | None:
    for node in nodes:
        if node.isdigit() and int(node) >= robots:
            return "unknown_robot", f"robot {node} is not one of the {robots} robots"
    return None
