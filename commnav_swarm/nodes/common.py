"""What every node shares: its options (:class:`~commnav_swarm.options.NodeOptions`) and the constants of the loop
that feeds it messages, ticks and deadlines (:class:`commnav_swarm.nodes.phase_node.PhaseNode`)."""

from __future__ import annotations

from commnav_swarm.options import NodeOptions  # the options record lives with every other run option

__all__ = ["SETTLE_S", "TICK", "TICK_WINDOW", "NodeOptions"]

SETTLE_S = 3.0
"""After the run, a node that relays to the recorder keeps receiving until the nodes it relays for have left (at
most this long), so that their last samples — late ones under the real-time clock — still reach the recording."""
TICK = "tick"
"""The relative key of the world's ticks (the inlet a node blocks on between steps)."""
TICK_WINDOW = 8
"""Ticks this many steps ahead are kept (a node that was paused catches up); further ones are rejected."""
