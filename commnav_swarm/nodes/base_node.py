"""The base-station process: fuses what the proxy delivered and (centralized) sends every connected robot its control.

Subscribes: ``tick``, ``rx/base`` (its Inbox: measurements or local estimates), ``event/world``.
Publishes: ``tx/base`` (its Outbox: the controls; empty when decentralized; learned maps), ``estimate``, ``map``.

Lockstep: it fuses step k when its up-phase Inbox arrives (bounded wait). Real time: it fuses at 40 % of the step
period with whatever has arrived; later packets are dropped and their lateness is recorded.
"""

from __future__ import annotations

from commnav_swarm.keys import BASE
from commnav_swarm.messages import Tick
from commnav_swarm.nodes.common import FUSE_SHARE, InboxNode, NodeOptions, main_of
from commnav_swarm.nodes.inbox import InboxBuffer
from commnav_swarm.packet import outbox
from commnav_swarm.roles import base


class BaseNode(InboxNode):
    role = "base"

    def __init__(self, opts: NodeOptions) -> None:
        super().__init__(opts, BASE)
        self.inbox = InboxBuffer(self, BASE, FUSE_SHARE)

    def run_node(self) -> int:
        rt = self.rt
        rt.open()
        rt.subscribe_inputs()
        rt.announce()
        state = base.start(self.env)
        while self.next_step():
            state = self.do_step(state, self.ticks.pop(self.step))
            self.step += 1
        return 0

    def do_step(self, state: base.BaseState, tick: Tick) -> base.BaseState:
        rt, k = self.rt, tick.step
        if self.opts.realtime:
            self.wait_until_share(k, FUSE_SHARE)
            self.flush_late(k)
        else:
            self.wait_phase(lambda: self.inbox.complete(k), "fusing")
        state, estimate, downlink = base.step(state, k, self.inbox.pop(k), self.env)
        rt.publish(rt.keys.tx(BASE), outbox(k, BASE, "fuse", downlink))
        rt.publish(rt.keys.estimate, estimate)
        if state.published is not None:
            rt.publish(rt.keys.map, state.published)
        return state


main = main_of(BaseNode)
