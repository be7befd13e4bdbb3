"""Node names and roles of a swarm (the vocabulary the protocol tables are written in).

Nodes: ``world``, ``channel``, ``base``, ``recorder`` and robots named by their index (``0``, ``1``, …); a beacon is
addressed to ``all``. A node's *role* is its name, except that every robot has the role ``robot``; the supervisor of
``commnav up`` watches the run without publishing.
"""

from __future__ import annotations

ROOT = "commnav"
"""Every key lives under ``commnav/<swarm>/``."""
BASE = "base"
WORLD = "world"
CHANNEL = "channel"
RECORDER = "recorder"
SUPERVISOR = "supervisor"
ROBOT = "robot"
BROADCAST = "all"
ROLES = (WORLD, CHANNEL, BASE, ROBOT, RECORDER, SUPERVISOR)


def robot_node(robot: int) -> str:
    """Node name of robot ``robot`` (its index as text)."""
    return str(robot)


def node_robot(node: str) -> int | None:
    """The robot index of a node name, or None for world/channel/base/recorder."""
    return int(node) if node.isdigit() else None


def role_of(node: str) -> str:
    """The role of a node name: ``robot`` for a robot index, else the name itself."""
    return ROBOT if node.isdigit() else node
