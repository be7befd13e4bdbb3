"""The inbox a base or robot keeps: packets delivered by the proxy, per step, ready for the role's step function."""

from __future__ import annotations

from typing import TYPE_CHECKING

from commnav_swarm.messages import Inbox
from commnav_swarm.nodes.runtime import Inbound
from commnav_swarm.packet import Packet
from commnav_swarm.roles import channel

if TYPE_CHECKING:  # common imports this module
    from commnav_swarm.nodes.common import NodeLoop


class InboxBuffer:
    """Lockstep: exactly one Inbox per step (a second one is a duplicate). Real time: every Inbox of the step until
    the node acts at ``share`` of the period; later ones are late."""

    def __init__(self, node: NodeLoop, me: str, share: float) -> None:
        self.node = node
        self.me = me
        self.share = share
        self.packets: dict[int, list[Packet]] = {}
        self.done: set[int] = set()

    def take(self, item: Inbound, msg: Inbox) -> None:
        node = self.node
        if node.opts.realtime and msg.step < node.step:
            node.note_late(msg.step, self.share, item.received_s)
        elif node.step_ok(item.key, msg.step):
            if msg.step in self.done:
                node.rt.reject("duplicate", item.key, f"second inbox for step {msg.step}")
                return
            self.packets.setdefault(msg.step, []).extend(channel.inbox_packets(msg, self.me))
            if not node.opts.realtime:
                self.done.add(msg.step)

    def complete(self, step: int) -> bool:
        return step in self.done

    def pop(self, step: int) -> list[Packet]:
        self.done.discard(step)
        return self.packets.pop(step, [])
