"""The processes of a swarm, written once as data: one row per role.

Each row says how many nodes the role has (one, or one per robot), what it needs before step 0 (``--require``),
whether it writes the recording, and which functions run it and give its state before step 0 (``module:function``,
loaded on use: reading this table loads no model, so the command line stays fast). ``commnav up`` spawns the rows in
:func:`spawn_order`, ``commnav node ROLE`` accepts their names, and ``docker/compose.yaml`` and its deployment in
network namespaces are checked against them (tests/test_phases.py). The phases each role runs are the rows of
:data:`commnav_swarm.phases.PHASES` that name it.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from commnav_swarm.protocol.names import BASE, CHANNEL, RECORDER, ROBOT, WORLD, robot_node

PHASE_NODE = "commnav_swarm.nodes.phase_node:main"
"""The node that runs a role's rows of the phase table (every role with phases)."""


def load(ref: str) -> Any:
    """The object a ``module:attr`` reference names."""
    module, attr = ref.split(":")
    return getattr(importlib.import_module(module), attr)


@dataclass(frozen=True, slots=True)
class Role:
    """One kind of process of a swarm."""

    name: str
    start: str | None  # ``module:function(env, node name) → state`` before step 0; None: a role without phases
    per_robot: bool = False  # one process per robot of the scenario (named by the robot's index)
    requires: tuple[str, ...] = ()  # nodes it waits for before step 0 (``--require``)
    records: bool = False  # it writes the recording (``--record``)
    entry: str = PHASE_NODE  # ``module:function(opts, role) → exit code`` that runs the process

    def main(self) -> Callable[..., int]:
        """The function that runs this role's process."""
        return load(self.entry)

    def initial(self) -> Callable[..., Any]:
        """``(env, node name) → state``: the role's state before step 0."""
        assert self.start is not None
        return load(self.start)

    def nodes(self, robots: int) -> list[str]:
        """The node names of this role in a swarm of ``robots`` robots."""
        return [robot_node(j) for j in range(robots)] if self.per_robot else [self.name]


ROLES: tuple[Role, ...] = (
    Role(WORLD, "commnav_swarm.phases:start_world", requires=(RECORDER,)),
    Role(CHANNEL, "commnav_swarm.phases:start_channel"),
    Role(BASE, "commnav_swarm.phases:start_base"),
    Role(ROBOT, "commnav_swarm.phases:start_robot", per_robot=True),
    Role(RECORDER, None, records=True, entry="commnav_swarm.nodes.recorder_node:main"),
)  # fmt: skip
"""The roles of a swarm: name, initial state, one node or one per robot, what it waits for, whether it records, its
process."""

ROLE = {r.name: r for r in ROLES}


def spawn_order() -> list[Role]:
    """The order ``commnav up`` starts the roles: what another role requires first, a role that requires others
    last (it waits for them), the rest in table order — recorder, channel, base, robots, world."""
    required = {name for r in ROLES for name in r.requires}
    return sorted(ROLES, key=lambda r: 0 if r.name in required else 2 if r.requires else 1)


def role_names() -> str:
    """``world, channel, base, robot or recorder``: how help and errors list the roles."""
    names = [r.name for r in ROLES]
    return ", ".join(names[:-1]) + " or " + names[-1]
