"""The key-expression scheme, in one place. All keys live under ``commnav/<swarm>/``.

| key (under commnav/<swarm>/)  | message        | publisher     | subscribers                  |
|-------------------------------|----------------|---------------|------------------------------|
| tick                          | Tick           | world         | robots, channel, base, recorder |
| tx/<src>/<dst>/<kind>         | Measurement, LocalEstimate, Control, Beacon | robots, base | channel |
| rx/<dst>/<src>/<kind>         | (same as tx)   | channel       | the receiving node, recorder |
| link/<src>/<dst>              | LinkDecision   | channel       | recorder                     |
| estimate                      | Estimate       | base          | world, recorder              |
| report/<robot>                | RobotReport    | robot         | world, recorder              |
| event/<node>                  | NodeEvent      | any node      | recorder, supervisor         |
| alive/<node>                  | liveliness token | every node  | world, supervisor            |

Nodes: ``world``, ``channel``, ``base``, ``recorder`` and robots named by their index (``0``, ``1``, ...).
``<kind>`` is ``meas`` (Measurement), ``info`` (LocalEstimate), ``ctrl`` (Control) or ``beacon`` (Beacon, with
``<dst>`` = ``all``: the proxy fans a beacon out to every other live robot, one decision per link).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

from commnav_swarm.messages import Beacon, Control, LocalEstimate, Measurement, Message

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

    def event(self, node: str) -> str:
        return f"{self.prefix}/event/{node}"

    def alive(self, node: str) -> str:
        return f"{self.prefix}/alive/{node}"

    @property
    def alive_all(self) -> str:
        return f"{self.prefix}/alive/*"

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
