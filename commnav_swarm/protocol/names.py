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

# The phases of a step, in the order they run (their rows, with role, step function, inputs, outputs and real-time
# share, are the table of :mod:`commnav_swarm.phases`). Their names are protocol: an Outbox names the phase that
# sent it, an Inbox and a LinkBatch the phase that routed it.
TICK = "tick"
SENSE = "sense"
ROUTE_UP = "route_up"
FUSE = "fuse"
ROUTE_DOWN = "route_down"
ACT = "act"
ADVANCE = "advance"
ROUTE_NOW = "realtime"
"""What the real-time clock's channel routes instead of its two phases: each outbox on arrival."""
DEFAULT_SWARM = "default"
"""The swarm name of ``commnav node`` (and docker compose) unless ``--swarm`` says otherwise; ``commnav up`` names
each run's swarm anew instead (:func:`fresh_swarm_name`)."""
NOT_IN_A_CHUNK = "/*?#$ "
"""Characters a swarm name cannot hold: it is one chunk of Zenoh key expressions, without wildcards or spaces."""


def swarm_name_error(name: str) -> str | None:
    """Why ``name`` cannot be a swarm name (None if it can): it must be one non-empty key chunk without wildcards."""
    if not name or any(c in name for c in NOT_IN_A_CHUNK):
        return f"{name!r}: a swarm name must be a single Zenoh key chunk without wildcards (no / * $ ? # or spaces)"
    return None


def fresh_swarm_name() -> str:
    """A swarm name no other run uses (``run-`` and 8 random hex digits), so that swarms sharing a router never mix."""
    import secrets

    return f"run-{secrets.token_hex(4)}"


def robot_node(robot: int) -> str:
    """Node name of robot ``robot`` (its index as text)."""
    return str(robot)


def node_robot(node: str) -> int | None:
    """The robot index of a node name, or None for world/channel/base/recorder."""
    return int(node) if node.isdigit() else None


def role_of(node: str) -> str:
    """The role of a node name: ``robot`` for a robot index, else the name itself."""
    return ROBOT if node.isdigit() else node
