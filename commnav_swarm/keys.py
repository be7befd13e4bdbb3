"""The key-expression scheme, in one place. All keys live under ``commnav/<swarm>/``.

| key (under commnav/<swarm>/)  | message        | publisher     | subscribers                  |
|-------------------------------|----------------|---------------|------------------------------|
| tick                          | Tick           | world         | robots, channel, base, recorder |
| tx/<src>/<dst>/<kind>         | Measurement, LocalEstimate, Control, Beacon | robots, base | channel |
| rx/<dst>/<src>/<kind>         | (same as tx)   | channel       | the receiving node, recorder |
| link/<src>/<dst>              | LinkDecision   | channel       | recorder                     |
| estimate                      | Estimate       | base          | world, recorder              |
| report/<robot>                | RobotReport    | robot         | world, recorder              |
| done/<node>                   | PhaseDone      | robots, base, channel (lockstep) | channel, base, robots |
| event/<node>                  | NodeEvent      | any node      | recorder, supervisor         |
| claim/<token>                 | query → robot id (JSON) | robot without --id | world (queryable)  |
| alive/<node>                  | liveliness token | every node  | world, channel, base, recorder, supervisor |

Nodes: ``world``, ``channel``, ``base``, ``recorder`` and robots named by their index (``0``, ``1``, ...).
``<kind>`` is ``meas`` (Measurement), ``info`` (LocalEstimate), ``ctrl`` (Control) or ``beacon`` (Beacon, with
``<dst>`` = ``all``: the proxy fans a beacon out to every other live robot, one decision per link).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

from commnav_swarm.messages import (
    Beacon,
    Control,
    Estimate,
    LinkDecision,
    LocalEstimate,
    Measurement,
    Message,
    NodeEvent,
    PhaseDone,
    RobotReport,
    Tick,
)

ROOT = "commnav"
BASE = "base"
WORLD = "world"
CHANNEL = "channel"
RECORDER = "recorder"
BROADCAST = "all"

KIND_TYPES: dict[str, type[Message]] = {
    "meas": Measurement,
    "info": LocalEstimate,
    "ctrl": Control,
    "beacon": Beacon,
}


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

    def tx(self, src: str, dst: str, kind: str) -> str:
        return f"{self.prefix}/tx/{src}/{dst}/{kind}"

    def rx(self, dst: str, src: str, kind: str) -> str:
        return f"{self.prefix}/rx/{dst}/{src}/{kind}"

    def rx_for(self, dst: str) -> str:
        return f"{self.prefix}/rx/{dst}/**"

    @property
    def tx_all(self) -> str:
        return f"{self.prefix}/tx/**"

    def link(self, src: str, dst: str) -> str:
        return f"{self.prefix}/link/{src}/{dst}"

    def report(self, robot: int) -> str:
        return f"{self.prefix}/report/{robot_node(robot)}"

    @property
    def reports(self) -> str:
        return f"{self.prefix}/report/*"

    def done(self, node: str) -> str:
        return f"{self.prefix}/done/{node}"

    @property
    def done_all(self) -> str:
        return f"{self.prefix}/done/*"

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

    def envelope_error(self, key: str, msg: Message, robots: int) -> tuple[str, str] | None:
        """(reason, detail) if ``msg`` cannot have come from the node its key names, or names a robot outside
        0..robots−1; None if the envelope is consistent. Every node and the recorder apply this check."""
        parts = self.relative(key).split("/")
        nodes = (
            [p for p in parts[1:] if p != BROADCAST]
            if parts[0] in ("tx", "rx", "link", "report", "done", "event")
            else []
        )
        robot_field = getattr(msg, "robot", None)
        for node in [*nodes, *([str(robot_field)] if robot_field is not None else [])]:
            if node.isdigit() and int(node) >= robots:
                return "unknown_robot", f"robot {node} is not one of the {robots} robots"
        expected = _sender_of(parts)
        if expected is not None and msg.sender != expected:
            return "sender_mismatch", f"{type(msg).__name__} on {key} from {msg.sender!r}, expected {expected!r}"
        if robot_field is not None:
            # A control names the robot it is for; every other robot field names its author.
            owner = {"tx": parts[2], "rx": parts[1]}.get(parts[0]) if isinstance(msg, Control) else msg.sender
            if owner is not None and str(robot_field) != owner:
                return "sender_mismatch", f"robot {robot_field} in {type(msg).__name__} on {key}"
        return None

    def relative(self, key: str) -> str:
        """The part of ``key`` after ``commnav/<swarm>/``."""
        return key[len(self.prefix) + 1 :] if key.startswith(self.prefix + "/") else key

    def parse_packet(self, key: str) -> tuple[str, str, str, str] | None:
        """('tx'|'rx', a, b, kind) for a tx/rx key, else None."""
        return _parse_packet(self.prefix, key)


@lru_cache(maxsize=65536)
def _parse_packet(prefix: str, key: str) -> tuple[str, str, str, str] | None:
    if not key.startswith(prefix + "/"):
        return None
    parts = key[len(prefix) + 1 :].split("/")
    if len(parts) == 4 and parts[0] in ("tx", "rx"):
        return parts[0], parts[1], parts[2], parts[3]
    return None


_SINGLE: dict[str, type[Message]] = {"tick": Tick, "estimate": Estimate}
_BY_FIRST: dict[tuple[str, int], type[Message]] = {
    ("link", 3): LinkDecision,
    ("report", 2): RobotReport,
    ("event", 2): NodeEvent,
    ("done", 2): PhaseDone,
}


@lru_cache(maxsize=65536)
def _expected_type(prefix: str, key: str) -> type[Message] | None:
    if not key.startswith(prefix + "/"):
        return None
    parts = key[len(prefix) + 1 :].split("/")
    if len(parts) == 1:
        return _SINGLE.get(parts[0])
    if len(parts) == 4 and parts[0] in ("tx", "rx"):
        return KIND_TYPES.get(parts[3])
    return _BY_FIRST.get((parts[0], len(parts)))


def _sender_of(parts: list[str]) -> str | None:
    """The node a key says published it (rx/<dst>/<src>/… carries <src>'s bytes)."""
    head = parts[0]
    if head == "tick":
        return WORLD
    if head == "estimate":
        return BASE
    if head == "link":
        return CHANNEL
    if head == "tx" and len(parts) == 4:
        return parts[1]
    if head == "rx" and len(parts) == 4:
        return parts[2]
    if head in ("report", "done", "event") and len(parts) == 2:
        return parts[1]
    return None
